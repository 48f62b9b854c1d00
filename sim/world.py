"""The UR5 world in PyBullet: reset, step, state, clearance, contacts, occupancy.

One :class:`World` owns one PyBullet ``DIRECT`` client. ``reset(scene, seed)``
rebuilds the simulation from scratch (``resetSimulation``), so an episode is
a pure function of ``(scene, seed, actions)``. In kinematic mode, where the
engine is never stepped and keeps no history, a reset on the same scene with
the same scene only moves the existing bodies (several times cheaper).

Rates and the Δq bound
----------------------
A decision applies a joint step Δq clipped to ±``max_dq_rad`` (0.1 rad) and
lasts ``decision_period_s`` (0.04 s) = ``round(physics_hz · decision_period_s)``
physics steps at ``physics_hz`` (200 Hz, 8 steps). 0.1 rad per 0.04 s is
2.5 rad/s, under the UR5's π rad/s joint limit, so the bound is physical; the
paper's 10 ms decision period would need 10 rad/s.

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

import itertools
import logging
import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np
import pybullet as pb
from armreflex.sim import geometry
from armreflex.sim import kinematics as kin
from armreflex.sim.metrics import EpisodeMetrics, EpisodeRecorder
from armreflex.sim.motion import MotionModel
from armreflex.sim.occupancy import OccupancyGrid
from armreflex.sim.scene import Scene, Task, load_scene, resolve_scene_path, sample_task
from armreflex.sim.sensor import ObstacleSensor, SensorConfig
from armreflex.sim.task import GOAL_TOLERANCE_M, goal_reached
from armreflex.sim.urdf import TABLE_URDF, UR5_URDF

log = logging.getLogger(__name__)

ARM_JOINTS = list(range(6))
FLANGE_LINK = 6
CLEARANCE_QUERY_M = 2.0
"""``getClosestPoints`` search distance, m: beyond it an obstacle reports this value."""
_CONTACT_TOL_M = 1e-4
SELF_COLLISION_IGNORE = frozenset({
    frozenset({"forearm_link", "wrist_2_link"}),
    frozenset({"wrist_1_link", "wrist_3_link"}),
    frozenset({"base_link", "upper_arm_link"}),
})
"""Link pairs one joint housing apart whose primitive capsules touch (0.1–3 mm) in the
UR5's ordinary wrist-down posture although the real links cannot meet: the wrist-1
housing sits between forearm and wrist 2, wrist 2 between wrist 1 and wrist 3, the
shoulder between base and upper arm. As in cuRobo's self-collision ignore lists,
they are not self-collisions. (The table check still catches an upper arm driven
into the table.) Without this list nearly every wrist motion counted as a collision."""
_PARK = (0.0, 0.0, -20.0)  # where inactive moving obstacles wait, m
STATIC_RGBA = (0.55, 0.55, 0.6, 1.0)
DYNAMIC_RGBA = (0.9, 0.3, 0.2, 1.0)
GOAL_RGBA = (0.1, 0.8, 0.2, 1.0)
GOAL_MARKER_RADIUS_M = 0.035  # visual only: large enough to see in a 320 x 240 frame
"""Visual colours of the static obstacles, the moving ones and the goal marker."""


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
        Time per decision, s; must be a whole number of physics steps.
    max_dq_rad : float
        Per-decision joint step bound, rad.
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
    sensor : SensorConfig
        The obstacle sensor planners see through (:mod:`armreflex.sim.sensor`):
        rate, noise, dropout.
    position_gain : float
        PyBullet POSITION_CONTROL ``positionGain`` (dynamic mode). Each
        physics step's set-point is interpolated along the decision's ramp
        with ``targetVelocity`` = Δq / decision_period_s; a gain of 0.05
        tracks it to ~1e-5 rad while keeping the motor torque free of the
        step-to-step chatter that a stiff gain adds to ``Σ|τ·q̇|``
        (at 0.5 the work of a smooth 4 s motion triples).
    """

    physics_hz: float = 200.0
    decision_period_s: float = 0.04
    max_dq_rad: float = 0.1
    kinematic: bool = False
    time_limit_s: float = 20.0
    goal_tolerance_m: float = GOAL_TOLERANCE_M
    stop_on_collision: bool = True
    kinematic_energy: bool = True
    position_gain: float = 0.05
    sensor: SensorConfig = SensorConfig()  # noqa: RUF009 - frozen, immutable

    def __post_init__(self) -> None:
        for name in (
            "physics_hz",
            "decision_period_s",
            "max_dq_rad",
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

    @property
    def physics_steps_per_decision(self) -> int:
        """``round(physics_hz * decision_period_s)``."""
        return round(self.physics_hz * self.decision_period_s)

    @property
    def physics_dt_s(self) -> float:
        """Physics step, s."""
        return 1.0 / self.physics_hz


@dataclass(frozen=True)
class Clearance:
    """Arm–obstacle distances at one instant (the table is :class:`WorldState`'s own field).

    Parameters
    ----------
    min_m : float
        Minimum over obstacles, m (``inf`` with no obstacles; negative when penetrating).
    per_link_m : dict
        Link name → minimum distance of that link to any obstacle, m.
    per_obstacle_m : ndarray, shape (N,)
        Minimum distance of each obstacle to the arm, m (capped at ``CLEARANCE_QUERY_M``).
    arm_points : ndarray, shape (N, 3)
        Closest point on the arm to each obstacle, m, world frame.
    obstacle_points : ndarray, shape (N, 3)
        Closest point on each obstacle to the arm, m. ``obstacle_points − arm_points``
        is the observation's ``rel``.
    """

    min_m: float
    per_link_m: dict[str, float]
    per_obstacle_m: np.ndarray
    arm_points: np.ndarray
    obstacle_points: np.ndarray


@dataclass(frozen=True)
class Contact:
    """One penetrating contact of the arm.

    Parameters
    ----------
    kind : str
        ``"obstacle"``, ``"table"`` or ``"self"``.
    link : str
        Arm link name.
    other : str
        ``"table"``, ``"obstacle <i>"`` or the other arm link's name.
    distance_m : float
        Signed distance (negative: penetration), m.
    position : ndarray, shape (3,)
        Contact point on the arm, m.
    """

    kind: str
    link: str
    other: str
    distance_m: float
    position: np.ndarray


@dataclass(frozen=True)
class WorldState:
    """What a planner may read at one decision: a frozen snapshot (:meth:`World.snapshot`).

    Built once per decision, so the flange pose is fetched from PyBullet once and
    the arm's kinematics (frames, collision spheres) are computed once; every
    array is read-only. Obstacle order is the world's: static, then moving.

    Attributes
    ----------
    time_s : float
        Simulated time, s.
    q, qd : ndarray (6,)
        Joint angles, rad, and velocities, rad/s.
    ee_pos : ndarray (3,)
        Flange position, m, world frame (PyBullet's forward kinematics).
    ee_quat : ndarray (4,)
        Flange orientation, quaternion (x, y, z, w).
    dh_frames : ndarray (7, 4, 4)
        :func:`armreflex.sim.kinematics.dh_frames` at ``q`` (for Jacobians).
    spheres_m : ndarray (S, 3)
        Arm collision-sphere centres (:func:`armreflex.sim.kinematics.arm_spheres`), m.
    sphere_radii_m : ndarray (S,)
    obstacle_positions : ndarray (N, 3)
        Obstacle centres as sensed, m.
    obstacle_velocities : ndarray (N, 3)
        Obstacle velocities, m/s (zero for static ones).
    obstacle_radii : ndarray (N,)
        Sphere radius (moving) or bounding-sphere radius (static), m.
    dynamic_mask : ndarray of bool (N,)
        True for moving obstacles.
    clearance_m : ndarray (N,)
        Arm–obstacle surface distance per obstacle, m (capped at
        ``CLEARANCE_QUERY_M``; negative when penetrating). Moving spheres are
        measured analytically (:mod:`armreflex.sim.geometry`), static shapes
        by PyBullet.
    arm_points_m, obstacle_points_m : ndarray (N, 3)
        Closest arm point and closest obstacle point per obstacle, m (beyond the
        query distance: the flange and the obstacle centre).
    goal_pos : ndarray (3,)
        The episode's goal, m.
    table_clearance_m : float
        Surface distance of the moving arm to the table top, m (negative when
        penetrating; :func:`armreflex.sim.geometry.table_closest`).
    table_arm_point_m, table_point_m : ndarray (3,)
        The closest points on the arm and on the table top, m.
    """

    time_s: float
    q: np.ndarray
    qd: np.ndarray
    ee_pos: np.ndarray
    ee_quat: np.ndarray
    dh_frames: np.ndarray
    spheres_m: np.ndarray
    sphere_radii_m: np.ndarray
    obstacle_positions: np.ndarray
    obstacle_velocities: np.ndarray
    obstacle_radii: np.ndarray
    dynamic_mask: np.ndarray
    clearance_m: np.ndarray
    arm_points_m: np.ndarray
    obstacle_points_m: np.ndarray
    goal_pos: np.ndarray
    table_clearance_m: float
    table_arm_point_m: np.ndarray
    table_point_m: np.ndarray

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, np.ndarray):
                v.setflags(write=False)

    @property
    def min_clearance_m(self) -> float:
        """Smallest arm–obstacle distance, m (``inf`` without obstacles)."""
        return float(self.clearance_m.min()) if len(self.clearance_m) else math.inf


