"""The MPC's optimiser: the forecast, the candidates, MPPI weighting and the warm start.

:class:`MPCOptimizer` is the whole sampler in one class, as pytorch-mppi's is; the
roll-outs and costs it calls are functions of :mod:`armreflex.sw.mpc_rollout`.
:class:`Forecast` turns the predictor's (or the oracle's) output into obstacle centres
at every roll-out step. What each part does and why is :mod:`armreflex.sw.mpc`'s
module docstring.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from armreflex.sim.oracle import MotionOracle
from armreflex.sim.task import ReachTask
from armreflex.sw import predictor as pred
from armreflex.sw.mpc_body import ArmBody
from armreflex.sw.mpc_config import MPCSettings
from armreflex.sw.mpc_geometry import StaticSDF, StaticShapes
from armreflex.sw.mpc_rollout import (
    PLAN_STEP_S,
    Candidates,
    GateModel,
    Problem,
    SsmGateModel,
    Timer,
    rollout,
    rollout_open_loop,
    score,
)

SEED_TAG = 0x3C0
"""The sampler's generator is ``default_rng([episode seed, SEED_TAG])``, reseeded at reset."""


def shift_plan(plan: np.ndarray, steps: float) -> np.ndarray:
    """The warm start: ``plan`` (H, 6) advanced by ``steps`` plan steps (0 < steps ≤ 1).

    The plan's steps are piecewise constant in time; advancing by a fraction blends each
    step with the next one, and the last step repeats. ``steps = 1`` (the 25 Hz loop) is
    the plain shift ``plan[1:] + plan[-1:]``, exactly.
    """
    nxt = np.concatenate([plan[1:], plan[-1:]])
    if steps == 1.0:
        return nxt
    return (1.0 - steps) * plan + steps * nxt


