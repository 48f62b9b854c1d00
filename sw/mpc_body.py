"""The MPC's arm model: batched UR5 forward kinematics and every body point it measures.

:mod:`armreflex.sw.mpc` rolls K candidate policies out over H decisions; every
step needs the forward kinematics of K configurations, and the costs need the
arm's geometry at all K × H of them, in vectorised numpy over leading batch axes:

* :func:`fk_batch`: the DH frames ``T_0 … T_6`` of N configurations at once
  (the products of :func:`armreflex.sim.kinematics.dh_frames`), the flange
  position and its position Jacobian;
* :class:`ArmBody`: every point the MPC measures, fixed in a link and placed
  by one small matrix product per link: the interlock's 12 collision spheres
  (:func:`armreflex.sim.kinematics.arm_spheres`), the ends of the URDF capsules
  (:data:`armreflex.sim.kinematics.LINK_CAPSULES`: exact distances to the
  moving spheres, the table and the other links), and a finer chain of spheres
  along each capsule axis for the static shapes (the interlock's spheres are
  up to 3.3 cm larger than the upper arm's capsule; beside a cage post that is
  the difference between a free goal and a blocked one).

Points are kept coordinate-major, ``(..., 3, P)``: each coordinate is one
contiguous row, so a distance is a few whole-array operations
(:mod:`armreflex.sw.mpc_geometry`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from armreflex.sim import geometry
from armreflex.sim import kinematics as kin

FINE_SPACING_M = 0.04
"""Largest gap between the centres of the fine spheres along a capsule axis, m."""

@dataclass(frozen=True)
class Kinematics:
    """Forward kinematics of N configurations.

    Attributes
    ----------
    frames : ndarray (7, N, 4, 4)
        DH frames ``T_0 … T_6`` in the base frame, frame-major (``frames[:, n]`` is
        configuration n's :func:`~armreflex.sim.kinematics.dh_frames`).
    ee : ndarray (N, 3)
        Flange position, m, world frame.
    jacobian : ndarray (N, 3, 6)
        Position Jacobian of the flange, m/rad.
    """

    frames: np.ndarray
    ee: np.ndarray
    jacobian: np.ndarray


def _dh_constants() -> tuple[np.ndarray, np.ndarray]:
    """``C_i = Tz(d_i) Tx(a_i) Rx(alpha_i)``, and ``Rz(q_i) C_i = [1, cos q_i, sin q_i] · coef_i``.

    Returns ``C`` (6, 4, 4) and ``coef`` (6, 3, 16): the constant, cosine and sine parts of
    each joint's DH matrix, flattened.
    """
    C = np.zeros((6, 4, 4))
    for i in range(6):
        ca, sa = math.cos(kin.DH_ALPHA[i]), math.sin(kin.DH_ALPHA[i])
        C[i] = [[1.0, 0.0, 0.0, kin.DH_A[i]], [0.0, ca, -sa, 0.0],
                [0.0, sa, ca, kin.DH_D[i]], [0.0, 0.0, 0.0, 1.0]]
    rz_c = np.diag([1.0, 1.0, 0.0, 0.0])
    rz_s = np.zeros((4, 4))
    rz_s[0, 1], rz_s[1, 0] = -1.0, 1.0
    rz_0 = np.diag([0.0, 0.0, 1.0, 1.0])
    coef = np.stack([(rz_0 @ C).reshape(6, 16), (rz_c @ C).reshape(6, 16),
                     (rz_s @ C).reshape(6, 16)], axis=1)
    return C, coef


_C, _COEF = _dh_constants()


def fk_batch(q: np.ndarray) -> Kinematics:
    """DH forward kinematics and flange Jacobians of a batch of configurations.

    The products of :func:`armreflex.sim.kinematics.dh_frames`, batched: each joint's
    matrix is one small matrix product of ``[1, cos q, sin q]``, and the chain is five
    batched 4 × 4 products.

    Parameters
    ----------
    q : ndarray (N, 6)
        Joint angles, rad.

    Returns
    -------
    Kinematics
    """
    q = np.asarray(q, dtype=np.float64).reshape(-1, 6)
    n = len(q)
    feats = np.empty((6, n, 3))
    feats[:, :, 0] = 1.0
    np.cos(q.T, out=feats[:, :, 1])
    np.sin(q.T, out=feats[:, :, 2])
    A = np.matmul(feats, _COEF).reshape(6, n, 4, 4)
    T = np.empty((7, n, 4, 4))
    T[0] = np.eye(4)
    T[1] = A[0]
    for i in range(1, 6):
        np.matmul(T[i], A[i], out=T[i + 1])
    pe = T[6, :, :3, 3]
    z = T[:6, :, :3, 2]
    r = pe - T[:6, :, :3, 3]  # (6, n, 3)
    jac = np.empty((3, 6, n))  # column i: z_i × (p_e − o_i)
    jac[0] = z[..., 1] * r[..., 2] - z[..., 2] * r[..., 1]
    jac[1] = z[..., 2] * r[..., 0] - z[..., 0] * r[..., 2]
    jac[2] = z[..., 0] * r[..., 1] - z[..., 1] * r[..., 0]
    return Kinematics(T, pe + kin.BASE_POSITION_WORLD, jac.transpose(2, 0, 1))


def damped_pinv_step(jacobian: np.ndarray, step_m: np.ndarray, damping_m: float) -> np.ndarray:
    """Joint steps ``Jᵀ (J Jᵀ + λ² I)⁻¹ x`` for a batch (the APF step's attraction mapping).

    Parameters
    ----------
    jacobian : ndarray (N, 3, 6)
    step_m : ndarray (N, 3)
        Cartesian steps of the flange, m.
    damping_m : float
        λ, m.

    Returns
    -------
    ndarray (N, 6), rad.
    """
    Jt = jacobian.transpose(0, 2, 1)
    JJt = jacobian @ Jt
    JJt[:, [0, 1, 2], [0, 1, 2]] += damping_m * damping_m
    return (Jt @ np.linalg.solve(JJt, step_m[..., None]))[..., 0]


def _interlock_sphere_locals() -> np.ndarray:
    """The interlock spheres' centres in their URDF link frames, from the public kinematics."""
    q = np.array([0.3, -1.1, 0.9, -0.7, 0.5, 0.2])
    F = kin.link_frames(q)[kin.SPHERE_LINKS]
    centres, _ = kin.arm_spheres(q)
    return np.einsum("sji,sj->si", F[:, :3, :3], centres - kin.BASE_POSITION_WORLD - F[:, :3, 3])


class ArmBody:
    """Every arm point the MPC measures, fixed in its link (see the module docstring).

    Parameters
    ----------
    spacing_m : float
        Largest gap between fine spheres along a capsule axis, m.
    with_fine : bool
        Place the fine spheres too (only scenes with static shapes need them).
    with_spheres : bool
        Place the interlock's spheres too (the APF step needs them, the costs do not).

    Attributes
    ----------
    spheres, capsule_a, capsule_b, fine : ndarray of int
        Where :meth:`place`'s output holds the interlock's spheres
        (:data:`~armreflex.sim.kinematics.N_SPHERES`), the two ends of each capsule
        (:data:`~armreflex.sim.kinematics.LINK_CAPSULES`, one per link, in link
        order) and the fine spheres.
    fine_radii_m : ndarray (F,)
    capsule_radii_m : ndarray (C,)
    table_ends : ndarray of bool (C, 2)
        Capsule ends whose height depends on the joints (the table check's).
    """

    def __init__(self, spacing_m: float = FINE_SPACING_M, with_fine: bool = True,
                 with_spheres: bool = True) -> None:
        caps = kin.LINK_CAPSULES
        links: list[int] = [int(j) for j in kin.SPHERE_LINKS] if with_spheres else []
        local: list[np.ndarray] = list(_interlock_sphere_locals()) if with_spheres else []
        n_s, n_c = len(local), len(caps)
        links += [c.link for c in caps] * 2
        local += [np.array(c.p0) for c in caps] + [np.array(c.p1) for c in caps]
        fine_r = []
        for c in caps if with_fine else ():
            p0, p1 = np.array(c.p0), np.array(c.p1)
            length = float(np.linalg.norm(p1 - p0))
            n = max(2, math.ceil(length / spacing_m) + 1)
            for t in np.linspace(0.0, 1.0, n):
                links.append(c.link)
                local.append(p0 + t * (p1 - p0))
                fine_r.append(math.sqrt(c.radius**2 + (length / (n - 1) / 2) ** 2))
        link = np.array(links, dtype=np.int64)
        groups = [np.flatnonzero(link == j) for j in range(6)]
        # place() returns the points grouped by link; where each input point lands:
        where = np.empty(len(link), dtype=np.int64)
        where[np.concatenate(groups)] = np.arange(len(link))
        self.spheres = where[:n_s]
        self.capsule_a = where[n_s: n_s + n_c]
        self.capsule_b = where[n_s + n_c: n_s + 2 * n_c]
        self.fine = where[n_s + 2 * n_c:]
        self.fine_radii_m = np.array(fine_r)
        self.capsule_radii_m = geometry.CAPSULE_RADII_M.copy()
        # a point of link j in DH frame j+1: link frame j = T_j Rz(q_j) = T_{j+1} C_j^-1
        homog = np.c_[np.array(local), np.ones(len(local))]
        inv_c = np.linalg.inv(_C)
        self._locals = [inv_c[j] @ homog[g].T for j, g in enumerate(groups)]
        self._offsets = np.cumsum([0] + [len(g) for g in groups])
        # the capsule ends in their DH frames (one capsule per link), for capsule_ends()
        ends = [np.c_[np.array([c.p0 for c in caps]), np.ones(n_c)],
                np.c_[np.array([c.p1 for c in caps]), np.ones(n_c)]]
        self._ends = [np.einsum("jik,jk->ji", inv_c, e)[:, :, None, None] for e in ends]
        # the interlock's spheres lie on the capsule axes: sphere s at a + t (b - a)
        on, at = [], []
        for c, cap in enumerate(caps):
            n = cap.n_spheres
            ts = [0.5] if n == 1 else [i / (n - 1) for i in range(n)]
            on += [c] * len(ts)
            at += ts
        self._sphere_capsule = np.array(on, dtype=np.int64)
        self._sphere_t = np.array(at)
        mid = [np.array(caps[c].p0) + t * (np.array(caps[c].p1) - np.array(caps[c].p0))
               for c, t in zip(on, at, strict=True)]
        self._sphere_frame = np.array([caps[c].link + 1 for c in on], dtype=np.int64)
        self._sphere_local = np.stack([inv_c[caps[c].link] @ np.r_[m, 1.0]
                                       for c, m in zip(on, mid, strict=True)], axis=1)[
            :, :, None, None]
        self.capsule_len2_m2 = np.array([float(np.sum((np.array(c.p1) - np.array(c.p0)) ** 2))
                                         for c in caps])
        self.table_ends = self._table_ends()
        self.table_end_radii_m = np.broadcast_to(self.capsule_radii_m[:, None],
                                                 self.table_ends.shape)[self.table_ends]

    @property
    def n_points(self) -> int:
        """P, the points :meth:`place` returns per configuration."""
        return int(self._offsets[-1])

    def place(self, frames: np.ndarray) -> np.ndarray:
        """World positions of the points at configurations given by their DH frames, m.

        Parameters
        ----------
        frames : ndarray (7, N, 4, 4)
            :attr:`Kinematics.frames`.

        Returns
        -------
        ndarray (N, 3, P), coordinate-major.
        """
        out = np.empty((frames.shape[1], 3, self.n_points))
        o = self._offsets
        for j, loc in enumerate(self._locals):
            if o[j + 1] > o[j]:
                np.matmul(frames[j + 1, :, :3, :], loc, out=out[:, :, o[j]: o[j + 1]])
        out += kin.BASE_POSITION_WORLD[:, None]
        return out

    def capsule_ends(self, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The two ends of every capsule's axis at configurations given by their DH frames, m.

        The same points as :meth:`place`'s ``capsule_a`` and ``capsule_b``, by four
        whole-array products per end (cheaper than placing them one link at a time).

        Parameters
        ----------
        frames : ndarray (7, N, 4, 4)

        Returns
        -------
        a, b : ndarray (N, 3, C), coordinate-major.
        """
        F = frames[1:, :, :3, :]  # the DH frame after each link: (6, N, 3, 4)
        out = []
        for loc in self._ends:  # (6, 4, 1, 1)
            p = F[..., 3] + kin.BASE_POSITION_WORLD
            p += F[..., 0] * loc[:, 0]
            p += F[..., 1] * loc[:, 1]
            p += F[..., 2] * loc[:, 2]
            out.append(np.ascontiguousarray(p.transpose(1, 2, 0)))
        return out[0], out[1]

    def sphere_centres(self, frames: np.ndarray) -> np.ndarray:
        """The interlock's sphere centres straight from the DH frames, m, (S, N, 3).

        Parameters
        ----------
        frames : ndarray (7, N, 4, 4)
        """
        F = frames[self._sphere_frame, :, :3, :]  # (S, N, 3, 4)
        loc = self._sphere_local  # (4, S, 1, 1)
        out = F[..., 3] + kin.BASE_POSITION_WORLD
        out += F[..., 0] * loc[0]
        out += F[..., 1] * loc[1]
        out += F[..., 2] * loc[2]
        return out

    def spheres_on_axes(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """The interlock's sphere centres from the capsule ends (they lie on the axes), m.

        Parameters
        ----------
        a, b : ndarray (..., 3, C)
            :meth:`capsule_ends`.

        Returns
        -------
        ndarray (..., 3, S): the centres of :func:`armreflex.sim.kinematics.arm_spheres`.
        """
        c = self._sphere_capsule
        return a[..., c] + self._sphere_t * (b[..., c] - a[..., c])

    def _table_ends(self) -> np.ndarray:
        q = np.array([[0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0, 1.0, 1.0, 1.0, 1.0, 0.0]])
        z = self.place(fk_batch(q).frames)[:, 2]
        moved = np.abs(z[1] - z[0]) > 1e-6
        return np.stack([moved[self.capsule_a], moved[self.capsule_b]], axis=1)
