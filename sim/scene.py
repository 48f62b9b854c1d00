"""Scenes as data: TOML files describing obstacles and start/goal sampling.

A scene file (see ``sim/scenes/*.toml`` for commented examples) holds::

    name = "dynamic"                 # optional, default: the file's stem
    description = "..."              # optional
    time_limit_s = 20.0              # optional, overrides WorldConfig.time_limit_s
    dynamic_count = [3, 5]           # optional: active moving obstacles per episode
    dynamic_bounds = [[x0, y0, z0], [x1, y1, z1]]   # default motion bounds, m

    [world]                          # optional: settings of the loop in this scene
    decision_hz = 25                 # decision rate, Hz (armreflex.sim.rates; default 25;
                                     # --decision-hz overrides it)

    [interlock]                      # optional: the SSM interlock's settings in this scene
    min_closing_speed_mps = 1.6      # closing-speed floor, m/s (ISO 13855's hand; default 0:
                                     # none; read under --interlock ssm, the radii have none)

    [sampling]
    start_region = [[x0, y0, z0], [x1, y1, z1]]     # EE start box, m, world frame
    goal_region  = [[x0, y0, z0], [x1, y1, z1]]     # EE goal box
    min_start_goal_m = 0.4           # optional
    clearance_margin_m = 0.08        # optional: start/goal arm clearance to obstacles
    max_tries = 300                  # optional

    [[static_obstacles]]             # boxes (half_extents_m, yaw_rad) or
    shape = "box"                    # vertical cylinders (radius_m, height_m)
    position = [x, y, z]             # centre, m
    half_extents_m = [hx, hy, hz]

    [[dynamic_obstacles]]            # spheres moved by a motion model
    radius_m = 0.06
    motion = { kind = "turning", speed_mps = [0.1, 0.5] }

Units: metres, seconds, radians; world frame (the table top is z = 0, the
UR5's base at the origin, its workspace in front along +x).

Every error raises :class:`SceneError`, whose message is one line naming the
file, the field and the reason. Unknown keys are refused in every table
(motion tables included). Caps, so that no scene can hang a run:

* :data:`MAX_SCENE_FILE_BYTES` on the file's size (checked before parsing);
* :data:`MAX_OBSTACLES` static and as many moving obstacles, :data:`MAX_BELTS` belts;
* :data:`MAX_TIME_LIMIT_S` on ``time_limit_s``;
* :data:`MAX_SAMPLING_TRIES` on ``sampling.max_tries``;
* obstacle speeds at :data:`armreflex.sim.motion.MAX_SPEED_MPS`.

Start/goal sampling (:func:`sample_task`) is seeded. The start is a joint
configuration from position-only IK of a point drawn in ``start_region``; it
is accepted only when every arm collision sphere keeps ``clearance_margin_m``
from every static obstacle and from every active moving obstacle's initial
position, and stays above the table. The goal is drawn in ``goal_region`` at
least ``min_start_goal_m`` from the start's EE, and must have an IK solution
with the same clearance to the static obstacles. The arm spheres of
:func:`~armreflex.sim.kinematics.arm_spheres` are conservative, so the true
clearance is at least the checked one.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from armreflex.sim import kinematics as kin
from armreflex.sim.motion import MAX_PATH_POINTS, MotionModel, MotionSpecError, make_motion
from armreflex.sim.rates import RateError, check_decision_hz

SCENES_DIR = Path(__file__).resolve().parent / "scenes"
MAX_REACH_M = 0.96
"""Upper bound of the flange's distance from the shoulder (sampled maximum 0.950 m)."""
BASE_KEEPOUT_M = 0.2
"""Static obstacles must stay this far (horizontally) from the base axis."""
TABLE_MARGIN_M = 0.02
"""Minimum height of the moving arm spheres' lowest points above the table at start/goal."""

