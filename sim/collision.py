"""PyBullet's collision truth for the arm: penetrating contacts and closest points.

:class:`Collisions` asks the engine about the arm of a
:class:`~armreflex.sim.arm.UR5Arm` against the table, itself and the bodies of an
:class:`~armreflex.sim.obstacle_field.ObstacleField`. The metrics
(:meth:`World.clearance <armreflex.sim.world.World.clearance>`) and the
collision check (:meth:`World.contacts <armreflex.sim.world.World.contacts>`)
always come from here; the snapshot's analytic clearance of the moving
spheres (:mod:`armreflex.sim.snapshot`) falls back to it where the base might
be nearer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from armreflex.sim.arm import UR5Arm
from armreflex.sim.obstacle_field import ObstacleField
from armreflex.sim.physics import Physics

CLEARANCE_QUERY_M = 2.0
"""``getClosestPoints`` search distance, m: beyond it an obstacle reports this value."""
CONTACT_TOL_M = 1e-4
"""A contact counts when its signed distance is below −this, m."""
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


class Collisions:
    """Contact and distance queries of one world's arm (PyBullet, the collision truth).

    Parameters
    ----------
    physics : Physics
    arm : UR5Arm
    field : ObstacleField
    """

    def __init__(self, physics: Physics, arm: UR5Arm, field: ObstacleField) -> None:
        self._physics, self._arm, self._field = physics, arm, field

    def contacts(self) -> list[Contact]:
        """Penetrating contacts of the arm, as of the last step or collision detection.

        Returns
        -------
        list of Contact
            With obstacles, the table (the base link, which rests on it,
            excluded) and between non-adjacent arm links.
        """
        arm, names = self._arm.body_id, self._arm.link_names
        table, index = self._physics.table_id, self._field.index
        out = []
        for p in self._physics.contact_points(arm):
            dist = p[8]
            if dist > -CONTACT_TOL_M:
                continue
            b, la, lb = p[2], p[3], p[4]
            if b == table:
                if la == -1:
                    continue
                kind, other = "table", "table"
            elif b == arm:
                if frozenset({names.get(la), names.get(lb)}) in SELF_COLLISION_IGNORE:
                    continue
                kind, other = "self", names.get(lb, str(lb))
            elif b in index:
                kind, other = "obstacle", f"obstacle {index[b]}"
            else:
                continue
            out.append(Contact(kind, names.get(la, str(la)), other, float(dist), np.array(p[5])))
        return out

    def closest_points(
        self, k: int, per_link: dict[str, float] | None = None
    ) -> tuple[float, np.ndarray, np.ndarray]:
        """PyBullet's arm–obstacle ``k`` distance and closest points (updates ``per_link``).

        Beyond :data:`CLEARANCE_QUERY_M` the points fall back to the flange and
        the obstacle's centre.
        """
        pts = self._physics.closest_points(
            self._arm.body_id, self._field.obstacle_ids[k], CLEARANCE_QUERY_M
        )
        if not pts:
            return CLEARANCE_QUERY_M, self._arm.flange()[0], self._field.position(k)
        names = self._arm.link_names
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

    def clearance(self) -> Clearance:
        """Arm–obstacle distances now, every obstacle asked of PyBullet (no physics step)."""
        n = len(self._field.obstacle_ids)
        per_obs = np.full(n, CLEARANCE_QUERY_M)
        arm_pts = np.zeros((n, 3))
        obs_pts = np.zeros((n, 3))
        per_link = dict.fromkeys(self._arm.collision_links, CLEARANCE_QUERY_M)
        for k in range(n):
            per_obs[k], arm_pts[k], obs_pts[k] = self.closest_points(k, per_link)
        return Clearance(
            float(per_obs.min()) if n else math.inf, per_link, per_obs, arm_pts, obs_pts
        )
