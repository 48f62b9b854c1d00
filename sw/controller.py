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
   timed out 2.3–3.3 cm from the goal without it, none with it;
   ``experiments/waypoints_where_needed.py --goal-handover``).

Every ``global_period_s`` the global layer checks whether the static map has
changed or the arm has strayed more than ``replan_distance_m`` from its
waypoint, and replans from the end effector if so.

Rates
-----
The controller runs at the loop's ``decision_period_s`` (:mod:`armreflex.sim.rates`;
0.04 s by default): the joint-step bound that normalises the observation's
``dq_hint`` and the floor's action is ``2.5 rad/s × period``, the APF gains are those
of :meth:`armreflex.sw.apf.APFGains.at_period`, and the watchdog's deadline is the
period. The global layer keeps its 0.4 s. A learned actor records the rate it was
trained at (its ``meta.decision_hz``; none recorded: 25 Hz, the rate of every model
shipped before rates were a setting), and :meth:`HRLController.from_spec` refuses
another rate with :class:`TrainedRateError`; the floor (``apf``) runs at any rate. A
planner's model for another rate than 25 Hz sits beside its 25 Hz one as
``<stem>_<hz>hz.npz`` (``reflex_100hz.npz``; :meth:`PlannerSpec.at_rate`), and
:meth:`HRLController.from_spec` takes it at that rate where it is shipped.

The planners are built by name (:func:`armreflex.sw.planners.make_planner`); a
variant of a spec is :meth:`HRLController.from_spec`, and the experiments' settings
(the APF gains, the where-needed step, the goal handover, a backend hook, extra APF
rows) are :class:`armreflex.sw.planners.PlannerOptions`.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from armreflex.common.files import models_dir
from armreflex.hw_model.image import AcceleratorImage, image_from_float, load_planner_image
from armreflex.hw_model.interlock import InterlockConfig, Status, image_under
from armreflex.sim.kinematics import N_SPHERES, SPHERE_RADII_M
from armreflex.sim.rates import GLOBAL_PERIOD_S, REFERENCE_PERIOD_S, decision_hz_of, max_dq_rad
from armreflex.sim.task import STALL_S, ReachTask
from armreflex.sw.apf import APFGains, gains_at_period
from armreflex.sw.backends import Backend, BackendHook, SafetyInput, Watchdog, make_backend
from armreflex.sw.global_plan import GlobalLayer
from armreflex.sw.local_obs import APFRows, LocalObserver, LocalState
from armreflex.sw.observation import K_OBSTACLES, OBS_LAYOUT_VERSION
from armreflex.sw.policy_io import MLPPolicy
from armreflex.sw.prior import PriorBackend

if TYPE_CHECKING:
    from armreflex.sw.planners import PlannerOptions

logger = logging.getLogger(__name__)

GLOBAL_POLICY = "global_ppo.npz"
RTL_SIM_DEADLINE_S = 30.0  # watchdog deadline in wall time while the RTL is simulated
GOAL_HANDOVER_M = 0.05  # the goal handover's radius (the paper's ε), m
HANDOVER_HOLD_S = 0.8  # ... and the time without progress that triggers it, s
HANDOVER_PROGRESS_M = 0.001  # a goal distance this much below the best so far is progress


class TrainedRateError(ValueError):
    """A learned planner asked to run at a decision rate it was not trained at (one line)."""


def check_trained_rate(name: str, actor: MLPPolicy, decision_period_s: float) -> None:
    """Refuse a learned actor at a decision rate other than the one it was trained at.

    Parameters
    ----------
    name : str
        The planner's name, for the message.
    actor : MLPPolicy
        Its actor; :attr:`~armreflex.sw.policy_io.MLPPolicy.decision_hz` is its rate.
    decision_period_s : float
        The loop's decision period, s.

    Raises
    ------
    TrainedRateError
        ``hrl was trained at 25 Hz; --decision-hz 100 needs a model trained for it``.
    """
    trained, asked = actor.decision_hz, decision_hz_of(decision_period_s)
    if abs(trained - asked) > 1e-6 * asked:
        raise TrainedRateError(f"{name} was trained at {trained:g} Hz; --decision-hz "
                               f"{asked:g} needs a model trained for it")