MAX_SCENE_FILE_BYTES = 1 << 20
"""Largest scene file read, bytes (1 MiB; the shipped scenes are about 3 KB).

TOML parsing runs at about 0.5 MB/s here, so this bounds the parse to ~2 s."""
MAX_OBSTACLES = 64
"""Most ``static_obstacles``, and separately most ``dynamic_obstacles``, in a scene."""
MAX_BELTS = 16
"""Most ``belts`` (render-only polylines) in a scene."""
MAX_TIME_LIMIT_S = 300.0
"""Longest episode time limit a scene may set, s (60,000 physics steps at 200 Hz)."""
MAX_SAMPLING_TRIES = 1000
"""Largest ``sampling.max_tries``. A failed try costs about 25 ms (IK with restarts),
so an impossible start or goal region is reported within about 25 s per region."""

_PLACE_TRIES = 20


def _table_checked_spheres() -> np.ndarray:
    """Spheres whose height depends on the joints (those on the shoulder axis never move)."""
    z0 = kin.arm_spheres(np.zeros(6))[0][:, 2]
    z1 = kin.arm_spheres(np.array([0.0, 1.0, 1.0, 1.0, 0.0, 0.0]))[0][:, 2]
    return np.abs(z1 - z0) > 1e-6


_TABLE_CHECKED = _table_checked_spheres()

_TOP_KEYS = {
    "name",
    "description",
    "time_limit_s",
    "dynamic_count",
    "dynamic_bounds",
    "sampling",
    "static_obstacles",
    "dynamic_obstacles",
    "belts",
    "world",
    "interlock",
}
_WORLD_KEYS = {"decision_hz"}
_INTERLOCK_KEYS = {"min_closing_speed_mps"}
MAX_CLOSING_SPEED_MPS = 5.0  # hw_model.interlock.SSM_MAX_SPEED_MPS, the image bound
_SAMPLING_KEYS = {
    "start_region",
    "goal_region",
    "min_start_goal_m",
    "clearance_margin_m",
    "max_tries",
}


class SceneError(ValueError):
    """An invalid or unknown scene; ``str()`` is one line: ``file: field: reason``.

    Parameters
    ----------
    file : str
        The scene file (or the requested name).
    field : str
        The offending field, dotted (``static_obstacles[2].radius_m``).
    reason : str
        Why it is refused.
    """

    def __init__(self, file: str, field: str, reason: str) -> None:
        self.file, self.field, self.reason = file, field, reason
        super().__init__(f"{file}: {field}: {reason}")


