"""UR5 kinematics in numpy: DH forward kinematics, Jacobian, collision spheres, IK.

This module is the one numeric description of the UR5 used outside PyBullet.
The URDF (``sim/assets/ur5.urdf``) is generated from the constants here by
:mod:`armreflex.sim.urdf`, so both agree by construction; a test checks
PyBullet's flange pose against :func:`fk_dh`.

Frames
------
* **World frame**: origin on the table top, z up. The table top is the plane
  ``z = TABLE_TOP_Z`` (= 0).
* **Base frame**: the UR5's DH frame 0 (z along joint 1, at the bottom of the
  base flange). It sits at ``BASE_POSITION_WORLD`` in the world with no
  rotation. Today that offset is zero, so both frames coincide, but code that
  mixes them must still go through :func:`base_to_world`.
* **Flange frame**: DH frame 6, z out of the tool flange. The ``tool0`` frame
  of the URDF coincides with it (no tool is mounted); the end effector (EE) is
  the flange origin.

DH convention (standard, Craig's "distal"): ``T_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``.

URDF link frame ``j`` (1…6) is ``T_{j-1} Rz(q_j)``: the DH frame of the
joint's axis, rotating with the joint. The capsules of :data:`LINK_CAPSULES`
are expressed in those frames.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# --- Universal Robots' published UR5 parameters (DESIGN.md) -------------------
DH_D = np.array([0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823])
DH_A = np.array([0.0, -0.425, -0.39225, 0.0, 0.0, 0.0])
DH_ALPHA = np.array([math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0])

JOINT_NAMES = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
LINK_NAMES = (
    "shoulder_link",
    "upper_arm_link",
    "forearm_link",
    "wrist_1_link",
    "wrist_2_link",
    "wrist_3_link",
)
JOINT_UPPER = np.array([2 * math.pi, 2 * math.pi, math.pi, 2 * math.pi, 2 * math.pi, 2 * math.pi])
JOINT_LOWER = -JOINT_UPPER
VELOCITY_LIMIT_RADPS = np.full(6, math.pi)
EFFORT_LIMIT_NM = np.array([150.0, 150.0, 150.0, 28.0, 28.0, 28.0])
LINK_MASS_KG = np.array([3.7, 8.393, 2.33, 1.219, 1.219, 0.1879])
# Centres of mass in DH frame i (Universal Robots' "DH parameters for
# calculations of kinematics and dynamics", UR5 column).
LINK_COM_DH = np.array(
    [
        [0.0, -0.02561, 0.00193],
        [0.2125, 0.0, 0.11336],
        [0.15, 0.0, 0.0265],
        [0.0, -0.0018, 0.01634],
        [0.0, 0.0018, 0.01634],
        [0.0, 0.0, -0.001159],
    ]
)

# A comfortable pose: flange in front of the robot (+x), elbow up.
HOME_Q = np.array([math.pi, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0])

# --- Mounting ---------------------------------------------------------------
TABLE_TOP_Z = 0.0
BASE_POSITION_WORLD = np.array([0.0, 0.0, TABLE_TOP_Z])

# Physical lateral offsets along the (parallel) joint 2/3/4 axes: shoulder
# 0.13585 m out, elbow 0.1197 m back, wrist 1 0.093 m out; their sum is d4.
_SHOULDER_OFFSET = 0.13585
_FOREARM_OFFSET = 0.13585 - 0.1197


@dataclass(frozen=True)
class Capsule:
    """A collision capsule in a URDF link frame.

    Parameters
    ----------
    link : int
        Index into :data:`LINK_NAMES` (0 = shoulder_link … 5 = wrist_3_link).
    p0, p1 : tuple of float
        Segment end points in the link frame, m.
    radius : float
        Capsule radius, m.
    n_spheres : int
        Spheres used for this capsule by :func:`arm_spheres`.
    """

    link: int
    p0: tuple[float, float, float]
    p1: tuple[float, float, float]
    radius: float
    n_spheres: int


LINK_CAPSULES: tuple[Capsule, ...] = (
    # shoulder housing along joint 2's axis (−y of link frame 1)
    Capsule(0, (0.0, 0.0, DH_D[0]), (0.0, -0.07, DH_D[0]), 0.065, 1),
    # upper arm along x of link frame 2, offset along the joint axis; its
    # cap and the forearm's close the elbow (their axes are 0.12 m apart)
    Capsule(1, (0.0, 0.0, _SHOULDER_OFFSET), (DH_A[1], 0.0, _SHOULDER_OFFSET), 0.06, 4),
    # forearm tube
    Capsule(2, (0.0, 0.0, _FOREARM_OFFSET), (DH_A[2], 0.0, _FOREARM_OFFSET), 0.05, 4),
    # wrist 1 housing along joint 4's axis
    Capsule(3, (0.0, 0.0, 0.035), (0.0, 0.0, DH_D[3]), 0.045, 1),
    # wrist 2 housing along joint 5's axis
    Capsule(4, (0.0, 0.0, 0.02), (0.0, 0.0, DH_D[4] - 0.02), 0.045, 1),
    # wrist 3 and flange along joint 6's axis
    Capsule(5, (0.0, 0.0, 0.0), (0.0, 0.0, DH_D[5] - 0.035), 0.04, 1),
)
BASE_RADIUS_M = 0.075
BASE_HEIGHT_M = 0.07


def _dh(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    ct, st = math.cos(theta), math.sin(theta)
    ca, sa = math.cos(alpha), math.sin(alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


_CROSS_1 = np.array([1, 2, 0])
_CROSS_2 = np.array([2, 0, 1])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of (…, 3) arrays, same operations (bit for bit), without its axis handling.

    Component k is ``a[k+1] b[k+2] − a[k+2] b[k+1]`` (indices mod 3), as two
    gathers per operand and one product each.
    """
    return (a.take(_CROSS_1, axis=-1) * b.take(_CROSS_2, axis=-1)
            - a.take(_CROSS_2, axis=-1) * b.take(_CROSS_1, axis=-1))


