"""Accelerator backends: one interface for the local layer's decision logic.

A backend takes the encoded observation (:mod:`armreflex.sw.observation`) and
the interlock inputs (arm-sphere centres and the current and predicted
obstacle centres) and returns a :class:`Decision`: the gated joint step Δq
plus the interlock status, and the cycle count where the backend has one.

* ``float``: the float actor (torch) and the image's interlock, gated in float.
* ``fixed``: :mod:`armreflex.hw_model`, the normative integer model (default).
* ``rtl``: the exported Verilog under Icarus via cocotb (:mod:`armreflex.sw.rtl_backend`).

``fixed`` and ``rtl`` send the same wire request (:mod:`armreflex.hw_model.codec`)
and agree bit for bit. Every backend applies the interlock of its image
(:class:`~armreflex.hw_model.interlock.InterlockConfig`) and refuses an image
built for another observation layout. :class:`Watchdog` holds the arm when a
backend raises or returns a non-finite step; a late decision is counted and,
only in realtime mode, held.

An experiment changes a planner's backend through a :data:`BackendHook` (the planner
option :attr:`armreflex.sw.planners.PlannerOptions.wrap_backend`), e.g.
:class:`WrapFloatActor`, the float backend with its actor wrapped (noise on its output,
random signs on its residual).
"""

from __future__ import annotations

import copy
import dataclasses
import logging
import queue
import signal
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TypeAlias

import numpy as np
from armreflex.hw_model import codec
from armreflex.hw_model import interlock as hwi
from armreflex.hw_model import mlp as hwm
from armreflex.hw_model.image import AcceleratorImage
from armreflex.hw_model.interlock import SLOW_FRAC, Status
from armreflex.sim import kinematics as kin
from armreflex.sw.observation import OBS_LAYOUT_VERSION
from armreflex.sw.policy_io import MLPPolicy

logger = logging.getLogger(__name__)

STATUS_NAMES = {s: s.name.lower() for s in Status}


@dataclass(frozen=True)
class JudgedStep:
    """The step an SSM interlock judges: the arm at ``q_rad`` moving by ``step_rad`` in one period.

    Attributes
    ----------
    q_rad : ndarray (6,)
        Joint angles of the decision, rad.
    step_rad : ndarray (6,)
        The joint step, rad per decision.
    period_s : float
        The decision period, s.
    """

    q_rad: np.ndarray
    step_rad: np.ndarray
    period_s: float

    def sphere_velocities(self, spheres_m: np.ndarray) -> np.ndarray:
        """Each arm sphere's velocity under the step, m/s, (S, 3): ``(c(q + Δq) − c(q)) / T``.

        ``spheres_m`` are the centres at ``q`` (the snapshot's,
        :func:`armreflex.sim.kinematics.arm_spheres`); the centres after the step come
        from the same analytic kinematics (no simulator call).
        """
        ahead, _ = kin.arm_spheres(np.asarray(self.q_rad, dtype=np.float64)
                                   + np.asarray(self.step_rad, dtype=np.float64))
        return (ahead - np.asarray(spheres_m, dtype=np.float64)) / float(self.period_s)