@dataclass(frozen=True)
class StaticObstacle:
    """A fixed box or vertical cylinder.

    Parameters
    ----------
    shape : str
        ``"box"`` or ``"cylinder"``.
    position : ndarray, shape (3,)
        Centre, m.
    half_extents_m : ndarray, shape (3,)
        Box half sizes, m (for a cylinder: ``(r, r, h/2)``).
    radius_m, height_m : float
        Cylinder radius and full height, m (for a box: 0).
    yaw_rad : float
        Rotation of a box about z.
    """

    shape: str
    position: np.ndarray
    half_extents_m: np.ndarray
    radius_m: float = 0.0
    height_m: float = 0.0
    yaw_rad: float = 0.0

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Distance from points (P, 3) to the surface, m; 0 inside."""
        d = np.asarray(points, dtype=np.float64) - self.position
        if self.shape == "cylinder":
            radial = np.maximum(np.hypot(d[:, 0], d[:, 1]) - self.radius_m, 0.0)
            axial = np.maximum(np.abs(d[:, 2]) - self.height_m / 2, 0.0)
            return np.hypot(radial, axial)
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        local = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]], 1)
        return np.linalg.norm(np.maximum(np.abs(local) - self.half_extents_m, 0.0), axis=1)


@dataclass(frozen=True)
class DynamicObstacle:
    """A moving sphere.

    Parameters
    ----------
    radius_m : float
        Sphere radius, m.
    motion : dict
        Motion-model spec for :func:`~armreflex.sim.motion.make_motion`.
    """

    radius_m: float
    motion: dict[str, Any]


@dataclass(frozen=True)
class Sampling:
    """Start/goal sampling settings (see the module docstring)."""

    start_region: np.ndarray
    goal_region: np.ndarray
    min_start_goal_m: float = 0.4
    clearance_margin_m: float = 0.08
    max_tries: int = 300


@dataclass(frozen=True)
class Scene:
    """A validated scene.

    Parameters
    ----------
    name : str
        Scene name.
    source : str
        File it was loaded from.
    description : str
        Free text.
    time_limit_s : float or None
        Episode time limit override, s.
    static : tuple of StaticObstacle
    dynamic : tuple of DynamicObstacle
    dynamic_count : (int, int)
        Range of the number of active moving obstacles per episode.
    sampling : Sampling
    belts : tuple of ndarray
        Conveyor belt polylines (render only), each (P, 3), m.
    decision_hz : int or None
        The scene's decision rate, Hz (``[world] decision_hz``); None: the default
        (:data:`armreflex.sim.rates.DEFAULT_DECISION_HZ`). An explicit ``--decision-hz``
        overrides it.
    min_closing_speed_mps : float
        SSM's closing-speed floor, m/s (``[interlock] min_closing_speed_mps``; 0: none).
    """

    name: str
    source: str
    description: str
    time_limit_s: float | None
    static: tuple[StaticObstacle, ...]
    dynamic: tuple[DynamicObstacle, ...]
    dynamic_count: tuple[int, int]
    sampling: Sampling
    belts: tuple[np.ndarray, ...] = field(default_factory=tuple)
    decision_hz: int | None = None
    min_closing_speed_mps: float = 0.0


@dataclass
class Task:
    """One sampled episode set-up.

    Parameters
    ----------
    start_q : ndarray, shape (6,)
        Start joint configuration, rad.
    goal_pos : ndarray, shape (3,)
        Goal EE position, m, world frame.
    goal_q : ndarray, shape (6,)
        One IK solution reaching the goal (a witness, not a requirement).
    dynamic_index : ndarray of int
        Indices into ``scene.dynamic`` of the active moving obstacles.
    motions : list of MotionModel
        Reset motion models of the active moving obstacles, same order.
    """

    start_q: np.ndarray
    goal_pos: np.ndarray
    goal_q: np.ndarray
    dynamic_index: np.ndarray
    motions: list[MotionModel]


# --- validation helpers --------------------------------------------------------


class _Checker:
    def __init__(self, file: str) -> None:
        self.file = file

    def fail(self, fld: str, reason: str) -> SceneError:
        return SceneError(self.file, fld, reason)

    def number(
        self,
        val: Any,
        fld: str,
        *,
        lo: float | None = None,
        gt: float | None = None,
        hi: float | None = None,
    ) -> float:
        if isinstance(val, bool) or not isinstance(val, int | float) or not math.isfinite(val):
            raise self.fail(fld, f"expected a finite number, got {val!r}")
        v = float(val)
        if gt is not None and not v > gt:
            raise self.fail(fld, f"must be > {gt}, got {v}")
        if lo is not None and v < lo:
            raise self.fail(fld, f"must be >= {lo}, got {v}")
        if hi is not None and v > hi:
            raise self.fail(fld, f"must be <= {hi}, got {v}")
        return v

    def vec3(self, val: Any, fld: str, *, positive: bool = False) -> np.ndarray:
        if not isinstance(val, list) or len(val) != 3:
            raise self.fail(fld, f"expected [x, y, z], got {val!r}")
        out = np.array([self.number(v, f"{fld}[{i}]") for i, v in enumerate(val)])
        if positive and np.any(out <= 0):
            raise self.fail(fld, f"all values must be > 0, got {val!r}")
        return out

    def box(self, val: Any, fld: str) -> np.ndarray:
        if not isinstance(val, list) or len(val) != 2:
            raise self.fail(fld, f"expected [[x0, y0, z0], [x1, y1, z1]], got {val!r}")
        b = np.stack([self.vec3(val[0], f"{fld}[0]"), self.vec3(val[1], f"{fld}[1]")])
        if np.any(b[1] < b[0]):
            raise self.fail(fld, f"low corner must be <= high corner, got {val!r}")
        return b

    def table(self, val: Any, fld: str, keys: set[str]) -> dict[str, Any]:
        if not isinstance(val, dict):
            raise self.fail(fld, f"expected a table, got {type(val).__name__}")
        unknown = sorted(set(val) - keys)
        if unknown:
            raise self.fail(
                f"{fld}.{unknown[0]}" if fld else unknown[0],
                f"unknown field (allowed: {', '.join(sorted(keys))})",
            )
        return val


def _parse_static(c: _Checker, raw: Any, i: int) -> StaticObstacle:
    fld = f"static_obstacles[{i}]"
    keys = {"shape", "position", "half_extents_m", "radius_m", "height_m", "yaw_rad", "rgba"}
    t = c.table(raw, fld, keys)
    shape = t.get("shape")
    if "position" not in t:
        raise c.fail(f"{fld}.position", "missing")
    pos = c.vec3(t["position"], f"{fld}.position")
    if shape == "box":
        if "half_extents_m" not in t:
            raise c.fail(f"{fld}.half_extents_m", "missing (required for a box)")
        he = c.vec3(t["half_extents_m"], f"{fld}.half_extents_m", positive=True)
        yaw = c.number(t.get("yaw_rad", 0.0), f"{fld}.yaw_rad")
        obs = StaticObstacle("box", pos, he, yaw_rad=yaw)
        reach_xy = float(np.linalg.norm(he[:2]))
    elif shape == "cylinder":
        for k in ("radius_m", "height_m"):
            if k not in t:
                raise c.fail(f"{fld}.{k}", "missing (required for a cylinder)")
        r = c.number(t["radius_m"], f"{fld}.radius_m", gt=0.0)
        h = c.number(t["height_m"], f"{fld}.height_m", gt=0.0)
        obs = StaticObstacle("cylinder", pos, np.array([r, r, h / 2]), radius_m=r, height_m=h)
        reach_xy = r
    else:
        raise c.fail(f"{fld}.shape", f"expected 'box' or 'cylinder', got {shape!r}")
    if float(np.hypot(pos[0], pos[1])) - reach_xy < BASE_KEEPOUT_M:
        raise c.fail(
            f"{fld}.position", f"obstacle reaches within {BASE_KEEPOUT_M} m of the robot base axis"
        )
    return obs


def _parse_dynamic(
    c: _Checker, raw: Any, i: int, default_bounds: np.ndarray | None
) -> DynamicObstacle:
    fld = f"dynamic_obstacles[{i}]"
    t = c.table(raw, fld, {"radius_m", "motion", "rgba"})
    if "radius_m" not in t:
        raise c.fail(f"{fld}.radius_m", "missing")
    r = c.number(t["radius_m"], f"{fld}.radius_m", gt=0.0, hi=0.3)
    motion = t.get("motion")
    if not isinstance(motion, dict):
        raise c.fail(f"{fld}.motion", "missing or not a table (needs at least kind = ...)")
    motion = dict(motion)
    if motion.get("kind") != "conveyor" and "bounds" not in motion:
        if default_bounds is None:
            raise c.fail(f"{fld}.motion.bounds", "missing and no scene-level dynamic_bounds")
        motion["bounds"] = default_bounds.tolist()
    try:
        make_motion(motion, np.random.default_rng(0))
    except MotionSpecError as e:
        msg = str(e)
        sub, _, reason = msg.partition(": ")
        raise c.fail(f"{fld}.{sub}", reason) from None
    return DynamicObstacle(r, motion)


def _check_region(c: _Checker, region: np.ndarray, fld: str) -> None:
    shoulder = np.array([0.0, 0.0, kin.DH_D[0]]) + kin.BASE_POSITION_WORLD
    nearest = np.clip(shoulder, region[0], region[1])
    if np.linalg.norm(nearest - shoulder) > MAX_REACH_M:
        raise c.fail(
            fld,
            f"unreachable: the whole region is beyond the UR5's reach "
            f"({MAX_REACH_M} m from the shoulder)",
        )
    if region[1][2] < kin.TABLE_TOP_Z:
        raise c.fail(fld, "unreachable: the whole region is below the table top")


def parse_scene(data: dict[str, Any], source: str) -> Scene:
    """Validate a parsed TOML document and build a :class:`Scene`.

    Parameters
    ----------
    data : dict
        The TOML document.
    source : str
        Name used in error messages (usually the file path).

    Returns
    -------
    Scene

    Raises
    ------
    SceneError
    """
    c = _Checker(source)
    c.table(data, "", _TOP_KEYS)
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        raise c.fail("name", f"expected a non-empty string, got {name!r}")
    desc = data.get("description", "")
    if not isinstance(desc, str):
        raise c.fail("description", "expected a string")
    tl = data.get("time_limit_s")
    time_limit = None if tl is None else c.number(tl, "time_limit_s", gt=0.0, hi=MAX_TIME_LIMIT_S)

    sampling = _parse_sampling(c, data)
    static, dynamic = _parse_obstacles(c, data)
    cnt = _parse_count(c, data, len(dynamic))
    belts = _parse_belts(c, data)
    return Scene(
        name, source, desc, time_limit, static, dynamic, (cnt[0], cnt[1]), sampling, tuple(belts),
        _parse_world(c, data.get("world", {})), _parse_interlock(c, data.get("interlock", {})),
    )


def _parse_sampling(c: _Checker, data: dict[str, Any]) -> Sampling:
    """The scene's ``[sampling]`` table: the start and goal regions (reachable) and limits."""
    if "sampling" not in data:
        raise c.fail("sampling", "missing (needs start_region and goal_region)")
    st = c.table(data["sampling"], "sampling", _SAMPLING_KEYS)
    for k in ("start_region", "goal_region"):
        if k not in st:
            raise c.fail(f"sampling.{k}", "missing")
    start_region = c.box(st["start_region"], "sampling.start_region")
    goal_region = c.box(st["goal_region"], "sampling.goal_region")
    _check_region(c, start_region, "sampling.start_region")
    _check_region(c, goal_region, "sampling.goal_region")
    max_tries = st.get("max_tries", 300)
    if (
        isinstance(max_tries, bool)
        or not isinstance(max_tries, int)
        or not 1 <= max_tries <= MAX_SAMPLING_TRIES
    ):
        raise c.fail(
            "sampling.max_tries",
            f"expected an integer in [1, {MAX_SAMPLING_TRIES}], got {max_tries!r}",
        )
    return Sampling(
        start_region,
        goal_region,
        c.number(st.get("min_start_goal_m", 0.4), "sampling.min_start_goal_m", lo=0.0),
        c.number(st.get("clearance_margin_m", 0.08), "sampling.clearance_margin_m", lo=0.0),
        max_tries,
    )


