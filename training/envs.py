"""Gymnasium environments of the learning stack, registered under ``armreflex/``.

Importing this module registers three environment ids. gymnasium ≥ 1.0 has no
plugin entry points, so a program that has imported only ``gymnasium`` names
the module in the id, which imports it on demand::

    gym.make("armreflex.training.envs:armreflex/LocalAvoid-v0", render_mode="rgb_array")

The import is light (neither torch nor pybullet is loaded until an env is
built). Every env declares ``metadata`` and supports ``render_mode="rgb_array"``:
the local envs return the world's frame (``World.render_frame``), the grid env
a top view of its map.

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
    * Rate: ``decision_hz`` (a training config's ``[world] decision_hz``, default
      25 Hz; :mod:`armreflex.sim.rates`) sets the world's decision period, the
      sensor's rate and the APF step behind ``dq_hint``
      (:meth:`armreflex.sw.apf.APFGains.at_period`); ``max_dq_rad`` must be that
      rate's bound (2.5 rad/s × period: 0.1 rad at 25 Hz, 0.025 rad at 100 Hz), the
      normalisation the deployed controller uses at that rate.
    * Waypoints: a path from the start to the goal (straight-line
      subdivision, or A* over the static occupancy grid when
      ``armreflex.sw.astar_apf`` is available and ``waypoints = "astar"``),
      spaced ``waypoint_spacing_m`` (≈ the global grid resolution), held by
      the env's :class:`armreflex.sim.task.ReachTask` (the same class the
      HRL controller and A*+APF use): the current waypoint advances when the
      end effector is within ``waypoint_eps_m`` = 0.05 m of it (the paper's
      eq. 1 trigger). The last waypoint is the goal itself; success is the
      task's ``is_success``: the end effector within ``goal_tol_m`` = 0.02 m
      of the goal, ``≤`` as in the world's termination. The task has no
      reward; the env adds it.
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
    (the move is refused), a bonus at the goal cell. :func:`plan_with_policy`
    turns a trained policy into waypoints (cell centres) with a no-revisit
    decoding; :func:`global_observation` is the one definition of the
    observation (the HRL controller must build it the same way).
"""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import asdict, dataclass, field, fields
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from armreflex.common.files import models_dir
from armreflex.sim import kinematics as kin
from armreflex.sim.occupancy import OccupancyGrid
from armreflex.sim.rates import (
    DEFAULT_DECISION_HZ,
    RateError,
    check_decision_hz,
    decision_period_s,
    max_dq_rad,
)
from armreflex.sim.sensor import MAX_NOISE_M, SensorConfig
from armreflex.sim.task import ReachTask
from armreflex.sw import observation as obsmod
from armreflex.sw.apf import APFGains, gains_at_period
from armreflex.sw.astar_apf import PlanningError, plan_waypoints
from armreflex.sw.global_plan import MOVES, GlobalLayer, global_obs_dim, global_observation
from armreflex.sw.local_obs import PREDICTORS, WEIGHT_MODES, LocalObserver, ObserverConfigError
from armreflex.sw.policy_io import MLPPolicy, PolicyFileError, residual_action
from armreflex.training import rewards as rw
from armreflex.training.registration import register_envs

log = logging.getLogger(__name__)


ALL_SCENES = ("static", "dynamic", "assembly", "warehouse", "narrow", "welding")
WAYPOINT_MODES = ("line", "astar", "goal", "global", "global-where-needed", "global-dense")
ACTION_MODES = ("direct", "residual")
PREDICTION_HORIZON_S = 0.5


TRAIN_SEED_BASE = 1_000_000
"""Every training episode's world seed is drawn at or above this, so no training episode
shares a seed with an evaluation (the bench's seeds start at 1000; training-time
validation in :mod:`armreflex.training.learners` uses 100000 and up)."""


class EnvConfigError(ValueError):
    """An environment setting is unknown or out of range (one-line message)."""


