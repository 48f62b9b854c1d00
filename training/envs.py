"""Gymnasium environments of the learning stack, registered under ``armreflex/``.

Importing this module registers three environment ids:

``armreflex/LocalAvoid-v0`` (:class:`LocalAvoidEnv`, the SAC layer)
    The arm follows waypoints to the goal while avoiding static and moving
    obstacles. The world runs in kinematic mode (the fast path: joint
    positions are set, contacts are queried, no dynamics are integrated).

    * Observation: :func:`armreflex.sw.observation.encode`, ``OBS_DIM`` = 69
      floats in ``Box(-CLIP, CLIP)``. Nothing here rebuilds it by hand.
    * Action: ``Box(-1, 1, (6,))``; the env multiplies it by
      ``max_dq_rad`` = 0.1 rad, so Δq ∈ [-0.1, 0.1]⁶ rad exactly as in the
      paper. SB3's SAC squashes its Gaussian with tanh into a symmetric unit
      box, so the unit box is the natural policy output and the scale is the
      paper's bound (``WorldConfig.max_dq_rad``).
    * Waypoints: a path from the start to the goal (straight-line
      subdivision, or A* over the static occupancy grid when
      ``armreflex.sw.astar_apf`` is available and ``waypoints = "astar"``),
      spaced ``waypoint_spacing_m`` (≈ the global grid resolution). The
      current waypoint advances when the end effector is within
      ``waypoint_eps_m`` = 0.05 m of it (the paper's eq. 1 trigger). The last
      waypoint is the goal itself; success is the end effector within
      ``goal_tol_m`` = 0.02 m of the goal (``armreflex.sim.metrics``).
    * Reward, see :meth:`LocalAvoidEnv._reward`: the paper's eq. 9
      (``armreflex.training.rewards.reward_terms``: eq. 2 with the fuzzy or
      fixed weights plus the repulsion of eq. 8 over the dynamic obstacles),
      plus three extras that are not in the paper, kept apart in ``info``:

      - a collision penalty (terminal): collisions end the episode. With
        only the paper's negative dense terms, ending an episode early is
        *rewarded* (no more negative steps), and SAC learns to crash. The
        penalty makes a crash cost more than any remaining episode could.
      - a reach bonus (terminal) on success.
      - potential-based progress shaping ``progress_gain · (Φ(s') − Φ(s))``
        with ``Φ = −`` (remaining path length to the goal along the
        waypoints). Potential-based shaping leaves the optimal policy
        unchanged (Ng, Harada & Russell 1999) and gives a dense signal for
        the ~0.05 m per decision the arm moves, which the paper's eq. 3
        (distance to a waypoint ≤ 0.1 m away) barely resolves.

      - a bound on eq. 8: ``max(R_repel, −repel_cap)``. Eq. 8 with η = 10
        is −90 at 0.2 m and −640 at 0.1 m per obstacle and decision, 100–1000×
        every other term; unbounded, it swamps the critic (and makes any
        state near a moving obstacle worse than a crash, unless the crash
        penalty is larger still). The bound keeps eq. 8's shape at range
        (with the default cap of 3 it is exact beyond ≈ 0.39 m for one obstacle) and caps it near
        contact, where the collision penalty takes over. ``repel_cap = 0``
        switches the bound off.

      The whole sum is multiplied by ``reward_scale`` (critic targets of
      order 1–10 learn fastest with SB3's default learning rates).
    * Options: ``scenes`` to sample from (seeded), ``predictor``
      (``"lstm"`` | ``"cv"`` | ``"none"``; ``"none"`` is the no-LSTM
      ablation: the policy sees current positions only, the predicted
      displacement is zero), ``weights`` (``"fuzzy"`` | ``"fixed"``),
      ``time_limit_s``.

``armreflex/EndToEnd-v0`` (:class:`EndToEndEnv`)
    The DDPG baseline and the single-layer SAC ablation: the same world,
    observation and action, but the goal is given directly (the waypoint is
    the goal, no global layer) and no prediction.

``armreflex/GlobalPlan-v0`` (:class:`GlobalPlanEnv`, the PPO layer)
    A pure grid world, no physics. The map is the static occupancy grid of a
    scene (``World.static_occupancy``) or a random box map of the same size.
    See :func:`global_observation` for the observation: an egocentric
    ``crop³`` window of the occupancy around the current cell (cells outside
    the grid count as occupied) plus goal − position and the position. An
    egocentric crop generalises across scenes and grid sizes, where a whole
    map flattened into the observation would tie the policy to one grid
    shape. Action ``Discrete(6)``: one-cell increments ``+x, −x, +y, −y, +z,
    −z``. Reward: progress in geodesic (BFS) cell distance to the goal, a
    small step cost, a penalty for a move into an occupied or outside cell
    (the move is refused), a bonus at the goal cell.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from armreflex.sim import kinematics as kin
from armreflex.sw import observation as obsmod
from armreflex.sw.fuzzy import FIXED_WEIGHTS, FuzzyWeights
from armreflex.training import rewards as rw

log = logging.getLogger(__name__)

LOCAL_ENV_ID = "armreflex/LocalAvoid-v0"
GLOBAL_ENV_ID = "armreflex/GlobalPlan-v0"
END_TO_END_ENV_ID = "armreflex/EndToEnd-v0"

ALL_SCENES = ("static", "dynamic", "assembly", "warehouse", "narrow", "welding")
PREDICTORS = ("lstm", "cv", "none")
WEIGHT_MODES = ("fuzzy", "fixed")
WAYPOINT_MODES = ("line", "astar", "goal")
PREDICTION_HORIZON_S = 0.5


class EnvConfigError(ValueError):
    """An environment setting is unknown or out of range (one-line message)."""


def _from_mapping(cls: type, values: dict[str, Any], where: str) -> Any:
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise EnvConfigError(f"{where}: unknown key(s) {unknown}; known: {sorted(known)}")
    kwargs = {}
    for key, value in values.items():
        if isinstance(value, list):
            value = tuple(value)
        kwargs[key] = value
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise EnvConfigError(f"{where}: {exc}") from None


# ---------------------------------------------------------------------------
# Local layer (SAC) and end-to-end (DDPG / SAC-only) environments
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class LocalEnvConfig:
    """Settings of :class:`LocalAvoidEnv` (TOML table ``[env]``).

    Parameters
    ----------
    scenes : tuple of str
        Scene names (``armreflex.sim.scene.list_scenes``) sampled uniformly
        per episode from the env's seeded generator.
    predictor : {"lstm", "cv", "none"}
        Obstacle predictor feeding ``pred_rel``; ``"none"`` gives zero
        predicted displacement (the no-LSTM ablation).
    lstm_path : str
        Weights of the LSTM predictor (``predictor = "lstm"``).
    weights : {"fuzzy", "fixed"}
        Reward weights of eq. 2: the fuzzy controller or the fixed ablation.
    waypoints : {"line", "astar", "goal"}
        How the waypoints are laid: straight-line subdivision, A* over the
        static occupancy grid, or the goal only (end-to-end).
    waypoint_spacing_m : float
        Spacing of the waypoints, m (≈ the global grid resolution).
    waypoint_eps_m : float
        Eq. 1 trigger distance, m.
    goal_tol_m : float
        Success distance to the goal, m.
    time_limit_s : float
        Episode time limit, s (0 = the world's / scene's default).
    max_dq_rad : float
        Action scale, rad per decision.
    collision_penalty, reach_bonus : float
        Terminal extras (not in the paper), see the module docstring.
    progress_gain : float
        Gain of the potential-based progress shaping, 1/m (0 = off).
    reward_scale : float
        Multiplies the whole reward.
    repel_cap : float
        Bound on eq. 8's penalty per decision (0 = no bound), see the module
        docstring.
    reward : dict
        Overrides of :class:`armreflex.training.rewards.RewardParams` (the
        paper's constants by default).
    """

    scenes: tuple[str, ...] = ALL_SCENES
    predictor: str = "cv"
    lstm_path: str = "models/lstm.pt"
    weights: str = "fuzzy"
    waypoints: str = "line"
    waypoint_spacing_m: float = 0.1
    waypoint_eps_m: float = 0.05
    goal_tol_m: float = 0.02
    time_limit_s: float = 10.0
    max_dq_rad: float = 0.1
    collision_penalty: float = 20.0
    reach_bonus: float = 10.0
    progress_gain: float = 10.0
    reward_scale: float = 0.1
    repel_cap: float = 3.0
    reward: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.scenes:
            raise EnvConfigError("env.scenes: must name at least one scene")
        if self.predictor not in PREDICTORS:
            raise EnvConfigError(f"env.predictor={self.predictor!r}: expected one of {PREDICTORS}")
        if self.weights not in WEIGHT_MODES:
            raise EnvConfigError(f"env.weights={self.weights!r}: expected one of {WEIGHT_MODES}")
        if self.waypoints not in WAYPOINT_MODES:
            raise EnvConfigError(
                f"env.waypoints={self.waypoints!r}: expected one of {WAYPOINT_MODES}"
            )
        for name in ("waypoint_spacing_m", "waypoint_eps_m", "goal_tol_m", "max_dq_rad",
                     "reward_scale"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise EnvConfigError(f"env.{name}={value!r}: must be a finite number > 0")
        for name in ("time_limit_s", "collision_penalty", "reach_bonus", "progress_gain",
                     "repel_cap"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise EnvConfigError(f"env.{name}={value!r}: must be a finite number >= 0")
        try:
            rw.RewardParams.from_mapping(dict(self.reward))
        except rw.RewardConfigError as exc:
            raise EnvConfigError(f"env.reward: {exc}") from None

    @classmethod
    def from_mapping(cls, values: dict[str, Any]) -> LocalEnvConfig:
        """Build from a config table, raising :class:`EnvConfigError` on bad input."""
        return _from_mapping(cls, dict(values), "env")

    def as_dict(self) -> dict[str, Any]:
        """Plain-dict form (for the manifest)."""
        d = asdict(self)
        d["scenes"] = list(self.scenes)
        return d


def closest_points_static(obstacle: Any, points: np.ndarray) -> np.ndarray:
    """Closest point of a static obstacle (box with yaw, or vertical cylinder) to points.

    Parameters
    ----------
    obstacle : armreflex.sim.scene.StaticObstacle
    points : ndarray, shape (P, 3)
        Query points, m (inside the obstacle a point is its own closest point).

    Returns
    -------
    ndarray, shape (P, 3)
    """
    pts = np.asarray(points, dtype=np.float64)
    d = pts - np.asarray(obstacle.position, dtype=np.float64)
    if obstacle.shape == "cylinder":
        rn = np.hypot(d[:, 0], d[:, 1])
        scale = np.minimum(1.0, obstacle.radius_m / np.maximum(rn, 1e-12))
        half_h = obstacle.height_m / 2
        out = np.stack([d[:, 0] * scale, d[:, 1] * scale, np.clip(d[:, 2], -half_h, half_h)], 1)
        return out + obstacle.position
    c, s = math.cos(obstacle.yaw_rad), math.sin(obstacle.yaw_rad)
    local = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]], 1)
    h = np.asarray(obstacle.half_extents_m, dtype=np.float64)
    cl = np.clip(local, -h, h)
    back = np.stack([c * cl[:, 0] - s * cl[:, 1], s * cl[:, 0] + c * cl[:, 1], cl[:, 2]], 1)
    return back + obstacle.position


def obstacle_geometry(
    arm_centres: np.ndarray,
    arm_radii: np.ndarray,
    static_obstacles: Any,
    sphere_pos: np.ndarray,
    sphere_radii: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Closest-point vectors and surface distances between the arm and each obstacle.

    The arm is its collision-sphere model (``kinematics.arm_spheres``); the
    obstacles are the scene's static boxes / cylinders followed by the moving
    spheres (the world's obstacle order).

    Parameters
    ----------
    arm_centres : ndarray, shape (S, 3)
    arm_radii : ndarray, shape (S,)
    static_obstacles : sequence of armreflex.sim.scene.StaticObstacle
    sphere_pos : ndarray, shape (M, 3)
        Moving sphere centres, m.
    sphere_radii : ndarray, shape (M,)

    Returns
    -------
    rel : ndarray, shape (N, 3)
        Closest obstacle point minus closest arm point, m (N = statics +
        spheres); its norm is the surface distance (zero vector in
        penetration).
    dist : ndarray, shape (N,)
        Signed surface distance, m (negative in penetration).
    """
    c = np.asarray(arm_centres, dtype=np.float64)
    r = np.asarray(arm_radii, dtype=np.float64)
    sp = np.asarray(sphere_pos, dtype=np.float64).reshape(-1, 3)
    sr = np.asarray(sphere_radii, dtype=np.float64).reshape(-1)
    cores = [closest_points_static(o, c) for o in static_obstacles]  # each (S, 3)
    cores += [np.broadcast_to(p, c.shape) for p in sp]
    n = len(cores)
    if n == 0:
        return np.zeros((0, 3)), np.zeros(0)
    vec = np.stack(cores) - c[None]  # (N, S, 3): sphere centre -> obstacle core point
    norm = np.linalg.norm(vec, axis=2)
    extra = np.concatenate([np.zeros(len(cores) - len(sp)), sr])
    surf = norm - r[None, :] - extra[:, None]
    k = np.argmin(surf, axis=1)
    idx = np.arange(n)
    dist = surf[idx, k]
    unit = vec[idx, k] / np.maximum(norm[idx, k], 1e-9)[:, None]
    return unit * np.maximum(dist, 0.0)[:, None], dist


def line_waypoints(start: np.ndarray, goal: np.ndarray, spacing_m: float) -> list[np.ndarray]:
    """Waypoints every ``spacing_m`` on the segment start→goal; the last is the goal."""
    start = np.asarray(start, dtype=np.float64)
    goal = np.asarray(goal, dtype=np.float64)
    n = max(1, math.ceil(float(np.linalg.norm(goal - start)) / spacing_m))
    return [start + (goal - start) * (i / n) for i in range(1, n + 1)]


class _Tracker:
    """Per-episode obstacle tracking with ``armreflex.sw.predictor`` (dynamic obstacles only)."""

    def __init__(self, kind: str, lstm_path: str) -> None:
        from armreflex.sw import predictor as pred

        if kind == "lstm":
            path = Path(lstm_path)
            if not path.is_file():
                raise EnvConfigError(
                    f"env.lstm_path={lstm_path!r}: no such file (train it: armreflex train lstm)"
                )
            predictor: Any = pred.LSTMPredictor.load(path)
        else:
            predictor = pred.ConstantVelocityPredictor()
        self._tracker = pred.ObstacleTracker(predictor)

    def reset(self) -> None:
        self._tracker.reset()

    def update(self, positions: np.ndarray, time_s: float) -> np.ndarray:
        """Record the positions (M, 3) at ``time_s``; the predicted displacement (M, 3)."""
        if len(positions) == 0:
            return np.zeros((0, 3))
        self._tracker.update(time_s, positions)
        return np.asarray(self._tracker.predicted_displacement(), dtype=np.float64)


def _make_predictor(kind: str, lstm_path: str) -> _Tracker | None:
    return None if kind == "none" else _Tracker(kind, lstm_path)


def _default_world(max_dq_rad: float) -> Any:
    from armreflex.sim.world import World, WorldConfig

    return World(WorldConfig(kinematic=True, max_dq_rad=max_dq_rad))


class LocalAvoidEnv(gym.Env):
    """The local obstacle-avoidance env of the SAC layer (see the module docstring).

    Parameters
    ----------
    config : LocalEnvConfig or dict, optional
        Settings; a dict is read with :meth:`LocalEnvConfig.from_mapping`.
    world : object, optional
        A world with the ``armreflex.sim.world.World`` interface (default: a
        new kinematic ``World``; one PyBullet client per env).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(self, config: LocalEnvConfig | dict | None = None, world: Any = None) -> None:
        super().__init__()
        if config is None:
            config = LocalEnvConfig()
        elif isinstance(config, dict):
            config = LocalEnvConfig.from_mapping(config)
        self.config = config
        self.params = rw.RewardParams.from_mapping(
            {"collision_penalty": config.collision_penalty, "reach_bonus": config.reach_bonus,
             **dict(config.reward)}
        )
        self.world = world if world is not None else _default_world(config.max_dq_rad)
        self.observation_space = gym.spaces.Box(
            -obsmod.CLIP, obsmod.CLIP, (obsmod.OBS_DIM,), np.float32
        )
        self.action_space = gym.spaces.Box(-1.0, 1.0, (6,), np.float32)
        self._fuzzy = FuzzyWeights()
        self._predictor = _make_predictor(config.predictor, config.lstm_path)
        self._waypoints: list[np.ndarray] = []
        self._wp_index = 0
        self._tail_m = np.zeros(0)
        self._scene = ""
        self._steps = 0
        self._occ_cache: dict[tuple[str, float], Any] = {}

    # -- episode --------------------------------------------------------------

    def _time_limit_s(self) -> float:
        if self.config.time_limit_s > 0:
            return float(self.config.time_limit_s)
        return float(getattr(self.world, "time_limit_s", 20.0))

    def _lay_waypoints(self, start: np.ndarray, goal: np.ndarray) -> list[np.ndarray]:
        spacing = self.config.waypoint_spacing_m
        if self.config.waypoints == "goal":
            return [np.asarray(goal, dtype=np.float64)]
        if self.config.waypoints == "astar":
            from armreflex.sw.astar_apf import PlanningError, plan_waypoints

            grid = self._occupancy(spacing / 2)
            try:
                pts = plan_waypoints(grid.occupied, grid.origin_m, grid.resolution_m,
                                     start, goal, spacing_m=spacing)
                return [np.asarray(p, dtype=np.float64) for p in pts]
            except PlanningError:
                log.debug("A* found no path: straight-line waypoints")
        return line_waypoints(start, goal, spacing)

    def _occupancy(self, resolution_m: float) -> Any:
        """The scene's static occupancy grid (cached per scene; statics never move)."""
        key = (self._scene, resolution_m)
        if key not in self._occ_cache:
            self._occ_cache[key] = self.world.static_occupancy(resolution_m)
        return self._occ_cache[key]

    def _set_tail(self) -> None:
        wps = np.array(self._waypoints)
        seg = np.linalg.norm(np.diff(wps, axis=0), axis=1) if len(wps) > 1 else np.zeros(0)
        # tail[i]: path length from waypoint i to the goal along the waypoints.
        self._tail_m = np.concatenate([np.cumsum(seg[::-1])[::-1], [0.0]])

    def _potential(self, ee: np.ndarray) -> float:
        wp = self._waypoints[self._wp_index]
        return -(float(np.linalg.norm(wp - ee)) + float(self._tail_m[self._wp_index]))

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode in a scene drawn from ``config.scenes``.

        ``options`` may carry ``scene`` (a name) and ``episode_seed`` (the
        world's seed) to pin an evaluation episode.
        """
        super().reset(seed=seed)
        options = options or {}
        scenes = self.config.scenes
        scene = options.get("scene") or scenes[int(self.np_random.integers(len(scenes)))]
        ep_seed = options.get("episode_seed")
        if ep_seed is None:
            ep_seed = int(self.np_random.integers(0, 2**31 - 1))
        self.world.reset(scene, seed=int(ep_seed))
        self._scene = scene
        self._steps = 0
        ee = np.asarray(self.world.ee_pos, dtype=np.float64)
        goal = np.asarray(self.world.goal_pos, dtype=np.float64)
        self._waypoints = self._lay_waypoints(ee, goal)
        self._wp_index = 0
        self._advance(ee)
        self._set_tail()
        if self._predictor is not None:
            self._predictor.reset()
        obs, self._state = self._observe()
        info = {"scene": scene, "episode_seed": int(ep_seed), "n_waypoints": len(self._waypoints)}
        return obs, info

    # -- world reads ----------------------------------------------------------

    def _obstacle_pos(self) -> np.ndarray:
        return np.asarray(self.world.obstacle_positions, dtype=np.float64).reshape(-1, 3)

    def _geometry(self) -> tuple[np.ndarray, np.ndarray]:
        """Per obstacle: closest obstacle point − closest arm point (m) and the distance (m)."""
        w = self.world
        clearance = getattr(w, "clearance", None)
        if clearance is not None:
            cl = clearance()
            if hasattr(cl, "arm_points") and hasattr(cl, "obstacle_points"):
                dist = np.asarray(cl.per_obstacle_m, dtype=np.float64).reshape(-1)
                rel = (np.asarray(cl.obstacle_points, dtype=np.float64).reshape(-1, 3)
                       - np.asarray(cl.arm_points, dtype=np.float64).reshape(-1, 3))
                return rel, dist
        dyn = np.asarray(w.dynamic_mask, dtype=bool).reshape(-1)
        centres, radii = kin.arm_spheres(np.asarray(w.q, dtype=np.float64))
        return obstacle_geometry(centres, radii, w.static_obstacles,
                                 self._obstacle_pos()[dyn],
                                 np.asarray(w.obstacle_radii, dtype=np.float64)[dyn])

    def _advance(self, ee: np.ndarray) -> int:
        """Eq. 1: move on while within ε of the current waypoint; returns waypoints passed."""
        passed = 0
        eps = self.config.waypoint_eps_m
        while (self._wp_index < len(self._waypoints) - 1
               and np.linalg.norm(self._waypoints[self._wp_index] - ee) < eps):
            self._wp_index += 1
            passed += 1
        return passed

    def _observe(self) -> tuple[np.ndarray, dict[str, Any]]:
        w = self.world
        q = np.asarray(w.q, dtype=np.float64)
        ee = np.asarray(w.ee_pos, dtype=np.float64)
        rel, dist = self._geometry()
        pos = self._obstacle_pos()
        vel = np.asarray(w.obstacle_velocities, dtype=np.float64).reshape(-1, 3)
        dyn = np.asarray(w.dynamic_mask, dtype=bool).reshape(-1)
        disp = np.zeros_like(pos)
        if self._predictor is not None and dyn.any():
            disp[dyn] = self._predictor.update(pos[dyn], float(w.time_s))
        d_min = float(dist.min()) if len(dist) else math.inf
        goal = np.asarray(w.goal_pos, dtype=np.float64)
        dist_goal = float(np.linalg.norm(goal - ee))
        if self.config.weights == "fixed":
            weights = np.asarray(FIXED_WEIGHTS, dtype=np.float64)
        else:
            n_dyn = int(dyn.sum())
            speed = float(np.linalg.norm(vel[dyn], axis=1).mean()) if n_dyn else 0.0
            weights = self._fuzzy.weights(n_dyn, speed, dist_goal)
        wp = self._waypoints[self._wp_index]
        obs = obsmod.encode(
            q, ee, wp, kin.position_jacobian(q), rel, vel, disp,
            d_min if math.isfinite(d_min) else obsmod.PAD_DISTANCE_M, weights,
            max_dq_rad=self.config.max_dq_rad,
        )
        state = {"ee": ee, "d_min": d_min, "dist": dist, "dyn": dyn, "weights": weights,
                 "dist_goal": dist_goal}
        return obs, state

    # -- step -------------------------------------------------------------------

    def _reward(self, dq: np.ndarray, phi_before: float, state: dict[str, Any],
                collided: bool, success: bool) -> tuple[float, dict[str, float]]:
        """Eq. 9 + terminal extras + progress shaping, times ``reward_scale``."""
        terms = rw.reward_terms(
            state["weights"], state["ee"], self._waypoints[self._wp_index],
            max(state["d_min"], 0.0), dq, np.maximum(state["dist"][state["dyn"]], 0.0),
            collided=collided, reached=success, params=self.params,
        )
        shaping = self.config.progress_gain * (self._potential(state["ee"]) - phi_before)
        repel = terms.repel
        if self.config.repel_cap > 0:
            repel = max(repel, -self.config.repel_cap)
        sac = terms.total + repel
        reward = self.config.reward_scale * (sac + terms.terminal + shaping)
        info = terms.as_dict()
        info["shaping"] = float(shaping)
        info["repel_bounded"] = float(repel)
        return float(reward), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply Δq = ``max_dq_rad`` · clip(action, −1, 1) for one decision."""
        a = np.asarray(action, dtype=np.float64).reshape(6)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"LocalAvoidEnv.step: action must be finite, got {a.tolist()}")
        dq = np.clip(a, -1.0, 1.0) * self.config.max_dq_rad
        phi_before = self._potential(self._state["ee"])
        self.world.step(dq)
        self._steps += 1
        ee = np.asarray(self.world.ee_pos, dtype=np.float64)
        passed = self._advance(ee)
        collided = bool(self.world.in_collision())
        obs, state = self._observe()
        success = (not collided) and state["dist_goal"] < self.config.goal_tol_m
        reward, terms = self._reward(dq, phi_before, state, collided, success)
        self._state = state
        terminated = collided or success
        truncated = (not terminated) and float(self.world.time_s) >= self._time_limit_s() - 1e-9
        info = {
            "is_success": success, "collision": collided, "waypoints_passed": passed,
            "waypoint_index": self._wp_index, "dist_goal_m": state["dist_goal"],
            "clearance_m": state["d_min"], "scene": self._scene, "reward_terms": terms,
        }
        return obs, reward, terminated, truncated, info

    def close(self) -> None:
        """Release the world's PyBullet client."""
        close = getattr(self.world, "close", None)
        if close is not None:
            close()


class EndToEndEnv(LocalAvoidEnv):
    """The end-to-end env (DDPG baseline, single-layer SAC ablation).

    The goal is the only waypoint and there is no obstacle prediction;
    everything else is :class:`LocalAvoidEnv`'s.
    """

    def __init__(self, config: LocalEnvConfig | dict | None = None, world: Any = None) -> None:
        if config is None:
            config = {}
        if isinstance(config, LocalEnvConfig):
            config = config.as_dict()
        config = {**config, "waypoints": "goal", "predictor": "none"}
        super().__init__(config, world)


# ---------------------------------------------------------------------------
# Global layer (PPO) grid environment
# ---------------------------------------------------------------------------

MOVES = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])


