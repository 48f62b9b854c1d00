"""World: seeded resets, stepping rules, limits, clearance/contacts, energy, occupancy."""

import math

import numpy as np
import pytest
from armreflex.sim import kinematics as kin
from armreflex.sim.rates import (
    SUPPORTED_DECISION_HZ,
    RateError,
    check_decision_hz,
    decision_period_s,
)
from armreflex.sim.scene import load_scene
from armreflex.sim.sensor import SensorConfig
from armreflex.sim.world import World, WorldConfig, WorldConfigError

EMPTY = """
name = "empty"
[sampling]
start_region = [[0.35, -0.5, 0.15], [0.6, -0.3, 0.45]]
goal_region = [[0.35, 0.3, 0.15], [0.6, 0.5, 0.45]]
"""
ONE_BOX = (
    EMPTY.replace('name = "empty"', 'name = "box"')
    + """
[[static_obstacles]]
shape = "box"
position = [0.55, 0.0, 0.3]
half_extents_m = [0.05, 0.05, 0.05]
"""
)


@pytest.fixture
def empty(tmp_path):
    p = tmp_path / "empty.toml"
    p.write_text(EMPTY)
    return load_scene(p)


def _free(**kw):
    return WorldConfig(stop_on_collision=False, time_limit_s=1e6, **kw)


def _rollout(world, scene, seed, n=30):
    world.reset(scene, seed)
    rng = np.random.default_rng(99)
    traj = [world.obstacle_positions]
    qs = [world.q]
    clear = [world.clearance().per_obstacle_m]
    for _ in range(n):
        world.step(rng.uniform(-0.05, 0.05, 6))
        traj.append(world.obstacle_positions)
        qs.append(world.q)
        clear.append(world.clearance().per_obstacle_m)
    return world.start_q, world.goal_pos, np.array(traj), np.array(qs), np.array(clear)


@pytest.mark.parametrize("kinematic", [True, False])
def test_reset_is_deterministic(kinematic):
    a, b = World(_free(kinematic=kinematic)), World(_free(kinematic=kinematic))
    ra = _rollout(a, "dynamic", 11)
    rb = _rollout(b, "dynamic", 11)
    for x, y in zip(ra, rb, strict=True):
        np.testing.assert_array_equal(x, y)
    rc = _rollout(a, "dynamic", 11)  # same world, again
    for x, y in zip(ra, rc, strict=True):
        np.testing.assert_array_equal(x, y)
    rd = _rollout(a, "dynamic", 12)
    assert not np.array_equal(ra[1], rd[1])
    a.close()
    b.close()


def test_state_shapes_and_obstacles():
    w = World(WorldConfig(kinematic=True))
    w.reset("assembly", 0)
    n = w.n_obstacles
    assert n == 5
    assert w.obstacle_positions.shape == (n, 3)
    assert w.obstacle_velocities.shape == (n, 3)
    assert w.obstacle_radii.shape == (n,)
    np.testing.assert_array_equal(w.dynamic_mask, [False] * 3 + [True] * 2)
    assert np.all(w.obstacle_velocities[:3] == 0)
    speeds = np.linalg.norm(w.obstacle_velocities[3:], axis=1)
    assert np.all(speeds <= 0.5 + 1e-9)
    np.testing.assert_allclose(w.ee_pos, kin.ee_position(w.q), atol=1e-6)
    np.testing.assert_allclose(w.jacobian(), kin.position_jacobian(w.q))
    assert w.ee_quat.shape == (4,)
    c = w.clearance()
    assert c.per_obstacle_m.shape == (n,) and c.arm_points.shape == (n, 3)
    assert set(c.per_link_m) == {"base_link", *kin.LINK_NAMES}
    assert c.min_m == pytest.approx(min(c.per_link_m.values()))
    np.testing.assert_allclose(
        np.linalg.norm(c.obstacle_points - c.arm_points, axis=1),
        np.abs(c.per_obstacle_m),
        atol=1e-6,
    )
    w.close()