def _parse_obstacles(c: _Checker, data: dict[str, Any]
                     ) -> tuple[tuple[StaticObstacle, ...], tuple[DynamicObstacle, ...]]:
    """The scene's static and dynamic obstacles, each list capped.

    A dynamic obstacle's motion without ``bounds`` takes the scene's ``dynamic_bounds``.
    """
    db = data.get("dynamic_bounds")
    default_bounds = None if db is None else c.box(db, "dynamic_bounds")
    raw_static = data.get("static_obstacles", [])
    raw_dynamic = data.get("dynamic_obstacles", [])
    for k, v in (("static_obstacles", raw_static), ("dynamic_obstacles", raw_dynamic)):
        if not isinstance(v, list):
            raise c.fail(k, "expected an array of tables ([[" + k + "]])")
        if len(v) > MAX_OBSTACLES:
            raise c.fail(k, f"{len(v)} obstacles, above the cap of {MAX_OBSTACLES}")
    static = tuple(_parse_static(c, o, i) for i, o in enumerate(raw_static))
    dynamic = tuple(_parse_dynamic(c, o, i, default_bounds) for i, o in enumerate(raw_dynamic))
    return static, dynamic


def _parse_count(c: _Checker, data: dict[str, Any], n_dynamic: int) -> list[int]:
    """``dynamic_count``: how many of the ``n_dynamic`` dynamic obstacles an episode draws.

    ``[low, high]``; an integer ``n`` is ``[n, n]``; by default all of them.
    """
    cnt = data.get("dynamic_count", [n_dynamic, n_dynamic])
    if isinstance(cnt, int) and not isinstance(cnt, bool):
        cnt = [cnt, cnt]
    if (
        not isinstance(cnt, list)
        or len(cnt) != 2
        or not all(isinstance(x, int) and not isinstance(x, bool) for x in cnt)
        or not 0 <= cnt[0] <= cnt[1] <= n_dynamic
    ):
        raise c.fail(
            "dynamic_count",
            f"expected [low, high] with 0 <= low <= high <= {n_dynamic}, got {cnt!r}",
        )
    return cnt