@dataclass
class _Episode:
    scene: Scene
    task: Task
    seed: int
    time_limit_s: float
    obstacle_ids: list[int] = field(default_factory=list)
    radii: np.ndarray = field(default_factory=lambda: np.zeros(0))
    dynamic_mask: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    static_pos: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))


class World:
    """A PyBullet UR5 world (see the module docstring).

    Parameters
    ----------
    config : WorldConfig, optional
        Settings (default: ``WorldConfig()``).
    """

    def __init__(self, config: WorldConfig | None = None) -> None:
        self.config = config or WorldConfig()
        self._cid = pb.connect(pb.DIRECT)
        self._ep: _Episode | None = None
        self._invalidate()
        self.metrics = EpisodeRecorder(self.config.decision_period_s, self.config.goal_tolerance_m)
        self._occ_cache: dict[tuple, OccupancyGrid] = {}
        self._scenes: dict[str, tuple[float, Scene]] = {}
        self._sensor = ObstacleSensor(self.config.sensor)

    def set_sensor(self, sensor: SensorConfig) -> None:
        """Use another obstacle sensor from the next :meth:`reset` on (training randomises it)."""
        if not isinstance(sensor, SensorConfig):
            raise WorldConfigError(f"World.set_sensor: expected a SensorConfig, got {sensor!r}")
        self.config = replace(self.config, sensor=sensor)
        self._sensor = ObstacleSensor(sensor)

    # --- lifecycle -------------------------------------------------------------

    def close(self) -> None:
        """Disconnect the PyBullet client (idempotent)."""
        if self._cid is not None and self._cid >= 0:
            try:
                pb.disconnect(self._cid)
            except pb.error:
                pass
            self._cid = -1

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
        return self._cid

    @property
    def arm_id(self) -> int:
        """Body id of the UR5."""
        return self._arm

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
        rng = np.random.default_rng(int(seed))
        task = sample_task(sc, rng)
        tl = sc.time_limit_s if sc.time_limit_s is not None else self.config.time_limit_s
        ep = _Episode(sc, task, int(seed), float(tl))
        prev = self._ep
        # Kinematic mode never steps the physics, so the engine keeps no
        # history: on the same scene the bodies are re-used, only moved.
        reuse = self.config.kinematic and prev is not None and prev.scene is sc
        c = self._cid
        if not reuse:
            self._build(ep)
        self._activate(ep)
        self._ep = ep
        self._motions: list[MotionModel] = list(task.motions)

        self._q = task.start_q.copy()
        self._qd = np.zeros(6)
        self._time_s = 0.0
        self._collision_kind = ""
        self._decisions = 0
        pb.resetJointStatesMultiDof(
            self._arm, ARM_JOINTS, [[v] for v in self._q], [[0.0]] * 6, physicsClientId=c
        )
        if not self.config.kinematic:
            for j in ARM_JOINTS:
                pb.setJointMotorControl2(
                    self._arm,
                    j,
                    pb.POSITION_CONTROL,
                    targetPosition=float(self._q[j]),
                    force=float(kin.EFFORT_LIMIT_NM[j]),
                    maxVelocity=float(kin.VELOCITY_LIMIT_RADPS[j]),
                    physicsClientId=c,
                )
        pb.performCollisionDetection(physicsClientId=c)
        self._invalidate()
        self._check_collision()
        self.metrics.reset(self.ee_pos, self._q, self.clearance().min_m)
        self._aim_motions(goal=True)
        self._sensor.reset(int(seed), self._true_moving_positions())
        log.debug("reset %s seed=%d: %d obstacles", sc.name, seed, len(ep.obstacle_ids))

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
        """Rebuild the whole simulation for ``ep`` (``resetSimulation``)."""
        sc, task = ep.scene, ep.task
        c = self._cid
        pb.resetSimulation(physicsClientId=c)
        pb.setGravity(0, 0, -9.81, physicsClientId=c)
        pb.setTimeStep(self.config.physics_dt_s, physicsClientId=c)
        pb.setPhysicsEngineParameter(deterministicOverlappingPairs=1, physicsClientId=c)
        self._table = pb.loadURDF(str(TABLE_URDF), useFixedBase=True, physicsClientId=c)
        flags = (
            pb.URDF_USE_INERTIA_FROM_FILE
            | pb.URDF_USE_SELF_COLLISION
            | pb.URDF_USE_SELF_COLLISION_EXCLUDE_PARENT
        )
        self._arm = pb.loadURDF(
            str(UR5_URDF),
            kin.BASE_POSITION_WORLD.tolist(),
            useFixedBase=True,
            flags=flags,
            physicsClientId=c,
        )
        self._link_names = {-1: "base_link"}
        for i in range(pb.getNumJoints(self._arm, physicsClientId=c)):
            self._link_names[i] = pb.getJointInfo(self._arm, i, physicsClientId=c)[12].decode()

        self._collision_links = [
            self._link_names[i]
            for i in self._link_names
            if pb.getCollisionShapeData(self._arm, i, physicsClientId=c)
        ]
        ids, radii, static_pos = [], [], []
        for o in sc.static:
            if o.shape == "box":
                col = pb.createCollisionShape(
                    pb.GEOM_BOX, halfExtents=o.half_extents_m.tolist(), physicsClientId=c
                )
                vis = pb.createVisualShape(
                    pb.GEOM_BOX,
                    halfExtents=o.half_extents_m.tolist(),
                    rgbaColor=STATIC_RGBA,
                    physicsClientId=c,
                )
                radius = float(np.linalg.norm(o.half_extents_m))
            else:
                col = pb.createCollisionShape(
                    pb.GEOM_CYLINDER, radius=o.radius_m, height=o.height_m, physicsClientId=c
                )
                vis = pb.createVisualShape(
                    pb.GEOM_CYLINDER,
                    radius=o.radius_m,
                    length=o.height_m,
                    rgbaColor=STATIC_RGBA,
                    physicsClientId=c,
                )
                radius = math.hypot(o.radius_m, o.height_m / 2)
            orn = pb.getQuaternionFromEuler([0.0, 0.0, o.yaw_rad])
            ids.append(
                pb.createMultiBody(0.0, col, vis, o.position.tolist(), orn, physicsClientId=c)
            )
            radii.append(radius)
            static_pos.append(o.position)
        # one body per listed moving obstacle; inactive ones are parked far below
        # the table (beyond every query distance) so a reset can re-use them
        self._pool = []
        for d in sc.dynamic:
            col = pb.createCollisionShape(pb.GEOM_SPHERE, radius=d.radius_m, physicsClientId=c)
            vis = pb.createVisualShape(
                pb.GEOM_SPHERE, radius=d.radius_m, rgbaColor=DYNAMIC_RGBA, physicsClientId=c
            )
            self._pool.append(pb.createMultiBody(0.0, col, vis, _PARK, physicsClientId=c))
        goal_vis = pb.createVisualShape(
            pb.GEOM_SPHERE, radius=GOAL_MARKER_RADIUS_M, rgbaColor=GOAL_RGBA, physicsClientId=c
        )
        # visual-only goal marker: no collision shape, so no contacts or clearance
        self._goal_marker = pb.createMultiBody(
            0.0, -1, goal_vis, task.goal_pos.tolist(), physicsClientId=c
        )
        for belt in sc.belts:  # visual-only conveyor strips (the parts are the obstacles)
            for a, b in itertools.pairwise(belt):
                d = b - a
                half = [float(np.linalg.norm(d[:2])) / 2 + 0.06, 0.06, 0.004]
                vis = pb.createVisualShape(
                    pb.GEOM_BOX, halfExtents=half, rgbaColor=(0.3, 0.3, 0.3, 1), physicsClientId=c
                )
                orn = pb.getQuaternionFromEuler([0.0, 0.0, math.atan2(d[1], d[0])])
                pb.createMultiBody(0.0, -1, vis, ((a + b) / 2).tolist(), orn, physicsClientId=c)
        self._static_ids = ids
        self._static_radii = radii
        self._static_pos = np.array(static_pos).reshape(-1, 3)

    def _activate(self, ep: _Episode) -> None:
        """Place the episode's active moving obstacles, park the others, move the goal."""
        sc, task, c = ep.scene, ep.task, self._cid
        active = {int(i): m for i, m in zip(task.dynamic_index, task.motions, strict=True)}
        dyn_ids = []
        for i, body in enumerate(self._pool):
            pos = active[i].position_tuple if i in active else _PARK
            pb.resetBasePositionAndOrientation(body, pos, (0, 0, 0, 1), physicsClientId=c)
            if i in active:
                dyn_ids.append(body)
        pb.resetBasePositionAndOrientation(
            self._goal_marker, task.goal_pos.tolist(), (0, 0, 0, 1), physicsClientId=c
        )
        ids = self._static_ids + dyn_ids
        radii = self._static_radii + [sc.dynamic[int(i)].radius_m for i in task.dynamic_index]
        ep.obstacle_ids = ids
        ep.radii = np.array(radii, dtype=np.float64)
        ep.dynamic_mask = np.array([False] * len(sc.static) + [True] * len(task.motions))
        ep.static_pos = self._static_pos
        self._dyn_ids = dyn_ids
        self._obs_index = {b: k for k, b in enumerate(ids)}

    # --- stepping --------------------------------------------------------------

    def _require(self) -> _Episode:
        if self._ep is None:
            raise RuntimeError("World.reset(scene, seed) must be called before use")
        return self._ep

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
        target = np.clip(self._q + a, kin.JOINT_LOWER, kin.JOINT_UPPER)
        self._aim_motions()
        if cfg.kinematic:
            self._step_kinematic(target)
        else:
            self._step_dynamic(target)
        self._time_s = (self._decisions + 1) * cfg.decision_period_s
        self._decisions += 1
        self._invalidate()
        self._sensor.update(self._time_s, self._true_moving_positions())
        self.metrics.on_decision(self.ee_pos, self._q, self._qd, self.clearance().min_m, latency_s)

    def _invalidate(self) -> None:
        """Forget this decision's cached clearance, flange pose and snapshot."""
        self._clear: Clearance | None = None
        self._flange_pose: tuple[np.ndarray, np.ndarray] | None = None
        self._snap: WorldState | None = None

    def _true_moving_positions(self) -> np.ndarray:
        return np.array([m.position_tuple for m in self._motions]).reshape(-1, 3)

    def _aim_motions(self, goal: bool = False) -> None:
        """Tell the targeted motion models where the arm (and, at reset, the goal) is."""
        ee = self.ee_pos
        g = self._ep.task.goal_pos if goal and self._ep is not None else None
        for m in self._motions:
            m.set_targets(goal_m=g, arm_m=ee)

    def _move_obstacles(self, dt: float) -> None:
        for m, b in zip(self._motions, self._dyn_ids, strict=True):
            m.step(dt)
            pb.resetBasePositionAndOrientation(
                b, m.position_tuple, (0, 0, 0, 1), physicsClientId=self._cid
            )

    def _step_kinematic(self, target: np.ndarray) -> None:
        cfg, c = self.config, self._cid
        period = cfg.decision_period_s
        qd = (target - self._q) / period
        if cfg.kinematic_energy:
            qdd = (qd - self._qd) / period
            tau = np.array(
                pb.calculateInverseDynamics(
                    self._arm, self._q.tolist(), qd.tolist(), qdd.tolist(), physicsClientId=c
                )
            )
            self.metrics.on_physics_step(tau, qd, period)
        self._q, self._qd = target, qd
        pb.resetJointStatesMultiDof(
            self._arm, ARM_JOINTS, [[v] for v in target], [[v] for v in qd], physicsClientId=c
        )
        dt = cfg.physics_dt_s
        for _ in range(cfg.physics_steps_per_decision):
            for m in self._motions:
                m.step(dt)
        for m, b in zip(self._motions, self._dyn_ids, strict=True):
            pb.resetBasePositionAndOrientation(b, m.position_tuple, (0, 0, 0, 1), physicsClientId=c)
        pb.performCollisionDetection(physicsClientId=c)
        self._check_collision()

    def _step_dynamic(self, target: np.ndarray) -> None:
        cfg, c, arm = self.config, self._cid, self._arm
        n = cfg.physics_steps_per_decision
        q0 = self._q
        step = (target - q0) / n
        vel = step / cfg.physics_dt_s
        dt = cfg.physics_dt_s
        for k in range(n):
            # Interpolated set-point (like a servo controller's trajectory
            # interpolation): the joint tracks a constant-velocity ramp instead
            # of jumping at each decision and braking before the next.
            sp = q0 + step * (k + 1)
            for j in ARM_JOINTS:
                pb.setJointMotorControl2(
                    arm,
                    j,
                    pb.POSITION_CONTROL,
                    targetPosition=float(sp[j]),
                    targetVelocity=float(vel[j]),
                    force=float(kin.EFFORT_LIMIT_NM[j]),
                    positionGain=cfg.position_gain,
                    velocityGain=1.0,
                    maxVelocity=float(kin.VELOCITY_LIMIT_RADPS[j]),
                    physicsClientId=c,
                )
            self._move_obstacles(dt)
            pb.stepSimulation(physicsClientId=c)
            states = pb.getJointStates(arm, ARM_JOINTS, physicsClientId=c)
            q = np.array([s[0] for s in states])
            qd = np.array([s[1] for s in states])
            tau = np.array([s[3] for s in states])
            self.metrics.on_physics_step(tau, qd, dt)
            self._q, self._qd = q, qd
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
        out = []
        names = self._link_names
        for p in pb.getContactPoints(bodyA=self._arm, physicsClientId=self._cid):
            dist = p[8]
            if dist > -_CONTACT_TOL_M:
                continue
            b, la, lb = p[2], p[3], p[4]
            if b == self._table:
                if la == -1:
                    continue
                kind, other = "table", "table"
            elif b == self._arm:
                if frozenset({names.get(la), names.get(lb)}) in SELF_COLLISION_IGNORE:
                    continue
                kind, other = "self", names.get(lb, str(lb))
            elif b in self._obs_index:
                kind, other = "obstacle", f"obstacle {self._obs_index[b]}"
            else:
                continue
            out.append(Contact(kind, names.get(la, str(la)), other, float(dist), np.array(p[5])))
        return out

    def in_collision(self) -> bool:
        """Whether the arm penetrates an obstacle, the table or itself now."""
        return bool(self.contacts())

    def _check_collision(self) -> None:
        for ct in self.contacts():
            if not self._collision_kind:
                self._collision_kind = ct.kind
            self.metrics.on_collision(ct.kind, self._qd)
            break

    @property
    def collided(self) -> bool:
        """A collision happened during this episode."""
        return bool(self._collision_kind)

    @property
    def collision_kind(self) -> str:
        """Kind of the episode's first collision, ``""`` if none."""
        return self._collision_kind

    # --- clearance -------------------------------------------------------------------

    def clearance(self) -> Clearance:
        """Arm–obstacle distances now, without a physics step (cached per decision).

        Returns
        -------
        Clearance
        """
        ep = self._require()
        if self._clear is not None:
            return self._clear
        n = len(ep.obstacle_ids)
        per_obs = np.full(n, CLEARANCE_QUERY_M)
        arm_pts = np.zeros((n, 3))
        obs_pts = np.zeros((n, 3))
        per_link = dict.fromkeys(self._collision_links, CLEARANCE_QUERY_M)
        for k in range(n):
            per_obs[k], arm_pts[k], obs_pts[k] = self._closest_points(k, per_link)
        self._clear = Clearance(
            float(per_obs.min()) if n else math.inf, per_link, per_obs, arm_pts, obs_pts
        )
        return self._clear

    def _closest_points(
        self, k: int, per_link: dict[str, float] | None = None
    ) -> tuple[float, np.ndarray, np.ndarray]:
        """PyBullet's arm–obstacle ``k`` distance and closest points (updates ``per_link``)."""
        ep = self._require()
        pts = pb.getClosestPoints(
            self._arm, ep.obstacle_ids[k], CLEARANCE_QUERY_M, physicsClientId=self._cid
        )
        if not pts:  # beyond the query distance: fall back to the centres
            return CLEARANCE_QUERY_M, self.ee_pos, self._obstacle_position(k)
        names = self._link_names
        best, arm_pt, obs_pt = CLEARANCE_QUERY_M, None, None
        for p in pts:
            d = p[8]
            if per_link is not None and d < per_link[names[p[3]]]:
                per_link[names[p[3]]] = d
            if d < best:
                best, arm_pt, obs_pt = d, p[5], p[6]
        if arm_pt is None:
            return best, np.zeros(3), np.zeros(3)
        return best, np.array(arm_pt), np.array(obs_pt)

    def snapshot(self) -> WorldState:
        """The frozen state of this decision (built on the first call, then cached).

        Returns
        -------
        WorldState
        """
        ep = self._require()
        if self._snap is not None:
            return self._snap
        q = self._q.copy()
        frames = kin.dh_frames(q)
        links = kin.link_frames(q, frames)
        spheres, sphere_r = kin.spheres_at(links)
        ee, quat = self._flange()
        pos = np.vstack([ep.static_pos, self._sensor.positions])  # what the sensor reports
        vel = np.vstack([np.zeros_like(ep.static_pos), self._sensor.velocities])
        radii = ep.radii.copy()
        dyn = ep.dynamic_mask.copy()
        n = len(pos)
        dist = np.full(n, CLEARANCE_QUERY_M)
        arm_pts, obs_pts = np.zeros((n, 3)), np.zeros((n, 3))
        moving = np.flatnonzero(dyn)
        a, b = geometry.capsule_segments(links)
        table_d, table_arm, table_pt = geometry.table_closest(a, b)
        if len(moving):
            dmin, _, cp, sp = geometry.nearest_capsule_points(
                a, b, geometry.CAPSULE_RADII_M, pos[moving], radii[moving]
            )
            base_lb = geometry.base_lower_bound(pos[moving], radii[moving])
            for j, k in enumerate(moving):
                if base_lb[j] <= dmin[j]:  # the base might be nearer: ask PyBullet (truth)
                    dist[k], arm_pts[k], obs_pts[k] = self._closest_points(int(k))
                elif dmin[j] > CLEARANCE_QUERY_M:
                    arm_pts[k], obs_pts[k] = ee, pos[k]
                else:
                    dist[k], arm_pts[k], obs_pts[k] = dmin[j], cp[j], sp[j]
        for k in np.flatnonzero(~dyn):
            dist[k], arm_pts[k], obs_pts[k] = self._closest_points(int(k))
        self._snap = WorldState(
            time_s=self._time_s, q=q, qd=self._qd.copy(), ee_pos=ee, ee_quat=quat,
            dh_frames=frames, spheres_m=spheres, sphere_radii_m=sphere_r,
            obstacle_positions=pos, obstacle_velocities=vel,
            obstacle_radii=radii, dynamic_mask=dyn, clearance_m=dist, arm_points_m=arm_pts,
            obstacle_points_m=obs_pts, goal_pos=ep.task.goal_pos.copy(),
            table_clearance_m=table_d, table_arm_point_m=table_arm, table_point_m=table_pt,
        )
        return self._snap

    def _obstacle_position(self, k: int) -> np.ndarray:
        ep = self._require()
        ns = len(ep.static_pos)
        return ep.static_pos[k] if k < ns else self._motions[k - ns].position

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
        return self._q.copy()

    @property
    def qd(self) -> np.ndarray:
        """Joint velocities, rad/s, shape (6,) (kinematic mode: Δq / decision period)."""
        return self._qd.copy()

    def _flange(self) -> tuple[np.ndarray, np.ndarray]:
        """PyBullet's flange position and quaternion, fetched once per decision."""
        if self._flange_pose is None:
            st = pb.getLinkState(
                self._arm, FLANGE_LINK, computeForwardKinematics=True, physicsClientId=self._cid
            )
            self._flange_pose = (np.array(st[4]), np.array(st[5]))
        return self._flange_pose[0].copy(), self._flange_pose[1].copy()

    @property
    def ee_pos(self) -> np.ndarray:
        """Flange position, m, world frame, shape (3,)."""
        return self._flange()[0]

    @property
    def ee_quat(self) -> np.ndarray:
        """Flange orientation, quaternion (x, y, z, w), world frame."""
        return self._flange()[1]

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
        return len(self._require().obstacle_ids)

    @property
    def obstacle_positions(self) -> np.ndarray:
        """Obstacle centres, m, shape (N, 3): static first, then moving."""
        ep = self._require()
        dyn = np.array([m.position_tuple for m in self._motions]).reshape(-1, 3)
        return np.vstack([ep.static_pos, dyn])

    @property
    def obstacle_velocities(self) -> np.ndarray:
        """Obstacle velocities, m/s, shape (N, 3) (zero for static ones)."""
        ep = self._require()
        dyn = np.array([m.velocity for m in self._motions]).reshape(-1, 3)
        return np.vstack([np.zeros_like(ep.static_pos), dyn])

    @property
    def obstacle_radii(self) -> np.ndarray:
        """Sphere radius (moving) or bounding-sphere radius (static), m, shape (N,)."""
        return self._require().radii.copy()

    @property
    def dynamic_mask(self) -> np.ndarray:
        """True for moving obstacles, shape (N,)."""
        return self._require().dynamic_mask.copy()

    def jacobian(self) -> np.ndarray:
        """Position Jacobian of the flange at the current q, m/rad, shape (3, 6)."""
        return kin.position_jacobian(self._q)

    def arm_spheres(self) -> tuple[np.ndarray, np.ndarray]:
        """Collision spheres of the arm at the current q (see :func:`kinematics.arm_spheres`)."""
        return kin.arm_spheres(self._q)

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
        from armreflex.sim.render import render_frame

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
        """
        ep = self._require()
        if not (isinstance(resolution_m, int | float) and resolution_m > 0):
            raise ValueError(f"static_occupancy: resolution_m must be > 0, got {resolution_m!r}")
        b = np.array(
            [[-0.2, -0.8, 0.0], [1.0, 0.8, 0.9]] if bounds is None else bounds, dtype=np.float64
        )
        if b.shape != (2, 3) or np.any(b[1] <= b[0]):
            raise ValueError(f"static_occupancy: bad bounds {b.tolist()}")
        key = (id(ep.scene), float(resolution_m), b.tobytes(), reach_m, column_m)
        if key in self._occ_cache:
            return self._occ_cache[key]
        shape = tuple(np.maximum(np.ceil((b[1] - b[0]) / resolution_m).astype(int), 1))
        idx = np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), -1)
        centres = (b[0] + (idx + 0.5) * resolution_m).reshape(-1, 3)
        half_diag = resolution_m * math.sqrt(3) / 2
        occ = centres[:, 2] - resolution_m / 2 <= kin.TABLE_TOP_Z + 1e-9
        for o in ep.scene.static:
            occ |= o.distance(centres) <= half_diag
        shoulder = kin.BASE_POSITION_WORLD + np.array([0.0, 0.0, kin.DH_D[0]])
        reach = np.linalg.norm(centres - shoulder, axis=1) <= reach_m
        reach &= (
            np.hypot(
                centres[:, 0] - kin.BASE_POSITION_WORLD[0],
                centres[:, 1] - kin.BASE_POSITION_WORLD[1],
            )
            >= column_m
        )
        reach &= centres[:, 2] > kin.TABLE_TOP_Z
        grid = OccupancyGrid(
            occ.reshape(shape), b[0].copy(), float(resolution_m), reach.reshape(shape)
        )
        self._occ_cache = {key: grid}
        return grid