def test_dq_clipped_and_bad_actions_rejected(empty):
    w = World(_free(kinematic=True))
    w.reset(empty, 0)
    q0 = w.q
    w.step(np.array([1.0, -1.0, 0.05, -0.02, 0.3, -0.3]))
    np.testing.assert_allclose(w.q - q0, [0.1, -0.1, 0.05, -0.02, 0.1, -0.1], atol=1e-12)
    for bad in (np.nan, np.inf, -np.inf):
        a = np.zeros(6)
        a[2] = bad
        with pytest.raises(ValueError, match=f"must be finite, got {bad}"):
            w.step(a)
    with pytest.raises(ValueError, match="shape"):
        w.step(np.zeros(5))
    assert w.n_decisions == 1
    w.close()


def test_dynamic_mode_respects_velocity_limit(empty):
    w = World(_free(kinematic=False, max_joint_speed_rps=7.5))  # 0.3 rad per 40 ms
    w.reset(empty, 1)
    vmax = np.zeros(6)
    for _ in range(25):
        w.step(np.array([0.3, 0.0, 0.0, 0.0, 0.0, -0.3]))
        vmax = np.maximum(vmax, np.abs(w.qd))
    assert vmax[0] > 3.0 and vmax[5] > 3.0  # it does try
    assert np.all(vmax <= math.pi * 1.001)
    w.close()


def test_dynamic_mode_tracks_ramp(empty):
    w = World(_free(kinematic=False))
    w.reset(empty, 2)
    q0 = w.q
    dq = np.array([0.05, -0.05, 0.05, 0.05, 0.05, 0.05])  # shoulder up, away from the table
    for _ in range(10):
        w.step(dq)
    assert not w.collided
    # Δq is relative to the measured q, so small per-decision errors accumulate
    np.testing.assert_allclose(w.q - q0, 10 * dq, atol=0.03)
    np.testing.assert_allclose(w.qd, dq / 0.04, atol=0.1)
    w.close()


def test_clearance_consistent_with_contacts(tmp_path):
    p = tmp_path / "box.toml"
    p.write_text(ONE_BOX)
    scene = load_scene(p)
    w = World(_free(kinematic=True))
    w.reset(scene, 0)
    target = kin.ik_position(np.array([0.55, 0.0, 0.3]), w.q, np.random.default_rng(0))
    assert target is not None
    seen_far = seen_hit = False
    for _ in range(80):
        c = w.clearance()
        kinds = {ct.kind for ct in w.contacts()}
        if c.min_m > 1e-3:
            assert "obstacle" not in kinds
            seen_far = True
        if c.min_m < -1e-3:
            assert "obstacle" in kinds and w.in_collision()
            seen_hit = True
        # the sphere model is conservative: never more clearance than PyBullet
        centres, radii = kin.arm_spheres(w.q)
        est = float(np.min(scene.static[0].distance(centres) - radii))
        assert est <= max(c.min_m, 0.0) + 1e-6
        w.step(target - w.q)
    assert seen_far and seen_hit
    assert w.collided and w.collision_kind == "obstacle"
    assert w.episode_metrics().collision and not w.episode_metrics().success
    w.close()


def test_table_and_self_collision_detected(empty):
    w = World(_free(kinematic=True))
    w.reset(empty, 0)
    for _ in range(40):  # fold the shoulder down into the table
        w.step(np.array([0.0, 0.1, 0.0, 0.0, 0.0, 0.0]))
        if w.collided:
            break
    assert w.collision_kind == "table"
    w.reset(empty, 0)
    folded = np.array([-2.7, -0.6, 3.0, 0.9, -1.6, -0.4])  # elbow folded, wrist on the arm
    for _ in range(80):
        w.step(folded - w.q)
    np.testing.assert_allclose(w.q, folded, atol=1e-9)
    kinds = {ct.kind for ct in w.contacts()}
    assert kinds == {"self"}
    pairs = {(ct.link, ct.other) for ct in w.contacts()}
    assert ("upper_arm_link", "wrist_1_link") in pairs
    # adjacent links touch at every joint but are never reported
    names = ("base_link", *kin.LINK_NAMES)
    adjacent = {(names[i], names[i + 1]) for i in range(6)}
    assert not pairs & (adjacent | {(b, a) for a, b in adjacent})
    w.close()