@dataclass(frozen=True)
class GridMap:
    """A static occupancy grid.

    Parameters
    ----------
    occupied : ndarray of bool, shape (X, Y, Z)
        True where a cell is blocked.
    origin_m : ndarray, shape (3,)
        World position of the centre of cell (0, 0, 0), m.
    resolution_m : float
        Cell size, m.
    """

    occupied: np.ndarray
    origin_m: np.ndarray
    resolution_m: float

    def cell_of(self, xyz: np.ndarray) -> np.ndarray:
        """Nearest cell index of a world point (clipped into the grid)."""
        idx = np.rint((np.asarray(xyz, dtype=np.float64) - self.origin_m) / self.resolution_m)
        return np.clip(idx.astype(int), 0, np.array(self.occupied.shape) - 1)

    def centre_of(self, cell: np.ndarray) -> np.ndarray:
        """World position of a cell centre, m."""
        return self.origin_m + np.asarray(cell, dtype=np.float64) * self.resolution_m


def grid_from_occupancy(grid: Any) -> GridMap:
    """Convert ``World.static_occupancy(...)``'s result into a :class:`GridMap`."""
    if isinstance(grid, GridMap):
        return grid
    occ = None
    for name in ("occupied", "occupancy", "grid", "cells", "data"):
        if hasattr(grid, name):
            occ = np.asarray(getattr(grid, name), dtype=bool)
            break
    if occ is None or occ.ndim != 3:
        raise EnvConfigError("static occupancy: expected a (X, Y, Z) boolean grid")
    res = float(getattr(grid, "resolution_m", getattr(grid, "resolution", 0.1)))
    origin = None
    for name in ("origin_m", "origin", "min_corner_m", "lower_m"):
        if hasattr(grid, name):
            origin = np.asarray(getattr(grid, name), dtype=np.float64).reshape(3)
            break
    if origin is None:
        raise EnvConfigError("static occupancy: no origin")
    if hasattr(grid, "centre_of"):
        origin = np.asarray(grid.centre_of((0, 0, 0)), dtype=np.float64).reshape(3)
    return GridMap(occ, origin, res)