def _parse_belts(c: _Checker, data: dict[str, Any]) -> tuple[np.ndarray, ...]:
    """The scene's conveyor belts (capped): each one's path of 2 or more points, m."""
    belts_raw = data.get("belts", [])
    belts = []
    if not isinstance(belts_raw, list):
        raise c.fail("belts", "expected an array of tables ([[belts]])")
    if len(belts_raw) > MAX_BELTS:
        raise c.fail("belts", f"{len(belts_raw)} belts, above the cap of {MAX_BELTS}")
    for i, b in enumerate(belts_raw):
        t = c.table(b, f"belts[{i}]", {"path", "width_m"})
        pts = t.get("path")
        if not isinstance(pts, list) or not 2 <= len(pts) <= MAX_PATH_POINTS:
            raise c.fail(f"belts[{i}].path", f"expected 2 to {MAX_PATH_POINTS} points [x, y, z]")
        belts.append(np.stack([c.vec3(p, f"belts[{i}].path[{j}]") for j, p in enumerate(pts)]))
    return tuple(belts)


def _parse_world(c: _Checker, raw: Any) -> int | None:
    """The scene's ``[world]`` table: its decision rate, Hz (None when not set)."""
    t = c.table(raw, "world", _WORLD_KEYS)
    if "decision_hz" not in t:
        return None
    try:
        return check_decision_hz(t["decision_hz"], "decision_hz")
    except RateError as e:
        raise c.fail("world.decision_hz", str(e).partition(": ")[2]) from None


