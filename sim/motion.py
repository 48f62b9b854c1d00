"""Obstacle motion models: seeded, stepped with ``dt``, world frame, SI units.

Every model shares one interface (:class:`MotionModel`):

* ``reset(rng)`` draws the model's random parameters (start, heading, speed,
  phase lengths …) from ``rng`` and keeps a private child generator for the
  randomness it needs while stepping, so a model's trajectory depends only on
  the generator state at ``reset``;
* ``step(dt)`` advances the state by ``dt`` seconds;
* ``position`` and ``velocity`` (ndarray (3,), m and m/s) read the state.

Models, all bounded by an axis-aligned box ``bounds = [[x0, y0, z0], [x1, y1, z1]]``
(the obstacle *centre* stays inside it):

``linear_bounce``
    Straight line at constant speed; a velocity component flips when the
    centre reaches a face of the box. ``planar = true`` keeps z constant.
``turning``
    Constant speed in the horizontal plane, heading turning at a yaw rate
    ``|omega|`` drawn from ``yaw_rate_radps``; the sign flips after random
    intervals drawn from ``flip_interval_s``. Bounces off the box.
``stop_and_go``
    ``linear_bounce`` that alternates moving phases (length from ``move_s``)
    and stopped phases (length from ``stop_s``).
``conveyor``
    Follows a belt polyline ``path`` (points, m) at constant speed. Corners
    are rounded (``corner_radius_m``) so the belt has curves. When the part
    reaches the end it wraps to the start (``closed = false``, the part leaves
    the belt and a new one arrives) or goes round (``closed = true``).
    ``phase`` (0…1 of the belt length) places the part; default random.
``reach``
    A hand reaching in: from a point on the box's far face (``x = x1``, away
    from the robot) it darts at ``speed_mps`` toward the arm's position at
    launch (the end effector, from :meth:`MotionModel.set_targets`), stops
    ``stop_short_m`` before it or at the box, holds ``hold_s``, pulls back
    and waits ``pause_s`` before the next reach.
``dwell``
    Comes to rest on or beside the goal: after ``delay_s`` it travels to a
    point ``offset_m`` from the goal (a random horizontal direction), dwells
    ``dwell_s``, leaves for a random point of the box, waits ``away_s`` and
    comes back.

``reach`` and ``dwell`` are *targeted*: the world tells them where the arm
and the goal are (:meth:`MotionModel.set_targets`, once per decision); the
others ignore it. Without targets a ``reach`` aims at the box centre and a
``dwell`` at random points. The predictor training set
(:func:`sample_trajectories`) draws from :data:`MOTION_KINDS` only.

Ranges (``speed_mps``, ``yaw_rate_radps``, ``move_s``, ``stop_s`` …) are
``[low, high]`` pairs sampled uniformly at ``reset``, or a single number.

Every spec is checked when the model is built: a key the kind does not know
(a typo such as ``sped_mps``) is refused like any other bad value, speeds are
capped at :data:`MAX_SPEED_MPS`, yaw rates at :data:`MAX_YAW_RATE_RADPS` and
belt paths at :data:`MAX_PATH_POINTS` points. Errors are
:class:`MotionSpecError` with a one-line ``motion.<field>: reason`` message.

The state is kept in Python floats: ``step`` runs once per obstacle per
physics step (≈ 10⁵–10⁶ calls in training), where small-array numpy
overhead would dominate.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import Any

import numpy as np

WORKSPACE_BOUNDS = np.array([[0.2, -0.5, 0.1], [0.8, 0.5, 0.7]])
"""Default bounding box, m, world frame: in front of the UR5 and within its reach."""
DEFAULT_SPEED_MPS = (0.1, 0.5)
MOTION_KINDS = ("linear_bounce", "turning", "stop_and_go", "conveyor")
"""The untargeted kinds (the predictor's training motions)."""
TARGETED_KINDS = ("reach", "dwell")
"""Kinds that move relative to the arm or the goal (see :meth:`MotionModel.set_targets`)."""
ALL_KINDS = MOTION_KINDS + TARGETED_KINDS
MAX_SPEED_MPS = 3.0
"""Cap on any obstacle speed, m/s: a brisk run, or a fast conveyor.

It is a physical bound for objects sharing a cell with a UR5 (whose tool
moves at most about 3 m/s), and it keeps an obstacle's travel per 5 ms
physics step (15 mm) below the smallest sphere radius, so contacts are
never stepped over."""
MAX_YAW_RATE_RADPS = 10.0
"""Cap on a ``turning`` model's yaw rate, rad/s (1.6 turns per second)."""
MAX_PATH_POINTS = 256
"""Cap on the number of points of a ``conveyor`` belt path."""


class MotionSpecError(ValueError):
    """A motion specification is invalid (names the field and the reason)."""


def _range(
    spec: dict[str, Any],
    key: str,
    default: Sequence[float] | float,
    cap: float | None = None,
    unit: str = "",
) -> tuple[float, float]:
    val = spec.get(key, default)
    if isinstance(val, int | float) and not isinstance(val, bool):
        lo = hi = float(val)
    elif isinstance(val, Sequence) and not isinstance(val, str) and len(val) == 2:
        try:
            lo, hi = float(val[0]), float(val[1])
        except (TypeError, ValueError):
            raise MotionSpecError(f"motion.{key}: expected numbers, got {val!r}") from None
    else:
        raise MotionSpecError(f"motion.{key}: expected a number or [low, high], got {val!r}")
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi or lo < 0:
        raise MotionSpecError(f"motion.{key}: need 0 <= low <= high (finite), got {val!r}")
    if cap is not None and hi > cap:
        raise MotionSpecError(f"motion.{key}: {hi:g} is above the cap of {cap:g}{unit}")
    return lo, hi


def _flag(spec: dict[str, Any], key: str, default: bool) -> bool:
    val = spec.get(key, default)
    if not isinstance(val, bool):
        raise MotionSpecError(f"motion.{key}: expected true or false, got {val!r}")
    return val


def _check_keys(spec: dict[str, Any], model: type[MotionModel]) -> None:
    unknown = sorted(set(spec) - model.keys)
    if unknown:
        raise MotionSpecError(
            f"motion.{unknown[0]}: unknown field for kind {model.kind!r} "
            f"(allowed: {', '.join(sorted(model.keys))})"
        )


def _bounds(spec: dict[str, Any]) -> np.ndarray:
    raw = spec.get("bounds", WORKSPACE_BOUNDS)
    try:
        b = np.asarray(raw, dtype=np.float64)
    except (TypeError, ValueError):
        raise MotionSpecError(
            f"motion.bounds: expected [[x0,y0,z0],[x1,y1,z1]], got {raw!r}"
        ) from None
    if b.shape != (2, 3) or not np.all(np.isfinite(b)) or np.any(b[1] < b[0]):
        raise MotionSpecError(
            f"motion.bounds: expected [[x0,y0,z0],[x1,y1,z1]] with low <= high, got {raw!r}"
        )
    return b


def _point(spec: dict[str, Any], key: str) -> tuple[float, float, float] | None:
    raw = spec.get(key)
    if raw is None:
        return None
    try:
        p = np.asarray(raw, dtype=np.float64)
    except (TypeError, ValueError):
        raise MotionSpecError(f"motion.{key}: expected [x, y, z], got {raw!r}") from None
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise MotionSpecError(f"motion.{key}: expected [x, y, z], got {raw!r}")
    return float(p[0]), float(p[1]), float(p[2])


def _uniform(rng: np.random.Generator, r: tuple[float, float]) -> float:
    return r[0] if r[0] == r[1] else float(rng.uniform(r[0], r[1]))


class MotionModel(ABC):
    """Common interface of the obstacle motion models.

    Parameters
    ----------
    spec : dict
        The model's settings (see the module docstring); ``kind`` is ignored here.
    """

    kind: str = ""
    keys: frozenset[str] = frozenset({"kind"})
    """The spec keys this kind accepts; any other key is refused."""

    def __init__(self, spec: dict[str, Any]) -> None:
        self.spec = dict(spec)
        self._p = [0.0, 0.0, 0.0]
        self._v = [0.0, 0.0, 0.0]
        self._rng = np.random.default_rng(0)
        self._goal: tuple[float, float, float] | None = None
        self._arm: tuple[float, float, float] | None = None

    def set_targets(self, goal_m: np.ndarray | None = None,
                    arm_m: np.ndarray | None = None) -> None:
        """Tell the model where the episode's goal and the arm are (m, world frame).

        The world calls it once per decision; only the targeted kinds
        (:data:`TARGETED_KINDS`) use it. ``None`` leaves a target unchanged.
        """
        if goal_m is not None:
            self._goal = (float(goal_m[0]), float(goal_m[1]), float(goal_m[2]))
        if arm_m is not None:
            self._arm = (float(arm_m[0]), float(arm_m[1]), float(arm_m[2]))

    def reset(self, rng: np.random.Generator) -> None:
        """Draw the random parameters and the initial state from ``rng``."""
        self._rng = np.random.default_rng(int(rng.integers(0, 2**63 - 1)))
        self._reset()

    @abstractmethod
    def _reset(self) -> None: ...

    @abstractmethod
    def step(self, dt: float) -> None:
        """Advance the state by ``dt`` seconds."""

    @property
    def position(self) -> np.ndarray:
        """Centre position, m, world frame, shape (3,)."""
        return np.array(self._p)

    @property
    def velocity(self) -> np.ndarray:
        """Velocity, m/s, world frame, shape (3,)."""
        return np.array(self._v)

    @property
    def position_tuple(self) -> tuple[float, float, float]:
        """Centre position as a tuple of floats (cheap, for PyBullet calls)."""
        return self._p[0], self._p[1], self._p[2]


class _Boxed(MotionModel):
    """Shared parts of the box-bounded models."""

    keys = frozenset({"kind", "bounds", "speed_mps", "start", "planar"})

    def __init__(self, spec: dict[str, Any]) -> None:
        super().__init__(spec)
        self.bounds = _bounds(spec)
        self.speed_range = _range(spec, "speed_mps", DEFAULT_SPEED_MPS, MAX_SPEED_MPS, " m/s")
        self.start = _point(spec, "start")
        self.planar = _flag(spec, "planar", False)
        self._lo = [float(x) for x in self.bounds[0]]
        self._hi = [float(x) for x in self.bounds[1]]

    def _start_point(self) -> list[float]:
        if self.start is not None:
            return [min(max(self.start[i], self._lo[i]), self._hi[i]) for i in range(3)]
        return [float(x) for x in self._rng.uniform(self.bounds[0], self.bounds[1])]

    def _random_direction(self) -> list[float]:
        rng = self._rng
        if self.planar:
            a = float(rng.uniform(-math.pi, math.pi))
            return [math.cos(a), math.sin(a), 0.0]
        while True:
            d = rng.normal(size=3)
            n = float(np.linalg.norm(d))
            if n > 1e-6:
                return [float(x) / n for x in d]

    def _advance(self, dt: float) -> None:
        """Move by the current velocity and reflect at the box faces."""
        p, v, lo, hi = self._p, self._v, self._lo, self._hi
        for i in range(3):
            x = p[i] + v[i] * dt
            if x > hi[i]:
                x = 2 * hi[i] - x
                v[i] = -abs(v[i])
                if x < lo[i]:
                    x = lo[i]
            elif x < lo[i]:
                x = 2 * lo[i] - x
                v[i] = abs(v[i])
                if x > hi[i]:
                    x = hi[i]
            p[i] = x


class LinearBounce(_Boxed):
    """Straight line at constant speed, bouncing off the bounding box."""

    kind = "linear_bounce"

    def _reset(self) -> None:
        self._p = self._start_point()
        speed = _uniform(self._rng, self.speed_range)
        self._v = [speed * c for c in self._random_direction()]

    def step(self, dt: float) -> None:
        self._advance(dt)


class Turning(_Boxed):
    """Constant speed, heading turning at a yaw rate whose sign flips at random times."""

    kind = "turning"
    keys = _Boxed.keys | {"yaw_rate_radps", "flip_interval_s"}

    def __init__(self, spec: dict[str, Any]) -> None:
        super().__init__(spec)
        self.yaw_rate_range = _range(
            spec, "yaw_rate_radps", (0.5, 1.5), MAX_YAW_RATE_RADPS, " rad/s"
        )
        self.flip_range = _range(spec, "flip_interval_s", (1.0, 3.0))
        if self.flip_range[0] <= 0:
            raise MotionSpecError("motion.flip_interval_s: must be > 0")

    def _reset(self) -> None:
        rng = self._rng
        self._p = self._start_point()
        self._speed = _uniform(rng, self.speed_range)
        self._heading = float(rng.uniform(-math.pi, math.pi))
        self._omega = _uniform(rng, self.yaw_rate_range) * (1.0 if rng.random() < 0.5 else -1.0)
        self._until_flip = _uniform(rng, self.flip_range)
        self._set_velocity()

    def _set_velocity(self) -> None:
        self._v = [
            self._speed * math.cos(self._heading),
            self._speed * math.sin(self._heading),
            0.0,
        ]

    def step(self, dt: float) -> None:
        self._until_flip -= dt
        if self._until_flip <= 0.0:
            self._omega = -self._omega
            self._until_flip += _uniform(self._rng, self.flip_range)
        self._heading += self._omega * dt
        self._set_velocity()
        vx, vy = self._v[0], self._v[1]
        self._advance(dt)
        if self._v[0] != vx or self._v[1] != vy:  # bounced: keep heading consistent
            self._heading = math.atan2(self._v[1], self._v[0])
        self._v[2] = 0.0


class StopAndGo(_Boxed):
    """Straight line with bounces, alternating moving and stopped phases."""

    kind = "stop_and_go"
    keys = _Boxed.keys | {"move_s", "stop_s", "redirect"}

    def __init__(self, spec: dict[str, Any]) -> None:
        super().__init__(spec)
        self.move_range = _range(spec, "move_s", (0.5, 2.0))
        self.stop_range = _range(spec, "stop_s", (0.3, 1.5))
        if self.move_range[0] <= 0 or self.stop_range[0] <= 0:
            raise MotionSpecError("motion.move_s/stop_s: phase lengths must be > 0")
        self.redirect = _flag(spec, "redirect", True)

    def _reset(self) -> None:
        rng = self._rng
        self._p = self._start_point()
        self._speed = _uniform(rng, self.speed_range)
        self._dir = self._random_direction()
        self._moving = bool(rng.random() < 0.5)
        self._left = _uniform(rng, self.move_range if self._moving else self.stop_range)
        self._apply()

    def _apply(self) -> None:
        s = self._speed if self._moving else 0.0
        self._v = [s * c for c in self._dir]

    def step(self, dt: float) -> None:
        self._left -= dt
        if self._left <= 0.0:
            self._moving = not self._moving
            self._left += _uniform(self._rng, self.move_range if self._moving else self.stop_range)
            if self._moving and self.redirect:
                self._dir = self._random_direction()
            self._apply()
        if self._moving:
            self._advance(dt)
            n = math.sqrt(sum(c * c for c in self._v)) or 1.0
            self._dir = [c / n for c in self._v]


class _Waypointed(_Boxed):
    """A box-bounded model that moves in straight legs between points, with pauses."""

    def _clip(self, p: Sequence[float]) -> list[float]:
        return [min(max(float(p[i]), self._lo[i]), self._hi[i]) for i in range(3)]

    def _leg(self, target: list[float], speed: float, dt: float) -> bool:
        """Move toward ``target`` at ``speed`` for ``dt``; True once it is reached."""
        d = [target[i] - self._p[i] for i in range(3)]
        n = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        if n <= speed * dt or n < 1e-9:
            self._p, self._v = list(target), [0.0, 0.0, 0.0]
            return True
        self._v = [speed * c / n for c in d]
        self._p = [self._p[i] + self._v[i] * dt for i in range(3)]
        return False


class Reach(_Waypointed):
    """A hand reaching in: darts at the arm, holds, pulls back, reaches again."""

    kind = "reach"
    keys = _Boxed.keys | {"hold_s", "pause_s", "stop_short_m"}

    def __init__(self, spec: dict[str, Any]) -> None:
        super().__init__(spec)
        self.hold_range = _range(spec, "hold_s", (0.2, 0.6))
        self.pause_range = _range(spec, "pause_s", (0.5, 1.5))
        self.stop_short_m = _range(spec, "stop_short_m", 0.0)[0]

    def _reset(self) -> None:
        self._p = self._start_point()
        self._p[0] = self._hi[0]  # the far face
        self._home = list(self._p)
        self._aim = list(self._p)
        self._speed = _uniform(self._rng, self.speed_range)
        self._phase, self._left = "pause", _uniform(self._rng, self.pause_range)
        self._v = [0.0, 0.0, 0.0]

    def _launch(self) -> None:
        aim = self._arm if self._arm is not None else tuple(
            (self._lo[i] + self._hi[i]) / 2 for i in range(3))
        d = [aim[i] - self._home[i] for i in range(3)]
        n = math.sqrt(sum(c * c for c in d)) or 1.0
        short = min(self.stop_short_m, n)
        self._aim = self._clip([aim[i] - d[i] / n * short for i in range(3)])
        self._speed = _uniform(self._rng, self.speed_range)
        self._phase = "reach"

    def step(self, dt: float) -> None:
        self._left -= dt
        if self._phase == "pause" and self._left <= 0.0:
            self._launch()
        if self._phase == "reach" and self._leg(self._aim, self._speed, dt):
            self._phase, self._left = "hold", _uniform(self._rng, self.hold_range)
        elif self._phase == "hold" and self._left <= 0.0:
            self._phase = "back"
        elif self._phase == "back" and self._leg(self._home, self._speed, dt):
            self._phase, self._left = "pause", _uniform(self._rng, self.pause_range)


class Dwell(_Waypointed):
    """Comes to rest on or beside the goal for a while, leaves, and comes back."""

    kind = "dwell"
    keys = _Boxed.keys | {"dwell_s", "away_s", "offset_m", "delay_s"}

    def __init__(self, spec: dict[str, Any]) -> None:
        super().__init__(spec)
        self.dwell_range = _range(spec, "dwell_s", (1.0, 3.0))
        self.away_range = _range(spec, "away_s", (1.0, 3.0))
        self.offset_range = _range(spec, "offset_m", (0.0, 0.08))
        self.delay_range = _range(spec, "delay_s", (0.0, 1.0))

    def _reset(self) -> None:
        self._p = self._start_point()
        self._v = [0.0, 0.0, 0.0]
        self._speed = _uniform(self._rng, self.speed_range)
        self._phase, self._left = "away", _uniform(self._rng, self.delay_range)
        self._target = list(self._p)

    def _dwell_point(self) -> list[float]:
        if self._goal is None:
            return self._start_point()
        a = float(self._rng.uniform(-math.pi, math.pi))
        r = _uniform(self._rng, self.offset_range)
        g = self._goal
        return self._clip([g[0] + r * math.cos(a), g[1] + r * math.sin(a), g[2]])

    def step(self, dt: float) -> None:
        self._left -= dt
        if self._phase == "away" and self._left <= 0.0:
            self._phase, self._target = "in", self._dwell_point()
        if self._phase == "in" and self._leg(self._target, self._speed, dt):
            self._phase, self._left = "dwell", _uniform(self._rng, self.dwell_range)
        elif self._phase == "dwell" and self._left <= 0.0:
            self._phase, self._target = "out", self._start_point()
        elif self._phase == "out" and self._leg(self._target, self._speed, dt):
            self._phase, self._left = "away", _uniform(self._rng, self.away_range)


def _round_corners(points: np.ndarray, radius: float, closed: bool, n_arc: int = 8) -> np.ndarray:
    """Replace each interior corner of a polyline by a circular-ish fillet."""
    if radius <= 0 or len(points) < 3:
        return points
    n = len(points)
    idx = range(n) if closed else range(1, n - 1)
    out: list[np.ndarray] = [] if closed else [points[0]]
    for i in idx:
        prev, cur, nxt = points[i - 1], points[i], points[(i + 1) % n]
        a, b = prev - cur, nxt - cur
        la, lb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
        if la < 1e-9 or lb < 1e-9:
            out.append(cur)
            continue
        r = min(radius, 0.45 * la, 0.45 * lb)
        pa, pb = cur + a / la * r, cur + b / lb * r
        for t in np.linspace(0.0, 1.0, n_arc):
            # quadratic Bézier pa → cur → pb: tangent-continuous corner
            out.append((1 - t) ** 2 * pa + 2 * (1 - t) * t * cur + t**2 * pb)
    if not closed:
        out.append(points[-1])
    return np.array(out)


class Conveyor(MotionModel):
    """A part carried along a belt polyline at constant speed, wrapping around."""

    kind = "conveyor"
    keys = frozenset({"kind", "path", "closed", "corner_radius_m", "speed_mps", "phase"})

    def __init__(self, spec: dict[str, Any]) -> None:
        super().__init__(spec)
        raw = spec.get("path")
        if isinstance(raw, list | tuple) and len(raw) > MAX_PATH_POINTS:
            raise MotionSpecError(
                f"motion.path: {len(raw)} points, above the cap of {MAX_PATH_POINTS}"
            )
        try:
            pts = np.asarray(raw, dtype=np.float64)
        except (TypeError, ValueError):
            raise MotionSpecError(
                f"motion.path: expected a list of [x, y, z], got {raw!r}"
            ) from None
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 2 or not np.all(np.isfinite(pts)):
            raise MotionSpecError("motion.path: expected at least 2 points [x, y, z]")
        self.closed = _flag(spec, "closed", False)
        corner = spec.get("corner_radius_m", 0.1)
        if (
            isinstance(corner, bool)
            or not isinstance(corner, int | float)
            or not math.isfinite(corner)
            or corner < 0
        ):
            raise MotionSpecError(f"motion.corner_radius_m: expected a number >= 0, got {corner!r}")
        self.speed_range = _range(spec, "speed_mps", DEFAULT_SPEED_MPS, MAX_SPEED_MPS, " m/s")
        phase = spec.get("phase")
        if phase is not None and (
            isinstance(phase, bool) or not isinstance(phase, int | float) or not 0 <= phase <= 1
        ):
            raise MotionSpecError(f"motion.phase: expected a number in [0, 1], got {phase!r}")
        self.phase = None if phase is None else float(phase)
        path = _round_corners(pts, float(corner), self.closed)
        if self.closed:
            path = np.vstack([path, path[:1]])
        seg = np.diff(path, axis=0)
        seg_len = np.linalg.norm(seg, axis=1)
        keep = seg_len > 1e-9
        self._a = [tuple(map(float, p)) for p in path[:-1][keep]]
        self._dirs = [
            tuple(map(float, d / n)) for d, n in zip(seg[keep], seg_len[keep], strict=True)
        ]
        self._cum = [0.0, *np.cumsum(seg_len[keep]).tolist()]
        self.length_m = self._cum[-1]
        if self.length_m <= 0:
            raise MotionSpecError("motion.path: the belt has zero length")
        self.path = path

    def _reset(self) -> None:
        self._speed = _uniform(self._rng, self.speed_range)
        frac = float(self._rng.random()) if self.phase is None else self.phase
        self._s = frac * self.length_m
        self._seg = 0
        self._update()

    def _update(self) -> None:
        s, cum = self._s, self._cum
        k = self._seg
        if not (cum[k] <= s < cum[k + 1]):
            k = 0
            while k < len(self._dirs) - 1 and cum[k + 1] <= s:
                k += 1
            self._seg = k
        a, d, u = self._a[k], self._dirs[k], s - cum[k]
        self._p = [a[0] + d[0] * u, a[1] + d[1] * u, a[2] + d[2] * u]
        sp = self._speed
        self._v = [d[0] * sp, d[1] * sp, d[2] * sp]

    def step(self, dt: float) -> None:
        self._s += self._speed * dt
        if self._s >= self.length_m:
            self._s %= self.length_m
        self._update()


_MODELS: dict[str, type[MotionModel]] = {
    m.kind: m for m in (LinearBounce, Turning, StopAndGo, Conveyor, Reach, Dwell)
}


def make_motion(spec: dict[str, Any], rng: np.random.Generator | None = None) -> MotionModel:
    """Build a motion model from its spec and, if ``rng`` is given, reset it.

    Parameters
    ----------
    spec : dict
        ``{"kind": <one of ALL_KINDS>, ...settings}``.
    rng : numpy.random.Generator, optional
        When given, the model is reset from it.

    Returns
    -------
    MotionModel

    Raises
    ------
    MotionSpecError
        Unknown kind or invalid settings.
    """
    kind = spec.get("kind")
    if not isinstance(kind, str) or kind not in _MODELS:
        raise MotionSpecError(
            f"motion.kind: unknown {kind!r}, expected one of {list(ALL_KINDS)}"
        )
    _check_keys(spec, _MODELS[kind])
    model = _MODELS[kind](spec)
    if rng is not None:
        model.reset(rng)
    return model


def _random_belt(rng: np.random.Generator, bounds: np.ndarray) -> dict[str, Any]:
    """A random closed, rounded-rectangle belt at a random height inside ``bounds``."""
    lo, hi = bounds
    margin = 0.05
    z = float(rng.uniform(lo[2], hi[2]))
    side = 0.15  # minimum belt side, m
    x0, x1 = sorted(rng.uniform(lo[0] + margin, hi[0] - margin - side, 2))
    y0, y1 = sorted(rng.uniform(lo[1] + margin, hi[1] - margin - side, 2))
    x1, y1 = x1 + side, y1 + side
    path = [[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]]
    if rng.random() < 0.5:
        path = path[::-1]
    return {"kind": "conveyor", "path": path, "closed": True, "corner_radius_m": 0.1}


def sample_trajectories(
    kind: str,
    n: int,
    duration_s: float,
    dt: float,
    seed: int,
    *,
    bounds: np.ndarray | None = None,
    speed_mps: tuple[float, float] = DEFAULT_SPEED_MPS,
) -> np.ndarray:
    """Sample obstacle trajectories for predictor (LSTM) training.

    Parameters
    ----------
    kind : str
        One of :data:`MOTION_KINDS`, or ``"mixed"`` (each trajectory's kind
        drawn uniformly from them).
    n : int
        Number of trajectories.
    duration_s : float
        Length of each trajectory, s; ``T = round(duration_s / dt) + 1``
        samples including the start.
    dt : float
        Sample period, s (the model is stepped with 4 sub-steps per sample).
    seed : int
        Seed; the same arguments give the same array.
    bounds : ndarray, shape (2, 3), optional
        Bounding box, m (default :data:`WORKSPACE_BOUNDS`). Conveyor belts
        are random closed rounded rectangles inside it (closed so that the
        sequences have no wrap-around jumps).
    speed_mps : (float, float)
        Speed range, m/s.

    Returns
    -------
    ndarray, shape (n, T, 3)
        Positions, m, world frame.
    """
    kinds = (*MOTION_KINDS, "mixed")
    if kind not in kinds:
        raise MotionSpecError(
            f"sample_trajectories: unknown kind {kind!r}, expected one of {kinds}"
        )
    if n < 0 or duration_s <= 0 or dt <= 0:
        raise MotionSpecError(
            f"sample_trajectories: need n >= 0, duration_s > 0, dt > 0; got {n}, {duration_s}, {dt}"
        )
    b = WORKSPACE_BOUNDS if bounds is None else np.asarray(bounds, dtype=np.float64)
    T = round(duration_s / dt) + 1
    rng = np.random.default_rng(seed)
    out = np.empty((n, T, 3))
    sub = 4
    for i in range(n):
        k = str(rng.choice(MOTION_KINDS)) if kind == "mixed" else kind
        if k == "conveyor":
            spec = _random_belt(rng, b)
        else:
            spec = {"kind": k, "bounds": b.tolist(), "planar": k == "turning"}
        spec["speed_mps"] = list(speed_mps)
        model = make_motion(spec, rng)
        out[i, 0] = model.position
        for t in range(1, T):
            for _ in range(sub):
                model.step(dt / sub)
            out[i, t] = model.position
    return out
