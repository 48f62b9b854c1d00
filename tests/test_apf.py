"""The potential-field joint step: attraction, repulsion, clipping, the caller's kinematics."""

from __future__ import annotations

import numpy as np
from armreflex.sim import kinematics as kin
from armreflex.sw.apf import APFGains, apf_step

Q = np.array([0.3, -1.2, 1.4, -1.6, -1.5, 0.2])


def test_attraction_alone_is_the_damped_pseudo_inverse_step() -> None:
    ee = kin.ee_position(Q)
    wp = ee + np.array([0.01, -0.02, 0.005])
    dq = apf_step(Q, ee, wp, wp, np.zeros((0, 3)), np.zeros((0, 3)))
    J = kin.position_jacobian(Q)
    step = 0.5 * (wp - ee)
    want = J.T @ np.linalg.solve(J @ J.T + 0.05**2 * np.eye(3), step)
    np.testing.assert_allclose(dq, want, rtol=1e-12, atol=1e-15)
    # a far waypoint: the Cartesian step is capped at max_step_m, the joint step at max_dq
    far = apf_step(Q, ee, ee + np.array([2.0, 0.0, 0.0]), ee, np.zeros((0, 3)), np.zeros((0, 3)),
                   max_dq_rad=0.01)
    assert np.abs(far).max() <= 0.01 and np.abs(far).max() == 0.01


def test_repulsion_moves_the_arm_point_away_and_fades_at_the_goal() -> None:
    ee = kin.ee_position(Q)
    spheres = kin.arm_spheres(Q)[0]
    arm = spheres[5:6]  # a point on the forearm
    obstacle = arm + np.array([[0.0, 0.0, 0.08]])  # 8 cm above it
    far_goal = ee + np.array([0.5, 0.0, 0.0])
    base = apf_step(Q, ee, ee, far_goal, np.zeros((0, 3)), np.zeros((0, 3)))
    dq = apf_step(Q, ee, ee, far_goal, arm, obstacle, max_dq_rad=1.0)
    link = kin.SPHERE_LINKS[5]
    Jp = kin.point_jacobians(Q, arm, np.array([link]))[0]
    assert float((Jp @ (dq - base))[2]) < 0.0  # the arm point is pushed down, away
    at_goal = apf_step(Q, ee, ee, ee, arm, obstacle, max_dq_rad=1.0)
    np.testing.assert_array_equal(at_goal, base)  # fade = 0 at the goal
    out_of_range = apf_step(Q, ee, ee, far_goal, arm, arm + np.array([[0.0, 0.0, 0.6]]))
    np.testing.assert_array_equal(out_of_range, base)  # beyond d0: no repulsion


def test_given_frames_and_spheres_change_no_bit() -> None:
    """Passing the snapshot's kinematics gives exactly what apf_step computes itself."""
    rng = np.random.default_rng(2)
    for _ in range(20):
        q = rng.uniform(-3, 3, 6)
        frames = kin.dh_frames(q)
        ee = kin.ee_position(q)
        arm = ee + rng.normal(scale=0.2, size=(4, 3))
        obs = arm + rng.normal(scale=0.15, size=(4, 3))
        wp, goal = ee + rng.normal(scale=0.1, size=3), ee + rng.normal(scale=0.3, size=3)
        gains = APFGains(eta=20.0)
        own = apf_step(q, ee, wp, goal, arm, obs, gains)
        given = apf_step(q, ee, wp, goal, arm, obs, gains, frames=frames,
                         spheres_m=kin.arm_spheres(q, frames)[0])
        np.testing.assert_array_equal(own, given)


def test_the_table_repels_upward_within_its_own_radius_even_when_penetrated() -> None:
    """The table pushes its closest arm point up within ``table_d0_m`` only, and still up
    when that point is below the top face."""
    from armreflex.sim import geometry

    ee = kin.ee_position(Q)
    far_goal = ee + np.array([0.5, 0.0, 0.0])
    none = np.zeros((0, 3))
    base = apf_step(Q, ee, ee, far_goal, none, none)
    _, arm, top = geometry.table_closest(*geometry.capsule_segments(kin.link_frames(Q)))
    spheres = kin.arm_spheres(Q)[0]
    link = kin.SPHERE_LINKS[int(np.argmin(np.linalg.norm(spheres - arm, axis=1)))]
    Jp = kin.point_jacobians(Q, arm[None], np.array([link]))[0]
    for height in (0.05, -0.01):  # 5 cm above the top face, then 1 cm into it
        table = (arm, np.array([arm[0], arm[1], arm[2] - height]))
        dq = apf_step(Q, ee, ee, far_goal, none, none, max_dq_rad=1.0, table=table)
        assert float((Jp @ (dq - base))[2]) > 0.0
    beyond = (arm, arm - np.array([0.0, 0.0, APFGains().table_d0_m + 0.01]))
    np.testing.assert_array_equal(apf_step(Q, ee, ee, far_goal, none, none, table=beyond), base)
    assert top[2] == kin.TABLE_TOP_Z