def geodesic_distance(occupied: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """BFS cell distance to ``goal`` through free 6-connected cells (inf: unreachable)."""
    dist = np.full(occupied.shape, np.inf)
    g = tuple(int(v) for v in goal)
    if occupied[g]:
        return dist
    dist[g] = 0.0
    queue = deque([g])
    shape = occupied.shape
    while queue:
        c = queue.popleft()
        d = dist[c] + 1.0
        for m in MOVES:
            n = (c[0] + m[0], c[1] + m[1], c[2] + m[2])
            if (0 <= n[0] < shape[0] and 0 <= n[1] < shape[1] and 0 <= n[2] < shape[2]
                    and not occupied[n] and dist[n] > d):
                dist[n] = d
                queue.append(n)
    return dist


def global_obs_dim(crop: int) -> int:
    """Length of :func:`global_observation`'s vector."""
    return crop**3 + 6


def global_observation(grid: GridMap, cell: np.ndarray, goal_cell: np.ndarray,
                       crop: int = 5) -> np.ndarray:
    """The global layer's observation (GlobalPlan-v0 and the HRL controller).

    Layout (float32): the ``crop³`` occupancy window centred on ``cell``
    (x-major, 1 = occupied or outside the grid), then (goal − cell centre)
    in m ÷ 0.5 clipped to ±4, then the cell centre in m (world frame).
    """
    half = crop // 2
    padded = np.pad(grid.occupied, half, constant_values=True)
    c = np.asarray(cell, dtype=int)
    window = padded[c[0]:c[0] + crop, c[1]:c[1] + crop, c[2]:c[2] + crop]
    rel = (np.asarray(goal_cell) - c) * grid.resolution_m / 0.5
    pos = grid.centre_of(c)
    return np.concatenate([window.reshape(-1).astype(np.float32),
                           np.clip(rel, -4.0, 4.0).astype(np.float32),
                           np.clip(pos, -4.0, 4.0).astype(np.float32)])


@dataclass(frozen=True)
class GlobalEnvConfig:
    """Settings of :class:`GlobalPlanEnv` (TOML table ``[env]``).

    Parameters
    ----------
    scenes : tuple of str
        Scenes whose static occupancy maps are used (loaded once, lazily).
    random_map_fraction : float
        Fraction of episodes on a fresh random box map.
    resolution_m : float
        Grid cell size, m.
    crop : int
        Odd side of the egocentric occupancy window, cells.
    max_steps_factor, max_steps_extra : float, int
        Episode limit: ``factor · (geodesic start–goal distance) + extra`` moves.
    progress_reward, step_cost, blocked_penalty, goal_bonus : float
        Reward terms (per cell of geodesic progress, per move, per refused
        move, once at the goal).
    reach_min_m, reach_max_m : float
        Start and goal cells are free cells whose centre is this far from the
        robot base (the UR5's reachable shell).
    min_start_goal_cells : int
        Smallest geodesic start–goal distance, cells.
    grid_shape : tuple of int
        Shape of the random maps (and of all maps when no scene is given).
    grid_origin_m : tuple of float
        World position of cell (0, 0, 0) of the random maps, m.
    """

    scenes: tuple[str, ...] = ALL_SCENES
    random_map_fraction: float = 0.5
    resolution_m: float = 0.1
    crop: int = 5
    max_steps_factor: float = 3.0
    max_steps_extra: int = 10
    progress_reward: float = 1.0
    step_cost: float = 0.05
    blocked_penalty: float = 1.0
    goal_bonus: float = 10.0
    reach_min_m: float = 0.25
    reach_max_m: float = 0.8
    min_start_goal_cells: int = 3
    grid_shape: tuple[int, ...] = (12, 16, 9)
    grid_origin_m: tuple[float, ...] = (-0.15, -0.75, 0.05)

    def __post_init__(self) -> None:
        if not (0.0 <= self.random_map_fraction <= 1.0):
            raise EnvConfigError(
                f"env.random_map_fraction={self.random_map_fraction!r}: must be in [0, 1]"
            )
        if not self.scenes and self.random_map_fraction < 1.0:
            raise EnvConfigError("env.scenes: empty needs random_map_fraction = 1")
        if not (isinstance(self.crop, int) and self.crop >= 3 and self.crop % 2 == 1):
            raise EnvConfigError(f"env.crop={self.crop!r}: must be an odd integer >= 3")
        if not (self.resolution_m > 0):
            raise EnvConfigError(f"env.resolution_m={self.resolution_m!r}: must be > 0")
        if len(self.grid_shape) != 3 or min(self.grid_shape) < 3:
            raise EnvConfigError(f"env.grid_shape={self.grid_shape!r}: need 3 sizes >= 3")
        if len(self.grid_origin_m) != 3:
            raise EnvConfigError(f"env.grid_origin_m={self.grid_origin_m!r}: need 3 values")
        if not (0 <= self.reach_min_m < self.reach_max_m):
            raise EnvConfigError("env.reach_min_m/reach_max_m: need 0 <= min < max")

    @classmethod
    def from_mapping(cls, values: dict[str, Any]) -> GlobalEnvConfig:
        """Build from a config table, raising :class:`EnvConfigError` on bad input."""
        return _from_mapping(cls, dict(values), "env")

    def as_dict(self) -> dict[str, Any]:
        """Plain-dict form (for the manifest)."""
        d = asdict(self)
        for k in ("scenes", "grid_shape", "grid_origin_m"):
            d[k] = list(d[k])
        return d


def random_grid(rng: np.random.Generator, shape: tuple[int, ...], origin_m: np.ndarray,
                resolution_m: float, n_boxes: tuple[int, int] = (2, 7)) -> GridMap:
    """A random map of axis-aligned boxes (1–4 cells a side); the bottom layer is the table."""
    occ = np.zeros(shape, dtype=bool)
    occ[:, :, 0] = True
    for _ in range(int(rng.integers(n_boxes[0], n_boxes[1] + 1))):
        size = rng.integers(1, 5, size=3)
        lo = rng.integers(0, np.maximum(np.array(shape) - size, 1))
        occ[lo[0]:lo[0] + size[0], lo[1]:lo[1] + size[1], lo[2]:lo[2] + size[2]] = True
    return GridMap(occ, np.asarray(origin_m, dtype=np.float64), resolution_m)


def scene_grid(scene: str, resolution_m: float) -> GridMap:
    """The static occupancy grid of a scene (through a kinematic ``World``)."""
    world = _default_world(0.1)
    try:
        world.reset(scene, seed=0)
        return grid_from_occupancy(world.static_occupancy(resolution_m))
    finally:
        close = getattr(world, "close", None)
        if close is not None:
            close()


class GlobalPlanEnv(gym.Env):
    """The global planning grid env of the PPO layer (see the module docstring).

    Parameters
    ----------
    config : GlobalEnvConfig or dict, optional
    maps : list of GridMap, optional
        Fixed maps to use instead of the scenes' (tests).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(self, config: GlobalEnvConfig | dict | None = None,
                 maps: list[GridMap] | None = None) -> None:
        super().__init__()
        if config is None:
            config = GlobalEnvConfig()
        elif isinstance(config, dict):
            config = GlobalEnvConfig.from_mapping(config)
        self.config = config
        self._maps = maps
        dim = global_obs_dim(config.crop)
        self.observation_space = gym.spaces.Box(-4.0, 4.0, (dim,), np.float32)
        self.action_space = gym.spaces.Discrete(6)
        self._grid: GridMap | None = None
        self._dist = np.zeros(0)
        self._cell = np.zeros(3, dtype=int)
        self._goal = np.zeros(3, dtype=int)
        self._steps = 0
        self._max_steps = 1

    def _scene_maps(self) -> list[GridMap]:
        if self._maps is None:
            self._maps = [scene_grid(s, self.config.resolution_m) for s in self.config.scenes]
        return self._maps

    def _draw_map(self) -> GridMap:
        cfg = self.config
        use_random = (not cfg.scenes and self._maps is None) or (
            self.np_random.random() < cfg.random_map_fraction)
        if use_random:
            return random_grid(self.np_random, tuple(cfg.grid_shape),
                               np.array(cfg.grid_origin_m), cfg.resolution_m)
        maps = self._scene_maps()
        return maps[int(self.np_random.integers(len(maps)))]

    def _candidate_cells(self, grid: GridMap) -> np.ndarray:
        free = np.argwhere(~grid.occupied)
        centres = grid.centre_of(free)
        r = np.linalg.norm(centres - kin.BASE_POSITION_WORLD, axis=1)
        ok = (r >= self.config.reach_min_m) & (r <= self.config.reach_max_m)
        return free[ok]

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Draw a map, then a start and a reachable goal cell."""
        super().reset(seed=seed)
        for _ in range(100):
            grid = self._draw_map()
            cells = self._candidate_cells(grid)
            if len(cells) < 2:
                continue
            goal = cells[int(self.np_random.integers(len(cells)))]
            dist = geodesic_distance(grid.occupied, goal)
            d = dist[tuple(cells.T)]
            ok = np.isfinite(d) & (d >= self.config.min_start_goal_cells)
            if not ok.any():
                continue
            starts = cells[ok]
            self._cell = starts[int(self.np_random.integers(len(starts)))].copy()
            self._goal, self._grid, self._dist = goal, grid, dist
            break
        else:
            raise EnvConfigError("GlobalPlanEnv: no map with a reachable start/goal pair")
        self._steps = 0
        d0 = float(self._dist[tuple(self._cell)])
        self._max_steps = int(self.config.max_steps_factor * d0) + self.config.max_steps_extra
        return self._obs(), {"geodesic_cells": d0}

    def _obs(self) -> np.ndarray:
        return global_observation(self._grid, self._cell, self._goal, self.config.crop)

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Move one cell (refused into occupied or outside cells)."""
        a = int(action)
        if not 0 <= a < 6:
            raise ValueError(f"GlobalPlanEnv.step: action {action!r} not in 0..5")
        cfg = self.config
        new = self._cell + MOVES[a]
        inside = bool(np.all(new >= 0) and np.all(new < np.array(self._grid.occupied.shape)))
        blocked = (not inside) or bool(self._grid.occupied[tuple(new)])
        reward = -cfg.step_cost
        if blocked:
            reward -= cfg.blocked_penalty
        else:
            reward += cfg.progress_reward * (self._dist[tuple(self._cell)] - self._dist[tuple(new)])
            self._cell = new
        self._steps += 1
        at_goal = bool(np.array_equal(self._cell, self._goal))
        if at_goal:
            reward += cfg.goal_bonus
        truncated = (not at_goal) and self._steps >= self._max_steps
        info = {"is_success": at_goal, "blocked": blocked,
                "geodesic_cells": float(self._dist[tuple(self._cell)])}
        return self._obs(), float(reward), at_goal, truncated, info

    @property
    def grid(self) -> GridMap | None:
        """The current episode's map."""
        return self._grid


def _action_scores(policy: Any, obs: np.ndarray) -> np.ndarray:
    """Per-action preference (higher is better) of a global policy at one observation."""
    if hasattr(policy, "logits"):  # armreflex.sw.policy_io.MLPPolicy
        return np.asarray(policy.logits(obs), dtype=np.float64).reshape(6)
    if hasattr(policy, "policy") and hasattr(policy.policy, "get_distribution"):  # SB3 PPO
        import torch as th

        with th.no_grad():
            o = policy.policy.obs_to_tensor(obs)[0]
            probs = policy.policy.get_distribution(o).distribution.probs
        return probs.cpu().numpy().reshape(6)
    action, _ = policy.predict(obs, deterministic=True)
    scores = np.zeros(6)
    scores[int(action)] = 1.0
    return scores


def plan_with_policy(policy: Any, grid: GridMap, start_xyz: np.ndarray, goal_xyz: np.ndarray,
                     crop: int = 5, max_steps: int = 200,
                     avoid_revisits: bool = True) -> list[np.ndarray]:
    """Roll a trained global policy out on a grid; returns the waypoint cell centres.

    Greedy decoding takes the policy's best move. A deterministic policy on
    an egocentric window can oscillate between two cells whose windows look
    alike; with ``avoid_revisits`` the decoder takes the best-scoring move
    into a free cell not visited yet in this plan (falling back to the best
    free move when every neighbour was visited). Moves into occupied or
    outside cells are never taken.

    Parameters
    ----------
    policy : object
        An ``armreflex.sw.policy_io.MLPPolicy`` (argmax head), an SB3 PPO
        model, or anything with SB3's ``predict``.
    grid : GridMap
    start_xyz, goal_xyz : ndarray, shape (3,)
        World positions, m.
    crop : int
        Crop of the policy's observation.
    max_steps : int
        Move limit.
    avoid_revisits : bool
        Use the no-revisit decoding (else greedy).

    Returns
    -------
    list of ndarray
        Cell centres visited after the start; the goal cell is last when reached.
    """
    cell, goal = grid.cell_of(start_xyz), grid.cell_of(goal_xyz)
    shape = np.array(grid.occupied.shape)
    visited = {tuple(cell)}
    out: list[np.ndarray] = []
    for _ in range(max_steps):
        if np.array_equal(cell, goal):
            break
        scores = _action_scores(policy, global_observation(grid, cell, goal, crop))
        order = np.argsort(-scores, kind="stable")
        if not avoid_revisits:
            order = order[:1]
        free = []
        for a in order:
            new = cell + MOVES[int(a)]
            if np.all(new >= 0) and np.all(new < shape) and not grid.occupied[tuple(new)]:
                free.append(new)
        if not free:
            continue  # greedy decoding into a wall: stay (the env refuses the move too)
        fresh = [n for n in free if tuple(n) not in visited]
        cell = fresh[0] if fresh else free[0]
        visited.add(tuple(cell))
        out.append(grid.centre_of(cell))
    return out


def _register() -> None:
    specs = {
        LOCAL_ENV_ID: f"{__name__}:LocalAvoidEnv",
        GLOBAL_ENV_ID: f"{__name__}:GlobalPlanEnv",
        END_TO_END_ENV_ID: f"{__name__}:EndToEndEnv",
    }
    for env_id, entry in specs.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry)


_register()
