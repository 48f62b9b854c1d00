"""The PyBullet side of the world: one ``DIRECT`` client, its engine settings and the table.

:class:`Physics` is the only place that connects, resets and steps the
engine. The arm (:mod:`armreflex.sim.arm`) and the obstacle field
(:mod:`armreflex.sim.obstacle_field`) create their bodies on its client;
:class:`~armreflex.sim.world.World` composes the three. DIRECT mode is
deterministic after ``resetSimulation``, and there is one client per world.
"""

from __future__ import annotations

import pybullet as pb
from armreflex.sim.urdf import TABLE_URDF

GRAVITY_MPS2 = 9.81
"""Gravity along −z, m/s²."""


class Physics:
    """One PyBullet ``DIRECT`` client (connected on construction).

    Attributes
    ----------
    table_id : int
        Body id of the table, set by :meth:`rebuild` (-1 before).
    """

    def __init__(self) -> None:
        self._cid = pb.connect(pb.DIRECT)
        self.table_id = -1

    @property
    def client_id(self) -> int:
        """The PyBullet client id (-1 once closed)."""
        return self._cid

    def close(self) -> None:
        """Disconnect the client (idempotent)."""
        if self._cid is not None and self._cid >= 0:
            try:
                pb.disconnect(self._cid)
            except pb.error:
                pass
            self._cid = -1

    def rebuild(self, physics_dt_s: float) -> None:
        """Empty the simulation (``resetSimulation``), set gravity and the step, load the table.

        Parameters
        ----------
        physics_dt_s : float
            Physics step, s.
        """
        c = self._cid
        pb.resetSimulation(physicsClientId=c)
        pb.setGravity(0, 0, -GRAVITY_MPS2, physicsClientId=c)
        pb.setTimeStep(physics_dt_s, physicsClientId=c)
        pb.setPhysicsEngineParameter(deterministicOverlappingPairs=1, physicsClientId=c)
        self.table_id = pb.loadURDF(str(TABLE_URDF), useFixedBase=True, physicsClientId=c)

    def step(self) -> None:
        """One physics step (``stepSimulation``)."""
        pb.stepSimulation(physicsClientId=self._cid)

    def detect_collisions(self) -> None:
        """Refresh the contact points without stepping (``performCollisionDetection``)."""
        pb.performCollisionDetection(physicsClientId=self._cid)

    def contact_points(self, body: int) -> tuple:
        """PyBullet's contact points of ``body`` as of the last step or detection."""
        return pb.getContactPoints(bodyA=body, physicsClientId=self._cid)

    def closest_points(self, body_a: int, body_b: int, distance_m: float) -> tuple:
        """PyBullet's closest points of two bodies within ``distance_m``, m."""
        return pb.getClosestPoints(body_a, body_b, distance_m, physicsClientId=self._cid)
