"""Analytic arm–sphere distances in numpy (the observation's clearance of moving obstacles).

The arm's collision model is the URDF's: one capsule per moving link
(:data:`armreflex.sim.kinematics.LINK_CAPSULES`) and a cylinder for the fixed
base. A moving obstacle is a sphere, so its distance to a capsule is the
distance from its centre to the capsule's segment minus both radii, with
the closest points on the line between the centre and its foot on the
segment. This agrees with PyBullet's ``getClosestPoints`` to a few 1e-9 m
(``tests/test_sim_geometry.py`` checks 1e-6 m over random configurations).

PyBullet meshes the URDF base cylinder as a convex hull whose surface lies up
to :data:`BASE_HULL_SLACK_M` outside the true cylinder, so the base is handled
conservatively: :func:`base_lower_bound` bounds its distance from below, and
the caller asks PyBullet for any obstacle where the base might be the
nearest link. PyBullet stays the collision truth for metrics and contacts
(:meth:`armreflex.sim.world.World.clearance`, :meth:`~armreflex.sim.world.World.contacts`).

The table is the plane under the arm: :func:`table_closest` measures it from the
capsule ends whose height depends on the joints (a segment's lowest point is
one of its ends), so the shoulder, which rests just above it whatever the
joints do, is not reported as a constant near miss.
"""

from __future__ import annotations

import numpy as np
from armreflex.sim import kinematics as kin

BASE_HULL_SLACK_M = 1.5e-3
"""Upper bound on how far PyBullet's base hull reaches beyond the true cylinder, m (1.0 mm
measured)."""

_CAP_P0 = np.array([c.p0 for c in kin.LINK_CAPSULES], dtype=np.float64)
_CAP_P1 = np.array([c.p1 for c in kin.LINK_CAPSULES], dtype=np.float64)
CAPSULE_LINKS = np.array([c.link for c in kin.LINK_CAPSULES], dtype=np.int64)
"""Link index (:data:`~armreflex.sim.kinematics.LINK_NAMES`) of each capsule."""
CAPSULE_RADII_M = np.array([c.radius for c in kin.LINK_CAPSULES], dtype=np.float64)
_ONE_PER_LINK = np.array_equal(CAPSULE_LINKS, np.arange(len(CAPSULE_LINKS))) and (
    len(CAPSULE_LINKS) == len(kin.LINK_NAMES))


