"""The scene's obstacles in PyBullet: static bodies, the moving spheres and their motion models.

:class:`ObstacleField` builds a scene's bodies on a
:class:`~armreflex.sim.physics.Physics` client, activates an episode's moving
obstacles (the others wait parked far below the table, beyond every query
distance, so a reset can re-use them), advances the motion models
(:mod:`armreflex.sim.motion`) and moves the bodies with them. It holds the
true obstacle state; planners see it through the sensor
(:mod:`armreflex.sim.sensor`, the world's snapshot).

Index order everywhere is the scene's static obstacles, then the active
moving ones. ``radii`` gives a moving sphere's radius and a static
obstacle's bounding-sphere radius (conservative). The field also owns the
scene's visual-only bodies: the goal marker and the conveyor belts.
"""

from __future__ import annotations

import copy
import itertools
import math

import numpy as np
import pybullet as pb
from armreflex.sim.motion import MotionModel
from armreflex.sim.physics import Physics
from armreflex.sim.scene import Scene, StaticObstacle, Task

PARK_M = (0.0, 0.0, -20.0)
"""Where inactive moving obstacles wait, m."""
STATIC_RGBA = (0.55, 0.55, 0.6, 1.0)
DYNAMIC_RGBA = (0.9, 0.3, 0.2, 1.0)
GOAL_RGBA = (0.1, 0.8, 0.2, 1.0)
BELT_RGBA = (0.3, 0.3, 0.3, 1)
GOAL_MARKER_RADIUS_M = 0.035  # visual only: large enough to see in a 320 x 240 frame
"""Visual colours of the static obstacles, the moving ones and the goal marker."""
_IDENTITY = (0, 0, 0, 1)


