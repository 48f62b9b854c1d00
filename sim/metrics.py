"""The one definition of every episode metric and its unit.

Every report, test and README figure computes its numbers through this
module. :class:`EpisodeRecorder` is fed by :class:`armreflex.sim.world.World`
(physics-step and decision hooks); :meth:`EpisodeRecorder.finish` freezes the
figures into an :class:`EpisodeMetrics`; :func:`aggregate` summarises many.

Definitions
-----------
success (bool)
    The end effector (flange origin) came within ``goal_tolerance_m``
    (default 0.02 m) of the goal before the time limit, with no collision.
collision (bool) and collision_kind (str)
    Any penetrating contact of the arm with an obstacle (``"obstacle"``), the
    table (``"table"``; the base link resting on it excluded) or itself
    between non-adjacent links (``"self"``). ``collision_kind`` is the first
    kind seen, ``""`` if none.
collision_arm_moving (bool)
    The class of the episode's first collision, after ISO/TS 15066's
    speed-and-separation monitoring, which asks that the robot be stopped
    before contact: ``True`` (*arm moving*, the planner's fault: the headline
    safety figure) unless every joint turned slower than
    :data:`STOPPED_QD_RADPS` at the physics step of first contact (*arm
    stopped, struck* by a moving obstacle). ``False`` without a collision.
path_length_m (m)
    Sum of the end effector's straight displacements between consecutive
    decisions (the first from the start pose).
energy_j (J)
    Mechanical work ``Σ_t Σ_j |τ_j(t) · q̇_j(t)| · dt``, integrated at every
    physics step (200 Hz by default) from the joint motor torques and
    velocities. In the kinematic fast path no physics runs: the world feeds
    one sample per decision with τ from inverse dynamics (see
    :class:`~armreflex.sim.world.World`), so that figure is an estimate.
min_clearance_m, mean_clearance_m (m)
    Minimum and mean over decisions (start pose included) of the minimum
    surface distance between the arm and any obstacle (the table excluded).
max_joint_acc_radps2 (rad/s²)
    ``max_k max_j |q̇_j(k) − q̇_j(k−1)| / decision_period_s`` over decisions
    ``k``, from the joint velocities sampled at the decision rate; the arm
    starts at rest, so the first decision counts too. Decision-rate
    differences are used (not physics-rate ones) because the 200 Hz velocity
    of a position-controlled joint rings from step to step, which says
    more about the solver than about the motion.
latency_mean_ms, latency_p99_ms, latency_max_ms (ms)
    Statistics of the planner's per-decision compute time as passed to
    :meth:`EpisodeRecorder.on_decision`; NaN when nothing was measured.
episode_time_s (s)
    Simulated time when the episode ended.
n_decisions (1)
    Decisions taken.
final_goal_distance_m (m)
    End-effector distance to the goal at the end.

On the paper's 1.12 kJ
----------------------
A UR5 moving its flange about 2 m spends tens of joules of mechanical work
(lifting its 17 kg links by a few tens of centimetres is ~20–60 J; kinetic
energy at 1 m/s is a few J and is mostly returned). 1.12 kJ therefore cannot
be the mechanical work ``Σ|τ·q̇|·dt`` of one such motion. It could be
electrical energy drawn by the controller and motors (a UR5 idles at
≈ 90–150 W, so ≈ 10 s of operation is ≈ 1 kJ), an integral of ``|τ|`` or
``τ²`` without the velocity factor, a sum over many episodes, or a value in
other units. We report mechanical work in J and do not compare it with the
paper's number.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np

COLLISION_KINDS = ("", "obstacle", "table", "self")
STOPPED_QD_RADPS = 0.05
"""Largest joint speed, rad/s, at which the arm counts as stopped when struck."""
WILSON_Z = 1.959963984540054
"""The normal quantile of a two-sided 95 % interval."""


def wilson_interval(k: int, n: int, z: float = WILSON_Z) -> tuple[float, float]:
    """The Wilson score interval of a binomial rate ``k / n`` (95 % by default).

    Parameters
    ----------
    k : int
        Events (successes, collisions).
    n : int
        Trials (episodes), > 0.
    z : float
        Normal quantile of the two-sided level.

    Returns
    -------
    (low, high) : tuple of float
        Bounds in 0…1. Unlike the normal approximation it stays inside
        [0, 1] and is not empty at 0 or n events.
    """
    if n <= 0 or not 0 <= k <= n:
        raise ValueError(f"wilson_interval: need 0 <= k <= n and n > 0, got k={k}, n={n}")
    p = k / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


@dataclass(frozen=True)
class EpisodeMetrics:
    """Figures of one episode (units in the names; see the module docstring)."""

    success: bool
    collision: bool
    collision_kind: str
    collision_arm_moving: bool
    path_length_m: float
    energy_j: float
    min_clearance_m: float
    mean_clearance_m: float
    max_joint_acc_radps2: float
    latency_mean_ms: float
    latency_p99_ms: float
    latency_max_ms: float
    episode_time_s: float
    n_decisions: int
    final_goal_distance_m: float

    def to_dict(self) -> dict[str, float | int | bool | str]:
        """Plain dict (JSON-ready; NaN stays NaN)."""
        return asdict(self)


class EpisodeRecorder:
    """Accumulates the metrics of one running episode.

    Parameters
    ----------
    decision_period_s : float
        Time between decisions, s (for the joint acceleration).
    goal_tolerance_m : float
        Success radius, m.
    """

    def __init__(self, decision_period_s: float = 0.04, goal_tolerance_m: float = 0.02) -> None:
        if not decision_period_s > 0:
            raise ValueError(f"decision_period_s must be > 0, got {decision_period_s}")
        self.decision_period_s = float(decision_period_s)
        self.goal_tolerance_m = float(goal_tolerance_m)
        self.reset(np.zeros(3), np.zeros(6), math.inf)

    def reset(
        self,
        ee_pos: np.ndarray,
        q: np.ndarray,
        clearance_m: float,
        qd: np.ndarray | None = None,
    ) -> None:
        """Start a new episode at the given pose.

        Parameters
        ----------
        ee_pos : ndarray, shape (3,)
            Start EE position, m.
        q : ndarray, shape (6,)
            Start joint angles, rad.
        clearance_m : float
            Clearance at the start pose, m.
        qd : ndarray, shape (6,), optional
            Start joint velocities, rad/s (default: at rest).
        """
        self._ee = np.array(ee_pos, dtype=np.float64)
        self._qd = np.zeros(6) if qd is None else np.array(qd, dtype=np.float64)
        self.energy_j = 0.0
        self.path_length_m = 0.0
        self.max_joint_acc_radps2 = 0.0
        self._clear_min = float(clearance_m)
        self._clear_sum = float(clearance_m) if math.isfinite(clearance_m) else 0.0
        self._clear_n = 1 if math.isfinite(clearance_m) else 0
        self._latencies: list[float] = []
        self.n_decisions = 0
        self.collision_kind = ""
        self.collision_arm_moving = False

    def on_physics_step(self, tau: np.ndarray, qd: np.ndarray, dt: float) -> None:
        """Integrate mechanical work over one physics step.

        Parameters
        ----------
        tau : ndarray, shape (6,)
            Joint torques, N·m.
        qd : ndarray, shape (6,)
            Joint velocities, rad/s.
        dt : float
            Step length, s.
        """
        self.energy_j += float(np.sum(np.abs(np.asarray(tau) * np.asarray(qd)))) * dt

    def on_decision(
        self,
        ee_pos: np.ndarray,
        q: np.ndarray,
        qd: np.ndarray,
        clearance_m: float,
        latency_s: float | None = None,
    ) -> None:
        """Record the state after one decision.

        Parameters
        ----------
        ee_pos : ndarray, shape (3,)
            EE position after the decision, m.
        q : ndarray, shape (6,)
            Joint angles, rad (kept for future metrics; unused today).
        qd : ndarray, shape (6,)
            Joint velocities at the decision instant, rad/s.
        clearance_m : float
            Minimum arm–obstacle distance, m (``inf`` with no obstacles).
        latency_s : float, optional
            The planner's compute time for this decision, s.
        """
        ee = np.asarray(ee_pos, dtype=np.float64)
        qd = np.asarray(qd, dtype=np.float64)
        self.path_length_m += float(np.linalg.norm(ee - self._ee))
        self._ee = ee.copy()
        acc = float(np.max(np.abs(qd - self._qd))) / self.decision_period_s
        self.max_joint_acc_radps2 = max(self.max_joint_acc_radps2, acc)
        self._qd = qd.copy()
        if math.isfinite(clearance_m):
            self._clear_min = min(self._clear_min, float(clearance_m))
            self._clear_sum += float(clearance_m)
            self._clear_n += 1
        if latency_s is not None:
            self._latencies.append(float(latency_s))
        self.n_decisions += 1

    def on_collision(self, kind: str, qd: np.ndarray | None = None) -> None:
        """Record a collision of ``kind`` (the first one is kept) and classify it.

        Parameters
        ----------
        kind : str
            One of ``COLLISION_KINDS[1:]``.
        qd : ndarray, shape (6,), optional
            Joint velocities at the contact, rad/s; the arm counts as moving
            when any exceeds :data:`STOPPED_QD_RADPS` (and when not given).
        """
        if kind not in COLLISION_KINDS[1:]:
            raise ValueError(f"collision kind must be one of {COLLISION_KINDS[1:]}, got {kind!r}")
        if not self.collision_kind:
            self.collision_kind = kind
            self.collision_arm_moving = qd is None or bool(
                np.max(np.abs(np.asarray(qd, dtype=np.float64))) > STOPPED_QD_RADPS)

    def finish(self, reached_goal: bool, time_s: float, goal_distance_m: float) -> EpisodeMetrics:
        """Freeze the episode's figures.

        Parameters
        ----------
        reached_goal : bool
            The EE came within the goal tolerance before the time limit.
        time_s : float
            Simulated time at the end, s.
        goal_distance_m : float
            Final EE–goal distance, m.

        Returns
        -------
        EpisodeMetrics
        """
        lat = np.array(self._latencies) * 1e3
        nan = float("nan")
        collided = bool(self.collision_kind)
        return EpisodeMetrics(
            success=bool(reached_goal) and not collided,
            collision=collided,
            collision_kind=self.collision_kind,
            collision_arm_moving=collided and self.collision_arm_moving,
            path_length_m=self.path_length_m,
            energy_j=self.energy_j,
            min_clearance_m=self._clear_min,
            mean_clearance_m=self._clear_sum / self._clear_n if self._clear_n else math.inf,
            max_joint_acc_radps2=self.max_joint_acc_radps2,
            latency_mean_ms=float(lat.mean()) if lat.size else nan,
            latency_p99_ms=float(np.percentile(lat, 99)) if lat.size else nan,
            latency_max_ms=float(lat.max()) if lat.size else nan,
            episode_time_s=float(time_s),
            n_decisions=self.n_decisions,
            final_goal_distance_m=float(goal_distance_m),
        )


_FLOAT_FIELDS = tuple(
    f.name
    for f in fields(EpisodeMetrics)
    if f.name not in ("success", "collision", "collision_kind", "collision_arm_moving")
)


def aggregate(episodes: Sequence[EpisodeMetrics]) -> dict[str, Any]:
    """Summarise episodes.

    Parameters
    ----------
    episodes : sequence of EpisodeMetrics

    Returns
    -------
    dict
        ``n_episodes``; ``success_rate`` and ``collision_rate`` (fractions,
        0…1); ``collision_rate_<kind>``; ``collision_moving_rate`` and
        ``collision_stopped_rate`` (the two classes of
        ``collision_arm_moving``); ``<rate>_ci95`` (a ``[low, high]`` Wilson
        interval) for the success, collision and both class rates; for every
        numeric field ``<f>_mean``
        and ``<f>_std`` (population std, NaN-ignoring, NaN when no value);
        ``path_length_m_mean_success`` and ``energy_j_mean_success`` (over
        successful episodes only, NaN if none); ``latency_p99_ms_all`` and
        ``latency_max_ms_all`` (worst over episodes).
    """
    n = len(episodes)
    out: dict[str, Any] = {"n_episodes": n}
    nan = float("nan")
    if n == 0:
        return out | {"success_rate": nan, "collision_rate": nan}
    counts = {
        "success_rate": sum(e.success for e in episodes),
        "collision_rate": sum(e.collision for e in episodes),
        "collision_moving_rate": sum(e.collision and e.collision_arm_moving for e in episodes),
        "collision_stopped_rate": sum(e.collision and not e.collision_arm_moving
                                      for e in episodes),
    }
    for key, k in counts.items():
        out[key] = k / n
        out[f"{key}_ci95"] = list(wilson_interval(k, n))  # type: ignore[assignment]
    for kind in COLLISION_KINDS[1:]:
        out[f"collision_rate_{kind}"] = sum(e.collision_kind == kind for e in episodes) / n

    def stats(vals: list[float]) -> tuple[float, float]:
        a = np.array(vals, dtype=np.float64)
        a = a[np.isfinite(a)]
        return (float(a.mean()), float(a.std())) if a.size else (nan, nan)

    for name in _FLOAT_FIELDS:
        out[f"{name}_mean"], out[f"{name}_std"] = stats([getattr(e, name) for e in episodes])
    ok = [e for e in episodes if e.success]
    out["path_length_m_mean_success"] = stats([e.path_length_m for e in ok])[0]
    out["energy_j_mean_success"] = stats([e.energy_j for e in ok])[0]
    p99 = [e.latency_p99_ms for e in episodes if math.isfinite(e.latency_p99_ms)]
    mx = [e.latency_max_ms for e in episodes if math.isfinite(e.latency_max_ms)]
    out["latency_p99_ms_all"] = max(p99) if p99 else nan
    out["latency_max_ms_all"] = max(mx) if mx else nan
    return out