def capsule_segments(link_frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World end points of the arm's capsule axes.

    Parameters
    ----------
    link_frames : ndarray, shape (6, 4, 4)
        :func:`armreflex.sim.kinematics.link_frames` at the current q.

    Returns
    -------
    a, b : ndarray, shape (C, 3)
        Segment end points, m, world frame.
    """
    # one capsule per link, in link order: the frames themselves when the gather's copy
    # would have their layout (so that the products below are the same)
    same = _ONE_PER_LINK and link_frames.flags.c_contiguous and link_frames.dtype == np.float64
    F = link_frames if same else link_frames[CAPSULE_LINKS]
    R, t = F[:, :3, :3], F[:, :3, 3]
    a = np.einsum("cij,cj->ci", R, _CAP_P0)
    a += t
    b = np.einsum("cij,cj->ci", R, _CAP_P1)
    b += t
    a += kin.BASE_POSITION_WORLD  # kinematics.base_to_world, in place
    b += kin.BASE_POSITION_WORLD
    return a, b


def capsule_sphere_distances(
    a: np.ndarray, b: np.ndarray, capsule_radii_m: np.ndarray,
    centres_m: np.ndarray, radii_m: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Signed surface distances between capsules and spheres.

    Parameters
    ----------
    a, b : ndarray, shape (C, 3)
        Capsule segment end points, m.
    capsule_radii_m : ndarray, shape (C,)
    centres_m : ndarray, shape (N, 3)
        Sphere centres, m.
    radii_m : ndarray, shape (N,)

    Returns
    -------
    distance_m : ndarray, shape (C, N)
        Surface distance (negative when penetrating), m.
    offset_m : ndarray, shape (C, N, 3)
        Sphere centre minus its foot on each capsule axis, m.
    """
    ab = b - a
    ac = np.asarray(centres_m, dtype=np.float64)[None, :, :] - a[:, None, :]
    t = (ac @ ab[:, :, None])[:, :, 0] / np.einsum("ck,ck->c", ab, ab)[:, None]
    np.maximum(t, 0.0, out=t)  # np.clip's values, without its wrapper
    np.minimum(t, 1.0, out=t)
    v = ac - t[:, :, None] * ab[:, None, :]
    dist = np.sqrt(np.einsum("cnk,cnk->cn", v, v))
    dist -= np.asarray(capsule_radii_m, dtype=np.float64)[:, None]
    dist -= np.asarray(radii_m, dtype=np.float64)[None, :]
    return dist, v


def nearest_capsule_points(
    a: np.ndarray, b: np.ndarray, capsule_radii_m: np.ndarray,
    centres_m: np.ndarray, radii_m: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per sphere: its distance to the nearest capsule and the two closest points.

    Parameters
    ----------
    a, b, capsule_radii_m, centres_m, radii_m
        As :func:`capsule_sphere_distances`.

    Returns
    -------
    distance_m : ndarray, shape (N,)
        Surface distance to the nearest capsule (negative when penetrating), m.
    capsule : ndarray of int, shape (N,)
        Index of that capsule.
    capsule_points, sphere_points : ndarray, shape (N, 3)
        Closest point on the capsule's and on the sphere's surface, m.
    """
    d, v = capsule_sphere_distances(a, b, capsule_radii_m, centres_m, radii_m)
    best = np.argmin(d, axis=0)
    cols = np.arange(d.shape[1])
    v = v[best, cols]
    norm = np.sqrt(np.einsum("nk,nk->n", v, v))
    # a centre exactly on a capsule axis has no normal: any direction is as good
    # (np.maximum(norm, 1e-12) is norm where the normal is taken)
    if (norm > 1e-12).all():
        n = v / norm[:, None]
    else:
        n = np.where(norm[:, None] > 1e-12, v / np.maximum(norm, 1e-12)[:, None], _UP)
    c = np.asarray(centres_m, dtype=np.float64)
    r_cap = np.asarray(capsule_radii_m, dtype=np.float64)[best, None]
    foot = c - v
    return (d[best, cols], best, foot + r_cap * n,
            c - np.asarray(radii_m, dtype=np.float64)[:, None] * n)


_UP = np.array([0.0, 0.0, 1.0])


def base_lower_bound(centres_m: np.ndarray, radii_m: np.ndarray) -> np.ndarray:
    """A lower bound of each sphere's distance to PyBullet's base hull, m, shape (N,)."""
    d = np.asarray(centres_m, dtype=np.float64).reshape(-1, 3) - kin.BASE_POSITION_WORLD
    half_h = kin.BASE_HEIGHT_M / 2
    radial = np.maximum(np.hypot(d[:, 0], d[:, 1]) - kin.BASE_RADIUS_M, 0.0)
    axial = np.maximum(np.abs(d[:, 2] - half_h) - half_h, 0.0)
    return np.hypot(radial, axial) - np.asarray(radii_m, dtype=np.float64) - BASE_HULL_SLACK_M


def _moving_capsule_ends() -> np.ndarray:
    """Mask (C, 2) of the capsule ends whose height depends on the joints."""
    a0, b0 = capsule_segments(kin.link_frames(np.zeros(6)))
    a1, b1 = capsule_segments(kin.link_frames(np.array([0.0, 1.0, 1.0, 1.0, 1.0, 0.0])))
    return np.stack([np.abs(a1[:, 2] - a0[:, 2]) > 1e-6, np.abs(b1[:, 2] - b0[:, 2]) > 1e-6],
                    axis=1)


_TABLE_ENDS = _moving_capsule_ends()
_TABLE_END_ROWS = np.flatnonzero(_TABLE_ENDS.reshape(-1))
"""Rows of the (C·2, 3) stack of capsule ends (``a_0, b_0, a_1, …``) that count for the table."""
_TABLE_END_RADII = np.broadcast_to(CAPSULE_RADII_M[:, None], _TABLE_ENDS.shape)[_TABLE_ENDS]


def table_closest(a: np.ndarray, b: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """The moving arm's surface distance to the table top and the two closest points.

    The table is the half-space below its top face, the plane the arm works
    above (its 1.6 m slab reaches past everything a scene places; PyBullet
    stays the contact truth). Only capsule ends whose height depends on the
    joints count: the shoulder's never changes.

    Parameters
    ----------
    a, b : ndarray, shape (C, 3)
        Capsule segment end points (:func:`capsule_segments`), m.

    Returns
    -------
    distance_m : float
        Surface distance (negative below the top face), m.
    arm_point, table_point : ndarray (3,)
        Lowest point of the arm's surface and the point of the top face under it, m.
    """
    ends = np.stack([a, b], axis=1).reshape(-1, 3)[_TABLE_END_ROWS]  # (E, 3)
    d = ends[:, 2] - _TABLE_END_RADII
    d -= kin.TABLE_TOP_Z
    k = int(np.argmin(d))
    # ends[k] - radii[k]·(0, 0, 1), per coordinate (x - 0.0 is x, bit for bit)
    x, y, z = ends[k].tolist()
    z -= float(_TABLE_END_RADII[k])
    return float(d[k]), np.array([x, y, z]), np.array([x, y, kin.TABLE_TOP_Z])