class ObstacleField:
    """A scene's obstacle bodies and an episode's moving obstacles.

    Parameters
    ----------
    physics : Physics
        The client the bodies live on; :meth:`build` creates them after each rebuild.

    Attributes
    ----------
    obstacle_ids : list of int
        Body ids in obstacle order (static, then active moving).
    dynamic_ids : list of int
        Body ids of the active moving obstacles.
    index : dict
        Body id → obstacle index.
    radii : ndarray (N,)
        Moving: sphere radius; static: bounding-sphere radius, m.
    dynamic_mask : ndarray of bool (N,)
        True for moving obstacles.
    static_pos : ndarray (S, 3)
        Static obstacle centres, m.
    motions : list of MotionModel
        The active moving obstacles' motion models (the truth).
    """

    def __init__(self, physics: Physics) -> None:
        self._physics = physics
        self._static_ids: list[int] = []
        self._static_radii: list[float] = []
        self._pool: list[int] = []
        self._goal_marker = -1
        self.static_pos = np.zeros((0, 3))
        self.obstacle_ids: list[int] = []
        self.dynamic_ids: list[int] = []
        self.index: dict[int, int] = {}
        self.radii = np.zeros(0)
        self.dynamic_mask = np.zeros(0, bool)
        self.motions: list[MotionModel] = []

    # --- bodies -----------------------------------------------------------------

    def build(self, scene: Scene, goal_pos: np.ndarray) -> None:
        """Create the static bodies, one parked body per listed moving obstacle, the markers."""
        c = self._physics.client_id
        ids, radii, static_pos = [], [], []
        for o in scene.static:
            body, radius = self._static_body(o)
            ids.append(body)
            radii.append(radius)
            static_pos.append(o.position)
        self._pool = []
        for d in scene.dynamic:
            col = pb.createCollisionShape(pb.GEOM_SPHERE, radius=d.radius_m, physicsClientId=c)
            vis = pb.createVisualShape(
                pb.GEOM_SPHERE, radius=d.radius_m, rgbaColor=DYNAMIC_RGBA, physicsClientId=c
            )
            self._pool.append(pb.createMultiBody(0.0, col, vis, PARK_M, physicsClientId=c))
        self._build_markers(scene, goal_pos)
        self._static_ids = ids
        self._static_radii = radii
        self.static_pos = np.array(static_pos).reshape(-1, 3)

    def _static_body(self, o: StaticObstacle) -> tuple[int, float]:
        """One static box or cylinder; its body id and bounding-sphere radius, m."""
        c = self._physics.client_id
        if o.shape == "box":
            half = o.half_extents_m.tolist()
            col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=c)
            vis = pb.createVisualShape(
                pb.GEOM_BOX, halfExtents=half, rgbaColor=STATIC_RGBA, physicsClientId=c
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
        body = pb.createMultiBody(0.0, col, vis, o.position.tolist(), orn, physicsClientId=c)
        return body, radius

    def _build_markers(self, scene: Scene, goal_pos: np.ndarray) -> None:
        """The visual-only goal marker and conveyor strips: no collision shape, no contacts."""
        c = self._physics.client_id
        goal_vis = pb.createVisualShape(
            pb.GEOM_SPHERE, radius=GOAL_MARKER_RADIUS_M, rgbaColor=GOAL_RGBA, physicsClientId=c
        )
        self._goal_marker = pb.createMultiBody(
            0.0, -1, goal_vis, goal_pos.tolist(), physicsClientId=c
        )
        for belt in scene.belts:  # the parts on a belt are the obstacles
            for a, b in itertools.pairwise(belt):
                d = b - a
                half = [float(np.linalg.norm(d[:2])) / 2 + 0.06, 0.06, 0.004]
                vis = pb.createVisualShape(
                    pb.GEOM_BOX, halfExtents=half, rgbaColor=BELT_RGBA, physicsClientId=c
                )
                orn = pb.getQuaternionFromEuler([0.0, 0.0, math.atan2(d[1], d[0])])
                pb.createMultiBody(0.0, -1, vis, ((a + b) / 2).tolist(), orn, physicsClientId=c)

    def activate(self, scene: Scene, task: Task) -> None:
        """Place the task's active moving obstacles, park the others, move the goal marker."""
        c = self._physics.client_id
        active = {int(i): m for i, m in zip(task.dynamic_index, task.motions, strict=True)}
        dyn_ids = []
        for i, body in enumerate(self._pool):
            pos = active[i].position_tuple if i in active else PARK_M
            pb.resetBasePositionAndOrientation(body, pos, _IDENTITY, physicsClientId=c)
            if i in active:
                dyn_ids.append(body)
        pb.resetBasePositionAndOrientation(
            self._goal_marker, task.goal_pos.tolist(), _IDENTITY, physicsClientId=c
        )
        self.obstacle_ids = self._static_ids + dyn_ids
        radii = self._static_radii + [scene.dynamic[int(i)].radius_m for i in task.dynamic_index]
        self.radii = np.array(radii, dtype=np.float64)
        self.dynamic_mask = np.array([False] * len(scene.static) + [True] * len(task.motions))
        self.dynamic_ids = dyn_ids
        self.index = {b: k for k, b in enumerate(self.obstacle_ids)}
        self.motions = list(task.motions)

    # --- motion -----------------------------------------------------------------

    def aim(self, arm_m: np.ndarray, goal_m: np.ndarray | None = None) -> None:
        """Tell the targeted motion models where the arm (and, at reset, the goal) is."""
        for m in self.motions:
            m.set_targets(goal_m=goal_m, arm_m=arm_m)

    def advance(self, dt: float) -> None:
        """Advance every motion model by ``dt`` s and move its body (each physics step)."""
        c = self._physics.client_id
        for m, b in zip(self.motions, self.dynamic_ids, strict=True):
            m.step(dt)
            pb.resetBasePositionAndOrientation(b, m.position_tuple, _IDENTITY, physicsClientId=c)

    def advance_kinematic(self, dt: float, steps: int) -> None:
        """Advance the motion models ``steps`` times by ``dt`` s, then move the bodies once."""
        c = self._physics.client_id
        for _ in range(steps):
            for m in self.motions:
                m.step(dt)
        for m, b in zip(self.motions, self.dynamic_ids, strict=True):
            pb.resetBasePositionAndOrientation(b, m.position_tuple, _IDENTITY, physicsClientId=c)

    def clone_motion_models(self) -> list[MotionModel]:
        """Privileged: deep copies of the moving obstacles' motion models, for the mpc-oracle only.

        The copies can be stepped ahead without moving the field's bodies.
        """
        return copy.deepcopy(self.motions)

    # --- true state ---------------------------------------------------------------

    def moving_positions(self) -> np.ndarray:
        """True centres of the active moving obstacles, m, shape (M, 3)."""
        return np.array([m.position_tuple for m in self.motions]).reshape(-1, 3)

    def positions(self) -> np.ndarray:
        """True obstacle centres, m, shape (N, 3): static first, then moving."""
        return np.vstack([self.static_pos, self.moving_positions()])

    def velocities(self) -> np.ndarray:
        """True obstacle velocities, m/s, shape (N, 3) (zero for static ones)."""
        dyn = np.array([m.velocity for m in self.motions]).reshape(-1, 3)
        return np.vstack([np.zeros_like(self.static_pos), dyn])

    def position(self, k: int) -> np.ndarray:
        """True centre of obstacle ``k``, m."""
        ns = len(self.static_pos)
        return self.static_pos[k] if k < ns else self.motions[k - ns].position