@pytest.mark.parametrize("kinematic", [False, True])
def test_energy_tens_of_joules_for_two_metre_motion(empty, kinematic):
    w = World(_free(kinematic=kinematic))
    w.reset(empty, 0)
    q0, n = w.q, 150
    s = (1 - np.cos(np.pi * np.arange(n + 1) / n)) / 2  # smooth 6 s motion
    traj = q0 + s[:, None] * np.array([3.2, -0.3, 0.5, 0.4, 0.0, 0.0])
    for k in range(n):
        w.step(traj[k + 1] - w.q)
    m = w.episode_metrics()
    assert 1.6 < m.path_length_m < 2.6
    assert 5.0 < m.energy_j < 100.0
    assert not m.collision
    w.close()


def test_goal_reached_success_and_metrics(empty):
    w = World(WorldConfig(kinematic=True))
    w.reset(empty, 3)
    straight = float(np.linalg.norm(w.goal_pos - w.ee_pos))
    while not w.done:
        J, e = w.jacobian(), w.goal_pos - w.ee_pos
        w.step(J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(3), e))
    assert w.terminated and not w.truncated and w.reached_goal()
    m = w.episode_metrics()
    assert m.success and not m.collision and m.collision_kind == ""
    assert m.path_length_m >= straight - 0.02
    assert m.n_decisions == w.n_decisions and m.episode_time_s == pytest.approx(w.time_s)
    assert m.final_goal_distance_m <= 0.02
    assert math.isnan(m.latency_mean_ms)
    assert m.energy_j > 0 and m.max_joint_acc_radps2 > 0
    assert m.min_clearance_m == math.inf  # no obstacles
    w.close()


def test_time_limit_truncates(empty):
    w = World(WorldConfig(kinematic=True, time_limit_s=0.2))
    w.reset(empty, 0)
    for _ in range(4):
        w.step(np.zeros(6))
        assert not w.done
    w.step(np.zeros(6), latency_s=0.001)
    assert w.truncated and w.done and not w.terminated
    m = w.episode_metrics()
    assert not m.success and m.latency_max_ms == pytest.approx(1.0)
    w.close()


def test_static_occupancy(tmp_path):
    p = tmp_path / "box.toml"
    p.write_text(ONE_BOX)
    w = World(WorldConfig(kinematic=True))
    w.reset(load_scene(p), 0)
    g = w.static_occupancy(0.05)
    assert g.occupied[g.index_of([0.55, 0.0, 0.3])]
    assert not g.occupied[g.index_of([0.55, 0.0, 0.5])]
    assert g.occupied[g.index_of([0.3, 0.3, 0.01])]  # table layer
    assert not g.reachable_mask[g.index_of([0.0, 0.0, 0.4])]  # base column
    assert not g.reachable_mask[g.index_of([0.95, 0.75, 0.8])]  # beyond reach
    assert g.reachable_mask[g.index_of([0.5, 0.0, 0.4])]
    np.testing.assert_allclose(g.centre_of(g.index_of([0.52, 0.01, 0.31])), [0.525, 0.025, 0.325])
    assert w.static_occupancy(0.05) is g
    w.close()


def test_bad_config():
    with pytest.raises(WorldConfigError, match="decision_period_s"):
        WorldConfig(decision_period_s=0.033)
    with pytest.raises(WorldConfigError, match="max_joint_speed_rps"):
        WorldConfig(max_joint_speed_rps=float("nan"))
    with pytest.raises(WorldConfigError, match="sensor"):
        WorldConfig(sensor=25.0)
    with pytest.raises(RuntimeError, match="reset"):
        World().step(np.zeros(6))