@dataclass(frozen=True)
class SafetyInput:
    """What the interlock compares, in metres and m/s, world frame.

    A radii image reads the positions only. An SSM image
    (:mod:`armreflex.hw_model.interlock`) also reads the current obstacles' sensed
    velocities and each arm sphere's velocity under *the step being judged*: the
    step the host knows before the accelerator answers, ``step`` (the
    observer's: the observation's ``dq_hint``, the APF prior's step). For the
    floor (``apf``, :class:`armreflex.sw.prior.PriorBackend`) and the MPC, whose
    backends gate a step they computed on the host, it is exactly the executed
    step (the prior backend re-judges its own step with :meth:`with_step`). For a
    residual actor (``hrl`` and the other learned planners, on every backend) it
    is the prior's step only: the executed step adds the actor's residual, bounded
    by the image's residual bound but not seen by the interlock, so a residual
    that turns the arm toward an obstacle is judged at the prior's speed and
    direction (the retreat rule may pass a step whose residual does not retreat).

    Attributes
    ----------
    spheres_m : ndarray, shape (S, 3)
        Arm collision-sphere centres.
    obstacles_m : ndarray, shape (2, M, 3)
        Obstacle centres: ``[0]`` current, ``[1]`` predicted at the horizon.
    valid : ndarray of bool, shape (2, M)
        Which obstacle rows are real.
    obstacle_vel_mps : ndarray, shape (M, 3), optional
        Sensed velocity of each current obstacle row (the observer's sensor, same
        slots and order; zero for padding), m/s. None: zero.
    step : JudgedStep, optional
        The step being judged (its sphere velocities are computed when an SSM image
        first asks, :meth:`sphere_velocities`). None: the arm is judged at rest.
    sphere_vel_mps : ndarray, shape (S, 3), optional
        Sphere velocities given outright (tests, replays); they take precedence over
        ``step``.
    """

    spheres_m: np.ndarray
    obstacles_m: np.ndarray
    valid: np.ndarray
    obstacle_vel_mps: np.ndarray | None = None
    step: JudgedStep | None = None
    sphere_vel_mps: np.ndarray | None = None

    def obstacle_velocities(self) -> np.ndarray:
        """The current obstacles' sensed velocities, m/s, (M, 3) (zeros when none were given)."""
        if self.obstacle_vel_mps is None:
            return np.zeros(np.shape(self.obstacles_m)[1:])
        return np.asarray(self.obstacle_vel_mps, dtype=np.float64)

    def sphere_velocities(self) -> np.ndarray:
        """Each arm sphere's velocity under the judged step, m/s, (S, 3) (computed once)."""
        if self.sphere_vel_mps is not None:
            return np.asarray(self.sphere_vel_mps, dtype=np.float64)
        if self.step is None:
            return np.zeros(np.shape(self.spheres_m))
        vel = self.step.sphere_velocities(self.spheres_m)
        object.__setattr__(self, "sphere_vel_mps", vel)  # a cache: the value follows `step`
        return vel

    def with_step(self, step_rad: np.ndarray) -> SafetyInput:
        """This input judging ``step_rad`` instead (the same one when it is already judged).

        Raises
        ------
        ValueError
            When this input has no :class:`JudgedStep` (no joint angles to move from).
        """
        if self.step is None:
            raise ValueError("SafetyInput.with_step: no judged step (joint angles) to replace")
        step_rad = np.asarray(step_rad, dtype=np.float64)
        if np.array_equal(step_rad, self.step.step_rad):
            return self
        return dataclasses.replace(self, step=dataclasses.replace(self.step, step_rad=step_rad),
                                   sphere_vel_mps=None)

    def without_obstacles(self) -> SafetyInput:
        """The same arm with every obstacle row invalid (the no-interlock ablation)."""
        slots = np.shape(self.obstacles_m)[1]
        return dataclasses.replace(self, obstacles_m=np.zeros((2, slots, 3)),
                                   valid=np.zeros((2, slots), dtype=bool),
                                   obstacle_vel_mps=np.zeros((slots, 3)))

    @staticmethod
    def padded(
        spheres_m: np.ndarray, current_m: np.ndarray, predicted_m: np.ndarray, n_slots: int,
        velocities_mps: np.ndarray | None = None, step: JudgedStep | None = None,
    ) -> SafetyInput:
        """Pack up to ``n_slots`` obstacles, in the given order, padding with invalid rows.

        The choice and order of the obstacles is the caller's (the observer's
        nearest-obstacle rule, :meth:`armreflex.sw.local_obs.LocalObserver.observe`).
        ``velocities_mps`` are the current obstacles' sensed velocities (same order;
        default zero) and ``step`` the step being judged (see the class docstring).
        """
        cur = np.asarray(current_m, dtype=np.float64).reshape(-1, 3)[:n_slots]
        pred = np.asarray(predicted_m, dtype=np.float64).reshape(-1, 3)[:n_slots]
        obstacles = np.zeros((2, n_slots, 3))
        valid = np.zeros((2, n_slots), dtype=bool)
        vel = np.zeros((n_slots, 3))
        obstacles[0, : len(cur)] = cur
        obstacles[1, : len(pred)] = pred
        valid[:, : len(cur)] = True
        if velocities_mps is not None:
            v = np.asarray(velocities_mps, dtype=np.float64).reshape(-1, 3)[:n_slots]
            vel[: len(v)] = v
        return SafetyInput(np.asarray(spheres_m, dtype=np.float64), obstacles, valid, vel, step)


