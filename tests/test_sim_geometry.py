"""Analytic arm–sphere clearance against PyBullet's getClosestPoints; the per-decision snapshot."""

import numpy as np
import pybullet as pb
import pytest
from armreflex.sim import geometry
from armreflex.sim import kinematics as kin
from armreflex.sim.urdf import TABLE_CENTRE_XY_M
from armreflex.sim.world import World, WorldConfig


@pytest.fixture(scope="module")
def world():
    w = World(WorldConfig(kinematic=True))
    w.reset("dynamic", seed=3)
    yield w
    w.close()


def test_capsule_sphere_distance_matches_pybullet_to_1e6(world):
    """Over random arm configurations and sphere positions, every link's distance and
    closest points agree with getClosestPoints to 1e-6 m."""
    rng = np.random.default_rng(0)
    c, arm = world.client_id, world.arm_id
    body = world._dyn_ids[0]
    rho = float(world.obstacle_radii[world.dynamic_mask][0])
    checked = 0
    for _ in range(200):
        q = rng.uniform(-np.pi, np.pi, 6)
        pb.resetJointStatesMultiDof(arm, list(range(6)), [[v] for v in q], [[0.0]] * 6,
                                    physicsClientId=c)
        centre = rng.uniform([-0.7, -0.7, -0.1], [0.9, 0.7, 1.0])
        pb.resetBasePositionAndOrientation(body, centre.tolist(), (0, 0, 0, 1),
                                           physicsClientId=c)
        a, b = geometry.capsule_segments(kin.link_frames(q))
        d, _ = geometry.capsule_sphere_distances(a, b, geometry.CAPSULE_RADII_M,
                                                 centre[None], np.array([rho]))
        dmin, cap, cp, sp = geometry.nearest_capsule_points(
            a, b, geometry.CAPSULE_RADII_M, centre[None], np.array([rho]))
        pts = [p for p in pb.getClosestPoints(arm, body, 2.0, physicsClientId=c) if p[3] >= 0]
        for p in pts:
            k = int(np.flatnonzero(geometry.CAPSULE_LINKS == p[3])[0])
            assert abs(d[k, 0] - p[8]) < 1e-6
            checked += 1
        if pts:  # the nearest link's closest points
            p = min(pts, key=lambda p: p[8])
            assert geometry.CAPSULE_LINKS[cap[0]] == p[3] and abs(dmin[0] - p[8]) < 1e-6
            assert np.max(np.abs(cp[0] - p[5])) < 1e-6
            assert np.max(np.abs(sp[0] - p[6])) < 1e-6
        base = pb.getClosestPoints(arm, body, 2.0, linkIndexA=-1, physicsClientId=c)
        lb = geometry.base_lower_bound(centre[None], np.array([rho]))[0]
        assert all(lb <= p[8] + 1e-9 for p in base)
    assert checked > 500


def test_table_clearance_matches_pybullet_to_1e6(world):
    """With the elbow below the shoulder (so the upper arm's lowest point moves), the
    moving links' distance to the table top and its closest points are PyBullet's."""
    rng = np.random.default_rng(2)
    c, arm = world.client_id, world.arm_id
    below = checked = 0
    for _ in range(300):
        q = rng.uniform(-np.pi, np.pi, 6)
        q[1] = rng.uniform(0.0, 0.25)  # upper arm level or down from the shoulder
        pb.resetJointStatesMultiDof(arm, list(range(6)), [[v] for v in q], [[0.0]] * 6,
                                    physicsClientId=c)
        d, arm_pt, table_pt = geometry.table_closest(*geometry.capsule_segments(
            kin.link_frames(q)))
        pts = [p for p in pb.getClosestPoints(arm, world._table, 2.0, physicsClientId=c)
               if p[3] >= 1]  # the shoulder (0) and the base (-1) never move
        p = min(pts, key=lambda p: p[8])
        a, b = geometry.capsule_segments(kin.link_frames(q))
        over = np.all(np.abs(np.vstack([a, b])[:, :2] - TABLE_CENTRE_XY_M) < 0.7)
        if d < -0.02 or not over:  # PyBullet's slab: 5 cm thick, 1.6 m wide
            continue
        assert abs(d - p[8]) < 1e-6
        if p[8] > 1e-6:  # touching or penetrating: the closest points are not unique
            assert np.max(np.abs(arm_pt - p[5])) < 1e-6
            assert np.max(np.abs(table_pt - p[6])) < 1e-6
        checked += 1
        below += d < 0
    assert checked > 30 and below > 0  # shallow penetrations are measured too (d < 0)


def test_table_clearance_ignores_the_shoulder():
    """The shoulder rests 2.4 cm above the table whatever the joints do: it is not the
    nearest point of a raised arm."""
    q = np.array([0.3, -1.2, 1.5, -1.9, -1.57, 0.0])  # a working pose, flange ~0.3 m up
    d, arm_pt, _ = geometry.table_closest(*geometry.capsule_segments(kin.link_frames(q)))
    assert d > 0.2 and arm_pt[2] > 0.2


