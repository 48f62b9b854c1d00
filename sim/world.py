"""The UR5 world in PyBullet: reset, step, state, clearance, contacts, occupancy.

As in panda-gym, the world is composed of parts that each do one thing:

* :class:`~armreflex.sim.physics.Physics`: the PyBullet ``DIRECT`` client, its
  engine settings and the table;
* :class:`~armreflex.sim.arm.UR5Arm`: the UR5 body, its joint state, flange pose
  and collision spheres, and the joint stepping of both modes;
* :class:`~armreflex.sim.obstacle_field.ObstacleField`: the scene's static bodies,
  the moving spheres and their motion models (the truth);
* :class:`~armreflex.sim.sensor.ObstacleSensor`: the moving obstacles as planners
  see them, read by the snapshot (:mod:`armreflex.sim.snapshot`);
* :class:`~armreflex.sim.collision.Collisions`: PyBullet's contacts and closest
  points, the collision truth.

:class:`World` composes them and keeps the one public interface: ``reset``,
``step``, ``snapshot``, ``clearance``, ``contacts``, ``static_occupancy`` and the
state properties. The task (start, goal, success, :mod:`armreflex.sim.task`) is
sampled from the scene (:mod:`armreflex.sim.scene`).

One :class:`World` owns one PyBullet client. ``reset(scene, seed)`` rebuilds
the simulation from scratch (``resetSimulation``), so an episode is a pure
function of ``(scene, seed, actions)``. In kinematic mode, where the engine is
never stepped and keeps no history, a reset on the same scene only moves the
existing bodies (several times cheaper).

Rates and the Δq bound
----------------------
A decision lasts ``decision_period_s`` (0.04 s at the default 25 Hz) =
``round(physics_hz · decision_period_s)`` physics steps at ``physics_hz`` (200 Hz,
8 steps) and applies a joint step Δq clipped to ±``max_dq_rad`` =
``max_joint_speed_rps · decision_period_s`` (0.1 rad at 25 Hz, 0.025 rad at
100 Hz): the top joint speed is 2.5 rad/s at every rate, under the UR5's π rad/s
joint limit, so the bound is physical (the paper's 0.1 rad per 10 ms would need
10 rad/s). The obstacle sensor samples at the decision rate unless its own
rate is set (:attr:`WorldConfig.sensor`). The rates the tools support are in
:mod:`armreflex.sim.rates`.

Two stepping modes
------------------
Dynamic (``kinematic=False``, default)
    Each joint is position-controlled towards ``q + Δq`` with the UR5's
    velocity limit (``maxVelocity`` = π rad/s) and effort limits
    (150/150/150/28/28/28 N·m), gravity on, ``stepSimulation`` at
    ``physics_hz``. After every physics step the moving obstacles advance
    by their motion models, the joint states are read, the mechanical work
    ``Σ|τ·q̇|·dt`` is integrated from ``getJointState()[3]`` (the motor torque
    in POSITION_CONTROL) and contacts are checked.
Kinematic (``kinematic=True``, the training fast path)
    No ``stepSimulation``: the joints are set to ``q + Δq`` with
    ``resetJointStatesMultiDof`` (velocity Δq / decision_period_s), the
    motion models advance by the same physics sub-steps, the obstacle bodies
    are moved once, and ``performCollisionDetection`` refreshes contacts.
    Contacts are therefore checked at decision instants only. Energy is an
    **estimate**: per decision, ``τ = calculateInverseDynamics(q, q̇, q̈)``
    (gravity included, ``q̈`` the decision-rate velocity difference) and
    ``Σ|τ·q̇|·decision_period_s`` is fed to the recorder as one sample.

Obstacles
---------
Index order everywhere is the scene's static obstacles, then the active
moving ones. ``obstacle_radii`` gives a moving sphere's radius and a static
obstacle's bounding-sphere radius (conservative; :meth:`World.clearance`
uses the exact shapes).

What planners read: the per-decision snapshot
---------------------------------------------
:meth:`World.snapshot` returns a frozen :class:`WorldState` built once per
decision (cached until the next ``step`` or ``reset``): joint angles, the
flange pose (one PyBullet query), the DH frames and the arm's collision
spheres (computed once), the obstacles as sensed, the clearance with its
closest points, time and goal. Its clearance of the moving spheres is
analytic numpy geometry (:mod:`armreflex.sim.geometry`, within a few 1e-9 m
of PyBullet); static shapes are measured by PyBullet. PyBullet stays the
collision truth: :meth:`World.clearance` (the metrics) and
:meth:`World.contacts` always query it.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from armreflex.sim import kinematics as kin
from armreflex.sim.arm import ARM_JOINTS, FLANGE_LINK, UR5Arm
from armreflex.sim.collision import (
    CLEARANCE_QUERY_M,
    SELF_COLLISION_IGNORE,
    Clearance,
    Collisions,
    Contact,
)
from armreflex.sim.metrics import EpisodeMetrics, EpisodeRecorder
from armreflex.sim.motion import MotionModel
from armreflex.sim.obstacle_field import (
    DYNAMIC_RGBA,
    GOAL_MARKER_RADIUS_M,
    GOAL_RGBA,
    STATIC_RGBA,
    ObstacleField,
)
from armreflex.sim.occupancy import OccupancyGrid
from armreflex.sim.physics import Physics
from armreflex.sim.rates import MAX_JOINT_SPEED_RPS, REFERENCE_PERIOD_S, decision_hz_of
from armreflex.sim.scene import Scene, Task, load_scene, resolve_scene_path, sample_task
from armreflex.sim.sensor import ObstacleSensor, SensorConfig
from armreflex.sim.snapshot import WorldState, build_snapshot
from armreflex.sim.static_map import map_bounds, static_occupancy
from armreflex.sim.task import GOAL_TOLERANCE_M, goal_reached

__all__ = [
    "ARM_JOINTS", "CLEARANCE_QUERY_M", "DYNAMIC_RGBA", "FLANGE_LINK", "GOAL_MARKER_RADIUS_M",
    "GOAL_RGBA", "SELF_COLLISION_IGNORE", "STATIC_RGBA", "Clearance", "Contact", "World",
    "WorldConfig", "WorldConfigError", "WorldState",
]

log = logging.getLogger(__name__)
class WorldConfigError(ValueError):
    """An invalid :class:`WorldConfig` field (named in the message)."""


@dataclass(frozen=True)
class WorldConfig:
    """Settings of the world (rates, limits, mode).

    Parameters
    ----------
    physics_hz : float
        Physics rate, Hz.
    decision_period_s : float
        Time per decision, s; must be a whole number of physics steps
        (:func:`armreflex.sim.rates.decision_period_s` of ``--decision-hz``).
    max_joint_speed_rps : float
        Top joint speed the per-decision bound allows, rad/s: :attr:`max_dq_rad` is
        this times ``decision_period_s`` (0.1 rad at the default 0.04 s).
    kinematic : bool
        Use the kinematic fast path (see the module docstring).
    time_limit_s : float
        Episode time limit, s (a scene's ``time_limit_s`` overrides it).
    goal_tolerance_m : float
        Success radius around the goal, m.
    stop_on_collision : bool
        A collision terminates the episode.
    kinematic_energy : bool
        Estimate energy by inverse dynamics in kinematic mode (costs ~10 %).
    position_gain : float
        PyBullet POSITION_CONTROL ``positionGain`` (dynamic mode). Each
        physics step's set-point is interpolated along the decision's ramp
        with ``targetVelocity`` = Δq / decision_period_s; a gain of 0.05
        tracks it to ~1e-5 rad while keeping the motor torque free of the
        step-to-step chatter that a stiff gain adds to ``Σ|τ·q̇|``
        (at 0.5 the work of a smooth 4 s motion triples).
    sensor : SensorConfig or None
        The obstacle sensor planners see through (:mod:`armreflex.sim.sensor`):
        rate, noise, dropout. None: a noiseless sensor at the decision rate
        (:attr:`sensor_config`).
    """

    physics_hz: float = 200.0
    decision_period_s: float = REFERENCE_PERIOD_S
    max_joint_speed_rps: float = MAX_JOINT_SPEED_RPS
    kinematic: bool = False
    time_limit_s: float = 20.0
    goal_tolerance_m: float = GOAL_TOLERANCE_M
    stop_on_collision: bool = True
    kinematic_energy: bool = True
    position_gain: float = 0.05
    sensor: SensorConfig | None = None

    def __post_init__(self) -> None:
        for name in (
            "physics_hz",
            "decision_period_s",
            "max_joint_speed_rps",
            "time_limit_s",
            "goal_tolerance_m",
        ):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise WorldConfigError(
                    f"WorldConfig.{name}: must be a finite number > 0, got {v!r}"
                )
        n = self.physics_hz * self.decision_period_s
        if abs(n - round(n)) > 1e-6 or round(n) < 1:
            raise WorldConfigError(
                f"WorldConfig.decision_period_s: {self.decision_period_s} s is not a whole number "
                f"of physics steps at {self.physics_hz} Hz"
            )
        if self.sensor is not None and not isinstance(self.sensor, SensorConfig):
            raise WorldConfigError(f"WorldConfig.sensor: expected a SensorConfig or None, "
                                   f"got {self.sensor!r}")

    @property
    def physics_steps_per_decision(self) -> int:
        """``round(physics_hz * decision_period_s)``."""
        return round(self.physics_hz * self.decision_period_s)

    @property
    def physics_dt_s(self) -> float:
        """Physics step, s."""
        return 1.0 / self.physics_hz

    @property
    def decision_hz(self) -> float:
        """The decision rate, Hz (``1 / decision_period_s``; 25.0 at the default)."""
        return decision_hz_of(self.decision_period_s)

    @property
    def max_dq_rad(self) -> float:
        """Per-decision joint step bound, rad: ``max_joint_speed_rps · decision_period_s``."""
        return self.max_joint_speed_rps * self.decision_period_s

    @property
    def sensor_config(self) -> SensorConfig:
        """The obstacle sensor: :attr:`sensor`, else a noiseless one at the decision rate."""
        return self.sensor if self.sensor is not None else SensorConfig(rate_hz=self.decision_hz)



@dataclass
class _Episode:
    scene: Scene
    task: Task
    seed: int
    time_limit_s: float


class World:
    """A PyBullet UR5 world (see the module docstring).

    Parameters
    ----------
    config : WorldConfig, optional
        Settings (default: ``WorldConfig()``).

    Attributes
    ----------
    config : WorldConfig
    metrics : EpisodeRecorder
        The running episode's metrics (fed at every physics step and decision).
    """

    def __init__(self, config: WorldConfig | None = None) -> None:
        self.config = config or WorldConfig()
        self._physics = Physics()
        self._arm = UR5Arm(self._physics)
        self._field = ObstacleField(self._physics)
        self._collisions = Collisions(self._physics, self._arm, self._field)
        self._sensor = ObstacleSensor(self.config.sensor_config)
        self._ep: _Episode | None = None
        self._invalidate()
        self.metrics = EpisodeRecorder(self.config.decision_period_s, self.config.goal_tolerance_m)
        self._occ_cache: dict[tuple, OccupancyGrid] = {}
        self._scenes: dict[str, tuple[float, Scene]] = {}
        self._time_s = 0.0
        self._decisions = 0
        self._collision_kind = ""

    def set_sensor(self, sensor: SensorConfig) -> None:
        """Use another obstacle sensor from the next :meth:`reset` on (training randomises it)."""
        if not isinstance(sensor, SensorConfig):
            raise WorldConfigError(f"World.set_sensor: expected a SensorConfig, got {sensor!r}")
        self.config = replace(self.config, sensor=sensor)
        self._sensor = ObstacleSensor(sensor)

    # --- lifecycle -------------------------------------------------------------

    def close(self) -> None:
        """Disconnect the PyBullet client (idempotent)."""
        self._physics.close()

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass

    @property
    def client_id(self) -> int:
        """The PyBullet client id (for rendering)."""
        return self._physics.client_id

    @property
    def arm_id(self) -> int:
        """Body id of the UR5."""
        return self._arm.body_id

    @property
    def _table(self) -> int:
        """Body id of the table (tests compare PyBullet's own queries with it)."""
        return self._physics.table_id

    @property
    def _dyn_ids(self) -> list[int]:
        """Body ids of the active moving obstacles (tests move them by hand)."""
        return self._field.dynamic_ids

    def reset(self, scene: Scene | str | Path, seed: int) -> None:
        """Start an episode: rebuild the simulation and sample start and goal.

        Parameters
        ----------
        scene : Scene, str or Path
            A scene or a scene name/path for :func:`~armreflex.sim.scene.load_scene`.
        seed : int
            Episode seed (start, goal, active obstacles, motion parameters).

        Raises
        ------
        SceneError
            Unknown/invalid scene, or no valid start/goal could be sampled.
        """
        sc = self._load_scene(scene)
        task = sample_task(sc, np.random.default_rng(int(seed)))
        tl = sc.time_limit_s if sc.time_limit_s is not None else self.config.time_limit_s
        ep = _Episode(sc, task, int(seed), float(tl))
        prev = self._ep
        # Kinematic mode never steps the physics, so the engine keeps no
        # history: on the same scene the bodies are re-used, only moved.
        if not (self.config.kinematic and prev is not None and prev.scene is sc):
            self._build(ep)
        self._field.activate(sc, task)
        self._ep = ep
        self._time_s = 0.0
        self._collision_kind = ""
        self._decisions = 0
        self._arm.reset(task.start_q, position_control=not self.config.kinematic)
        self._physics.detect_collisions()
        self._invalidate()
        self._check_collision()
        self.metrics.reset(self.ee_pos, self._arm.q, self.clearance().min_m)
        self._field.aim(self.ee_pos, task.goal_pos)
        self._sensor.reset(int(seed), self._field.moving_positions())
        log.debug("reset %s seed=%d: %d obstacles", sc.name, seed, len(self._field.obstacle_ids))

    def _load_scene(self, scene: Scene | str | Path) -> Scene:
        """Load a scene, cached by resolved path and file modification time."""
        if isinstance(scene, Scene):
            return scene
        path = resolve_scene_path(scene)
        try:
            mtime = path.stat().st_mtime
        except OSError:
            mtime = None
        hit = self._scenes.get(str(path))
        if mtime is not None and hit is not None and hit[0] == mtime:
            return hit[1]
        sc = load_scene(path)
        if mtime is not None:
            self._scenes[str(path)] = (mtime, sc)
        return sc

    def _build(self, ep: _Episode) -> None:
        """Rebuild the whole simulation for ``ep``: table, arm, then the scene's bodies."""
        self._physics.rebuild(self.config.physics_dt_s)
        self._arm.load()
        self._field.build(ep.scene, ep.task.goal_pos)

    def _require(self) -> _Episode:
        if self._ep is None:
            raise RuntimeError("World.reset(scene, seed) must be called before use")
        return self._ep

    # --- stepping --------------------------------------------------------------

    def step(self, dq: np.ndarray, latency_s: float | None = None) -> None:
        """Apply one decision's joint step.

        Parameters
        ----------
        dq : array_like, shape (6,)
            Joint step, rad; clipped to ±``max_dq_rad``. The target is also
            clipped to the joint limits.
        latency_s : float, optional
            The planner's compute time for this decision, s (for the metrics).

        Raises
        ------
        ValueError
            ``dq`` has the wrong shape or holds NaN/Inf.
        """
        self._require()
        a = np.asarray(dq, dtype=np.float64)
        if a.shape != (6,):
            raise ValueError(f"World.step: dq must have shape (6,), got {a.shape}")
        if not np.all(np.isfinite(a)):
            bad = next(float(v) for v in a if not math.isfinite(v))
            raise ValueError(f"World.step: dq must be finite, got {bad} in {a.tolist()}")
        cfg = self.config
        a = np.clip(a, -cfg.max_dq_rad, cfg.max_dq_rad)
        target = np.clip(self._arm.q + a, kin.JOINT_LOWER, kin.JOINT_UPPER)
        self._field.aim(self.ee_pos)
        if cfg.kinematic:
            self._step_kinematic(target)
        else:
            self._step_dynamic(target)
        self._time_s = (self._decisions + 1) * cfg.decision_period_s
        self._decisions += 1
        self._invalidate()
        self._sensor.update(self._time_s, self._field.moving_positions())
        self.metrics.on_decision(self.ee_pos, self._arm.q, self._arm.qd, self.clearance().min_m,
                                 latency_s)

    def _invalidate(self) -> None:
        """Forget this decision's cached clearance, flange pose and snapshot."""
        self._clear: Clearance | None = None
        self._snap: WorldState | None = None
        self._arm.invalidate()

    def _step_kinematic(self, target: np.ndarray) -> None:
        cfg = self.config
        period = cfg.decision_period_s
        tau = self._arm.move_kinematic(target, period, cfg.kinematic_energy)
        if tau is not None:
            self.metrics.on_physics_step(tau, self._arm.qd, period)
        self._field.advance_kinematic(cfg.physics_dt_s, cfg.physics_steps_per_decision)
        self._physics.detect_collisions()
        self._check_collision()

    def _step_dynamic(self, target: np.ndarray) -> None:
        cfg = self.config
        n = cfg.physics_steps_per_decision
        q0 = self._arm.q
        step = (target - q0) / n
        dt = cfg.physics_dt_s
        vel = step / dt
        for k in range(n):
            # Interpolated set-point (like a servo controller's trajectory
            # interpolation): the joint tracks a constant-velocity ramp instead
            # of jumping at each decision and braking before the next.
            self._arm.drive(q0 + step * (k + 1), vel, cfg.position_gain)
            self._field.advance(dt)
            self._physics.step()
            tau = self._arm.read_joints()
            self.metrics.on_physics_step(tau, self._arm.qd, dt)
            self._check_collision()

    # --- collision ----------------------------------------------------------------

    def contacts(self) -> list[Contact]:
        """Penetrating contacts of the arm, as of the last step or reset.

        Returns
        -------
        list of Contact
            With obstacles, the table (the base link, which rests on it,
            excluded) and between non-adjacent arm links.
        """
        self._require()
        return self._collisions.contacts()

    def in_collision(self) -> bool:
        """Whether the arm penetrates an obstacle, the table or itself now."""
        return bool(self.contacts())

    def _check_collision(self) -> None:
        for ct in self.contacts():
            if not self._collision_kind:
                self._collision_kind = ct.kind
            self.metrics.on_collision(ct.kind, self._arm.qd)
            break

    @property
    def collided(self) -> bool:
        """A collision happened during this episode."""
        return bool(self._collision_kind)

    @property
    def collision_kind(self) -> str:
        """Kind of the episode's first collision, ``""`` if none."""
        return self._collision_kind

    # --- clearance and the snapshot ---------------------------------------------------

    def clearance(self) -> Clearance:
        """Arm–obstacle distances now, without a physics step (cached per decision).

        Returns
        -------
        Clearance
        """
        self._require()
        if self._clear is None:
            self._clear = self._collisions.clearance()
        return self._clear

    def snapshot(self) -> WorldState:
        """The frozen state of this decision (built on the first call, then cached).

        Returns
        -------
        WorldState
        """
        ep = self._require()
        if self._snap is None:
            self._snap = build_snapshot(self._arm, self._field, self._sensor,
                                        self._collisions.closest_points, self._time_s,
                                        ep.task.goal_pos)
        return self._snap

    def clone_motion_models(self) -> list[MotionModel]:
        """Privileged: deep copies of the moving obstacles' motion models, for the mpc-oracle only.

        Planners see the obstacles through the sensor (:meth:`snapshot`); these
        are the true models, in obstacle order (after the static ones), which a
        look-ahead can step without moving the world's.

        Returns
        -------
        list of MotionModel
        """
        self._require()
        return self._field.clone_motion_models()

    # --- state -------------------------------------------------------------------

    @property
    def scene(self) -> Scene:
        """The current scene."""
        return self._require().scene

    @property
    def seed(self) -> int:
        """The current episode's seed."""
        return self._require().seed

    @property
    def q(self) -> np.ndarray:
        """Joint angles, rad, shape (6,)."""
        return self._arm.q.copy()

    @property
    def qd(self) -> np.ndarray:
        """Joint velocities, rad/s, shape (6,) (kinematic mode: Δq / decision period)."""
        return self._arm.qd.copy()

    @property
    def ee_pos(self) -> np.ndarray:
        """Flange position, m, world frame, shape (3,)."""
        return self._arm.flange()[0]

    @property
    def ee_quat(self) -> np.ndarray:
        """Flange orientation, quaternion (x, y, z, w), world frame."""
        return self._arm.flange()[1]

    @property
    def start_q(self) -> np.ndarray:
        """The episode's start configuration, rad."""
        return self._require().task.start_q.copy()

    @property
    def goal_pos(self) -> np.ndarray:
        """Goal EE position, m, world frame."""
        return self._require().task.goal_pos.copy()

    @property
    def goal_q(self) -> np.ndarray:
        """One IK solution at the goal (a witness that it is reachable), rad."""
        return self._require().task.goal_q.copy()

    @property
    def time_s(self) -> float:
        """Simulated time since reset, s."""
        return self._time_s

    @property
    def n_decisions(self) -> int:
        """Decisions taken since reset."""
        return self._decisions

    @property
    def time_limit_s(self) -> float:
        """This episode's time limit, s."""
        return self._require().time_limit_s

    @property
    def n_obstacles(self) -> int:
        """Number of obstacles (static + active moving)."""
        self._require()
        return len(self._field.obstacle_ids)

    @property
    def obstacle_positions(self) -> np.ndarray:
        """Obstacle centres, m, shape (N, 3): static first, then moving (the truth)."""
        self._require()
        return self._field.positions()

    @property
    def obstacle_velocities(self) -> np.ndarray:
        """Obstacle velocities, m/s, shape (N, 3) (zero for static ones)."""
        self._require()
        return self._field.velocities()

    @property
    def obstacle_radii(self) -> np.ndarray:
        """Sphere radius (moving) or bounding-sphere radius (static), m, shape (N,)."""
        self._require()
        return self._field.radii.copy()

    @property
    def dynamic_mask(self) -> np.ndarray:
        """True for moving obstacles, shape (N,)."""
        self._require()
        return self._field.dynamic_mask.copy()

    def jacobian(self) -> np.ndarray:
        """Position Jacobian of the flange at the current q, m/rad, shape (3, 6)."""
        return self._arm.jacobian()

    def arm_spheres(self) -> tuple[np.ndarray, np.ndarray]:
        """Collision spheres of the arm at the current q (see :func:`kinematics.arm_spheres`)."""
        return self._arm.spheres()

    def goal_distance_m(self) -> float:
        """EE–goal distance, m."""
        return float(np.linalg.norm(self.ee_pos - self.goal_pos))

    def reached_goal(self) -> bool:
        """EE within ``goal_tolerance_m`` of the goal (:func:`armreflex.sim.task.goal_reached`)."""
        return goal_reached(self.ee_pos, self._require().task.goal_pos,
                            self.config.goal_tolerance_m)

    @property
    def terminated(self) -> bool:
        """Goal reached, or a collision (when ``stop_on_collision``)."""
        return self.reached_goal() or (self.config.stop_on_collision and self.collided)

    @property
    def truncated(self) -> bool:
        """Time limit reached without termination."""
        return not self.terminated and self._time_s >= self.time_limit_s - 1e-9

    @property
    def done(self) -> bool:
        """``terminated or truncated``."""
        return self.terminated or self.truncated

    def episode_metrics(self) -> EpisodeMetrics:
        """The running episode's metrics so far (final once :attr:`done`)."""
        reached = self.reached_goal() and self._time_s <= self.time_limit_s + 1e-9
        return self.metrics.finish(reached, self._time_s, self.goal_distance_m())

    def render_frame(self, width: int = 320, height: int = 240) -> np.ndarray:
        """RGB image (height, width, 3) uint8 of the current state (see :mod:`.render`)."""
        from armreflex.sim.render import render_frame  # deferred: render imports this module

        return render_frame(self, width, height)

    # --- static map ------------------------------------------------------------------

    def static_occupancy(
        self,
        resolution_m: float = 0.05,
        bounds: np.ndarray | None = None,
        *,
        reach_m: float = 0.9,
        column_m: float = 0.15,
    ) -> OccupancyGrid:
        """Voxel grid of the static obstacles and the table (cached per scene).

        Parameters
        ----------
        resolution_m : float
            Cell edge, m.
        bounds : ndarray, shape (2, 3), optional
            Grid box, m (default ``[[-0.2, -0.8, 0.0], [1.0, 0.8, 0.9]]``).
        reach_m : float
            Reach radius around the shoulder for ``reachable_mask``, m.
        column_m : float
            Horizontal keep-out radius around the base axis, m.

        Returns
        -------
        OccupancyGrid
            See :func:`armreflex.sim.static_map.static_occupancy`.
        """
        ep = self._require()
        b = map_bounds(resolution_m, bounds)
        key = (id(ep.scene), float(resolution_m), b.tobytes(), reach_m, column_m)
        if key not in self._occ_cache:
            grid = static_occupancy(ep.scene, resolution_m, b, reach_m, column_m)
            self._occ_cache = {key: grid}
        return self._occ_cache[key]