def _parse_interlock(c: _Checker, raw: Any) -> float:
    """The scene's ``[interlock]`` table: SSM's closing-speed floor, m/s (0 when not set)."""
    t = c.table(raw, "interlock", _INTERLOCK_KEYS)
    return c.number(t.get("min_closing_speed_mps", 0.0), "interlock.min_closing_speed_mps",
                    lo=0.0, hi=MAX_CLOSING_SPEED_MPS)


def list_scenes() -> list[str]:
    """Names of the bundled scenes (``sim/scenes/*.toml``), sorted."""
    return sorted(p.stem for p in SCENES_DIR.glob("*.toml"))


def resolve_scene_path(name_or_path: str | Path) -> Path:
    """The file a scene name or path refers to.

    Parameters
    ----------
    name_or_path : str or Path
        A bundled scene's name, or a path (anything ending in ``.toml``,
        containing a ``/`` or naming an existing file).

    Returns
    -------
    Path

    Raises
    ------
    SceneError
        An unknown bundled-scene name.
    """
    s = str(name_or_path)
    p = Path(s)
    if p.suffix == ".toml" or "/" in s or p.exists():
        return p
    path = SCENES_DIR / f"{s}.toml"
    if not path.exists():
        raise SceneError(s, "name", f"unknown scene (known: {', '.join(list_scenes())})")
    return path


def load_scene(name_or_path: str | Path) -> Scene:
    """Load a bundled scene by name, or a scene TOML file by path.

    Parameters
    ----------
    name_or_path : str or Path
        A bundled scene's name (see :func:`list_scenes`) or a path to a
        ``.toml`` file.

    Returns
    -------
    Scene

    Raises
    ------
    SceneError
        Unknown name, missing or unreadable file, malformed TOML or invalid content.
    """
    path = resolve_scene_path(name_or_path)
    try:
        with path.open("rb") as f:
            raw = f.read(MAX_SCENE_FILE_BYTES + 1)
    except OSError as e:
        raise SceneError(str(path), "file", f"cannot read: {e.strerror or e}") from None
    if len(raw) > MAX_SCENE_FILE_BYTES:
        raise SceneError(str(path), "file", f"larger than the cap of {MAX_SCENE_FILE_BYTES} bytes")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise SceneError(
            str(path), "file", f"not UTF-8 text (byte {e.start}): is it a scene TOML file?"
        ) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SceneError(str(path), "toml", f"malformed TOML: {e}") from None
    return parse_scene(data, str(path))


def load(scene: Scene | str | Path) -> Scene:
    """Return ``scene`` if it already is a :class:`Scene`, else :func:`load_scene` it."""
    return scene if isinstance(scene, Scene) else load_scene(scene)


# --- sampling --------------------------------------------------------------------


