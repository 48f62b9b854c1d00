"""What a planner may read at one decision: the arm's state and the obstacles as sensed.

:func:`build_snapshot` makes the frozen :class:`WorldState` of
:meth:`World.snapshot <armreflex.sim.world.World.snapshot>`, once per decision: the
flange pose (one PyBullet query), the DH frames and the arm's collision spheres
(computed once), the obstacles as the sensor (:mod:`armreflex.sim.sensor`)
reports them, and the clearance with its closest points. The clearance of the
moving spheres is analytic numpy geometry (:mod:`armreflex.sim.geometry`, within
a few 1e-9 m of PyBullet); static shapes, and a moving sphere the base might be
nearer to, are measured by PyBullet (:class:`~armreflex.sim.collision.Collisions`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from armreflex.sim import geometry
from armreflex.sim import kinematics as kin
from armreflex.sim.arm import UR5Arm
from armreflex.sim.collision import CLEARANCE_QUERY_M
from armreflex.sim.obstacle_field import ObstacleField
from armreflex.sim.sensor import ObstacleSensor

ClosestPoints = Callable[[int], tuple[float, np.ndarray, np.ndarray]]
"""PyBullet's distance and closest arm and obstacle points of obstacle ``k``."""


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
        for v in vars(self).values():  # the fields (a frozen dataclass without slots)
            if isinstance(v, np.ndarray):
                v.setflags(write=False)

    @property
    def min_clearance_m(self) -> float:
        """Smallest arm–obstacle distance, m (``inf`` without obstacles)."""
        return float(self.clearance_m.min()) if len(self.clearance_m) else math.inf


def _moving_clearance(
    a: np.ndarray, b: np.ndarray, pos: np.ndarray, radii: np.ndarray, moving: np.ndarray,
    ee: np.ndarray, closest: ClosestPoints,
    out: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> None:
    """Fill ``out`` (distance, arm points, obstacle points) for the moving spheres ``moving``.

    Analytic against the capsules ``a``–``b``; PyBullet where the base might be nearer.
    """
    dist, arm_pts, obs_pts = out
    centres, r = pos[moving], radii[moving]
    dmin, _, cp, sp = geometry.nearest_capsule_points(a, b, geometry.CAPSULE_RADII_M, centres, r)
    ask = geometry.base_lower_bound(centres, r) <= dmin  # the base might be nearer
    far = dmin > CLEARANCE_QUERY_M
    if not (ask.any() or far.any()):  # the usual case: every one analytic
        dist[moving], arm_pts[moving], obs_pts[moving] = dmin, cp, sp
        return
    far &= ~ask
    near = ~far
    near &= ~ask
    k = moving[near]  # the analytic distance and points
    dist[k], arm_pts[k], obs_pts[k] = dmin[near], cp[near], sp[near]
    k = moving[far]  # beyond the query distance: the flange and the obstacle centre
    arm_pts[k] = ee
    obs_pts[k] = centres[far]
    for k in moving[ask].tolist():  # PyBullet (truth)
        dist[k], arm_pts[k], obs_pts[k] = closest(k)


def build_snapshot(arm: UR5Arm, field: ObstacleField, sensor: ObstacleSensor,
                   closest: ClosestPoints, time_s: float, goal_pos: np.ndarray) -> WorldState:
    """The frozen state of this decision (see the module docstring).

    Parameters
    ----------
    arm : UR5Arm
        Joint state and flange pose.
    field : ObstacleField
        Radii, the dynamic mask and the static centres (static obstacles are not sensed).
    sensor : ObstacleSensor
        The moving obstacles' sensed positions and velocities.
    closest : callable
        PyBullet's closest points of obstacle ``k``
        (:meth:`~armreflex.sim.collision.Collisions.closest_points`).
    time_s : float
        Simulated time, s.
    goal_pos : ndarray (3,)
        The episode's goal, m.

    Returns
    -------
    WorldState
    """
    q = arm.q.copy()
    frames, links = kin.arm_frames(q)  # each joint's cos and sin once
    spheres, sphere_r = kin.spheres_at(links)
    ee, quat = arm.flange()
    # what the sensor reports (np.vstack's values: both are (n, 3) already)
    pos = np.concatenate([field.static_pos, sensor.positions])
    vel = np.concatenate([np.zeros_like(field.static_pos), sensor.velocities])
    radii = field.radii.copy()
    dyn = field.dynamic_mask.copy()
    n = len(pos)
    dist = np.full(n, CLEARANCE_QUERY_M)
    arm_pts, obs_pts = np.zeros((n, 3)), np.zeros((n, 3))
    moving = np.flatnonzero(dyn)
    a, b = geometry.capsule_segments(links)
    table_d, table_arm, table_pt = geometry.table_closest(a, b)
    if len(moving):
        _moving_clearance(a, b, pos, radii, moving, ee, closest, (dist, arm_pts, obs_pts))
    for k in np.flatnonzero(~dyn):
        dist[k], arm_pts[k], obs_pts[k] = closest(int(k))
    return WorldState(
        time_s=time_s, q=q, qd=arm.qd.copy(), ee_pos=ee, ee_quat=quat,
        dh_frames=frames, spheres_m=spheres, sphere_radii_m=sphere_r,
        obstacle_positions=pos, obstacle_velocities=vel,
        obstacle_radii=radii, dynamic_mask=dyn, clearance_m=dist, arm_points_m=arm_pts,
        obstacle_points_m=obs_pts, goal_pos=goal_pos.copy(),
        table_clearance_m=table_d, table_arm_point_m=table_arm, table_point_m=table_pt,
    )
