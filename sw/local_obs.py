"""From world state to the local layer's observation and interlock input: one path for both.

:class:`LocalObserver` reads the world's per-decision snapshot
(:meth:`armreflex.sim.world.World.snapshot`: joints, flange, arm spheres,
closest points to every obstacle, obstacle velocities), feeds the moving
obstacles to the obstacle tracker, asks the fuzzy controller for the reward
weights, and returns, from the same numbers, the observation
(:func:`armreflex.sw.observation.encode`) and the interlock's input
(:class:`armreflex.sw.backends.SafetyInput`). The training env
(``armreflex.training.envs``) and the HRL controller (:mod:`armreflex.sw.controller`)
both use it, so a policy sees exactly the inputs it was trained on.

The nearest-obstacle rule
-------------------------
Obstacles are ranked once per decision by their surface distance to the
arm, ``‖closest obstacle point − closest arm point‖``
(:func:`armreflex.sw.observation.nearest_obstacles`; ties keep the world's
order). The observation takes the ``K_OBSTACLES`` first; the interlock takes
the first ``interlock_slots`` *moving* ones, in the same order, with their
current and predicted centres (the interlock compares centres with the arm
spheres, so it needs no static shapes). Before this rule the interlock picked
its moving obstacles by centre distance to the spheres; both rules pick the
same set whenever a scene has at most ``interlock_slots`` moving obstacles
(every shipped scene), so the interlock's status is unchanged.

The table
---------
The table top is perceived like a static obstacle: its closest point to the
moving arm (:attr:`armreflex.sim.world.WorldState.table_clearance_m`) is one
more row for the nearest-obstacle rule (``vel = 0``, no predicted
displacement), it repels in the APF step (with its own, short influence
radius, :class:`armreflex.sw.apf.APFGains`), and the observation's
``clearance`` is the smaller of the obstacles' and the table's. The reward's
``d_min`` stays the obstacles' only: the arm works just above the table, and
eq. 4's 0.2 m threshold would punish every low goal. The interlock compares
arm spheres with moving obstacles, so the table is not in its input.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeAlias

import numpy as np
from armreflex.common.files import models_dir
from armreflex.sim.rates import MAX_JOINT_SPEED_RPS
from armreflex.sw import observation as obsmod
from armreflex.sw.apf import APFGains, apf_step
from armreflex.sw.backends import JudgedStep, SafetyInput
from armreflex.sw.fuzzy import FIXED_WEIGHTS, FuzzyWeights

if TYPE_CHECKING:
    from armreflex.sim.world import WorldState

APFRows: TypeAlias = Callable[["WorldState", np.ndarray], tuple[np.ndarray, np.ndarray]]
"""An observer's extra APF rows (:attr:`LocalObserver.apf_rows`, the planner option
:attr:`armreflex.sw.planners.PlannerOptions.apf_rows`): called with the decision's
snapshot and the tracker's predicted centres of the moving obstacles, (M, 5, 3) m at
+0.1 … +0.5 s, it returns ``(arm_points, obstacle_points)``, (K, 3) m each: K more
(closest arm point, obstacle point) pairs the APF step repels along, after the snapshot's
own. It changes the hint (and so the floor's action), not the observation's obstacle rows
or the interlock input."""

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
        Smallest arm–obstacle surface distance, m (inf without obstacles; the table excluded).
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
    table_m : float
        Surface distance of the moving arm to the table top, m.
    """

    ee: np.ndarray
    d_min: float
    dist: np.ndarray
    dyn: np.ndarray
    weights: np.ndarray
    dist_goal: float
    pred_disp: np.ndarray
    table_m: float = math.inf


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
    interlock_slots : int
        Obstacle rows of the interlock input (the accelerator image's ``n_obstacles``).
    gains : APFGains, optional
        Gains of the APF step ``dq_hint`` (default: :class:`~armreflex.sw.apf.APFGains`'
        defaults, the deployed prior).
    apf_rows : APFRows, optional
        More rows for the APF step (see :data:`APFRows`), asked for at every decision
        with moving obstacles when there is a predictor (``predictor != "none"``);
        default none, the deployed prior.
    decision_period_s : float, optional
        The decision period, s: what the judged step's sphere displacement is divided by
        into the SSM interlock's sphere velocities (:class:`~armreflex.sw.backends.SafetyInput`).
        Default: the period whose joint-step bound is ``max_dq_rad``
        (``max_dq_rad / MAX_JOINT_SPEED_RPS``, :mod:`armreflex.sim.rates`).
    """

    def __init__(
        self,
        predictor: str = "lstm",
        weights: str = "fuzzy",
        lstm_path: str | None = None,
        max_dq_rad: float = 0.1,
        interlock_slots: int = obsmod.K_OBSTACLES,
        gains: APFGains | None = None,
        apf_rows: APFRows | None = None,
        decision_period_s: float | None = None,
    ) -> None:
        if predictor not in PREDICTORS:
            raise ObserverConfigError(f"predictor={predictor!r}: expected one of {PREDICTORS}")
        if weights not in WEIGHT_MODES:
            raise ObserverConfigError(f"weights={weights!r}: expected one of {WEIGHT_MODES}")
        if not (isinstance(interlock_slots, int) and interlock_slots >= 1):
            raise ObserverConfigError(f"interlock_slots={interlock_slots!r}: must be an int >= 1")
        self.predictor_kind = predictor
        self.weight_mode = weights
        self.max_dq_rad = max_dq_rad
        self.interlock_slots = interlock_slots
        self.gains = gains
        self.apf_rows = apf_rows
        self.decision_period_s = (float(decision_period_s) if decision_period_s is not None
                                  else max_dq_rad / MAX_JOINT_SPEED_RPS)
        if not self.decision_period_s > 0:
            raise ObserverConfigError(f"decision_period_s={decision_period_s!r}: must be > 0")
        self._fuzzy = FuzzyWeights()
        self._tracker = _make_tracker(predictor, lstm_path)

    def reset(self) -> None:
        """Forget the obstacle histories (call at every episode start)."""
        if self._tracker is not None:
            self._tracker.reset()

    def observe(
        self, world: Any, waypoint: np.ndarray
    ) -> tuple[np.ndarray, LocalState, SafetyInput]:
        """Encode the world's current state toward ``waypoint``; call once per decision.

        Parameters
        ----------
        world : World
            Anything with :meth:`armreflex.sim.world.World.snapshot`.
        waypoint : ndarray (3,)
            The waypoint the local layer steers to, m.

        Returns
        -------
        obs : ndarray (OBS_DIM,), float32
        state : LocalState
        safety : SafetyInput
            The interlock's input under the same nearest-obstacle rule.
        """
        st = world.snapshot()
        q, ee, goal = st.q, st.ee_pos, st.goal_pos
        dist, arm, near = st.clearance_m, st.arm_points_m, st.obstacle_points_m
        pos, vel, dyn = st.obstacle_positions, st.obstacle_velocities, st.dynamic_mask
        n = len(pos)
        # the obstacle rows and then the table's (a static obstacle for the nearest-obstacle
        # rule: no velocity, no predicted displacement), built in place once
        rel = np.empty((n + 1, 3))
        vel_rows, disp_rows = np.zeros((n + 1, 3)), np.zeros((n + 1, 3))
        vel_rows[:n] = vel
        disp = disp_rows[:n]
        moving_idx = np.flatnonzero(dyn)
        n_dyn = len(moving_idx)
        if self._tracker is not None and n_dyn:
            self._tracker.update(st.time_s, pos[moving_idx])
            disp[moving_idx] = self._tracker.predicted_displacement()
        d_min = float(dist.min()) if n else math.inf
        to_goal = goal - ee
        dist_goal = math.sqrt(to_goal.dot(to_goal))  # np.linalg.norm's value, without its wrapper
        if self.weight_mode == "fixed":
            weights = np.asarray(FIXED_WEIGHTS, dtype=np.float64)
        else:
            v = vel[moving_idx]
            # ndarray.mean's value (its sum, then / n) without its wrapper
            speed = float(np.add.reduce(np.sqrt(np.add.reduce(v * v, axis=1)))) / n_dyn \
                if n_dyn else 0.0
            weights = self._fuzzy.weights(n_dyn, speed, dist_goal)
        table_m, table_arm, table_pt = st.table_clearance_m, st.table_arm_point_m, st.table_point_m
        rows_arm, rows_near = arm, near
        if self.apf_rows is not None and self._tracker is not None and n_dyn:
            extra_arm, extra_near = self.apf_rows(st, self._tracker.predict())
            rows_arm = np.vstack([np.reshape(arm, (-1, 3)), extra_arm])
            rows_near = np.vstack([np.reshape(near, (-1, 3)), extra_near])
        hint = apf_step(q, ee, waypoint, goal, rows_arm, rows_near, self.gains,
                        max_dq_rad=self.max_dq_rad, frames=st.dh_frames, spheres_m=st.spheres_m,
                        table=(table_arm, table_pt))
        np.subtract(near, arm, out=rel[:n])
        np.subtract(table_pt, table_arm, out=rel[n])
        order = obsmod.nearest_obstacles(rel)
        obs = obsmod.encode(q, ee, waypoint, hint, rel, vel_rows, disp_rows,
                            min(d_min, table_m), weights, max_dq_rad=self.max_dq_rad, order=order)
        is_moving = np.zeros(n + 1, dtype=bool)  # the table row does not move
        is_moving[:n] = dyn
        moving = order[is_moving[order]][: self.interlock_slots]
        cur = pos[moving]
        # the step judged by an SSM interlock: the hint as the observation carries it (the
        # floor's executed step, bit for bit); its sphere velocities are computed on demand
        step = JudgedStep(np.array(q, dtype=np.float64),
                          obs[obsmod.FIELDS["dq_hint"].slice].astype(np.float64)
                          * self.max_dq_rad, self.decision_period_s)
        safety = SafetyInput.padded(np.array(st.spheres_m), cur, cur + disp[moving],
                                    self.interlock_slots, vel[moving], step)
        state = LocalState(ee, d_min, dist, dyn, weights, dist_goal, disp, table_m)
        return obs, state, safety


def _make_tracker(kind: str, lstm_path: str | None):
    if kind == "none":
        return None
    # deferred: the LSTM predictor loads torch
    from armreflex.sw import predictor as pred

    if kind == "lstm":
        path = Path(lstm_path) if lstm_path else models_dir() / "lstm.pt"
        if not path.is_file():
            raise ObserverConfigError(
                f"lstm_path={str(path)!r}: no such file (train it: armreflex train lstm)"
            )
        return pred.ObstacleTracker(pred.LSTMPredictor.load(path))
    return pred.ObstacleTracker(pred.ConstantVelocityPredictor())