@dataclass
class Decision:
    """One local-layer decision.

    Attributes
    ----------
    dq_rad : ndarray, shape (6,)
        Joint step to apply, after the interlock gate (and the watchdog).
    status : Status
        Interlock status (an ``IntEnum``: 0 ok, 1 slow, 2 stop).
    actor_dq_rad : ndarray, shape (6,)
        The actor's step before gating.
    cycles : int or None
        Accelerator cycles for this decision (rtl backend), else None.
    held : bool
        True when the watchdog replaced the decision by a hold.
    reason : str
        Why it was held ("late", "error: …", "non-finite"), else "".
    late : bool
        The backend took longer than the watchdog's deadline (wall clock).
        Outside realtime mode the decision still passes through.
    latency_s : float or None
        Wall-clock time of the backend call, s (set by the watchdog).
    raw_int : ndarray or None
        Gated action words, where the backend has them (fixed, rtl).
    """

    dq_rad: np.ndarray
    status: Status
    actor_dq_rad: np.ndarray
    cycles: int | None = None
    held: bool = False
    reason: str = ""
    late: bool = False
    latency_s: float | None = None
    raw_int: np.ndarray | None = field(default=None, repr=False)


class Backend(ABC):
    """The decision interface shared by every backend.

    Parameters
    ----------
    image : AcceleratorImage
        The quantised actor and interlock thresholds. The float backend uses
        the thresholds only. Its ``obs_layout_version`` must be the encoder's.

    Raises
    ------
    ValueError
        When the image was built for another observation layout.
    """

    name = "abstract"

    def __init__(self, image: AcceleratorImage) -> None:
        if image.obs_layout_version != OBS_LAYOUT_VERSION:
            raise ValueError(
                f"accelerator image was built for observation layout "
                f"v{image.obs_layout_version}, this encoder writes v{OBS_LAYOUT_VERSION}: "
                "re-quantise the actor (armreflex quantize)")
        self.image = image

    @abstractmethod
    def decide(self, obs: np.ndarray, safety: SafetyInput) -> Decision:
        """Return the gated decision for one encoded observation."""

    def close(self) -> None:  # noqa: B027 - optional hook, most backends hold nothing
        """Release resources (simulator processes, threads)."""

    def request(self, obs: np.ndarray, safety: SafetyInput) -> codec.Request:
        """The wire request of one decision (:mod:`armreflex.hw_model.codec`).

        An SSM image's request carries the sphere and obstacle velocities too
        (:class:`SafetyInput`); a radii image's does not ask for them.
        """
        if self.image.ssm is None:
            return codec.quantize_request(self.image, obs, safety.spheres_m, safety.obstacles_m,
                                          safety.valid)
        return codec.quantize_request(self.image, obs, safety.spheres_m, safety.obstacles_m,
                                      safety.valid, safety.sphere_velocities(),
                                      safety.obstacle_velocities())

    def _interlock_status(self, safety: SafetyInput) -> Status:
        """The image's integer interlock on ``safety`` (either mode), as the hardware's."""
        img = self.image
        if img.ssm is not None:  # the request's geometry words, answered by hw_model
            geo = codec.quantize_geometry(img, safety.spheres_m, safety.obstacles_m,
                                          safety.valid, safety.sphere_velocities(),
                                          safety.obstacle_velocities())
            status, _ = codec.interlock_of(img, geo[None])
            return Status(int(status[0]))
        s = hwi.quantize_positions(img, safety.spheres_m)[None]
        o = hwi.quantize_positions(img, safety.obstacles_m)[None]
        status, _ = hwi.interlock(img, s, o, safety.valid[None])
        return Status(int(status[0]))


class FixedBackend(Backend):
    """The bit-exact integer model (:mod:`armreflex.hw_model`), on the wire request's words."""

    name = "fixed"

    def decide(self, obs: np.ndarray, safety: SafetyInput) -> Decision:
        """Encode the request, and answer it with hw_model (MLP, interlock, gate)."""
        img = self.image
        reply, actor = codec.reply_of(img, self.request(obs, safety))
        return Decision(
            dq_rad=hwm.dequantize_action(img, reply.action),
            status=reply.status,
            actor_dq_rad=hwm.dequantize_action(img, actor),
            raw_int=reply.action,
        )


class FloatBackend(Backend):
    """The float actor in torch, with the same interlock applied in float.

    Parameters
    ----------
    image : AcceleratorImage
        Interlock thresholds and slow factor.
    actor : MLPPolicy
        The float actor (``tanh`` head scaled to ±0.1 rad).
    """

    name = "float"

    def __init__(self, image: AcceleratorImage, actor: MLPPolicy) -> None:
        super().__init__(image)
        if actor.obs_dim != image.obs_dim:
            raise ValueError(f"float actor takes {actor.obs_dim} inputs, image {image.obs_dim}")
        self.actor = actor

    def with_actor(self, actor: Callable[[np.ndarray], np.ndarray]) -> FloatBackend:
        """A copy of this backend that runs ``actor`` in place of its float actor.

        Parameters
        ----------
        actor : callable
            Observation (float32, ``(obs_dim,)``) in, Δq (rad, ``(6,)``) out, before the
            interlock gate: e.g. a wrapper of :attr:`actor`.

        Returns
        -------
        FloatBackend
            The same image and interlock; this backend is unchanged.
        """
        other = copy.copy(self)
        other.actor = actor
        return other

    def decide(self, obs: np.ndarray, safety: SafetyInput) -> Decision:
        """Run the float actor and gate it with the interlock status."""
        dq = np.asarray(self.actor(np.asarray(obs, dtype=np.float32)), dtype=np.float64)
        status = self._interlock_status(safety)
        if status == Status.STOP:
            gated = np.zeros(6)
        elif status == Status.OK:
            gated = dq
        else:
            gated = dq * (self.image.slow_factor / float(1 << SLOW_FRAC))
        return Decision(dq_rad=gated, status=status, actor_dq_rad=dq)