class PredictionTap:
    """Keeps the observer's predictions: a :data:`~armreflex.sw.local_obs.APFRows` hook
    that adds no rows.

    :class:`~armreflex.sw.local_obs.LocalObserver` hands its ``apf_rows`` hook the
    tracker's predictions of every moving obstacle (the shipped LSTM, from the sensor's
    positions) at every decision. Returning no rows leaves the APF step, and so the
    floor's action and the observation, exactly as they are (tested); keeping the
    predictions lets the ``mpc`` planner use the observer's one LSTM pass per decision
    instead of running the LSTM a second time.
    """

    def __init__(self) -> None:
        self.predicted: np.ndarray | None = None

    def __call__(self, state: Any, predicted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Keep ``predicted`` (M, 5, 3); no extra rows."""
        self.predicted = np.asarray(predicted, dtype=np.float64)
        return np.zeros((0, 3)), np.zeros((0, 3))


class Forecast:
    """The moving obstacles' centres over the horizon, once per decision for all of them.

    Parameters
    ----------
    kind : {"lstm", "cv", "oracle"}
        ``lstm``: the observer's LSTM predictions, through ``tap``; ``cv``: constant
        velocity (:class:`~armreflex.sw.predictor.ConstantVelocityPredictor` over the
        same :class:`~armreflex.sw.predictor.ObstacleTracker` history); ``oracle``:
        the true future (:class:`armreflex.sim.oracle.MotionOracle`).
    horizon_steps : int
    tap : PredictionTap, optional
        Required for ``kind="lstm"``.
    """

    def __init__(self, kind: str, horizon_steps: int, tap: PredictionTap | None = None) -> None:
        if kind not in ("lstm", "cv", "oracle") or (kind == "lstm" and tap is None):
            raise ValueError(f"Forecast: kind {kind!r} (lstm needs a tap)")
        self.kind = kind
        self.tap = tap
        self.tracker: pred.ObstacleTracker | None = None
        if kind == "cv":
            self.tracker = pred.ObstacleTracker(pred.ConstantVelocityPredictor())
        self.oracle: MotionOracle | None = None
        # weights of [now, +0.1 … +0.5 s] at each roll-out step (linear, then extrapolated)
        t = PLAN_STEP_S * np.arange(horizon_steps + 1)
        knots = pred.PREDICTION_DT_S * np.arange(pred.HORIZON_STEPS + 1)
        w = np.zeros((len(t), len(knots)))
        for h, th in enumerate(t):
            j = min(int(th / pred.PREDICTION_DT_S + 1e-9), len(knots) - 2)
            f = (th - knots[j]) / pred.PREDICTION_DT_S
            w[h, j], w[h, j + 1] = 1.0 - f, f
        self._weights = w

    def reset(self, world: Any) -> None:
        """Forget the histories; the oracle learns the world's rates."""
        if self.tracker is not None:
            self.tracker.reset()
        if self.tap is not None:
            self.tap.predicted = None
        if self.kind == "oracle":
            self.oracle = MotionOracle.for_world(world)

    def update(self, time_s: float, positions: np.ndarray) -> None:
        """Feed the sensor's positions of the moving obstacles (every decision)."""
        if self.tracker is not None and len(positions):
            self.tracker.update(time_s, positions)

    def centres(self, world: Any, now: np.ndarray, arm_path_m: np.ndarray) -> np.ndarray:
        """Centres now and at each roll-out step, (H + 1, M, 3), m.

        ``now`` is what the sensor reports; ``arm_path_m`` (H, 3) the planned flange
        path the oracle's targeted models aim at.
        """
        if len(now) == 0:
            return np.zeros((len(self._weights), 0, 3))
        if self.oracle is not None:
            return self.oracle.future_positions(world, arm_path_m)
        if self.tap is not None:
            future = self.tap.predicted  # this decision's, from the observer
        else:
            future = self.tracker.predict()  # (M, 5, 3) at +0.1 … +0.5 s
        knots = np.concatenate([now[:, None], future], axis=1)  # (M, 6, 3)
        out = np.einsum("hj,mjk->hmk", self._weights, knots)
        return out


@dataclass(frozen=True)
class Choice:
    """What the last decision weighed (for tests and diagnostics).

    Attributes
    ----------
    costs : ndarray (K,)
        Every candidate's cost.
    first_steps : ndarray (K, 6)
        Every candidate's first joint step, rad.
    apf : int or None
        The floor's candidate.
    plan_cost : float
        The cost of the plan whose first step was taken (never above ``costs[apf]``).
    which : str
        ``"apf"``, ``"mean"`` (the MPPI-weighted plan) or ``"other"``.
    """

    costs: np.ndarray
    first_steps: np.ndarray
    apf: int | None
    plan_cost: float
    which: str


@dataclass
class DecisionContext:
    """What one decision needs besides the observation: the world, its snapshot, the task."""

    world: Any
    state: Any
    task: ReachTask


class MPCOptimizer:
    """The sampler: candidates, roll-outs, MPPI weights and the warm start (module docstring).

    Parameters
    ----------
    settings : MPCSettings
    forecast : Forecast
    max_dq_rad : float
        The joint step bound per plan step (:data:`~armreflex.sw.mpc_rollout.PLAN_STEP_S`),
        rad.
    step_ratio : float
        The loop's decision period over the plan step (1 at 25 Hz, 0.25 at 100 Hz): how
        far the warm start shifts the last plan per decision, and the share of a plan
        step one decision applies (:meth:`applied` takes the applied step in loop units).
    """

    def __init__(self, settings: MPCSettings, forecast: Forecast,
                 max_dq_rad: float = 0.1, step_ratio: float = 1.0) -> None:
        if not 0.0 < step_ratio <= 1.0:
            raise ValueError(f"MPCOptimizer: step_ratio={step_ratio!r}: the loop's period must "
                             f"be a share (0, 1] of the {PLAN_STEP_S} s plan step")
        self.settings = settings
        self.forecast = forecast
        self.max_dq_rad = float(max_dq_rad)
        self.step_ratio = float(step_ratio)
        self.timer = Timer()
        self.chosen = {"apf": 0, "mean": 0, "other": 0}
        # per static map (shapes or none): the APF candidate's body and the costs' body
        self._bodies = {fine: (ArmBody(with_fine=fine), ArmBody(with_fine=fine,
                                                                with_spheres=False))
                        for fine in (True, False)}
        self.gate: GateModel | SsmGateModel | None = None
        self._sdf_cache: dict[tuple, StaticSDF] = {}
        self.rng = np.random.default_rng(0)
        self._clear_plan()

    def _clear_plan(self) -> None:
        self.last: Choice | None = None
        self.plan: np.ndarray | None = None
        self.ee_plan: np.ndarray | None = None
        self.prev_dq = np.zeros(6)

    def reset(self, world: Any) -> None:
        """A new episode: seed the sampler from the episode's seed, read the static map."""
        self.rng = np.random.default_rng([int(world.seed), SEED_TAG])
        self._clear_plan()
        self.shapes = StaticShapes(world.scene.static)
        key = tuple((o.shape, *np.asarray(o.position).tolist(),
                     *np.asarray(o.half_extents_m).tolist(), o.radius_m, o.height_m, o.yaw_rad)
                    for o in world.scene.static)
        if len(self.shapes) and key not in self._sdf_cache:
            self._sdf_cache = {key: StaticSDF(self.shapes)}  # one map at a time
        self.sdf = self._sdf_cache.get(key) if len(self.shapes) else None
        self.apf_body, self.body = self._bodies[len(self.shapes) > 0]

    def applied(self, dq: np.ndarray) -> None:
        """The step the world got (after the gate, loop units): the next plan's smoothness
        reference, as a plan step."""
        self.prev_dq = np.asarray(dq, dtype=np.float64) / self.step_ratio

    # -- one decision -------------------------------------------------------------------

    def decide(self, ctx: DecisionContext, hint_rad: np.ndarray) -> np.ndarray:
        """The MPC's joint step for this decision (before the interlock gate), rad (6,)."""
        s, timer = self.settings, self.timer
        st, task = ctx.state, ctx.task
        t = time.thread_time()
        dyn = np.asarray(st.dynamic_mask)
        arm_path = self._arm_path(np.asarray(st.ee_pos))
        centres = self.forecast.centres(ctx.world, np.asarray(st.obstacle_positions)[dyn],
                                        arm_path)
        t = timer.add("prediction", t)
        problem = Problem(np.asarray(st.q, dtype=np.float64), self.prev_dq,
                          np.asarray(task.waypoints), int(task.index), task.eps_m, centres,
                          np.asarray(st.obstacle_radii)[dyn], np.asarray(hint_rad),
                          self.shapes, self.sdf, self.max_dq_rad, self.gate)
        cand = self._candidates(problem, np.asarray(st.ee_pos))
        timer.add("sampling", t)
        ro = rollout(problem, cand, s, self.apf_body, timer)
        cost = score(problem, ro, s, self.body, timer)
        t = time.thread_time()
        best = int(np.argmin(cost))
        plan, ee_plan, which = ro.actions[best], ro.ee[:, best], "apf" if best == cand.apf \
            else "other"
        plan_cost = float(cost[best])
        w = np.exp(-(cost - cost[best]) / s.temperature)
        w /= w.sum()
        if s.refine_mean and w[best] < 0.99:  # else the weighted plan is the best one's
            mean = np.einsum("k,khj->hj", w, ro.actions)[None]
            timer.add("sampling", t)
            ro_mean = rollout_open_loop(problem, mean, s, self.body, timer)
            cost_mean = score(problem, ro_mean, s, self.body, timer)[0]
            t = time.thread_time()
            if cost_mean <= cost[best]:
                plan, ee_plan, which = ro_mean.actions[0], ro_mean.ee[:, 0], "mean"
                plan_cost = float(cost_mean)
        self.chosen[which] += 1
        self.last = Choice(cost, ro.actions[:, 0].copy(), cand.apf, plan_cost, which)
        self.plan = shift_plan(plan, self.step_ratio)
        self.ee_plan = ee_plan.copy()
        timer.add("sampling", t)
        timer.close_decision()
        return plan[0].copy()

    def _arm_path(self, ee: np.ndarray) -> np.ndarray:
        """The flange at the start of each roll-out step under the last plan (the oracle's aim)."""
        H = self.settings.horizon_steps
        path = np.repeat(ee[None], H, axis=0)
        if self.ee_plan is not None:
            path[1:] = self.ee_plan[1:H]
        return path

    def _candidates(self, problem: Problem, ee: np.ndarray) -> Candidates:
        """Draw this decision's K candidates (module docstring, step 3); sample 0 is the floor."""
        s, rng = self.settings, self.rng
        K, H = s.samples, s.horizon_steps
        attract = np.ones((K, H))
        dodge = np.zeros((K, H, 3))
        joint = np.zeros((K, H, 6))
        n_warm = round(s.warm_fraction * K) if self.plan is not None else 0
        n_dodge, n_hold = round(s.dodge_fraction * K), round(s.hold_fraction * K)
        n_dodge = min(n_dodge, K - 2 - n_warm)
        n_hold = min(n_hold, K - 2 - n_warm - n_dodge)
        noise = self._noise(K, H)
        i = 2  # 0: the floor's APF roll-out, 1: pure attraction
        if n_warm:
            attract[i: i + n_warm] = 0.0
            joint[i: i + n_warm] = self.plan
            joint[i + 1: i + n_warm] += noise[i + 1: i + n_warm]  # the first: the plan exactly
            i += n_warm
        i = self._dodges(problem, ee, attract, dodge, joint, noise, i, n_dodge)
        for n, row in enumerate(range(i, i + n_hold)):
            wait = 1 + (n * H) // max(1, n_hold)  # hold 1 … H steps, then go
            attract[row, :wait] = -0.5 if n % 2 else 0.0  # every other one backs off
        i += n_hold
        bias = rng.normal(0.0, s.joint_bias_rad, (K - i, 1, 6))
        joint[i:] = bias + noise[i:]
        return Candidates(attract, dodge, joint, apf=0)

    def _dodges(self, problem: Problem, ee: np.ndarray, attract: np.ndarray, dodge: np.ndarray,
                joint: np.ndarray, noise: np.ndarray, i: int, n: int) -> int:
        """Fill ``n`` Cartesian dodges from row ``i``: half sideways at random, half away from
        a moving obstacle's predicted closest approach to the flange; returns the next row."""
        s, rng = self.settings, self.rng
        H = s.horizon_steps
        units = rng.normal(size=(n, 3))
        centres = problem.centres[1:]  # (H, M, 3)
        if centres.shape[1]:
            gap = ee - centres  # (H, M, 3)
            dist = np.linalg.norm(gap, axis=-1)
            for r in range(0, n, 2):
                m = int(rng.integers(centres.shape[1]))
                units[r] = gap[int(np.argmin(dist[:, m])), m] + 0.02 * units[r]
        units /= np.maximum(np.linalg.norm(units, axis=1, keepdims=True), 1e-9)
        size = s.dodge_max_m * rng.uniform(0.25, 1.0, n)
        lasts = rng.integers(2, H + 1, n)
        scales = rng.choice(np.array([0.0, 0.5, 1.0]), n)
        for r in range(n):
            dodge[i + r, : lasts[r]] = size[r] * units[r]
            attract[i + r] = scales[r]
            joint[i + r] = 0.5 * noise[i + r]
        return i + n

    def _noise(self, K: int, H: int) -> np.ndarray:
        """AR(1) joint noise (K, H, 6), rad: smooth over the horizon."""
        s = self.settings
        beta = s.noise_correlation
        white = self.rng.normal(0.0, s.noise_rad, (K, H, 6))
        out = np.empty_like(white)
        out[:, 0] = white[:, 0]
        scale = math.sqrt(max(0.0, 1.0 - beta * beta))
        for h in range(1, H):
            out[:, h] = beta * out[:, h - 1] + scale * white[:, h]
        return out