def arm_clearance_estimate(
    scene: Scene, q: np.ndarray, dyn_pos: np.ndarray, dyn_r: np.ndarray
) -> tuple[float, float]:
    """Sphere-model clearance of configuration ``q``.

    Parameters
    ----------
    scene : Scene
    q : ndarray, shape (6,)
        Joint configuration, rad.
    dyn_pos : ndarray, shape (N, 3)
        Moving obstacle centres, m.
    dyn_r : ndarray, shape (N,)
        Their radii, m.

    Returns
    -------
    obstacle_m : float
        Minimum surface distance from the arm spheres to any obstacle, m
        (``inf`` with no obstacles; a lower bound of the true clearance).
    table_m : float
        Lowest sphere bottom above the table, m (spheres on the shoulder axis,
        whose height never changes, excluded).
    """
    centres, radii = kin.arm_spheres(q)
    best = math.inf
    for obs in scene.static:
        best = min(best, float(np.min(obs.distance(centres) - radii)))
    if len(dyn_pos):
        d = np.linalg.norm(centres[:, None, :] - dyn_pos[None, :, :], axis=2)
        best = min(best, float(np.min(d - radii[:, None] - dyn_r[None, :])))
    table = float(np.min(centres[_TABLE_CHECKED, 2] - radii[_TABLE_CHECKED])) - kin.TABLE_TOP_Z
    return best, table


def sample_task(scene: Scene, rng: np.random.Generator) -> Task:
    """Sample the active moving obstacles, a start configuration and a goal.

    Parameters
    ----------
    scene : Scene
    rng : numpy.random.Generator
        The episode's generator; the result depends only on its state.

    Returns
    -------
    Task

    Raises
    ------
    SceneError
        No valid start (``sampling.start_region``) or goal
        (``sampling.goal_region``) found within ``max_tries``.
    """
    lo, hi = scene.dynamic_count
    k = int(rng.integers(lo, hi + 1))
    index = np.sort(rng.choice(len(scene.dynamic), size=k, replace=False)).astype(int)
    motions = [make_motion(scene.dynamic[i].motion) for i in index]
    dyn_r = np.array([scene.dynamic[i].radius_m for i in index])
    s = scene.sampling
    no_dyn = np.zeros((0, 3)), np.zeros(0)

    def ok(q: np.ndarray, dyn: tuple[np.ndarray, np.ndarray]) -> bool:
        obst, table = arm_clearance_estimate(scene, q, *dyn)
        return obst >= s.clearance_margin_m and table >= TABLE_MARGIN_M

    def place(m: MotionModel, r: float, q: np.ndarray) -> bool:
        """Reset ``m`` until its initial position keeps the margin to the arm at ``q``."""
        for _ in range(_PLACE_TRIES):
            m.reset(rng)
            if ok(q, (m.position[None], np.array([r]))):
                return True
        return False

    start_q = None
    for _ in range(s.max_tries):
        p = rng.uniform(s.start_region[0], s.start_region[1])
        q = kin.ik_position(p, kin.HOME_Q, rng, restarts=3)
        if q is None or not ok(q, no_dyn):
            continue
        if all(place(m, float(r), q) for m, r in zip(motions, dyn_r, strict=True)):
            start_q = q
            break
    if start_q is None:
        raise SceneError(
            scene.source,
            "sampling.start_region",
            f"no collision-free, IK-reachable start (clear of the moving obstacles' "
            f"initial positions) found in {s.max_tries} tries",
        )
    start_ee = kin.ee_position(start_q)
    for _ in range(s.max_tries):
        p = rng.uniform(s.goal_region[0], s.goal_region[1])
        if np.linalg.norm(p - start_ee) < s.min_start_goal_m:
            continue
        if any(float(o.distance(p[None])[0]) < s.clearance_margin_m for o in scene.static):
            continue
        q = kin.ik_position(p, start_q, rng, restarts=3)
        if q is not None and ok(q, no_dyn):
            return Task(start_q, kin.ee_position(q), q, index, motions)
    raise SceneError(
        scene.source,
        "sampling.goal_region",
        f"no collision-free, IK-reachable goal at >= {s.min_start_goal_m} m from the "
        f"start found in {s.max_tries} tries",
    )
