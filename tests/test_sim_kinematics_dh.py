"""Numpy UR5 kinematics: Jacobian, spheres and IK (the PyBullet check is in test_sim_kinematics)."""

import math

import numpy as np
from armreflex.sim import kinematics as kin


def test_zero_pose_matches_dh_by_hand():
    # q = 0: arm stretched along -x, wrist offsets along -y/z (standard DH UR5)
    p = kin.fk_dh(np.zeros(6))[:3, 3]
    np.testing.assert_allclose(
        p, [-0.425 - 0.39225, -(0.10915 + 0.0823), 0.089159 - 0.09465], atol=1e-12
    )


def test_jacobian_matches_finite_differences():
    rng = np.random.default_rng(0)
    for _ in range(50):
        q = rng.uniform(-math.pi, math.pi, 6)
        J = kin.position_jacobian(q)
        eps = 1e-6
        Jn = np.stack(
            [
                (kin.ee_position(q + eps * e) - kin.ee_position(q - eps * e)) / (2 * eps)
                for e in np.eye(6)
            ],
            axis=1,
        )
        np.testing.assert_allclose(J, Jn, atol=1e-7)


def test_spheres_cover_the_flange_and_follow_links():
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = rng.uniform(-math.pi, math.pi, 6)
        c, r = kin.arm_spheres(q)
        assert c.shape == (kin.N_SPHERES, 3) and r.shape == (kin.N_SPHERES,)
        assert 8 <= kin.N_SPHERES <= 12
        # the last sphere (wrist 3) is within its radius + the flange length of the EE
        d = np.linalg.norm(c[-1] - kin.ee_position(q))
        assert d < r[-1] + 0.05
    # rigid: distances between spheres of the same link do not depend on q
    c1, _ = kin.arm_spheres(np.zeros(6))
    c2, _ = kin.arm_spheres(rng.uniform(-3, 3, 6))
    same = np.flatnonzero(kin.SPHERE_LINKS == 1)
    d1 = np.linalg.norm(c1[same[0]] - c1[same[-1]])
    d2 = np.linalg.norm(c2[same[0]] - c2[same[-1]])
    assert abs(d1 - d2) < 1e-12


def test_ik_reaches_workspace_within_limits():
    rng = np.random.default_rng(2)
    found = 0
    for _ in range(30):
        tgt = rng.uniform([0.2, -0.5, 0.1], [0.8, 0.5, 0.7])
        q = kin.ik_position(tgt, kin.HOME_Q, rng)
        if q is not None:
            found += 1
            assert np.linalg.norm(kin.ee_position(q) - tgt) <= 1e-3
            assert np.all(q >= kin.JOINT_LOWER) and np.all(q <= kin.JOINT_UPPER)
    assert found >= 27


def test_ik_unreachable_returns_none():
    assert kin.ik_position(np.array([2.0, 0.0, 0.5]), restarts=2) is None
