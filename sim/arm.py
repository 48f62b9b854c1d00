"""The UR5 body in PyBullet: joint state, flange pose, collision spheres, joint stepping.

:class:`UR5Arm` loads ``assets/ur5.urdf`` on a :class:`~armreflex.sim.physics.Physics`
client and moves its six joints, in one of the two modes of
:mod:`armreflex.sim.world`:

* dynamic: :meth:`UR5Arm.drive` commands one physics step of POSITION_CONTROL
  along the decision's ramp (velocity and effort limits of the UR5), and
  :meth:`UR5Arm.read_joints` reads the joints back after the step, with the
  motor torque for the energy integral;
* kinematic: :meth:`UR5Arm.move_kinematic` sets the joints to the target with
  ``resetJointStatesMultiDof`` and returns the inverse-dynamics torque estimate.

The world keeps the order of the PyBullet calls (an episode is a pure
function of scene, seed and actions).
"""

from __future__ import annotations

import numpy as np
import pybullet as pb
from armreflex.sim import kinematics as kin
from armreflex.sim.physics import Physics
from armreflex.sim.urdf import UR5_URDF

ARM_JOINTS = list(range(6))
FLANGE_LINK = 6


class UR5Arm:
    """The UR5 of one :class:`~armreflex.sim.physics.Physics` client.

    Parameters
    ----------
    physics : Physics
        The client the arm lives on; :meth:`load` creates the body after each rebuild.

    Attributes
    ----------
    body_id : int
        PyBullet body id (-1 before :meth:`load`).
    link_names : dict
        Link index → name (``-1`` is ``base_link``).
    collision_links : list of str
        Names of the links with a collision shape.
    """

    def __init__(self, physics: Physics) -> None:
        self._physics = physics
        self.body_id = -1
        self.link_names: dict[int, str] = {}
        self.collision_links: list[str] = []
        self._q = np.zeros(6)
        self._qd = np.zeros(6)
        self._flange_pose: tuple[np.ndarray, np.ndarray] | None = None

    def load(self) -> int:
        """Load the URDF at the base pose (self-collision on); its body id."""
        c = self._physics.client_id
        flags = (
            pb.URDF_USE_INERTIA_FROM_FILE
            | pb.URDF_USE_SELF_COLLISION
            | pb.URDF_USE_SELF_COLLISION_EXCLUDE_PARENT
        )
        self.body_id = pb.loadURDF(
            str(UR5_URDF),
            kin.BASE_POSITION_WORLD.tolist(),
            useFixedBase=True,
            flags=flags,
            physicsClientId=c,
        )
        self.link_names = {-1: "base_link"}
        for i in range(pb.getNumJoints(self.body_id, physicsClientId=c)):
            self.link_names[i] = pb.getJointInfo(self.body_id, i, physicsClientId=c)[12].decode()
        self.collision_links = [
            self.link_names[i]
            for i in self.link_names
            if pb.getCollisionShapeData(self.body_id, i, physicsClientId=c)
        ]
        return self.body_id

    # --- joint state -------------------------------------------------------------

    @property
    def q(self) -> np.ndarray:
        """Joint angles, rad, shape (6,) (the arm's own array: copy before changing it)."""
        return self._q

    @property
    def qd(self) -> np.ndarray:
        """Joint velocities, rad/s, shape (6,) (the arm's own array)."""
        return self._qd

    def reset(self, q: np.ndarray, position_control: bool) -> None:
        """Put the joints at ``q`` at rest; hold them there by POSITION_CONTROL (dynamic mode)."""
        c, arm = self._physics.client_id, self.body_id
        self._q = q.copy()
        self._qd = np.zeros(6)
        pb.resetJointStatesMultiDof(
            arm, ARM_JOINTS, [[v] for v in self._q], [[0.0]] * 6, physicsClientId=c
        )
        if position_control:
            for j in ARM_JOINTS:
                pb.setJointMotorControl2(
                    arm,
                    j,
                    pb.POSITION_CONTROL,
                    targetPosition=float(self._q[j]),
                    force=float(kin.EFFORT_LIMIT_NM[j]),
                    maxVelocity=float(kin.VELOCITY_LIMIT_RADPS[j]),
                    physicsClientId=c,
                )
        self.invalidate()

    def invalidate(self) -> None:
        """Forget the cached flange pose (the joints moved)."""
        self._flange_pose = None

    def flange(self) -> tuple[np.ndarray, np.ndarray]:
        """PyBullet's flange position (m) and quaternion (x, y, z, w), fetched once per decision."""
        if self._flange_pose is None:
            st = pb.getLinkState(
                self.body_id,
                FLANGE_LINK,
                computeForwardKinematics=True,
                physicsClientId=self._physics.client_id,
            )
            self._flange_pose = (np.array(st[4]), np.array(st[5]))
        return self._flange_pose[0].copy(), self._flange_pose[1].copy()

    def jacobian(self) -> np.ndarray:
        """Position Jacobian of the flange at the current q, m/rad, shape (3, 6)."""
        return kin.position_jacobian(self._q)

    def spheres(self) -> tuple[np.ndarray, np.ndarray]:
        """Collision spheres at the current q (see :func:`armreflex.sim.kinematics.arm_spheres`)."""
        return kin.arm_spheres(self._q)

    # --- stepping -----------------------------------------------------------------

    def drive(self, setpoint: np.ndarray, velocity: np.ndarray, position_gain: float) -> None:
        """One physics step's POSITION_CONTROL command toward ``setpoint`` (dynamic mode).

        Parameters
        ----------
        setpoint : ndarray (6,)
            This step's point of the decision's ramp, rad.
        velocity : ndarray (6,)
            The ramp's velocity, rad/s (``targetVelocity``).
        position_gain : float
            PyBullet ``positionGain`` (:class:`~armreflex.sim.world.WorldConfig`).
        """
        c, arm = self._physics.client_id, self.body_id
        for j in ARM_JOINTS:
            pb.setJointMotorControl2(
                arm,
                j,
                pb.POSITION_CONTROL,
                targetPosition=float(setpoint[j]),
                targetVelocity=float(velocity[j]),
                force=float(kin.EFFORT_LIMIT_NM[j]),
                positionGain=position_gain,
                velocityGain=1.0,
                maxVelocity=float(kin.VELOCITY_LIMIT_RADPS[j]),
                physicsClientId=c,
            )

    def read_joints(self) -> np.ndarray:
        """Read q and q̇ back after a physics step; the motor torques, N·m (dynamic mode)."""
        c = self._physics.client_id
        states = pb.getJointStates(self.body_id, ARM_JOINTS, physicsClientId=c)
        self._q = np.array([s[0] for s in states])
        self._qd = np.array([s[1] for s in states])
        return np.array([s[3] for s in states])

    def move_kinematic(self, target: np.ndarray, period_s: float,
                       energy: bool) -> np.ndarray | None:
        """Set the joints to ``target`` with velocity Δq / period (kinematic mode).

        Parameters
        ----------
        target : ndarray (6,)
            The decision's joint target, rad.
        period_s : float
            The decision period, s.
        energy : bool
            Compute the inverse-dynamics torque (gravity included) for the energy estimate.

        Returns
        -------
        ndarray (6,) or None
            ``τ = calculateInverseDynamics(q, q̇, q̈)`` at the decision's start, N·m
            (q̈ the decision-rate velocity difference), or None without ``energy``.
        """
        c = self._physics.client_id
        qd = (target - self._q) / period_s
        tau = None
        if energy:
            qdd = (qd - self._qd) / period_s
            tau = np.array(
                pb.calculateInverseDynamics(
                    self.body_id, self._q.tolist(), qd.tolist(), qdd.tolist(), physicsClientId=c
                )
            )
        self._q, self._qd = target, qd
        pb.resetJointStatesMultiDof(
            self.body_id, ARM_JOINTS, [[v] for v in target], [[v] for v in qd], physicsClientId=c
        )
        return tau