BackendHook: TypeAlias = Callable[[Backend], Backend]
"""Takes the backend a planner built for its decisions and returns the one it uses instead
(:attr:`armreflex.sw.planners.PlannerOptions.wrap_backend`). It must be picklable (a
module-level class or function) to reach evaluation worker processes."""


@dataclass(frozen=True)
class WrapFloatActor:
    """A :data:`BackendHook`: the float backend with its actor wrapped by ``wrap``.

    Attributes
    ----------
    wrap : callable
        Takes the float actor (:class:`~armreflex.sw.policy_io.MLPPolicy`) and returns the
        callable run in its place (:meth:`FloatBackend.with_actor`). Picklable, as the hook.

    Raises
    ------
    ValueError
        When called on a backend other than ``float`` (it has no float actor).
    """

    wrap: Callable[[MLPPolicy], Callable[[np.ndarray], np.ndarray]]

    def __call__(self, backend: Backend) -> Backend:
        """The float backend running the wrapped actor."""
        if not isinstance(backend, FloatBackend):
            raise ValueError(f"WrapFloatActor: the {backend.name} backend has no float actor "
                             "to wrap (use backend 'float')")
        return backend.with_actor(self.wrap(backend.actor))


def make_backend(name: str, image: AcceleratorImage, actor: MLPPolicy | None = None) -> Backend:
    """Build a backend by name (``float``, ``fixed`` or ``rtl``)."""
    if name == "fixed":
        return FixedBackend(image)
    if name == "float":
        if actor is None:
            raise ValueError("the float backend needs the float actor file")
        return FloatBackend(image, actor)
    if name == "rtl":
        # deferred: the rtl backend needs Amaranth and cocotb (optional), and imports this module
        from armreflex.sw.rtl_backend import RTLBackend

        return RTLBackend(image)
    raise ValueError(f"unknown backend {name!r}; choose float, fixed or rtl")


@dataclass
class WatchdogStats:
    """Counts kept by the watchdog.

    Attributes
    ----------
    decisions : int
        Decisions asked for.
    late : int
        Backend calls that took longer than the deadline (wall clock), held or not.
    late_held : int
        Late decisions replaced by a hold (realtime mode only).
    errors, non_finite : int
        Decisions held because the backend raised or returned a non-finite step.
    """

    decisions: int = 0
    late: int = 0
    late_held: int = 0
    errors: int = 0
    non_finite: int = 0

    @property
    def held(self) -> int:
        """Total held decisions."""
        return self.late_held + self.errors + self.non_finite


class DeadlineExceeded(Exception):  # noqa: N818 - an event, not an error of the caller
    """Raised inside a backend call by the watchdog's timer when the deadline passes."""