def _check_render_mode(env: type, render_mode: str | None) -> str | None:
    modes = env.metadata["render_modes"]
    if render_mode is not None and render_mode not in modes:
        raise EnvConfigError(f"{env.__name__}: render_mode={render_mode!r}: expected one of "
                             f"{modes} or None")
    return render_mode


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
        Weights of the LSTM predictor (``predictor = "lstm"``); empty: ``lstm.pt``
        in :func:`~armreflex.common.files.models_dir`.
    weights : {"fuzzy", "fixed"}
        Reward weights of eq. 2: the fuzzy controller or the fixed ablation.
    waypoints : {"line", "astar", "goal", "global", "global-where-needed", "global-dense"}
        How the waypoints are laid: straight-line subdivision, A* over the
        static occupancy grid, the goal only (end-to-end), the deployed
        global layer (``global``: :class:`armreflex.sw.global_plan.GlobalLayer`
        with the shipped PPO policy, its A* fallback, its periodic replans and
        the goal alone where the start–goal segment is free): the waypoints the
        HRL controller will give the local layer. ``global-where-needed`` is
        the same layer (the name the where-needed experiment's configs use);
        ``global-dense`` is it without the where-needed step
        (``where_needed=False``), the layer the local layers trained before
        that step learned on.
    global_policy : str
        The global policy for the ``global`` modes; empty: ``global_ppo.npz``
        in :func:`~armreflex.common.files.models_dir`.
    stall_s : float
        The task's stall advance, s (0 = off; the deployed controller uses
        :data:`armreflex.sim.task.STALL_S`).
    action_mode : {"direct", "residual"}
        ``direct``: Δq = ``max_dq_rad`` · a. ``residual``: Δq = ``max_dq_rad`` ·
        clip(hint + ``residual_gain`` · a, −1, 1), the action a correction of the
        APF step ``dq_hint`` the observation carries
        (:func:`armreflex.sw.policy_io.residual_action`, the exported actor's
        ``residual`` head). a = 0 is the prior-only floor.
    residual_gain : float
        Bound of the residual, in the unit action box (0, 1].
    sensor_noise_m : tuple of float
        Range ``(lo, hi)`` of the obstacle sensor's position noise, m, drawn
        per episode (the sensor's rate is the deployed default).
    waypoint_spacing_m : float
        Spacing of the waypoints, m (≈ the global grid resolution).
    waypoint_eps_m : float
        Eq. 1 trigger distance, m.
    goal_tol_m : float
        Success distance to the goal, m.
    time_limit_s : float
        Episode time limit, s (0 = the world's / scene's default).
    max_dq_rad : float
        Action scale, rad per decision: the joint-step bound at ``decision_hz``
        (:func:`armreflex.sim.rates.max_dq_rad`; 0.1 rad at 25 Hz).
    decision_hz : int
        The decision rate, Hz (a training config's ``[world] decision_hz``; one of
        :data:`armreflex.sim.rates.SUPPORTED_DECISION_HZ`).
    collision_penalty, reach_bonus : float
        Terminal extras (not in the paper), see the module docstring.
    progress_gain : float
        Gain of the potential-based progress shaping, 1/m (0 = off).
    reward_scale : float
        Multiplies the whole reward.
    repel_cap : float
        Bound on eq. 8's penalty per decision (0 = no bound), see the module
        docstring.
    apf_goal_fade_m : float
        The APF step's goal fade (:attr:`armreflex.sw.apf.APFGains.goal_fade_m`)
        behind ``dq_hint``, m; 0 = the deployed default. The shipped local layers
        learned their first 400k steps at the earlier 0.1 m and were fine-tuned at the
        deployed value (``training/configs/finetune/*.toml``).
    reward : dict
        Overrides of :class:`armreflex.training.rewards.RewardParams` (the
        paper's constants by default).
    """

    scenes: tuple[str, ...] = ALL_SCENES
    predictor: str = "cv"
    lstm_path: str = ""
    weights: str = "fuzzy"
    waypoints: str = "line"
    global_policy: str = ""
    stall_s: float = 0.0
    action_mode: str = "direct"
    residual_gain: float = 0.5
    sensor_noise_m: tuple[float, ...] = (0.0, 0.0)
    waypoint_spacing_m: float = 0.1
    waypoint_eps_m: float = 0.05
    goal_tol_m: float = 0.02
    time_limit_s: float = 10.0
    max_dq_rad: float = 0.1
    decision_hz: int = DEFAULT_DECISION_HZ
    collision_penalty: float = 20.0
    reach_bonus: float = 10.0
    progress_gain: float = 10.0
    reward_scale: float = 0.1
    repel_cap: float = 3.0
    apf_goal_fade_m: float = 0.0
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
        if self.action_mode not in ACTION_MODES:
            raise EnvConfigError(
                f"env.action_mode={self.action_mode!r}: expected one of {ACTION_MODES}"
            )
        if not (isinstance(self.residual_gain, int | float) and 0 < self.residual_gain <= 1):
            raise EnvConfigError(f"env.residual_gain={self.residual_gain!r}: must be in (0, 1]")
        noise = self.sensor_noise_m
        if not (len(noise) == 2 and all(isinstance(v, int | float) for v in noise)
                and 0 <= noise[0] <= noise[1] <= MAX_NOISE_M):
            raise EnvConfigError(f"env.sensor_noise_m={list(noise)!r}: need [lo, hi] with "
                                 f"0 <= lo <= hi <= {MAX_NOISE_M}")
        for name in ("waypoint_spacing_m", "waypoint_eps_m", "goal_tol_m", "max_dq_rad",
                     "reward_scale"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise EnvConfigError(f"env.{name}={value!r}: must be a finite number > 0")
        for name in ("time_limit_s", "collision_penalty", "reach_bonus", "progress_gain",
                     "repel_cap", "stall_s", "apf_goal_fade_m"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise EnvConfigError(f"env.{name}={value!r}: must be a finite number >= 0")
        try:
            rw.RewardParams.from_mapping(dict(self.reward))
        except rw.RewardConfigError as exc:
            raise EnvConfigError(f"env.reward: {exc}") from None
        self._check_rate()

    def _check_rate(self) -> None:
        """``decision_hz`` is supported and ``max_dq_rad`` is its joint-step bound."""
        try:
            hz = check_decision_hz(self.decision_hz, "decision_hz")
        except RateError as exc:
            raise EnvConfigError(f"env.{exc}") from None
        bound = max_dq_rad(decision_period_s(hz))
        if abs(self.max_dq_rad - bound) > 1e-12:
            raise EnvConfigError(
                f"env.max_dq_rad={self.max_dq_rad!r}: must be the joint-step bound at "
                f"decision_hz = {hz}, {bound:g} rad (2.5 rad/s x {1e3 / hz:g} ms)")

    @property
    def decision_period_s(self) -> float:
        """The decision period, s."""
        return decision_period_s(self.decision_hz)

    @classmethod
    def from_mapping(cls, values: dict[str, Any]) -> LocalEnvConfig:
        """Build from a config table, raising :class:`EnvConfigError` on bad input."""
        return _from_mapping(cls, dict(values), "env")

    def as_dict(self) -> dict[str, Any]:
        """Plain-dict form (for the manifest)."""
        d = asdict(self)
        d["scenes"] = list(self.scenes)
        d["sensor_noise_m"] = list(self.sensor_noise_m)
        return d


def line_waypoints(start: np.ndarray, goal: np.ndarray, spacing_m: float) -> list[np.ndarray]:
    """Waypoints every ``spacing_m`` on the segment start→goal; the last is the goal."""
    start = np.asarray(start, dtype=np.float64)
    goal = np.asarray(goal, dtype=np.float64)
    n = max(1, math.ceil(float(np.linalg.norm(goal - start)) / spacing_m))
    return [start + (goal - start) * (i / n) for i in range(1, n + 1)]


def _default_world(decision_hz: int = DEFAULT_DECISION_HZ,
                   goal_tolerance_m: float = 0.02) -> Any:
    """A kinematic world at ``decision_hz`` (its joint-step bound the rate's)."""
    # deferred: PyBullet (the world module starts it; the env module stays light to import)
    from armreflex.sim.world import World, WorldConfig

    return World(WorldConfig(kinematic=True, decision_period_s=decision_period_s(decision_hz),
                             goal_tolerance_m=goal_tolerance_m))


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

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(self, config: LocalEnvConfig | dict | None = None, world: Any = None,
                 render_mode: str | None = None) -> None:
        super().__init__()
        self.render_mode = _check_render_mode(type(self), render_mode)
        if config is None:
            config = LocalEnvConfig()
        elif isinstance(config, dict):
            config = LocalEnvConfig.from_mapping(config)
        self.config = config
        self.params = rw.RewardParams.from_mapping(
            {"collision_penalty": config.collision_penalty, "reach_bonus": config.reach_bonus,
             **dict(config.reward)}
        )
        self.world = world if world is not None else _default_world(config.decision_hz,
                                                                    config.goal_tol_m)
        self.observation_space = gym.spaces.Box(
            -obsmod.CLIP, obsmod.CLIP, (obsmod.OBS_DIM,), np.float32
        )
        self.action_space = gym.spaces.Box(-1.0, 1.0, (6,), np.float32)
        try:
            gains = (APFGains(goal_fade_m=config.apf_goal_fade_m) if config.apf_goal_fade_m
                     else None)
            self._observer = LocalObserver(config.predictor, config.weights,
                                           config.lstm_path or None, config.max_dq_rad,
                                           gains=gains_at_period(gains,
                                                                 config.decision_period_s))
        except ObserverConfigError as exc:
            raise EnvConfigError(f"env.{exc}") from None
        self.task = ReachTask(eps_m=config.waypoint_eps_m, goal_tolerance_m=config.goal_tol_m,
                              stall_s=config.stall_s or None)
        self._global = (self._global_layer() if config.waypoints.startswith("global")
                        else None)
        self._obs = np.zeros(obsmod.OBS_DIM, dtype=np.float32)
        self._scene = ""
        self._steps = 0
        self._occ_cache: dict[tuple[str, float], Any] = {}

    # -- episode --------------------------------------------------------------

    def _time_limit_s(self) -> float:
        if self.config.time_limit_s > 0:
            return float(self.config.time_limit_s)
        return float(getattr(self.world, "time_limit_s", 20.0))

    def _global_layer(self) -> GlobalLayer:
        path = self.config.global_policy or str(models_dir() / "global_ppo.npz")
        try:
            policy = MLPPolicy.load(path)
        except PolicyFileError as exc:
            raise EnvConfigError(f"env.global_policy: {exc}") from None
        return GlobalLayer(policy, where_needed=self.config.waypoints != "global-dense")

    def _lay_waypoints(self, start: np.ndarray, goal: np.ndarray) -> list[np.ndarray]:
        spacing = self.config.waypoint_spacing_m
        if self.config.waypoints == "goal":
            return [np.asarray(goal, dtype=np.float64)]
        if self.config.waypoints == "astar":
            grid = self._occupancy(spacing / 2)
            try:
                pts = plan_waypoints(grid, start, goal, spacing_m=spacing)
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

    def _potential(self, ee: np.ndarray) -> float:
        return -self.task.remaining_path_m(ee)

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
            ep_seed = int(self.np_random.integers(TRAIN_SEED_BASE, 2**31 - 1))
        lo, hi = self.config.sensor_noise_m
        if hi > 0 and hasattr(self.world, "set_sensor"):
            self.world.set_sensor(SensorConfig(rate_hz=float(self.config.decision_hz),
                                               noise_m=float(self.np_random.uniform(lo, hi))))
        self.world.reset(scene, seed=int(ep_seed))
        self._scene = scene
        self._steps = 0
        ee = np.asarray(self.world.ee_pos, dtype=np.float64)
        goal = np.asarray(self.world.goal_pos, dtype=np.float64)
        if self._global is not None:
            self._global.reset(self.world, self.task)
        else:
            self.task.set_waypoints(self._lay_waypoints(ee, goal), float(self.world.time_s))
        self.task.advance(ee, float(self.world.time_s))
        self._observer.reset()
        obs, self._state = self._observe()
        info = {"scene": scene, "episode_seed": int(ep_seed),
                "n_waypoints": len(self.task.waypoints)}
        return obs, info

    # -- world reads ----------------------------------------------------------

    def _observe(self) -> tuple[np.ndarray, dict[str, Any]]:
        obs, st, _ = self._observer.observe(self.world, self.task.waypoint)
        self._obs = obs
        state = {"ee": st.ee, "d_min": st.d_min, "dist": st.dist, "dyn": st.dyn,
                 "weights": st.weights, "dist_goal": st.dist_goal}
        return obs, state

    # -- step -------------------------------------------------------------------

    def _reward(self, dq: np.ndarray, phi_before: float, state: dict[str, Any],
                collided: bool, success: bool) -> tuple[float, dict[str, float]]:
        """Eq. 9 + terminal extras + progress shaping, times ``reward_scale``."""
        terms = rw.reward_terms(
            state["weights"], state["ee"], self.task.waypoint,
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

    def unit_action(self, action: np.ndarray) -> np.ndarray:
        """The applied step in the unit box for a policy action (see ``action_mode``)."""
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(6), -1.0, 1.0)
        if self.config.action_mode == "residual":
            return residual_action(self._obs, a, self.config.residual_gain,
                                   obsmod.FIELDS["dq_hint"].slice.start)
        return a

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply Δq = ``max_dq_rad`` · :meth:`unit_action` for one decision."""
        a = np.asarray(action, dtype=np.float64).reshape(6)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"LocalAvoidEnv.step: action must be finite, got {a.tolist()}")
        dq = self.unit_action(a) * self.config.max_dq_rad
        phi_before = self._potential(self._state["ee"])
        self.world.step(dq)
        self._steps += 1
        if self._global is not None and self._global.check(self.world, self.task):
            phi_before = self._potential(self._state["ee"])  # shaping within the new plan
        ee = np.asarray(self.world.ee_pos, dtype=np.float64)
        passed = self.task.advance(ee, float(self.world.time_s))
        collided = bool(self.world.in_collision())
        obs, state = self._observe()
        success = (not collided) and self.task.is_success(state["ee"])
        reward, terms = self._reward(dq, phi_before, state, collided, success)
        self._state = state
        terminated = collided or success
        truncated = (not terminated) and float(self.world.time_s) >= self._time_limit_s() - 1e-9
        info = {
            "is_success": success, "collision": collided, "waypoints_passed": passed,
            "waypoint_index": self.task.index, "dist_goal_m": state["dist_goal"],
            "clearance_m": state["d_min"], "scene": self._scene, "reward_terms": terms,
        }
        return obs, reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """The world's RGB frame (``render_mode="rgb_array"``), else None."""
        if self.render_mode is None:
            return None
        return self.world.render_frame()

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

    def __init__(self, config: LocalEnvConfig | dict | None = None, world: Any = None,
                 render_mode: str | None = None) -> None:
        if config is None:
            config = {}
        if isinstance(config, LocalEnvConfig):
            config = config.as_dict()
        config = {**config, "waypoints": "goal", "predictor": "none"}
        super().__init__(config, world, render_mode)


# ---------------------------------------------------------------------------
# Global layer (PPO) grid environment
# ---------------------------------------------------------------------------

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
        Lower corner of cell (0, 0, 0) of the random maps, m (the
        :mod:`armreflex.sim.occupancy` convention; the default is the corner of
        ``World.static_occupancy``'s default bounds).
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
    grid_origin_m: tuple[float, ...] = (-0.2, -0.8, 0.0)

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
                resolution_m: float, n_boxes: tuple[int, int] = (2, 7)) -> OccupancyGrid:
    """A random map of axis-aligned boxes (1–4 cells a side); the bottom layer is the table."""
    occ = np.zeros(shape, dtype=bool)
    occ[:, :, 0] = True
    for _ in range(int(rng.integers(n_boxes[0], n_boxes[1] + 1))):
        size = rng.integers(1, 5, size=3)
        lo = rng.integers(0, np.maximum(np.array(shape) - size, 1))
        occ[lo[0]:lo[0] + size[0], lo[1]:lo[1] + size[1], lo[2]:lo[2] + size[2]] = True
    return OccupancyGrid(occ, np.asarray(origin_m, dtype=np.float64), resolution_m)


def scene_grid(scene: str, resolution_m: float) -> OccupancyGrid:
    """The static occupancy grid of a scene (through a kinematic ``World``)."""
    world = _default_world()
    try:
        world.reset(scene, seed=0)
        return world.static_occupancy(resolution_m)
    finally:
        close = getattr(world, "close", None)
        if close is not None:
            close()


class GlobalPlanEnv(gym.Env):
    """The global planning grid env of the PPO layer (see the module docstring).

    Parameters
    ----------
    config : GlobalEnvConfig or dict, optional
    maps : list of OccupancyGrid, optional
        Fixed maps to use instead of the scenes' (tests).
    render_mode : {"rgb_array"}, optional
        ``render()`` returns a top view of the map: occupied columns grey,
        the current cell blue, the goal green.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, config: GlobalEnvConfig | dict | None = None,
                 maps: list[OccupancyGrid] | None = None, render_mode: str | None = None) -> None:
        super().__init__()
        self.render_mode = _check_render_mode(type(self), render_mode)
        if config is None:
            config = GlobalEnvConfig()
        elif isinstance(config, dict):
            config = GlobalEnvConfig.from_mapping(config)
        self.config = config
        self._maps = maps
        dim = global_obs_dim(config.crop)
        self.observation_space = gym.spaces.Box(-4.0, 4.0, (dim,), np.float32)
        self.action_space = gym.spaces.Discrete(6)
        self._grid: OccupancyGrid | None = None
        self._dist = np.zeros(0)
        self._cell = np.zeros(3, dtype=int)
        self._goal = np.zeros(3, dtype=int)
        self._steps = 0
        self._max_steps = 1

    def _scene_maps(self) -> list[OccupancyGrid]:
        if self._maps is None:
            self._maps = [scene_grid(s, self.config.resolution_m) for s in self.config.scenes]
        return self._maps

    def _draw_map(self) -> OccupancyGrid:
        cfg = self.config
        use_random = (not cfg.scenes and self._maps is None) or (
            self.np_random.random() < cfg.random_map_fraction)
        if use_random:
            return random_grid(self.np_random, tuple(cfg.grid_shape),
                               np.array(cfg.grid_origin_m), cfg.resolution_m)
        maps = self._scene_maps()
        return maps[int(self.np_random.integers(len(maps)))]

    def _candidate_cells(self, grid: OccupancyGrid) -> np.ndarray:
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
    def grid(self) -> OccupancyGrid | None:
        """The current episode's map."""
        return self._grid

    def render(self) -> np.ndarray | None:
        """Top view (x down, y across) of the map, 16 px per cell, as RGB uint8."""
        if self.render_mode is None or self._grid is None:
            return None
        column = self._grid.occupied.any(axis=2)
        img = np.where(column[..., None], 110, 235).astype(np.uint8).repeat(3, axis=2)
        img[tuple(self._goal[:2])] = (40, 180, 60)
        img[tuple(self._cell[:2])] = (50, 90, 200)
        return np.kron(img, np.ones((16, 16, 1), dtype=np.uint8))


register_envs()
