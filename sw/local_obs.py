"""From world state to the local layer's observation: the one path both training and the robot take.

:class:`LocalObserver` reads the world's public state (joints, end effector,
closest points to every obstacle, obstacle velocities), feeds the dynamic
obstacles to the obstacle tracker, asks the fuzzy controller for the reward
weights, and calls :func:`armreflex.sw.observation.encode`. The training env
(``armreflex.training.envs``) and the HRL controller (:mod:`armreflex.sw.controller`)
both use it, so a policy sees exactly the inputs it was trained on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from armreflex.common.files import models_dir
from armreflex.sw import observation as obsmod
from armreflex.sw.astar_apf import apf_step
from armreflex.sw.fuzzy import FIXED_WEIGHTS, FuzzyWeights

PREDICTORS = ("lstm", "cv", "none")
WEIGHT_MODES = ("fuzzy", "fixed")


class ObserverConfigError(ValueError):
    """A bad predictor or weight mode, or a missing LSTM file."""


@dataclass
class LocalState:
    """What one observation was built from (for rewards, the interlock and logging).

    Attributes
    ----------
    ee : ndarray (3,)
        End-effector position, m.
    d_min : float
        Smallest arm–obstacle surface distance, m (inf without obstacles).
    dist : ndarray (N,)
        Surface distance per obstacle, m.
    dyn : ndarray of bool (N,)
        Which obstacles move.
    weights : ndarray (3,)
        Fuzzy (or fixed) weights w1, w2, w3.
    dist_goal : float
        End effector to the final goal, m.
    pred_disp : ndarray (N, 3)
        Predicted displacement at the horizon per obstacle (zero for static ones), m.
    """

    ee: np.ndarray
    d_min: float
    dist: np.ndarray
    dyn: np.ndarray
    weights: np.ndarray
    dist_goal: float
    pred_disp: np.ndarray


class LocalObserver:
    """Builds observation-layout vectors from a :class:`armreflex.sim.world.World`.

    Parameters
    ----------
    predictor : {"lstm", "cv", "none"}
        Obstacle predictor for ``pred_rel``; ``"none"`` (the no-LSTM ablation
        and the end-to-end baselines) gives zero predicted displacement.
    weights : {"fuzzy", "fixed"}
        Reward weights shown to the policy: the fuzzy controller or the
        fixed-weight ablation.
    lstm_path : str, optional
        LSTM weights for ``predictor="lstm"`` (default ``lstm.pt`` in
        :func:`~armreflex.common.files.models_dir`).
    max_dq_rad : float
        Per-decision joint step bound, rad (scales ``dq_hint``).
    """

    def __init__(
        self,
        predictor: str = "lstm",
        weights: str = "fuzzy",
        lstm_path: str | None = None,
        max_dq_rad: float = 0.1,
    ) -> None:
        if predictor not in PREDICTORS:
            raise ObserverConfigError(f"predictor={predictor!r}: expected one of {PREDICTORS}")
        if weights not in WEIGHT_MODES:
            raise ObserverConfigError(f"weights={weights!r}: expected one of {WEIGHT_MODES}")
        self.predictor_kind = predictor
        self.weight_mode = weights
        self.max_dq_rad = max_dq_rad
        self._fuzzy = FuzzyWeights()
        self._tracker = _make_tracker(predictor, lstm_path)

    def reset(self) -> None:
        """Forget the obstacle histories (call at every episode start)."""
        if self._tracker is not None:
            self._tracker.reset()

    def observe(self, world: Any, waypoint: np.ndarray) -> tuple[np.ndarray, LocalState]:
        """Encode the world's current state toward ``waypoint``; call once per decision.

        Returns
        -------
        obs : ndarray (OBS_DIM,), float32
        state : LocalState
        """
        q = np.asarray(world.q, dtype=np.float64)
        ee = np.asarray(world.ee_pos, dtype=np.float64)
        cl = world.clearance()
        dist = np.asarray(cl.per_obstacle_m, dtype=np.float64).reshape(-1)
        arm = np.asarray(cl.arm_points, dtype=np.float64).reshape(-1, 3)
        near = np.asarray(cl.obstacle_points, dtype=np.float64).reshape(-1, 3)
        pos = np.asarray(world.obstacle_positions, dtype=np.float64).reshape(-1, 3)
        vel = np.asarray(world.obstacle_velocities, dtype=np.float64).reshape(-1, 3)
        dyn = np.asarray(world.dynamic_mask, dtype=bool).reshape(-1)
        disp = np.zeros_like(pos)
        if self._tracker is not None and dyn.any():
            self._tracker.update(float(world.time_s), pos[dyn])
            disp[dyn] = np.asarray(self._tracker.predicted_displacement(), dtype=np.float64)
        d_min = float(dist.min()) if len(dist) else math.inf
        goal = np.asarray(world.goal_pos, dtype=np.float64)
        dist_goal = float(np.linalg.norm(goal - ee))
        if self.weight_mode == "fixed":
            weights = np.asarray(FIXED_WEIGHTS, dtype=np.float64)
        else:
            n_dyn = int(dyn.sum())
            speed = float(np.linalg.norm(vel[dyn], axis=1).mean()) if n_dyn else 0.0
            weights = self._fuzzy.weights(n_dyn, speed, dist_goal)
        hint = apf_step(q, ee, waypoint, goal, arm, near, max_dq_rad=self.max_dq_rad)
        obs = obsmod.encode(
            q, ee, waypoint, hint, near - arm, vel, disp,
            d_min if math.isfinite(d_min) else obsmod.PAD_DISTANCE_M, weights,
            max_dq_rad=self.max_dq_rad,
        )
        return obs, LocalState(ee, d_min, dist, dyn, weights, dist_goal, disp)


def _make_tracker(kind: str, lstm_path: str | None):
    if kind == "none":
        return None
    from armreflex.sw import predictor as pred

    if kind == "lstm":
        path = Path(lstm_path) if lstm_path else models_dir() / "lstm.pt"
        if not path.is_file():
            raise ObserverConfigError(
                f"lstm_path={str(path)!r}: no such file (train it: armreflex train lstm)"
            )
        return pred.ObstacleTracker(pred.LSTMPredictor.load(path))
    return pred.ObstacleTracker(pred.ConstantVelocityPredictor())