def planner_image(image: AcceleratorImage, interlock: str = "image",
                  decision_period_s: float = REFERENCE_PERIOD_S,
                  min_closing_speed_mps: float = 0.0) -> AcceleratorImage:
    """A planner's image under the loop's interlock setting (``--interlock``).

    :func:`armreflex.hw_model.interlock.image_under` with the arm model's sphere radii
    and the loop's period (SSM's reaction time grows with it,
    :func:`~armreflex.hw_model.interlock.shipped_config`): ``"image"`` (default) keeps
    the image's own interlock, so the default rows are unchanged.

    Parameters
    ----------
    image : AcceleratorImage
        The planner's image, as loaded.
    interlock : {"image", "radii", "ssm"}
    decision_period_s : float
        The loop's decision period, s.
    min_closing_speed_mps : float
        SSM's closing-speed floor (the scene's), m/s; 0: none.

    Returns
    -------
    AcceleratorImage

    Raises
    ------
    ValueError
        An unknown ``interlock`` or one that does not fit the image (one line).
    """
    radii = tuple(float(r) for r in SPHERE_RADII_M)
    img, note = image_under(image, interlock, sphere_radii_m=radii,
                            decision_period_s=decision_period_s,
                            min_closing_speed_mps=min_closing_speed_mps)
    if note:
        logger.debug("planner image%s: %s", note, img.interlock.summary())
    return img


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
    trained_by : str
        How its actor is made, for the one-line error when it is missing.
    """

    actor: str
    predictor: str
    weights: str
    hierarchical: bool
    interlock: bool = True
    prior_only: bool = False
    trained_by: str = "scripts/train_all.sh (docs/training.md)"

    @property
    def image(self) -> str:
        """Accelerator image of the actor (``armreflex quantize`` output)."""
        return self.actor.replace(".npz", "_image.npz")

    def at_rate(self, decision_hz: float, models: Path | None = None) -> PlannerSpec:
        """This spec at a decision rate: its actor trained for that rate, where one is shipped.

        A learned planner's model for a rate other than 25 Hz is ``<stem>_<hz>hz.npz``
        beside the 25 Hz one (``reflex_100hz.npz``, with ``reflex_100hz_image.npz``).

        Parameters
        ----------
        decision_hz : float
            The loop's decision rate, Hz.
        models : Path, optional
            Default :func:`~armreflex.common.files.models_dir`.

        Returns
        -------
        PlannerSpec
            The rate's spec where its actor file exists; else this one (which
            :func:`check_trained_rate` then refuses at a rate it was not trained at).
        """
        hz = round(decision_hz)
        if self.prior_only or hz == round(decision_hz_of(REFERENCE_PERIOD_S)):
            return self
        rated = replace(self, actor=f"{Path(self.actor).stem}_{hz}hz.npz")
        return rated if (models_dir(models) / rated.actor).is_file() else self


SPECS: dict[str, PlannerSpec] = {
    "hrl": PlannerSpec("local_sac.npz", "lstm", "fuzzy", True),
    "hrl-nointerlock": PlannerSpec("local_sac.npz", "lstm", "fuzzy", True, interlock=False),
    "hrl-nolstm": PlannerSpec("local_sac_nolstm.npz", "none", "fuzzy", True),
    "hrl-fixed": PlannerSpec("local_sac_fixed.npz", "lstm", "fixed", True),
    "sac-only": PlannerSpec("sac_only.npz", "none", "fuzzy", False),
    "ddpg": PlannerSpec("ddpg.npz", "none", "fuzzy", False),
    "apf": PlannerSpec("local_sac.npz", "lstm", "fuzzy", True, prior_only=True),
    "reflex": PlannerSpec("reflex.npz", "lstm", "fuzzy", True,
                          trained_by="armreflex train distill --teacher mpc "
                                     "(docs/training.md)"),
    "reflex-oracle": PlannerSpec("reflex_oracle.npz", "lstm", "fuzzy", True,
                                 trained_by="armreflex train distill --teacher mpc-oracle "
                                            "--out models/reflex_oracle.npz"),
    "reflex-nolstm": PlannerSpec("reflex_nolstm.npz", "cv", "fuzzy", True,
                                 trained_by="armreflex train distill --config "
                                            "training/configs/distill_nolstm.toml"),
    "reflex-goal": PlannerSpec("reflex_goal.npz", "lstm", "fuzzy", False,
                               trained_by="armreflex train distill --config "
                                          "training/configs/distill_goal.toml"),
}
"""The planners built on this controller. ``apf`` is the prior-only floor: the full
HRL system with the APF step as the action. DDPG gets the same interlock as the
SAC layers (equal footing; the paper's DDPG had none). ``reflex`` is the local layer
distilled from the sampling MPC (:mod:`armreflex.sw.mpc`) by DAgger; its ablations
(issue 33) are the student of the privileged teacher (``reflex-oracle``), the student
with constant-velocity predictions in its observation (``reflex-nolstm``) and the one
given the goal only (``reflex-goal``). A distillation config's ``[run] name`` picks its
student's spec here by actor file (:func:`armreflex.training.distill_data.student_spec`)."""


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
    deadline_s : float, optional
        Watchdog deadline per decision, s (default: ``decision_period_s``).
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
    apf_gains : APFGains, optional
        Gains of the observer's APF step: the actor's ``dq_hint``, the floor's action and
        the goal handover's (default: the deployed :class:`~armreflex.sw.apf.APFGains`).
    where_needed : bool
        The global layer's where-needed step (:class:`~armreflex.sw.global_plan.GlobalLayer`;
        False: the dense layer before it).
    wrap_backend : BackendHook, optional
        Wraps the backend that answers the decisions (the actor's; the floor's
        :class:`~armreflex.sw.prior.PriorBackend`), inside the watchdog; the goal
        handover's prior is not wrapped.
    apf_rows : APFRows, optional
        Extra rows of the observer's APF step (:data:`armreflex.sw.local_obs.APFRows`).
    decision_period_s : float
        The loop's decision period, s (module docstring, "Rates"); the world it runs
        in must have the same (:meth:`reset` checks).
    interlock : {"image", "radii", "ssm"}
        The interlock the image runs under (:func:`planner_image`; default its own).
    min_closing_speed_mps : float
        SSM's closing-speed floor, m/s (the scene's; 0: none).
    """

    def __init__(
        self,
        spec: PlannerSpec,
        actor: MLPPolicy,
        image: AcceleratorImage | None,
        backend: str = "fixed",
        models: Path | None = None,
        deadline_s: float | None = None,
        global_period_s: float = GLOBAL_PERIOD_S,
        replan_distance_m: float = 0.25,
        stall_s: float = STALL_S,
        realtime: bool = False,
        goal_handover_m: float | None = GOAL_HANDOVER_M,
        handover_hold_s: float = HANDOVER_HOLD_S,
        *,
        apf_gains: APFGains | None = None,
        where_needed: bool = True,
        wrap_backend: BackendHook | None = None,
        apf_rows: APFRows | None = None,
        decision_period_s: float = REFERENCE_PERIOD_S,
        interlock: str = "image",
        min_closing_speed_mps: float = 0.0,
    ) -> None:
        if goal_handover_m is not None and not (goal_handover_m > 0 and handover_hold_s > 0):
            raise ValueError(f"goal_handover_m={goal_handover_m}, handover_hold_s="
                             f"{handover_hold_s}: both must be > 0 (None turns the handover off)")
        self.name = "learned"
        self.spec, self.backend_name = spec, backend
        if image is None:  # float-only use before quantisation (calibration runs)
            image = image_from_float(actor.weights, actor.biases, OBS_LAYOUT_VERSION,
                                     interlock=InterlockConfig(),
                                     action_max_rad=actor.action_scale)
        self.decision_period_s = float(decision_period_s)
        image = planner_image(image, interlock, self.decision_period_s, min_closing_speed_mps)
        self.image = image
        self.max_dq_rad = max_dq_rad(self.decision_period_s)
        if deadline_s is None:
            deadline_s = self.decision_period_s
        if backend == "rtl":
            # Icarus simulates ~5000 cycles/s, so one decision of the simulated hardware
            # takes ~0.15 s of wall time; the hardware's own time is its cycle count.
            deadline_s = max(deadline_s, RTL_SIM_DEADLINE_S)
        self._prior = PriorBackend(image, self.max_dq_rad)
        if spec.prior_only:
            self.backend_name = "prior"
            goal_handover_m = None
        engine: Backend = self._prior if spec.prior_only else make_backend(backend, image, actor)
        if wrap_backend is not None:
            engine = wrap_backend(engine)
        self.handover = GoalHandover(goal_handover_m, handover_hold_s)
        self.watchdog = Watchdog(engine, deadline_s, realtime=realtime)
        models = models_dir(models)
        self.observer = LocalObserver(spec.predictor, spec.weights, str(models / "lstm.pt"),
                                      max_dq_rad=self.max_dq_rad,
                                      interlock_slots=image.n_obstacles,
                                      gains=gains_at_period(apf_gains, self.decision_period_s),
                                      apf_rows=apf_rows,
                                      decision_period_s=self.decision_period_s)
        policy = MLPPolicy.load(models / GLOBAL_POLICY) if spec.hierarchical else None
        self.global_layer = GlobalLayer(policy, global_period_s, replan_distance_m,
                                        where_needed=where_needed)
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
        return loop_counts(self)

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
        if name not in SPECS:
            raise ValueError(f"unknown learned planner {name!r}; choose from {sorted(SPECS)}")
        return cls.from_spec(SPECS[name], name, backend, models, **kwargs)

    @classmethod
    def from_spec(cls, spec: PlannerSpec, name: str, backend: str = "fixed",
                  models: Path | None = None, **kwargs: Any) -> HRLController:
        """A planner of ``spec``'s files in ``models``, named ``name``: a shipped one or a
        variant (e.g. ``dataclasses.replace(SPECS["apf"], predictor="cv")``).

        Parameters
        ----------
        spec : PlannerSpec
            Its actor (and image) file, predictor, weights, hierarchy, interlock, floor.
        name : str
            The planner's name (:attr:`name`).
        backend : {"fixed", "float", "rtl"}
        models : Path, optional
            Default :func:`~armreflex.common.files.models_dir`.
        **kwargs
            The constructor's other arguments. At a ``decision_period_s`` other than
            25 Hz's, the actor is :meth:`PlannerSpec.at_rate`'s, where it is shipped.

        Raises
        ------
        TrainedRateError
            A learned actor (not the floor) at a ``decision_period_s`` it was not trained at.
        ValueError
            The actor's accelerator image is missing.
        """
        models = models_dir(models)
        period = kwargs.get("decision_period_s", REFERENCE_PERIOD_S)
        spec = spec.at_rate(decision_hz_of(period), models)
        if not (models / spec.actor).is_file():
            raise ValueError(f"{models / spec.actor}: no actor for planner {name!r}; "
                             f"make it with {spec.trained_by}")
        actor = MLPPolicy.load(models / spec.actor)
        if not spec.prior_only:
            check_trained_rate(name, actor, period)
        image_path = models / spec.image
        if not image_path.is_file():
            raise ValueError(f"{image_path}: no accelerator image; run: armreflex quantize "
                             f"{models / spec.actor} --out {image_path}")
        image = load_planner_image(image_path, obs_layout_version=OBS_LAYOUT_VERSION,
                                   n_spheres=N_SPHERES, n_obstacles=K_OBSTACLES)
        ctl = cls(spec, actor, image, backend, models, **kwargs)
        ctl.name = name
        return ctl

    # -- planner interface ----------------------------------------------------------------

    def reset(self, world: Any) -> None:
        """Plan the episode's waypoints and clear the per-episode state.

        Raises
        ------
        ValueError
            The world decides at another period than the controller.
        """
        period = getattr(getattr(world, "config", None), "decision_period_s", None)
        if period is not None and period != self.decision_period_s:
            raise ValueError(f"{self.name}: built for {decision_hz_of(self.decision_period_s):g}"
                             f" Hz decisions, but the world decides at "
                             f"{decision_hz_of(period):g} Hz")
        self._counts_at_reset = self._counts()
        self.handover.reset()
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
            safety = safety.without_obstacles()
        self.last_obs, self.last_state, self.last_safety = obs, state, safety
        if self.handover.check(self.task, state.dist_goal, float(st.time_s)):
            decision = self._prior.decide(obs, safety)
        else:
            decision = self.watchdog.decide(obs, safety)
        self.status_counts[decision.status] += 1
        if decision.cycles is not None:
            self.cycles.append(decision.cycles)
        self.local_latency_s.append(time.perf_counter() - t0)
        return decision.dq_rad

    @property
    def goal_handover_m(self) -> float | None:
        """The goal handover's radius, m (None: off)."""
        return self.handover.radius_m

    @property
    def handover_hold_s(self) -> float:
        """The goal handover's hold time, s."""
        return self.handover.hold_s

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
            f"goal handovers: {self.handover.count}; "
            f"local decision {1e3 * np.mean(self.local_latency_s):.3f} ms mean"
            + (f"; simulated accelerator: {len(self.cycles)} decisions, "
               f"{int(np.mean(self.cycles))} cycles each" if self.cycles else "")
        )

    def close(self) -> None:
        """Stop the watchdog and the backend."""
        self.watchdog.close()


