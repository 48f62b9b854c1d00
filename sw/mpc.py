"""Sampling MPC in joint space: the planners ``mpc``, ``mpc-cv`` and ``mpc-oracle``.

A planner that looks ahead (issue 32): every decision it rolls K candidate
feedback policies out over H decisions (``sw/configs/mpc.toml``: K = 64,
H = 13, a 0.52 s look-ahead) on the kinematic arm model, scores each roll-out
against where the moving obstacles are predicted to be, and applies the first
joint step of the MPPI-weighted plan (:class:`~armreflex.sw.mpc_optimizer.MPCOptimizer`),
as STORM and cuRobo's MPC do on a GPU, here in numpy on one CPU core.

What a decision does (:meth:`MPCPlanner.act`)
---------------------------------------------
1. The deployed global layer's periodic check, the task's eq.-1 and stall
   advance, and the observation and interlock input of the floor
   (:class:`~armreflex.sw.local_obs.LocalObserver`): the same pieces as the
   HRL controller, constructed, not copied.
2. Prediction, once per decision for all moving obstacles, from the sensor's
   sampled positions (contract 12): the shipped LSTM (``mpc``: the observer's own
   pass, through :class:`~armreflex.sw.mpc_optimizer.PredictionTap`) or constant
   velocity (``mpc-cv``), interpolated to the roll-out steps (+0.04 … +0.52 s;
   past the predictor's 0.5 s, extrapolated at its last velocity). ``mpc-oracle``
   reads the true future from :class:`armreflex.sim.oracle.MotionOracle`
   instead: the privileged measuring instrument, and the only planner that sees it.
3. Candidates (:mod:`armreflex.sw.mpc_rollout`): the floor's own APF step
   recomputed along its roll-out (always sample 0, so that for its cost the
   MPC is never worse than the floor's action); the last plan shifted by one
   step, exact and with noise (the warm start); the APF attraction with joint
   offsets and noise; Cartesian dodges (sideways, or away from an obstacle's
   predicted closest approach); hold-then-go and back-off.
4. Costs: the remaining path via the current waypoint to the goal (a roll-out
   inside the goal tolerance stops paying cost); clearance of the arm's
   capsules from each obstacle's predicted centre at each step; the table and
   the static shapes, exact (:mod:`armreflex.sw.mpc_geometry`); joint limits
   and self-collision; smoothness and energy of Δq. The roll-outs slow and stop
   where the interlock would (:func:`~armreflex.sw.mpc_rollout.gate_model`: either rule).
5. MPPI: weights ``exp(−(S − S_min)/T)``; the weighted plan is rolled out too
   and kept only if it scores at least as well as the best candidate, so the
   executed plan never costs more than the floor's roll-out.
6. The interlock gates the step (:class:`~armreflex.sw.prior.PriorBackend`'s gate,
   through the :class:`~armreflex.sw.backends.Watchdog`), and the goal handover
   hands the last centimetres to the floor when the MPC stalls there, as the
   HRL controller's does.

Why vectorised numpy, not ``pytorch-mppi``
------------------------------------------
The candidates are feedback policies: each roll-out step needs the forward
kinematics and a damped pseudo-inverse of K Jacobians before the next step can
be taken, so a decision is a few hundred small array operations on K = 64 rows,
and their per-call overhead, not the arithmetic, sets the time. Torch's is
larger on this CPU: one step's batched kinematics took 0.25 ms in torch against
0.12 ms in numpy, the pseudo-inverse 0.105 against 0.075 ms (one thread, the
same process; ``benchmarks/bench_decision.py --mpc-only`` prints the comparison).
As in pytorch-mppi, the optimiser is one readable class and the dynamics and
costs are functions.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

import numpy as np
from armreflex.common.files import models_dir
from armreflex.hw_model.image import AcceleratorImage, load_planner_image
from armreflex.hw_model.interlock import Status
from armreflex.sim.kinematics import N_SPHERES
from armreflex.sim.rates import GLOBAL_PERIOD_S, REFERENCE_PERIOD_S, decision_hz_of, max_dq_rad
from armreflex.sim.task import STALL_S, ReachTask
from armreflex.sw import predictor as pred
from armreflex.sw.apf import gains_at_period
from armreflex.sw.backends import Backend, Decision, SafetyInput, Watchdog
from armreflex.sw.controller import (
    GLOBAL_POLICY,
    GOAL_HANDOVER_M,
    HANDOVER_HOLD_S,
    SPECS,
    GoalHandover,
    loop_counts,
    planner_image,
)
from armreflex.sw.global_plan import GlobalLayer
from armreflex.sw.local_obs import LocalObserver
from armreflex.sw.mpc_config import MPCSettings, load_settings
from armreflex.sw.mpc_optimizer import DecisionContext, Forecast, MPCOptimizer, PredictionTap
from armreflex.sw.mpc_rollout import PLAN_STEP_S, gate_model
from armreflex.sw.observation import FIELDS, K_OBSTACLES, OBS_LAYOUT_VERSION
from armreflex.sw.policy_io import MLPPolicy
from armreflex.sw.prior import PriorBackend

logger = logging.getLogger(__name__)

MPC_PLANNERS = ("mpc", "mpc-cv", "mpc-oracle")
"""The MPC planners by CLI name: LSTM, constant-velocity and true-future prediction."""
PREDICTION = {"mpc": "lstm", "mpc-cv": "cv", "mpc-oracle": "oracle"}
HINT = FIELDS["dq_hint"].slice


class MPCBackend(Backend):
    """The MPC as a backend: its step, gated by the floor's interlock (inside the watchdog).

    Parameters
    ----------
    prior : PriorBackend
        Supplies the image and the gate: the MPC's step takes the hint's place in a
        copy of the observation, and the prior's :meth:`~PriorBackend.decide` gates it
        exactly as it gates the floor's.
    optimizer : MPCOptimizer
    """

    name = "mpc"

    def __init__(self, prior: PriorBackend, optimizer: MPCOptimizer) -> None:
        super().__init__(prior.image)
        self.prior = prior
        self.optimizer = optimizer
        self.context: DecisionContext | None = None

    def decide(self, obs: np.ndarray, safety: SafetyInput) -> Decision:
        """Plan, then gate (the context is set by :meth:`MPCPlanner.act` just before).

        The plan is in 40 ms plan steps at every loop rate: the hint (the floor's step of
        one loop period) is scaled up to a plan step, and the plan's first step down to
        one loop period (``step_ratio``; both identities at 25 Hz).
        """
        if self.context is None:
            raise RuntimeError("MPCBackend.decide: no context (call through MPCPlanner.act)")
        ratio = self.optimizer.step_ratio
        hint = np.asarray(obs, dtype=np.float64)[HINT] * self.prior.max_dq_rad
        dq = self.optimizer.decide(self.context, hint / ratio if ratio != 1.0 else hint)
        if ratio != 1.0:
            dq = dq * ratio
        plan_obs = np.asarray(obs, dtype=np.float64).copy()
        plan_obs[HINT] = dq / self.prior.max_dq_rad
        return self.prior.decide(plan_obs, safety)


class MPCPlanner:
    """A planner (the evaluation loop calls :meth:`reset` and :meth:`act`): the MPC.

    Parameters
    ----------
    name : str
        One of :data:`MPC_PLANNERS`.
    settings : MPCSettings
    image : AcceleratorImage
        The floor's accelerator image: the interlock the MPC is gated by.
    models : Path
        The models folder (the LSTM, the global policy).
    realtime : bool
        Hold decisions that miss ``deadline_s`` of wall time (the demo, a robot); off in
        evaluation, where late decisions are counted, never held.
    decision_period_s : float
        The loop's decision period, s (25 to 100 Hz, :mod:`armreflex.sim.rates`): the
        floor's step, the interlock and the watchdog run at it; the roll-outs keep their
        40 ms plan steps (:data:`~armreflex.sw.mpc_rollout.PLAN_STEP_S`).
    deadline_s, global_period_s, replan_distance_m, stall_s, goal_handover_m,
    handover_hold_s
        As :class:`~armreflex.sw.controller.HRLController`'s (``deadline_s`` defaults
        to the period).
    """

    def __init__(self, name: str, settings: MPCSettings, image: AcceleratorImage, models: Path,
                 realtime: bool = False, decision_period_s: float = REFERENCE_PERIOD_S,
                 deadline_s: float | None = None, global_period_s: float = GLOBAL_PERIOD_S,
                 replan_distance_m: float = 0.25, stall_s: float = STALL_S,
                 goal_handover_m: float | None = GOAL_HANDOVER_M,
                 handover_hold_s: float = HANDOVER_HOLD_S) -> None:
        if name not in MPC_PLANNERS:
            raise ValueError(f"unknown MPC planner {name!r}; choose one of {MPC_PLANNERS}")
        self.name, self.settings, self.image = name, settings, image
        self.backend_name = "mpc"
        self.decision_period_s = float(decision_period_s)
        loop_dq = max_dq_rad(self.decision_period_s)
        lstm = models / pred.LSTM_FILE
        self._prior = PriorBackend(image, loop_dq)
        tap = PredictionTap() if PREDICTION[name] == "lstm" else None
        forecast = Forecast(PREDICTION[name], settings.horizon_steps, tap)
        self.optimizer = MPCOptimizer(settings, forecast, max_dq_rad(PLAN_STEP_S),
                                      step_ratio=self.decision_period_s / PLAN_STEP_S)
        if settings.model_interlock:  # the image's rule, radii or SSM, in the roll-outs
            self.optimizer.gate = gate_model(image.interlock)
        self.engine = MPCBackend(self._prior, self.optimizer)
        self.watchdog = Watchdog(self.engine, deadline_s or self.decision_period_s,
                                 realtime=realtime)
        # the floor's observer, the same for all three: the hint (the APF candidate's first
        # step) and the interlock's input; only the roll-outs' forecast differs between them
        self.observer = LocalObserver(SPECS["apf"].predictor, SPECS["apf"].weights, str(lstm),
                                      max_dq_rad=loop_dq, interlock_slots=image.n_obstacles,
                                      gains=gains_at_period(None, self.decision_period_s),
                                      apf_rows=tap)
        self.global_layer = GlobalLayer(MLPPolicy.load(models / GLOBAL_POLICY), global_period_s,
                                        replan_distance_m)
        self.task = ReachTask(stall_s=stall_s)
        self.handover = GoalHandover(goal_handover_m, handover_hold_s)
        self.status_counts = np.zeros(3, dtype=np.int64)
        self.local_latency_s: list[float] = []
        self.last_obs = np.zeros(0, dtype=np.float32)
        self.last_safety: SafetyInput | None = None
        self._counts_at_reset = self._counts()

    def _counts(self) -> dict[str, int]:
        """Running totals behind :meth:`episode_stats` (the HRL controller's keys)."""
        return loop_counts(self)

    def episode_stats(self) -> dict[str, int]:
        """This episode's counts, as :meth:`HRLController.episode_stats
        <armreflex.sw.controller.HRLController.episode_stats>`."""
        now, then = self._counts(), self._counts_at_reset
        out = {k: now[k] - then[k] for k in now}
        out["replans"] = max(0, out["replans"] - 1)
        return out

    @property
    def waypoints(self) -> np.ndarray:
        """The waypoints of the current plan, m (W, 3); the last one is the goal."""
        return self.task.waypoints

    def reset(self, world: Any) -> None:
        """Plan the episode's waypoints, seed the sampler, clear the per-episode state.

        Raises
        ------
        ValueError
            The world decides at another period than the planner was built for.
        """
        period = world.config.decision_period_s
        if period != self.decision_period_s:
            raise ValueError(f"{self.name}: built for {decision_hz_of(self.decision_period_s):g}"
                             f" Hz decisions, but the world decides at "
                             f"{decision_hz_of(period):g} Hz")
        self._counts_at_reset = self._counts()
        self.handover.reset()
        self.observer.reset()
        self.optimizer.forecast.reset(world)
        self.optimizer.reset(world)
        self.global_layer.reset(world, self.task)

    def act(self, world: Any) -> np.ndarray:
        """One decision: Δq in rad, gated by the interlock (and the watchdog)."""
        self.global_layer.check(world, self.task)
        t0 = time.perf_counter()
        st = world.snapshot()
        self.task.advance(st.ee_pos, st.time_s)
        obs, state, safety = self.observer.observe(world, self.task.waypoint)
        self.last_obs, self.last_safety = obs, safety
        dyn = np.asarray(st.dynamic_mask)
        self.optimizer.forecast.update(float(st.time_s), np.asarray(st.obstacle_positions)[dyn])
        if self.handover.check(self.task, state.dist_goal, float(st.time_s)):
            decision = self._prior.decide(obs, safety)
        else:
            self.engine.context = DecisionContext(world, st, self.task)
            decision = self.watchdog.decide(obs, safety)
            self.engine.context = None
        self.optimizer.applied(decision.dq_rad)
        self.status_counts[decision.status] += 1
        self.local_latency_s.append(time.perf_counter() - t0)
        return decision.dq_rad

    def describe(self) -> str:
        """One line on what the planner did (interlock, watchdog, choices, time)."""
        total = max(1, int(self.status_counts.sum()))
        s, c = self.watchdog.stats, self.optimizer.chosen
        n = max(1, sum(c.values()))
        return (
            f"{self.name}: K={self.settings.samples}, H={self.settings.horizon_steps} "
            f"({self.settings.horizon_s:.2f} s); plan chosen: floor's roll-out "
            f"{c['apf'] / n:.0%}, weighted mean {c['mean'] / n:.0%}, other {c['other'] / n:.0%}; "
            f"interlock: {self.status_counts[Status.OK] / total:.0%} ok, "
            f"{self.status_counts[Status.SLOW] / total:.0%} slow, "
            f"{self.status_counts[Status.STOP] / total:.0%} stop; watchdog holds: {s.held} "
            f"(late {s.late_held} of {s.late} late, errors {s.errors}); "
            f"global plans: {self.global_layer.plans}; goal handovers: {self.handover.count}; "
            f"decision {1e3 * np.mean(self.local_latency_s or [0.0]):.2f} ms mean"
        )

    def close(self) -> None:
        """Stop the watchdog."""
        self.watchdog.close()


def make_mpc_planner(name: str, backend: str = "fixed", realtime: bool = False,
                     models: Path | None = None, config: Path | None = None,
                     decision_period_s: float = REFERENCE_PERIOD_S, interlock: str = "image",
                     min_closing_speed_mps: float = 0.0) -> MPCPlanner:
    """Build ``mpc``, ``mpc-cv`` or ``mpc-oracle``.

    Parameters
    ----------
    name : str
        One of :data:`MPC_PLANNERS`.
    backend : str
        Accepted for the planner factory's signature; the MPC has no actor, and its
        interlock is the floor's (:class:`~armreflex.sw.prior.PriorBackend`'s gate).
    realtime : bool
        Hold late decisions (the demo).
    models : Path, optional
        The models folder (default :func:`~armreflex.common.files.models_dir`).
    config : Path, optional
        A settings file (default the shipped ``sw/configs/mpc.toml``).
    decision_period_s : float
        The loop's decision period, s.
    interlock, min_closing_speed_mps
        The interlock the floor's image runs under (:func:`~armreflex.sw.controller.planner_image`).

    Raises
    ------
    ValueError
        An unknown name, a bad settings file (:class:`~armreflex.sw.mpc_config.MPCConfigError`),
        or missing models.
    """
    if name not in MPC_PLANNERS:
        raise ValueError(f"unknown MPC planner {name!r}; choose one of {MPC_PLANNERS}")
    settings = load_settings(config)
    models = models_dir(models)
    image_path = models / SPECS["apf"].image
    if not image_path.is_file():
        raise ValueError(f"{image_path}: no accelerator image (the MPC's interlock); run: "
                         f"armreflex quantize {models / SPECS['apf'].actor} --out {image_path}")
    image = load_planner_image(image_path, obs_layout_version=OBS_LAYOUT_VERSION,
                               n_spheres=N_SPHERES, n_obstacles=K_OBSTACLES)
    image = planner_image(image, interlock, decision_period_s, min_closing_speed_mps)
    logger.debug("%s: backend %r unused (no actor); settings %s", name, backend,
                 settings.digest()[:12])
    return MPCPlanner(name, settings, image, models, realtime=realtime,
                      decision_period_s=decision_period_s)
