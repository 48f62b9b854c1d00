"""The MPC's world geometry: exact static shapes, their distance grid, and every roll-out distance.

* :class:`StaticShapes`: the scene's boxes (yawed) and vertical cylinders with
  their exact signed distances. Bounding spheres swallow the start and goal
  regions of the cluttered scene (issue 32's probe scored 0 of 40 with them);
* :class:`StaticSDF`: a 1 cm signed-distance grid of those shapes, built once
  per static map, for the roll-outs' many queries;
* :func:`body_distances`: every distance a roll-out step is scored on: the
  capsules to the (predicted) moving spheres, the interlock's spheres to their
  centres, the fine spheres to the static shapes, the capsule ends to the table,
  and the capsules to each other;
* :func:`apf_rows`, :func:`table_rows`: the APF step's inputs at one roll-out
  configuration, so that the floor's policy can be rolled out.

Batches are evaluated in chunks of a few hundred configurations: past about
1 MB a temporary array is fresh memory, and first touches of fresh pages cost
more here than the arithmetic (832 configurations at once took 15 times as long
as four chunks of 208).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, TypeAlias

import numpy as np
from armreflex.sim import geometry
from armreflex.sim import kinematics as kin
from armreflex.sw.mpc_body import ArmBody

SELF_PAIRS = ((0, 2), (0, 3), (0, 4), (0, 5), (1, 3), (1, 4), (1, 5), (2, 5))
"""Capsule (= link) pairs checked for self-collision: not adjacent, and not one of the
world's ignored pairs (:data:`armreflex.sim.world.SELF_COLLISION_IGNORE`: forearm–wrist 2,
wrist 1–wrist 3)."""


class StaticShapes:
    """The scene's static obstacles with their exact shapes (boxes and vertical cylinders).

    Parameters
    ----------
    obstacles : sequence of armreflex.sim.scene.StaticObstacle
        ``world.scene.static``: the static map every planner is given.
    """

    def __init__(self, obstacles: Sequence[Any]) -> None:
        boxes = [o for o in obstacles if o.shape == "box"]
        cyls = [o for o in obstacles if o.shape != "box"]

        def col(values: list, k: int) -> np.ndarray:
            return np.array([v[k] for v in values], dtype=np.float64)

        centres = [np.asarray(o.position, dtype=np.float64) for o in boxes]
        half = [np.asarray(o.half_extents_m, dtype=np.float64) for o in boxes]
        self.box_x, self.box_y, self.box_z = (col(centres, k) for k in range(3))
        self.box_hx, self.box_hy, self.box_hz = (col(half, k) for k in range(3))
        yaw = np.array([o.yaw_rad for o in boxes], dtype=np.float64)
        self.box_cos, self.box_sin = np.cos(yaw), np.sin(yaw)
        centres = [np.asarray(o.position, dtype=np.float64) for o in cyls]
        self.cyl_x, self.cyl_y, self.cyl_z = (col(centres, k) for k in range(3))
        self.cyl_r = np.array([o.radius_m for o in cyls], dtype=np.float64)
        self.cyl_hh = np.array([o.height_m / 2 for o in cyls], dtype=np.float64)

    def __len__(self) -> int:
        return len(self.box_x) + len(self.cyl_x)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper corner of a box holding every shape, m (zeros without shapes)."""
        lo, hi = [], []
        if len(self.box_x):
            r = np.hypot(self.box_hx, self.box_hy)  # any yaw
            c = np.stack([self.box_x, self.box_y, self.box_z], axis=1)
            h = np.stack([r, r, self.box_hz], axis=1)
            lo.append(c - h)
            hi.append(c + h)
        if len(self.cyl_x):
            c = np.stack([self.cyl_x, self.cyl_y, self.cyl_z], axis=1)
            h = np.stack([self.cyl_r, self.cyl_r, self.cyl_hh], axis=1)
            lo.append(c - h)
            hi.append(c + h)
        if not lo:
            return np.zeros(3), np.zeros(3)
        return np.vstack(lo).min(axis=0), np.vstack(hi).max(axis=0)

    def signed_distance(self, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Signed distance of points to every shape, m (negative inside).

        The shape axis comes first, so that the usual reduction over it (the
        nearest shape) runs over whole arrays rather than along a short last axis.

        Parameters
        ----------
        x, y, z : ndarray (...)
            Point coordinates, m.

        Returns
        -------
        ndarray (S, ...): boxes first, then cylinders.
        """
        out = []
        if len(self.box_x):
            tail = (1,) * np.ndim(x)
            bx, by, bz = (v.reshape(-1, *tail) for v in (self.box_x, self.box_y, self.box_z))
            c, s = self.box_cos.reshape(-1, *tail), self.box_sin.reshape(-1, *tail)
            dx, dy = x - bx, y - by
            u = np.abs(c * dx + s * dy) - self.box_hx.reshape(-1, *tail)
            v = np.abs(c * dy - s * dx) - self.box_hy.reshape(-1, *tail)
            w = np.abs(z - bz) - self.box_hz.reshape(-1, *tail)
            inside = np.minimum(np.maximum(np.maximum(u, v), w), 0.0)
            np.maximum(u, 0.0, out=u)
            np.maximum(v, 0.0, out=v)
            np.maximum(w, 0.0, out=w)
            out.append(np.sqrt(u * u + v * v + w * w) + inside)
        if len(self.cyl_x):
            tail = (1,) * np.ndim(x)
            dx, dy = x - self.cyl_x.reshape(-1, *tail), y - self.cyl_y.reshape(-1, *tail)
            radial = np.sqrt(dx * dx + dy * dy) - self.cyl_r.reshape(-1, *tail)
            axial = np.abs(z - self.cyl_z.reshape(-1, *tail)) - self.cyl_hh.reshape(-1, *tail)
            inside = np.minimum(np.maximum(radial, axial), 0.0)
            np.maximum(radial, 0.0, out=radial)
            np.maximum(axial, 0.0, out=axial)
            out.append(np.sqrt(radial * radial + axial * axial) + inside)
        if not out:
            return np.zeros((0, *np.broadcast_shapes(np.shape(x), np.shape(y), np.shape(z))))
        return np.concatenate(out, axis=0) if len(out) > 1 else out[0]

    def nearest(self, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Signed distance to the nearest shape, m (inf without shapes), shape of ``x``."""
        if not len(self):
            return np.full(np.shape(x), np.inf)
        return self.signed_distance(x, y, z).min(axis=0)

    def closest_points(self, p: np.ndarray) -> np.ndarray:
        """The point of each shape closest to each point (the point itself if inside), m.

        Parameters
        ----------
        p : ndarray (S, 3)
            One point per shape, in :meth:`signed_distance`'s shape order.

        Returns
        -------
        ndarray (S, 3)
        """
        out = np.array(p, dtype=np.float64).reshape(-1, 3)
        nb = len(self.box_x)
        if nb:
            c, s = self.box_cos, self.box_sin
            dx, dy = out[:nb, 0] - self.box_x, out[:nb, 1] - self.box_y
            u = np.clip(c * dx + s * dy, -self.box_hx, self.box_hx)
            v = np.clip(c * dy - s * dx, -self.box_hy, self.box_hy)
            out[:nb, 0] = self.box_x + c * u - s * v
            out[:nb, 1] = self.box_y + s * u + c * v
            out[:nb, 2] = np.clip(out[:nb, 2], self.box_z - self.box_hz, self.box_z + self.box_hz)
        if len(self.cyl_x):
            dx, dy = out[nb:, 0] - self.cyl_x, out[nb:, 1] - self.cyl_y
            scale = np.minimum(1.0, self.cyl_r / np.maximum(np.hypot(dx, dy), 1e-12))
            out[nb:, 0] = self.cyl_x + dx * scale
            out[nb:, 1] = self.cyl_y + dy * scale
            out[nb:, 2] = np.clip(out[nb:, 2], self.cyl_z - self.cyl_hh, self.cyl_z + self.cyl_hh)
        return out


class StaticSDF:
    """A signed-distance grid of the static shapes, for the roll-outs' many queries.

    Built once per static map (a few hundred milliseconds on cluttered) from
    :meth:`StaticShapes.signed_distance` at the cell corners, over the shapes'
    bounding boxes grown by ``reach_m``, and read by trilinear interpolation;
    beyond ``reach_m`` from every shape it reports ``reach_m`` or more.
    Interpolating at ``resolution_m`` = 1 cm is exact on the faces and within
    a few millimetres of the exact distance beside edges and corners (tested);
    the exact shapes themselves are 25 element-wise operations per point and
    shape, a third of the MPC's time per decision on cluttered.

    Parameters
    ----------
    shapes : StaticShapes
    resolution_m : float
        Grid spacing, m.
    reach_m : float
        How far from the shapes the grid reaches, m.
    """

    def __init__(self, shapes: StaticShapes, resolution_m: float = 0.01,
                 reach_m: float = 0.15) -> None:
        self.reach_m = float(reach_m)
        self.resolution_m = float(resolution_m)
        lo, hi = shapes.bounds()
        lo, hi = lo - reach_m, hi + reach_m
        n = np.maximum(np.ceil((hi - lo) / resolution_m).astype(int) + 1, 2)
        self.origin = lo
        self.shape = tuple(int(v) for v in n)
        axes = [lo[k] + resolution_m * np.arange(n[k]) for k in range(3)]
        grid = np.empty(self.shape, dtype=np.float32)
        for i in range(n[0]):  # one x-slab at a time keeps the temporaries small
            y, z = np.meshgrid(axes[1], axes[2], indexing="ij")
            sd = shapes.signed_distance(np.full_like(y, axes[0][i]), y, z)
            grid[i] = np.minimum(sd.min(axis=0), reach_m)
        self._flat = grid.ravel()
        self._strides = np.array([n[1] * n[2], n[2], 1], dtype=np.int64)
        self._corners = np.array([a * self._strides[0] + b * self._strides[1] + c
                                  for a in (0, 1) for b in (0, 1) for c in (0, 1)])

    def __call__(self, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Signed distance to the nearest shape at points, m (capped near ``reach_m``)."""
        idx = np.zeros(np.shape(x), dtype=np.int64)
        frac = []
        for k, c in enumerate((x, y, z)):
            g = (c - self.origin[k]) * (1.0 / self.resolution_m)
            np.clip(g, 0.0, self.shape[k] - 1.000001, out=g)
            i = g.astype(np.int64)
            frac.append((g - i).astype(np.float32))
            idx += i * self._strides[k]
        # the eight corners in one gather; corner (a, b, c) is row 4a + 2b + c
        v = self._flat[idx[None] + self._corners.reshape(8, *(1,) * idx.ndim)]
        fx, fy, fz = frac
        vz = v[0::2] + (v[1::2] - v[0::2]) * fz
        vy = vz[0::2] + (vz[1::2] - vz[0::2]) * fy
        return vy[0] + (vy[1] - vy[0]) * fx


@functools.cache
def _coordinate_index(ndim: int, axis: int) -> tuple[tuple, tuple, tuple]:
    """Index tuples selecting coordinate 0, 1, 2 along ``axis`` of an ``ndim``-array."""
    axis %= ndim
    return tuple(tuple(k if d == axis else slice(None) for d in range(ndim)) for k in range(3))


def _dot(u: np.ndarray, v: np.ndarray, axis: int) -> np.ndarray:
    """Dot product over a length-3 coordinate axis (three products: faster than einsum here)."""
    i0, i1, i2 = _coordinate_index(u.ndim, axis)
    out = u[i0] * v[i0]
    out += u[i1] * v[i1]
    out += u[i2] * v[i2]
    return out


def segment_distance(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray,
                     b1: np.ndarray) -> np.ndarray:
    """Distance between segments a0–a1 and b0–b1, broadcast over leading axes (axis −2 = xyz).

    Ericson's closest points of two segments (Real-Time Collision Detection, 5.1.9).

    Parameters
    ----------
    a0, a1, b0, b1 : ndarray (..., 3, Q)

    Returns
    -------
    ndarray (..., Q), m.
    """
    d1, d2, r = a1 - a0, b1 - b0, a0 - b0
    a, e, f = _dot(d1, d1, -2), _dot(d2, d2, -2), _dot(d2, r, -2)
    c, b = _dot(d1, r, -2), _dot(d1, d2, -2)
    denom = np.maximum(a * e - b * b, 1e-12)
    s = np.clip((b * f - c * e) / denom, 0.0, 1.0)
    t = (b * s + f) / np.maximum(e, 1e-12)
    s = np.where(t < 0.0, np.clip(-c / np.maximum(a, 1e-12), 0.0, 1.0),
                 np.where(t > 1.0, np.clip((b - c) / np.maximum(a, 1e-12), 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    v = r + d1 * s[..., None, :] - d2 * t[..., None, :]
    return np.sqrt(_dot(v, v, -2))


@dataclass
class BodyDistances:
    """The distances one batch of roll-out configurations is scored on (leading axes ``...``).

    Attributes
    ----------
    moving_m : ndarray (..., M)
        Surface distance of the arm's capsules to each moving obstacle, m.
    static_m : ndarray (...)
        Smallest surface distance of the fine spheres to the static shapes, m (inf: none).
    table_m : ndarray (...)
        Height of the arm's lowest surface point above the table top, m.
    self_m : ndarray (...) or None
        Smallest surface distance between non-adjacent capsules, m (None: not measured).
    """

    moving_m: np.ndarray
    static_m: np.ndarray
    table_m: np.ndarray
    self_m: np.ndarray | None


StaticDistance: TypeAlias = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
"""Signed distance to the nearest static shape at points ``(x, y, z)``, m:
:class:`StaticSDF` or :meth:`StaticShapes.nearest`."""


def body_distances(body: ArmBody, a: np.ndarray, b: np.ndarray, centres: np.ndarray,
                   radii: np.ndarray, fine: np.ndarray | None = None,
                   static: StaticDistance | None = None) -> BodyDistances:
    """Every distance of a batch of configurations but self-collision (:class:`BodyDistances`).

    Parameters
    ----------
    body : ArmBody
    a, b : ndarray (T, K, 3, C)
        The capsule ends (:meth:`ArmBody.capsule_ends`) at T roll-out steps of K candidates.
    centres : ndarray (T, M, 3)
        The moving obstacles' centres at those steps, m.
    radii : ndarray (M,)
        Their radii, m.
    fine : ndarray (T, K, 3, F), optional
        The fine spheres' centres (:meth:`ArmBody.place`'s ``fine``), C-ordered.
    static : StaticDistance, optional
        The static shapes (None: there are none).

    Returns
    -------
    BodyDistances with leading axes (T, K) (``self_m`` None: :func:`link_distances`).
    """
    if len(radii):
        # |o − a − t·ab|² = |ac|² − t (2 ac·ab − t L²), with t = clip(ac·ab / L², 0, 1)
        o = centres.transpose(0, 2, 1)[:, None, :, None, :]  # (T, 1, 3, 1, M)
        ac = o - a[..., None]  # (T, K, 3, C, M)
        u = _dot(ac, (b - a)[..., None], 2)
        w = _dot(ac, ac, 2)
        L2 = body.capsule_len2_m2[:, None]
        t = np.clip(u / L2, 0.0, 1.0)
        w -= t * (2.0 * u - t * L2)
        np.maximum(w, 0.0, out=w)
        d = np.sqrt(w) - body.capsule_radii_m[:, None]
        moving = d.min(axis=2) - radii
    else:
        moving = np.zeros((*a.shape[:2], 0))
    ends = np.stack([a[:, :, 2], b[:, :, 2]], axis=-1)[..., body.table_ends]  # (T, K, E)
    table = (ends - body.table_end_radii_m).min(axis=-1) - kin.TABLE_TOP_Z
    if static is not None and fine is not None and fine.shape[-1]:
        dist = static(fine[:, :, 0], fine[:, :, 1], fine[:, :, 2]) - body.fine_radii_m
        static_m = dist.min(axis=-1)
    else:
        static_m = np.full(a.shape[:2], np.inf)
    return BodyDistances(moving, static_m, table, None)


_SELF_I, _SELF_J = np.array(SELF_PAIRS).T


def link_distances(body: ArmBody, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest surface distance between non-adjacent links (:data:`SELF_PAIRS`), m.

    Parameters
    ----------
    body : ArmBody
    a, b : ndarray (..., 3, C)
        The capsule ends (:meth:`ArmBody.capsule_ends`).

    Returns
    -------
    ndarray (...)
    """
    i, j = _SELF_I, _SELF_J
    d = segment_distance(a[..., i], b[..., i], a[..., j], b[..., j])
    d -= body.capsule_radii_m[i] + body.capsule_radii_m[j]
    return d.min(axis=-1)


def apf_rows(body: ArmBody, points: np.ndarray, shapes: StaticShapes,
             centres: np.ndarray, radii: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest arm and obstacle points per obstacle at one roll-out configuration.

    What :func:`armreflex.sw.apf.apf_step` takes as ``arm_points`` and
    ``obstacle_points``, measured on the roll-out model: the moving spheres
    exactly against the capsules (:func:`armreflex.sim.geometry.nearest_capsule_points`),
    the static shapes from the fine spheres (PyBullet measures the capsules; the
    fine spheres are at most a few millimetres larger).

    Parameters
    ----------
    body : ArmBody
    points : ndarray (3, P)
        :meth:`ArmBody.place` of one configuration.
    shapes : StaticShapes
    centres : ndarray (M, 3), radii : ndarray (M,)
        The moving obstacles (predicted), m.

    Returns
    -------
    arm_points, obstacle_points : ndarray (len(shapes) + M, 3)
    """
    rows_a, rows_o = [], []
    if len(shapes) and len(body.fine):
        fine = points[:, body.fine]
        sd = shapes.signed_distance(fine[0], fine[1], fine[2]) - body.fine_radii_m  # (S, F)
        best = np.argmin(sd, axis=1)  # the nearest fine sphere of each shape
        p = fine[:, best].T
        cp = shapes.closest_points(p)
        v = cp - p
        n = v / np.maximum(np.sqrt(np.einsum("sk,sk->s", v, v)), 1e-12)[:, None]
        rows_a.append(p + body.fine_radii_m[best, None] * n)
        rows_o.append(cp)
    if len(centres):
        a, b = points[:, body.capsule_a].T, points[:, body.capsule_b].T
        _, _, cp, sp = geometry.nearest_capsule_points(a, b, body.capsule_radii_m, centres, radii)
        rows_a.append(cp)
        rows_o.append(sp)
    if not rows_a:
        return np.zeros((0, 3)), np.zeros((0, 3))
    return np.vstack(rows_a), np.vstack(rows_o)


def table_rows(body: ArmBody, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The arm's lowest surface point and the table-top point under it, m (APF input).

    Parameters
    ----------
    body : ArmBody
    points : ndarray (3, P)
        :meth:`ArmBody.place` of one configuration.
    """
    _, arm, table = geometry.table_closest(points[:, body.capsule_a].T,
                                           points[:, body.capsule_b].T)
    return arm, table