def loop_counts(planner: Any) -> dict[str, int]:
    """A planner's running totals behind its ``episode_stats`` (this loop's keys).

    ``planner`` has the controller's ``watchdog``, ``status_counts``, ``global_layer``,
    ``task`` and ``handover`` (:class:`HRLController`, :class:`armreflex.sw.mpc.MPCPlanner`).
    """
    s = planner.watchdog.stats
    return {
        "late_decisions": s.late, "holds": s.held,
        "interlock_stops": int(planner.status_counts[Status.STOP]),
        "interlock_slows": int(planner.status_counts[Status.SLOW]),
        "replans": planner.global_layer.plans,
        "global_fallbacks": planner.global_layer.fallbacks,
        "stall_skips": planner.task.stall_skips, "goal_handovers": planner.handover.count,
    }


class GoalHandover:
    """The goal handover (module docstring, step 4), for every planner on the controller.

    On the task's last waypoint, once the goal distance has made no progress
    (:data:`HANDOVER_PROGRESS_M`) for ``hold_s`` within ``radius_m`` of the goal, the
    prior's step takes over for the rest of the episode.

    Parameters
    ----------
    radius_m : float or None
        The handover radius, m; None: never.
    hold_s : float
        Time without progress that hands over, s.

    Attributes
    ----------
    count : int
        Episodes handed over so far (a running total).
    """

    def __init__(self, radius_m: float | None = GOAL_HANDOVER_M,
                 hold_s: float = HANDOVER_HOLD_S) -> None:
        self.radius_m, self.hold_s = radius_m, float(hold_s)
        self.count = 0
        self.reset()

    def reset(self) -> None:
        """A new episode: no best distance yet, not handed over."""
        self.best_m, self.best_s, self.on = float("inf"), 0.0, False

    def check(self, task: ReachTask, dist_goal: float, time_s: float) -> bool:
        """True once the handover is on for this episode."""
        if self.on or self.radius_m is None:
            return self.on
        if task.index == len(task.waypoints) - 1:
            if dist_goal < self.best_m - HANDOVER_PROGRESS_M:
                self.best_m, self.best_s = dist_goal, time_s
            elif dist_goal <= self.radius_m and time_s - self.best_s >= self.hold_s:
                self.on = True
                self.count += 1
                logger.debug("goal handover at t=%.2f s, %.3f m from the goal", time_s, dist_goal)
        return self.on


def make_learned_planner(name: str, backend: str = "fixed", realtime: bool = False,
                         options: PlannerOptions | None = None) -> HRLController:
    """Build a learned planner (or the ``apf`` floor) by its CLI name (see :data:`SPECS`).

    Parameters
    ----------
    name : str
        A key of :data:`SPECS`.
    backend : {"fixed", "float", "rtl"}
    realtime : bool
        Hold late decisions (the demo).
    options : PlannerOptions, optional
        Settings beyond the name (default: the deployed ones).
    """
    kwargs = options.controller_kwargs() if options is not None else {}
    return HRLController.shipped(name, backend, realtime=realtime, **kwargs)


def spec_for_actor(actor: MLPPolicy) -> PlannerSpec:
    """The planner options an exported actor was trained with (from its ``meta.source``)."""
    source = str(actor.meta.get("source", ""))
    for spec in SPECS.values():
        if spec.actor == source.replace(".zip", ".npz"):
            return spec
    return SPECS["hrl"]