@pytest.mark.parametrize("hz, steps, bound", [(25, 8, 0.1), (50, 4, 0.05), (100, 2, 0.025)])
def test_the_decision_rate_sets_the_step_bound_and_the_sensor_rate(hz, steps, bound):
    cfg = WorldConfig(decision_period_s=decision_period_s(hz))
    assert cfg.physics_steps_per_decision == steps
    assert cfg.max_dq_rad == pytest.approx(bound, abs=1e-15)
    assert cfg.max_dq_rad / cfg.decision_period_s == pytest.approx(2.5)  # the top joint speed
    assert cfg.sensor_config == SensorConfig(rate_hz=float(hz))
    assert cfg.decision_hz == pytest.approx(hz)
    # set apart, the sensor keeps its own rate
    apart = WorldConfig(decision_period_s=decision_period_s(hz), sensor=SensorConfig(rate_hz=10))
    assert apart.sensor_config.rate_hz == 10


def test_at_25_hz_the_bound_and_the_sensor_are_exactly_the_old_defaults():
    cfg = WorldConfig(decision_period_s=decision_period_s(25))
    assert cfg.decision_period_s == 0.04 and cfg == WorldConfig()
    assert cfg.max_dq_rad == 0.1  # bit for bit, not approximately
    assert cfg.sensor_config == SensorConfig()


def test_a_step_at_100_hz_is_clipped_to_its_bound_and_lasts_10_ms(empty):
    w = World(_free(kinematic=True, decision_period_s=decision_period_s(100)))
    w.reset(empty, 0)
    q0 = w.q
    w.step(np.array([1.0, -1.0, 0.01, 0.0, 0.0, 0.0]))
    np.testing.assert_allclose(w.q - q0, [0.025, -0.025, 0.01, 0.0, 0.0, 0.0], atol=1e-12)
    assert w.time_s == pytest.approx(0.01)
    w.close()


@pytest.mark.parametrize("value, needle", [(30, "whole number of 200 Hz"), (200, "25-100 Hz"),
                                           (10, "25-100 Hz"), (2.5, "whole number of Hz"),
                                           (True, "whole number of Hz"), ("25", "whole number")])
def test_unsupported_decision_rates_are_refused_with_one_line(value, needle):
    with pytest.raises(RateError, match=needle) as exc:
        check_decision_hz(value, "--decision-hz")
    assert str(exc.value).startswith("--decision-hz: ") and "\n" not in str(exc.value)
    assert check_decision_hz(100.0, "x") == 100 and SUPPORTED_DECISION_HZ == (25, 40, 50, 100)


def test_cloned_motion_models_step_ahead_without_moving_the_world():
    w = World(WorldConfig(kinematic=True))
    w.reset("dynamic-fast", 3)
    before = w.obstacle_positions
    clones = w.clone_motion_models()
    assert len(clones) == int(w.dynamic_mask.sum()) > 0
    np.testing.assert_array_equal([c.position for c in clones], before[w.dynamic_mask])
    for c in clones:
        for _ in range(50):
            c.step(0.005)
    np.testing.assert_array_equal(w.obstacle_positions, before)  # the world's models unmoved
    assert not np.array_equal([c.position for c in clones], before[w.dynamic_mask])
    w.step(np.zeros(6))  # and the world's own models still step as before
    assert not np.array_equal(w.obstacle_positions, before)
    w.close()


def test_the_world_is_composed_of_its_parts():
    """The arm, the obstacle field and the physics client are separate objects; the world's
    public state reads through them (the panda-gym split of robot, task and physics)."""
    from armreflex.sim.arm import UR5Arm
    from armreflex.sim.obstacle_field import ObstacleField
    from armreflex.sim.physics import Physics

    w = World(WorldConfig(kinematic=True))
    w.reset("assembly", 0)
    assert isinstance(w._arm, UR5Arm) and isinstance(w._field, ObstacleField)
    assert isinstance(w._physics, Physics) and w.client_id == w._physics.client_id
    np.testing.assert_array_equal(w.q, w._arm.q)
    np.testing.assert_array_equal(w.obstacle_positions, w._field.positions())
    assert w.arm_id == w._arm.body_id and w.n_obstacles == len(w._field.obstacle_ids)
    w.close()
    assert w.client_id == -1
    w.close()  # idempotent