def _rz(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s, 0.0, 0.0], [s, c, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0, 0, 0, 1.0]])


_DH_CONST = [(float(DH_D[i]), float(DH_A[i]), math.cos(DH_ALPHA[i]), math.sin(DH_ALPHA[i]))
             for i in range(6)]
_EYE4 = np.eye(4)


def _trig(qs: list[float]) -> tuple[list[float], list[float]]:
    """``cos`` and ``sin`` of each joint angle, by libm (``math``), not numpy's SIMD loops."""
    return [math.cos(t) for t in qs], [math.sin(t) for t in qs]


def _dh_all(qs: list[float], trig: tuple[list[float], list[float]] | None = None) -> np.ndarray:
    """The six :func:`_dh` matrices at once (one array build; the same values).

    ``trig``: :func:`_trig` of ``qs``, when the caller already has it.
    """
    cos, sin = _trig(qs) if trig is None else trig
    flat: list[float] = []
    for ct, st, (d, a, ca, sa) in zip(cos, sin, _DH_CONST, strict=True):
        flat += (ct, -st * ca, st * sa, a * ct, st, ct * ca, -ct * sa, a * st,
                 0.0, sa, ca, d, 0.0, 0.0, 0.0, 1.0)
    return np.array(flat).reshape(6, 4, 4)


def _chain(A: np.ndarray) -> np.ndarray:
    """``T_0 … T_6`` from the six DH matrices: ``T_{i+1} = T_i A_i``, each product into place."""
    frames = np.empty((7, 4, 4))
    frames[0] = _EYE4
    matmul = np.matmul
    for i in range(6):
        matmul(frames[i], A[i], out=frames[i + 1])
    return frames


def dh_frames(q: np.ndarray) -> np.ndarray:
    """All DH frames ``T_0 … T_6`` in the base frame.

    Parameters
    ----------
    q : ndarray, shape (6,)
        Joint angles, rad.

    Returns
    -------
    ndarray, shape (7, 4, 4)
        ``T_0`` (identity) to ``T_6`` (flange).
    """
    q = np.asarray(q, dtype=np.float64).reshape(6)
    return _chain(_dh_all(q.tolist()))