def test_snapshot_clearance_matches_world_clearance(world):
    """The snapshot's analytic clearance agrees with the PyBullet truth over an episode."""
    world.reset("dynamic", seed=5)
    rng = np.random.default_rng(1)
    for _ in range(40):
        st = world.snapshot()
        assert world.snapshot() is st  # cached per decision
        cl = world.clearance()
        assert np.max(np.abs(st.clearance_m - cl.per_obstacle_m)) < 1e-6
        assert np.max(np.abs(st.arm_points_m - cl.arm_points)) < 1e-6
        assert np.max(np.abs(st.obstacle_points_m - cl.obstacle_points)) < 1e-6
        np.testing.assert_array_equal(st.ee_pos, world.ee_pos)
        np.testing.assert_array_equal(st.spheres_m, kin.arm_spheres(world.q)[0])
        np.testing.assert_array_equal(st.dh_frames, kin.dh_frames(world.q))
        assert st.time_s == world.time_s
        world.step(rng.uniform(-0.1, 0.1, 6))
        if world.done:
            break
        assert world.snapshot() is not st


def test_snapshot_is_read_only(world):
    world.reset("dynamic", seed=2)
    st = world.snapshot()
    with pytest.raises(ValueError):
        st.q[0] = 1.0
    with pytest.raises(AttributeError):
        st.time_s = 3.0  # frozen


def test_static_scene_snapshot_uses_pybullet_for_static_shapes():
    with World(WorldConfig(kinematic=True)) as w:
        w.reset("static", seed=0)
        st, cl = w.snapshot(), w.clearance()
        np.testing.assert_array_equal(st.clearance_m, cl.per_obstacle_m)
        np.testing.assert_array_equal(st.arm_points_m, cl.arm_points)


def _segments_reference(links: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """capsule_segments' first form: the gathered frames, then base_to_world."""
    F = links[geometry.CAPSULE_LINKS]
    R, t = F[:, :3, :3], F[:, :3, 3]
    a = np.einsum("cij,cj->ci", R, geometry._CAP_P0) + t
    b = np.einsum("cij,cj->ci", R, geometry._CAP_P1) + t
    return kin.base_to_world(a), kin.base_to_world(b)


def _table_reference(a: np.ndarray, b: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """table_closest's first form: the masked ends and the radius along the up vector."""
    mask = geometry._TABLE_ENDS
    ends = np.stack([a, b], axis=1)[mask]
    radii = np.broadcast_to(geometry.CAPSULE_RADII_M[:, None], mask.shape)[mask]
    d = ends[:, 2] - radii - kin.TABLE_TOP_Z
    k = int(np.argmin(d))
    arm = ends[k] - radii[k] * np.array([0.0, 0.0, 1.0])
    return float(d[k]), arm, np.array([arm[0], arm[1], kin.TABLE_TOP_Z])


def _nearest_reference(a, b, centres, radii):
    """nearest_capsule_points' first form: np.clip, and np.where for every normal."""
    ab = b - a
    ac = centres[None, :, :] - a[:, None, :]
    t = np.clip((ac @ ab[:, :, None])[:, :, 0] / np.einsum("ck,ck->c", ab, ab)[:, None], 0, 1)
    v = ac - t[:, :, None] * ab[:, None, :]
    d = np.sqrt(np.einsum("cnk,cnk->cn", v, v)) - geometry.CAPSULE_RADII_M[:, None]
    d = d - radii[None, :]
    best = np.argmin(d, axis=0)
    cols = np.arange(d.shape[1])
    v = v[best, cols]
    norm = np.sqrt(np.einsum("nk,nk->n", v, v))
    n = np.where(norm[:, None] > 1e-12, v / np.maximum(norm, 1e-12)[:, None], [0.0, 0.0, 1.0])
    foot = centres - v
    return (d[best, cols], best, foot + geometry.CAPSULE_RADII_M[best, None] * n,
            centres - radii[:, None] * n)


def test_fast_geometry_is_its_first_form_bit_for_bit():
    """The in-place segments, the precomputed table ends and the normal's fast path
    change no bit (signed zeros included), over random arms and spheres."""
    rng = np.random.default_rng(9)
    for trial in range(300):
        q = rng.uniform(-np.pi, np.pi, 6)
        q[trial % 6] = 0.0
        links = kin.link_frames(q)
        a, b = geometry.capsule_segments(links)
        a_ref, b_ref = _segments_reference(links)
        for got, want in ((a, a_ref), (b, b_ref)):
            np.testing.assert_array_equal(got.view(np.int64), want.view(np.int64))
        d, arm_pt, table_pt = geometry.table_closest(a, b)
        d_ref, arm_ref, table_ref = _table_reference(a, b)
        assert d == d_ref
        np.testing.assert_array_equal(arm_pt.view(np.int64), arm_ref.view(np.int64))
        np.testing.assert_array_equal(table_pt.view(np.int64), table_ref.view(np.int64))
        n = 1 + trial % 5
        centres = rng.uniform([-0.8, -0.8, -0.1], [0.9, 0.8, 1.0], (n, 3))
        if trial % 7 == 0:
            centres[0] = a[2] + 0.3 * (b[2] - a[2])  # on a capsule axis: no normal
        radii = rng.uniform(0.02, 0.1, n)
        got = geometry.nearest_capsule_points(a, b, geometry.CAPSULE_RADII_M, centres, radii)
        for x, y in zip(got, _nearest_reference(a, b, centres, radii), strict=True):
            np.testing.assert_array_equal(x, y)
