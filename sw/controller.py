"""The HRL controller: the PPO global layer lays waypoints, the SAC local layer steers the joints.

Per episode the global layer (:class:`armreflex.sw.global_plan.GlobalLayer`)
rolls its policy out on the static occupancy grid, shortens the roll-out on
a finer grid that keeps clear of the obstacles (the policy chooses the
route, the shortening straightens it), and lays the waypoints
``p_1 … p_n``; the exact goal is the last one. When the roll-out does not
reach the goal cell, it falls back to A* on the same grid and counts it
(``global_fallbacks``), so a weak global policy shows in the numbers instead
of failing silently.

Every decision (``decision_period_s``) the local layer

1. advances the waypoints through its :class:`armreflex.sim.task.ReachTask`:
   the paper's eq. 1 (within ε = 0.05 m of ``p_i`` it moves on to ``p_{i+1}``)
   and the stall advance (``stall_s``);
2. builds the observation and the interlock input with
   :class:`armreflex.sw.local_obs.LocalObserver` from the world's snapshot (the
   LSTM predicts every moving obstacle), exactly as in training;
3. asks the accelerator backend through the :class:`~armreflex.sw.backends.Watchdog`;
4. hands the last centimetres to the prior when the actor stalls there
   (``goal_handover_m``): on the last waypoint, within ``goal_handover_m`` of the
   goal and with no millimetre of progress for ``handover_hold_s``, the APF step
   (:class:`armreflex.sw.prior.PriorBackend`, through the same interlock) acts
   for the rest of the episode, and :meth:`HRLController.episode_stats` counts
   it (``goal_handovers``). A learned actor's residual can cancel the hint a few
   centimetres short of the goal, where the hint is small: the stall the
   handover ends (static, where-needed local layer, seed 0: 8 of 200 episodes
   timed out 2.3–3.3 cm from the goal without it, none with it; README,
   "Waypoints where needed").

Every ``global_period_s`` the global layer checks whether the static map has
changed or the arm has strayed more than ``replan_distance_m`` from its
waypoint, and replans from the end effector if so.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from armreflex.common.files import models_dir
from armreflex.hw_model.image import AcceleratorImage, load_image
from armreflex.hw_model.interlock import InterlockConfig, Status
from armreflex.sim.task import STALL_S, ReachTask
from armreflex.sw.backends import Backend, SafetyInput, Watchdog, make_backend
from armreflex.sw.global_plan import GlobalLayer
from armreflex.sw.local_obs import LocalObserver, LocalState
from armreflex.sw.observation import OBS_LAYOUT_VERSION
from armreflex.sw.policy_io import MLPPolicy
from armreflex.sw.prior import PriorBackend

logger = logging.getLogger(__name__)

GLOBAL_POLICY = "global_ppo.npz"
RTL_SIM_DEADLINE_S = 30.0  # watchdog deadline in wall time while the RTL is simulated
GOAL_HANDOVER_M = 0.05  # the goal handover's radius (the paper's ε), m
HANDOVER_HOLD_S = 0.8  # ... and the time without progress that triggers it, s
HANDOVER_PROGRESS_M = 0.001  # a goal distance this much below the best so far is progress


@dataclass(frozen=True)
class PlannerSpec:
    """Which shipped files and options make up a learned planner.

    Attributes
    ----------
    actor : str
        Float actor file (``sw.policy_io``) under models/.
    predictor, weights : str
        :class:`LocalObserver` options the actor was trained with.
    hierarchical : bool
        True: PPO waypoints; False: the goal is the only waypoint.
    interlock : bool
        Apply the hardware interlock (our addition, on for every planner but
        the ``hrl-nointerlock`` ablation).
    prior_only : bool
        Take the observation's APF step as the action
        (:class:`armreflex.sw.prior.PriorBackend`) instead of the actor: the
        floor. The actor's image still supplies the interlock.
    """

    actor: str
    predictor: str
    weights: str
    hierarchical: bool
    interlock: bool = True
    prior_only: bool = False

    @property
    def image(self) -> str:
        """Accelerator image of the actor (``armreflex quantize`` output)."""
        return self.actor.replace(".npz", "_image.npz")


SPECS: dict[str, PlannerSpec] = {
    "hrl": PlannerSpec("local_sac.npz", "lstm", "fuzzy", True),
    "hrl-nointerlock": PlannerSpec("local_sac.npz", "lstm", "fuzzy", True, interlock=False),
    "hrl-nolstm": PlannerSpec("local_sac_nolstm.npz", "none", "fuzzy", True),
    "hrl-fixed": PlannerSpec("local_sac_fixed.npz", "lstm", "fixed", True),
    "sac-only": PlannerSpec("sac_only.npz", "none", "fuzzy", False),
    "ddpg": PlannerSpec("ddpg.npz", "none", "fuzzy", False),
    "apf": PlannerSpec("local_sac.npz", "lstm", "fuzzy", True, prior_only=True),
}
"""The planners built on this controller. ``apf`` is the prior-only floor: the full
HRL system with the APF step as the action. DDPG gets the same interlock as the
SAC layers (equal footing; the paper's DDPG had none)."""


def shipped_models_present(models: Path | None = None) -> bool:
    """True when the full HRL system's files are in ``models`` (default :func:`models_dir`)."""
    models = models_dir(models)
    spec = SPECS["hrl"]
    return all((models / f).is_file() for f in (spec.actor, spec.image, GLOBAL_POLICY))


class HRLController:
    """A learned planner: the evaluation loop calls :meth:`reset` and :meth:`act`.

    Parameters
    ----------
    spec : PlannerSpec
        Options of the planner (see :data:`SPECS`).
    actor : MLPPolicy
        The float actor.
    image : AcceleratorImage or None
        Its accelerator image (None: a default quantisation, float backend only).
    backend : {"fixed", "float", "rtl"}
        Accelerator backend of the local actor.
    models : Path, optional
        Folder of the shipped models (default :func:`~armreflex.common.files.models_dir`).
    deadline_s : float
        Watchdog deadline per decision, s.
    global_period_s : float
        Period of the global layer's map and deviation check, s.
    replan_distance_m : float
        Deviation from the current waypoint that triggers a replan, m.
    stall_s : float
        Time without progress after which an intermediate waypoint within 2ε
        counts as reached, s (:class:`armreflex.sim.task.ReachTask`).
    realtime : bool
        Hold decisions that miss ``deadline_s`` of wall time (the demo, a
        robot). Off (evaluation): late decisions are counted, never held, so
        results do not depend on the machine's load.
    goal_handover_m : float or None
        Radius of the goal handover (module docstring, step 4), m; None: off.
        The prior-only floor has nothing to hand over.
    handover_hold_s : float
        Time without progress within ``goal_handover_m`` that hands over, s.
    """

    def __init__(
        self,
        spec: PlannerSpec,
        actor: MLPPolicy,
        image: AcceleratorImage | None,
        backend: str = "fixed",
        models: Path | None = None,
        deadline_s: float = 0.04,
        global_period_s: float = 0.4,
        replan_distance_m: float = 0.25,
        stall_s: float = STALL_S,
        realtime: bool = False,
        goal_handover_m: float | None = GOAL_HANDOVER_M,
        handover_hold_s: float = HANDOVER_HOLD_S,
    ) -> None:
        if goal_handover_m is not None and not (goal_handover_m > 0 and handover_hold_s > 0):
            raise ValueError(f"goal_handover_m={goal_handover_m}, handover_hold_s="
                             f"{handover_hold_s}: both must be > 0 (None turns the handover off)")
        self.name = "learned"
        self.spec, self.backend_name = spec, backend
        if image is None:  # float-only use before quantisation (calibration runs)
            from armreflex.hw_model.image import image_from_float

            image = image_from_float(actor.weights, actor.biases, OBS_LAYOUT_VERSION,
                                     interlock=InterlockConfig(),
                                     action_max_rad=actor.action_scale)
        self.image = image
        if backend == "rtl":
            # Icarus simulates ~5000 cycles/s, so one decision of the simulated hardware
            # takes ~0.15 s of wall time; the hardware's own time is its cycle count.
            deadline_s = max(deadline_s, RTL_SIM_DEADLINE_S)
        prior = PriorBackend(image)
        if spec.prior_only:
            self.backend_name = "prior"
            engine: Backend = prior
            goal_handover_m = None
        else:
            engine = make_backend(backend, image, actor)
        self._prior = prior
        self.goal_handover_m, self.handover_hold_s = goal_handover_m, float(handover_hold_s)
        self._handover = _Handover()
        self.handovers = 0
        self.watchdog = Watchdog(engine, deadline_s, realtime=realtime)
        models = models_dir(models)
        self.observer = LocalObserver(spec.predictor, spec.weights, str(models / "lstm.pt"),
                                      interlock_slots=image.n_obstacles)
        policy = MLPPolicy.load(models / GLOBAL_POLICY) if spec.hierarchical else None
        self.global_layer = GlobalLayer(policy, global_period_s, replan_distance_m)
        self.stall_s = stall_s
        self.task = ReachTask(stall_s=stall_s)
        self.status_counts = np.zeros(3, dtype=np.int64)
        self.cycles: list[int] = []
        self.local_latency_s: list[float] = []
        self.last_obs = np.zeros(0, dtype=np.float32)
        self.last_state: LocalState | None = None
        self.last_safety: SafetyInput | None = None
        self._counts_at_reset: dict[str, int] = self._counts()

    def _counts(self) -> dict[str, int]:
        """Running totals behind :meth:`episode_stats`."""
        s = self.watchdog.stats
        return {
            "late_decisions": s.late, "holds": s.held,
            "interlock_stops": int(self.status_counts[Status.STOP]),
            "interlock_slows": int(self.status_counts[Status.SLOW]),
            "replans": self.global_layer.plans, "global_fallbacks": self.global_layer.fallbacks,
            "stall_skips": self.task.stall_skips, "goal_handovers": self.handovers,
        }

    def episode_stats(self) -> dict[str, int]:
        """This episode's counts: late decisions, holds, interlock stops and slows,
        replans of the global layer (after the first plan), A* fallbacks, stall skips,
        goal handovers (0 or 1)."""
        now, then = self._counts(), self._counts_at_reset
        out = {k: now[k] - then[k] for k in now}
        out["replans"] = max(0, out["replans"] - 1)
        return out

    @classmethod
    def shipped(cls, name: str, backend: str = "fixed", models: Path | None = None,
                **kwargs: Any) -> HRLController:
        """The shipped planner ``name`` (a key of :data:`SPECS`) from ``models``."""
        models = models_dir(models)
        if name not in SPECS:
            raise ValueError(f"unknown learned planner {name!r}; choose from {sorted(SPECS)}")
        spec = SPECS[name]
        actor = MLPPolicy.load(models / spec.actor)
        image_path = models / spec.image
        if not image_path.is_file():
            raise ValueError(f"{image_path}: no accelerator image; run: armreflex quantize "
                             f"{models / spec.actor} --out {image_path}")
        ctl = cls(spec, actor, load_image(image_path), backend, models, **kwargs)
        ctl.name = name
        return ctl

    # -- planner interface ----------------------------------------------------------------

    def reset(self, world: Any) -> None:
        """Plan the episode's waypoints and clear the per-episode state."""
        self._counts_at_reset = self._counts()
        self._handover = _Handover()
        self.observer.reset()
        self.global_layer.reset(world, self.task)

    @property
    def waypoints(self) -> np.ndarray:
        """The waypoints of the current plan, m (W, 3); the last one is the goal."""
        return self.task.waypoints

    @property
    def index(self) -> int:
        """Index of the waypoint the local layer is steering to."""
        return self.task.index

    @property
    def stall_skips(self) -> int:
        """Intermediate waypoints passed by the stall advance (all episodes)."""
        return self.task.stall_skips

    @property
    def waypoint(self) -> np.ndarray:
        """The waypoint the local layer is steering to, m."""
        return self.task.waypoint

    def act(self, world: Any) -> np.ndarray:
        """One local decision: Δq in rad (already gated by the interlock and the watchdog)."""
        self.global_layer.check(world, self.task)
        t0 = time.perf_counter()
        st = world.snapshot()
        self.task.advance(st.ee_pos, st.time_s)
        obs, state, safety = self.observer.observe(world, self.task.waypoint)
        if not self.spec.interlock:
            slots = self.image.n_obstacles
            safety = SafetyInput(safety.spheres_m, np.zeros((2, slots, 3)),
                                 np.zeros((2, slots), dtype=bool))
        self.last_obs, self.last_state, self.last_safety = obs, state, safety
        if self._hand_over(state.dist_goal, float(st.time_s)):
            decision = self._prior.decide(obs, safety)
        else:
            decision = self.watchdog.decide(obs, safety)
        self.status_counts[decision.status] += 1
        if decision.cycles is not None:
            self.cycles.append(decision.cycles)
        self.local_latency_s.append(time.perf_counter() - t0)
        return decision.dq_rad

    def _hand_over(self, dist_goal: float, time_s: float) -> bool:
        """True once the goal handover (module docstring, step 4) is on for this episode."""
        h = self._handover
        if h.on or self.goal_handover_m is None:
            return h.on
        if self.task.index == len(self.task.waypoints) - 1:
            if dist_goal < h.best_m - HANDOVER_PROGRESS_M:
                h.best_m, h.best_s = dist_goal, time_s
            elif dist_goal <= self.goal_handover_m and time_s - h.best_s >= self.handover_hold_s:
                h.on = True
                self.handovers += 1
                logger.debug("goal handover at t=%.2f s, %.3f m from the goal", time_s, dist_goal)
        return h.on

    def describe(self) -> str:
        """One line on what the controller did (interlock, watchdog, global layer)."""
        total = max(1, int(self.status_counts.sum()))
        s = self.watchdog.stats
        return (
            f"interlock: {self.status_counts[Status.OK] / total:.0%} ok, "
            f"{self.status_counts[Status.SLOW] / total:.0%} slow, "
            f"{self.status_counts[Status.STOP] / total:.0%} stop; watchdog holds: {s.held} "
            f"(late {s.late_held} of {s.late} late decisions, errors {s.errors}, "
            f"non-finite {s.non_finite}); "
            f"global plans: {self.global_layer.plans}, "
            f"A* fallbacks: {self.global_layer.fallbacks}, "
            f"stalled waypoints passed: {self.stall_skips}, "
            f"goal handovers: {self.handovers}; "
            f"local decision {1e3 * np.mean(self.local_latency_s):.3f} ms mean"
            + (f"; simulated accelerator: {len(self.cycles)} decisions, "
               f"{int(np.mean(self.cycles))} cycles each" if self.cycles else "")
        )

    def close(self) -> None:
        """Stop the watchdog and the backend."""
        self.watchdog.close()


@dataclass
class _Handover:
    """Per-episode state of the goal handover: the best goal distance on the last
    waypoint, when it was reached, and whether the prior has taken over."""

    best_m: float = float("inf")
    best_s: float = 0.0
    on: bool = False


def make_learned_planner(name: str, backend: str = "fixed",
                         realtime: bool = False) -> HRLController:
    """Build a learned planner (or the ``apf`` floor) by its CLI name (see :data:`SPECS`)."""
    return HRLController.shipped(name, backend, realtime=realtime)


def spec_for_actor(actor: MLPPolicy) -> PlannerSpec:
    """The planner options an exported actor was trained with (from its ``meta.source``)."""
    source = str(actor.meta.get("source", ""))
    for spec in SPECS.values():
        if spec.actor == source.replace(".zip", ".npz"):
            return spec
    return SPECS["hrl"]
