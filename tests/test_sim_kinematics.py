"""The URDF in PyBullet agrees with the independent numpy DH kinematics."""

import numpy as np
import pybullet as pb
import pytest
from armreflex.sim import kinematics as kin
from armreflex.sim import urdf


@pytest.fixture(scope="module")
def arm():
    cid = pb.connect(pb.DIRECT)
    body = pb.loadURDF(
        str(urdf.UR5_URDF),
        kin.BASE_POSITION_WORLD.tolist(),
        useFixedBase=True,
        flags=pb.URDF_USE_INERTIA_FROM_FILE,
        physicsClientId=cid,
    )
    yield cid, body
    pb.disconnect(cid)


def _link_index(cid, body, name):
    for i in range(pb.getNumJoints(body, physicsClientId=cid)):
        if pb.getJointInfo(body, i, physicsClientId=cid)[12].decode() == name:
            return i
    raise KeyError(name)


def _set(cid, body, q):
    for j in range(6):
        pb.resetJointState(body, j, float(q[j]), physicsClientId=cid)


def test_committed_urdf_is_generated():
    assert urdf.UR5_URDF.read_text() == urdf.ur5_urdf()
    assert urdf.TABLE_URDF.read_text() == urdf.table_urdf()


def test_urdf_limits_and_masses(arm):
    cid, body = arm
    for j in range(6):
        info = pb.getJointInfo(body, j, physicsClientId=cid)
        assert info[1].decode() == kin.JOINT_NAMES[j]
        assert info[8] == pytest.approx(kin.JOINT_LOWER[j])
        assert info[9] == pytest.approx(kin.JOINT_UPPER[j])
        assert info[10] == pytest.approx(kin.EFFORT_LIMIT_NM[j])
        assert info[11] == pytest.approx(np.pi)
        assert pb.getDynamicsInfo(body, j, physicsClientId=cid)[0] == pytest.approx(
            kin.LINK_MASS_KG[j]
        )


def test_flange_pose_matches_dh_1000_configs(arm):
    cid, body = arm
    flange = _link_index(cid, body, "flange")
    rng = np.random.default_rng(2024)
    worst_pos, worst_ang = 0.0, 0.0
    for _ in range(1000):
        q = rng.uniform(kin.JOINT_LOWER, kin.JOINT_UPPER)
        _set(cid, body, q)
        st = pb.getLinkState(body, flange, computeForwardKinematics=True, physicsClientId=cid)
        pos = np.array(st[4])
        R = np.array(pb.getMatrixFromQuaternion(st[5])).reshape(3, 3)
        T = kin.fk_dh(q)
        worst_pos = max(worst_pos, float(np.linalg.norm(pos - kin.base_to_world(T[:3, 3]))))
        c = (np.trace(R.T @ T[:3, :3]) - 1) / 2
        worst_ang = max(worst_ang, float(np.arccos(np.clip(c, -1.0, 1.0))))
    assert worst_pos < 1e-3
    assert worst_ang < 0.01


def test_spheres_follow_pybullet_links(arm):
    cid, body = arm
    rng = np.random.default_rng(7)
    for _ in range(50):
        q = rng.uniform(kin.JOINT_LOWER, kin.JOINT_UPPER)
        _set(cid, body, q)
        centres, _ = kin.arm_spheres(q)
        for s, link in enumerate(kin.SPHERE_LINKS):
            st = pb.getLinkState(
                body, int(link), computeForwardKinematics=True, physicsClientId=cid
            )
            R = np.array(pb.getMatrixFromQuaternion(st[5])).reshape(3, 3)
            expect = np.array(st[4]) + R @ kin._SPHERE_LOCAL[s]
            np.testing.assert_allclose(centres[s], expect, atol=1e-6)


def test_spheres_contain_collision_capsules():
    """Every point of every URDF capsule lies inside some arm sphere (conservative model)."""
    rng = np.random.default_rng(4)
    for _ in range(5):
        q = rng.uniform(-3, 3, 6)
        centres, radii = kin.arm_spheres(q)
        F = kin.link_frames(q)
        for cap in kin.LINK_CAPSULES:
            p0, p1 = np.array(cap.p0), np.array(cap.p1)
            u = rng.normal(size=(400, 3))
            u /= np.linalg.norm(u, axis=1, keepdims=True)
            t = rng.random((400, 1))
            local = p0 + t * (p1 - p0) + cap.radius * u  # on the capsule's surface
            world = local @ F[cap.link, :3, :3].T + F[cap.link, :3, 3] + kin.BASE_POSITION_WORLD
            gap = np.linalg.norm(world[:, None] - centres[None], axis=2) - radii[None]
            assert np.all(gap.min(axis=1) <= 1e-9)


def test_cross_and_link_frames_match_the_plain_numpy_forms_bit_for_bit():
    """The gather-based cross product and the batched link frames change no bit."""
    rng = np.random.default_rng(7)
    a, b = rng.normal(size=(4, 6, 3)), rng.normal(size=(4, 6, 3))
    np.testing.assert_array_equal(kin._cross(a, b), np.cross(a, b))
    for _ in range(20):
        q = rng.uniform(-3, 3, 6)
        T = kin.dh_frames(q)
        want = np.stack([T[j] @ kin._rz(q[j]) for j in range(6)])
        np.testing.assert_array_equal(kin.link_frames(q, T), want)
        np.testing.assert_array_equal(kin.link_frames(q), want)