class Watchdog:
    """Deadline and fault guard around a backend: when in doubt, hold the arm.

    A decision whose backend raises or returns a non-finite Δq is replaced by
    a hold (Δq = 0, status stop). The interlock status of a good decision
    passes through. Lateness depends on the mode:

    * ``realtime=False`` (default; evaluation and benchmarks): the call's
      wall-clock latency is measured and a call over ``deadline_s`` is counted
      (``stats.late``, ``Decision.late``), but its decision passes through, so
      results never depend on machine load.
    * ``realtime=True`` (the demo, a robot): a decision not back within
      ``deadline_s`` is replaced by a hold. Two mechanisms, chosen per call:

      - **main thread**: the backend runs inline under a one-shot
        ``ITIMER_REAL`` timer whose ``SIGALRM`` handler raises
        :class:`DeadlineExceeded` inside the late call (also inside a blocking
        read or sleep). Costs two system calls per decision.
      - **other threads**: the backend runs on a worker thread and the caller
        waits with a timeout; while a late call is still running, later
        decisions hold at once rather than queue.

    Parameters
    ----------
    backend : Backend
        The guarded backend.
    deadline_s : float
        Per-decision deadline, s (by default the decision period).
    realtime : bool
        Hold late decisions (wall-clock deadline) instead of only counting them.
    """

    def __init__(self, backend: Backend, deadline_s: float, realtime: bool = False) -> None:
        if not deadline_s > 0:
            raise ValueError(f"deadline_s must be positive, got {deadline_s}")
        self.backend = backend
        self.deadline_s = float(deadline_s)
        self.realtime = bool(realtime)
        self.stats = WatchdogStats()
        self._jobs: queue.Queue | None = None
        self._busy = threading.Event()

    # -- worker-thread mode -------------------------------------------------------------

    def _start_worker(self) -> None:
        self._jobs = queue.Queue()
        threading.Thread(target=self._worker, name="watchdog", daemon=True).start()

    def _worker(self) -> None:
        assert self._jobs is not None
        while True:
            job = self._jobs.get()
            if job is None:
                return
            obs, safety, box, done = job
            try:
                box.append(self.backend.decide(obs, safety))
            except Exception as exc:  # any backend fault becomes a hold
                box.append(exc)
            finally:
                self._busy.clear()
                done.set()

    def _decide_threaded(self, obs: np.ndarray, safety: SafetyInput) -> Decision | Exception:
        if self._jobs is None:
            self._start_worker()
        assert self._jobs is not None
        if self._busy.is_set():
            return DeadlineExceeded("previous decision still running")
        box: list = []
        done = threading.Event()
        self._busy.set()
        self._jobs.put((obs, safety, box, done))
        if not done.wait(self.deadline_s):
            return DeadlineExceeded(f"> {self.deadline_s * 1e3:.1f} ms")
        return box[0]

    # -- main-thread mode -----------------------------------------------------------------

    def _decide_inline(self, obs: np.ndarray, safety: SafetyInput) -> Decision | Exception:
        def expire(signum, frame):
            raise DeadlineExceeded(f"> {self.deadline_s * 1e3:.1f} ms")

        previous = signal.signal(signal.SIGALRM, expire)
        try:
            signal.setitimer(signal.ITIMER_REAL, self.deadline_s)
            try:
                return self.backend.decide(obs, safety)
            finally:
                signal.setitimer(signal.ITIMER_REAL, 0.0)
        except Exception as exc:  # DeadlineExceeded or any backend fault
            return exc
        finally:
            signal.signal(signal.SIGALRM, previous)

    def _decide_measured(self, obs: np.ndarray, safety: SafetyInput) -> Decision | Exception:
        try:
            return self.backend.decide(obs, safety)
        except Exception as exc:  # any backend fault becomes a hold
            return exc

    # -- interface --------------------------------------------------------------------------

    def _hold(self, reason: str, late: bool, latency_s: float) -> Decision:
        if self.stats.held == 1:  # counted by the caller just before
            logger.warning("watchdog: holding the arm (%s); further holds are counted, "
                           "not logged", reason)
        else:
            logger.debug("watchdog: holding the arm (%s)", reason)
        return Decision(np.zeros(6), Status.STOP, np.zeros(6), held=True, reason=reason,
                        late=late, latency_s=latency_s)

    def decide(self, obs: np.ndarray, safety: SafetyInput) -> Decision:
        """Return the backend's decision, or a hold if it is faulty (or late, in realtime)."""
        self.stats.decisions += 1
        t0 = time.perf_counter()
        if not self.realtime:
            result = self._decide_measured(obs, safety)
        elif hasattr(signal, "setitimer") and threading.current_thread() is \
                threading.main_thread():
            result = self._decide_inline(obs, safety)
        else:
            result = self._decide_threaded(obs, safety)
        latency_s = time.perf_counter() - t0
        late = isinstance(result, DeadlineExceeded) or latency_s > self.deadline_s
        if late:
            self.stats.late += 1
        if isinstance(result, DeadlineExceeded):
            self.stats.late_held += 1
            return self._hold(f"late ({result})", True, latency_s)
        if isinstance(result, Exception):
            self.stats.errors += 1
            return self._hold(f"error: {type(result).__name__}: {result}", late, latency_s)
        if not np.all(np.isfinite(result.dq_rad)):
            self.stats.non_finite += 1
            return self._hold("non-finite action", late, latency_s)
        result.late, result.latency_s = late, latency_s
        return result

    def close(self) -> None:
        """Stop the worker thread, if one was started, and close the backend."""
        if self._jobs is not None:
            self._jobs.put(None)
        self.backend.close()