def _link_frames(frames: np.ndarray, trig: tuple[list[float], list[float]]) -> np.ndarray:
    """:func:`link_frames` from the DH frames and the joints' :func:`_trig`."""
    flat: list[float] = []
    for c, s in zip(*trig, strict=True):
        flat += (c, -s, 0.0, 0.0, s, c, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    return frames[:6] @ np.array(flat).reshape(6, 4, 4)


def link_frames(q: np.ndarray, frames: np.ndarray | None = None) -> np.ndarray:
    """URDF link frames ``T_{j-1} Rz(q_j)`` of the six moving links, base frame.

    Parameters
    ----------
    q : ndarray, shape (6,)
        Joint angles, rad.
    frames : ndarray, shape (7, 4, 4), optional
        :func:`dh_frames` at ``q``, when the caller already has them.

    Returns
    -------
    ndarray, shape (6, 4, 4)
    """
    q = np.asarray(q, dtype=np.float64).reshape(6)
    trig = _trig(q.tolist())
    T = _chain(_dh_all(q.tolist(), trig)) if frames is None else frames
    return _link_frames(T, trig)


def arm_frames(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`dh_frames` and :func:`link_frames` at ``q``, each joint's cosine and sine taken once.

    Parameters
    ----------
    q : ndarray, shape (6,)
        Joint angles, rad.

    Returns
    -------
    frames : ndarray, shape (7, 4, 4)
        ``dh_frames(q)``, bit for bit.
    links : ndarray, shape (6, 4, 4)
        ``link_frames(q, frames)``, bit for bit.
    """
    qs = np.asarray(q, dtype=np.float64).reshape(6).tolist()
    trig = _trig(qs)
    frames = _chain(_dh_all(qs, trig))
    return frames, _link_frames(frames, trig)


def fk_dh(q: np.ndarray) -> np.ndarray:
    """Flange pose in the robot base frame.

    Parameters
    ----------
    q : ndarray, shape (6,)
        Joint angles, rad.

    Returns
    -------
    ndarray, shape (4, 4)
        Homogeneous transform base → flange (m).
    """
    q = np.asarray(q, dtype=np.float64).reshape(6)
    T = np.eye(4)
    for i in range(6):
        T = T @ _dh(q[i], DH_D[i], DH_A[i], DH_ALPHA[i])
    return T


def base_to_world(p_base: np.ndarray) -> np.ndarray:
    """Map base-frame points (…, 3) to the world frame (pure translation)."""
    return np.asarray(p_base, dtype=np.float64) + BASE_POSITION_WORLD


def ee_position(q: np.ndarray) -> np.ndarray:
    """End-effector (flange) position in the **world** frame, m, shape (3,)."""
    return base_to_world(fk_dh(q)[:3, 3])


def position_jacobian(q: np.ndarray, frames: np.ndarray | None = None) -> np.ndarray:
    """Analytic position Jacobian of the flange origin, d p / d q.

    The base and world frames differ by a translation only, so the Jacobian
    is the same in both.

    Parameters
    ----------
    q : ndarray, shape (6,)
        Joint angles, rad.
    frames : ndarray, shape (7, 4, 4), optional
        :func:`dh_frames` at ``q``, when the caller already has them.

    Returns
    -------
    ndarray, shape (3, 6)
        m/rad; column i is ``z_{i-1} × (p_e − p_{i-1})``.
    """
    T = dh_frames(q) if frames is None else frames
    pe = T[6, :3, 3]
    z = T[:6, :3, 2]
    p = T[:6, :3, 3]
    return _cross(z, pe - p).T


def point_jacobians(
    q: np.ndarray, points: np.ndarray, links: np.ndarray, frames: np.ndarray | None = None
) -> np.ndarray:
    """Position Jacobians of points rigidly attached to arm links.

    Parameters
    ----------
    q : ndarray, shape (6,)
        Joint angles, rad.
    points : ndarray, shape (P, 3)
        Point positions at ``q``, world frame, m.
    links : ndarray of int, shape (P,)
        Index (0–5, :data:`LINK_NAMES`) of the link carrying each point.
    frames : ndarray, shape (7, 4, 4), optional
        :func:`dh_frames` at ``q``, when the caller already has them.

    Returns
    -------
    ndarray, shape (P, 3, 6)
        m/rad; column i is ``z_i × (p − o_i)`` for the joints i ≤ link that move
        the point, zero for the others.
    """
    T = dh_frames(q) if frames is None else frames
    z = T[:6, :3, 2]
    o = base_to_world(T[:6, :3, 3])
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    cols = _cross(z[None, :, :], p[:, None, :] - o[None, :, :])  # (P, 6, 3)
    moving = np.arange(6)[None, :] <= np.asarray(links).reshape(-1, 1)
    return np.transpose(cols * moving[:, :, None], (0, 2, 1))


def _sphere_layout() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    links, local, radii = [], [], []
    for cap in LINK_CAPSULES:
        p0, p1 = np.array(cap.p0), np.array(cap.p1)
        n = cap.n_spheres
        length = float(np.linalg.norm(p1 - p0))
        if n == 1:  # one sphere at the middle containing the whole capsule
            ts, r_s = [0.5], length / 2 + cap.radius
        else:  # n spheres from end to end, spacing h: r_s = sqrt(r^2 + (h/2)^2)
            ts = [k / (n - 1) for k in range(n)]
            r_s = math.sqrt(cap.radius**2 + (length / (2 * (n - 1))) ** 2)
        for t in ts:
            links.append(cap.link)
            local.append(p0 + t * (p1 - p0))
            radii.append(r_s)
    return np.array(links), np.array(local), np.array(radii)


SPHERE_LINKS, _SPHERE_LOCAL, SPHERE_RADII_M = _sphere_layout()
N_SPHERES: int = len(SPHERE_RADII_M)


def arm_spheres(
    q: np.ndarray, frames: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Collision-sphere model of the moving arm, world frame.

    Each capsule of :data:`LINK_CAPSULES` is covered by ``n_spheres``
    spheres: one at its middle of radius ``length/2 + r``, or ``n`` spread
    from end to end (spacing ``h``) of radius ``sqrt(r² + (h/2)²)``. Either
    way the spheres contain the capsule, so a sphere distance is a lower
    bound of the URDF's collision distance. The fixed base is not included
    (it never moves and scenes keep obstacles away from it).

    Parameters
    ----------
    q : ndarray, shape (6,)
        Joint angles, rad.
    frames : ndarray, shape (7, 4, 4), optional
        :func:`dh_frames` at ``q``, when the caller already has them.

    Returns
    -------
    centres : ndarray, shape (S, 3)
        Sphere centres, m, world frame (``S = N_SPHERES``).
    radii : ndarray, shape (S,)
        Sphere radii, m (constant; a copy of :data:`SPHERE_RADII_M`).
    """
    return spheres_at(link_frames(q, frames))


def spheres_at(link_frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`arm_spheres` from the :func:`link_frames` (6, 4, 4) the caller already has."""
    F = link_frames
    R = F[SPHERE_LINKS, :3, :3]
    t = F[SPHERE_LINKS, :3, 3]
    centres = np.einsum("sij,sj->si", R, _SPHERE_LOCAL) + t
    return base_to_world(centres), SPHERE_RADII_M.copy()


def ik_position(
    target_xyz: np.ndarray,
    q0: np.ndarray | None = None,
    rng: np.random.Generator | None = None,
    *,
    tol_m: float = 1e-3,
    max_iters: int = 100,
    restarts: int = 10,
    damping: float = 0.05,
    q_range: np.ndarray | None = None,
) -> np.ndarray | None:
    """Position-only inverse kinematics by damped least squares with restarts.

    The orientation of the flange is free. The first attempt starts from
    ``q0``; each restart starts from a random configuration drawn from
    ``rng`` inside ``q_range`` (default: the joint limits, the elbow kept
    away from its singular stretched pose). Iterates are clipped to the joint
    limits.

    Parameters
    ----------
    target_xyz : ndarray, shape (3,)
        Target flange position, m, world frame.
    q0 : ndarray, shape (6,), optional
        Initial guess, rad (default: a comfortable "home" pose).
    rng : numpy.random.Generator, optional
        Source of restart configurations (default: ``default_rng(0)``, so the
        result is deterministic).
    tol_m : float
        Position tolerance, m.
    max_iters : int
        DLS iterations per attempt.
    restarts : int
        Random restarts after the first attempt.
    damping : float
        DLS damping λ, m.
    q_range : ndarray, shape (2, 6), optional
        Lower and upper bounds for restart samples, rad.

    Returns
    -------
    ndarray, shape (6,) or None
        A joint configuration within the limits whose flange is within
        ``tol_m`` of the target, or ``None`` if none was found.
    """
    target = np.asarray(target_xyz, dtype=np.float64).reshape(3)
    if not np.all(np.isfinite(target)):
        raise ValueError(f"ik_position: target_xyz must be finite, got {target.tolist()}")
    rng = np.random.default_rng(0) if rng is None else rng
    if q_range is None:
        q_range = np.array(
            [
                [-math.pi, -math.pi, -2.8, -math.pi, -math.pi, -math.pi],
                [math.pi, 0.0, 2.8, math.pi, math.pi, math.pi],
            ]
        )
    q = HOME_Q.copy() if q0 is None else np.asarray(q0, dtype=np.float64).reshape(6).copy()
    lam2 = damping**2
    for attempt in range(restarts + 1):
        if attempt > 0:
            q = rng.uniform(q_range[0], q_range[1])
        for _ in range(max_iters):
            err = target - ee_position(q)
            if float(err @ err) <= tol_m * tol_m:
                return q
            J = position_jacobian(q)
            dq = J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(3), err)
            step = float(np.max(np.abs(dq)))
            if step > 0.5:  # keep each update in the linear regime
                dq *= 0.5 / step
            q = np.clip(q + dq, JOINT_LOWER, JOINT_UPPER)
        err = target - ee_position(q)
        if float(err @ err) <= tol_m * tol_m:
            return q
    return None


# A comfortable pose: flange in front of the robot, elbow up.
HOME_Q = np.array([0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0])


ik = ik_position
"""Alias of :func:`ik_position` (the name used in docs/ARCHITECTURE.md)."""
