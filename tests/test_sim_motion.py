"""Obstacle motion models: bounds, speeds, seeding and the factory's errors."""

import numpy as np
import pytest
from armreflex.sim.motion import (
    MAX_PATH_POINTS,
    MAX_SPEED_MPS,
    MAX_YAW_RATE_RADPS,
    MOTION_KINDS,
    WORKSPACE_BOUNDS,
    MotionSpecError,
    make_motion,
    sample_trajectories,
)


@pytest.mark.parametrize("kind", [*MOTION_KINDS, "mixed"])
def test_sample_trajectories_bounded_seeded(kind):
    a = sample_trajectories(kind, 20, 8.0, 0.1, seed=5)
    b = sample_trajectories(kind, 20, 8.0, 0.1, seed=5)
    c = sample_trajectories(kind, 20, 8.0, 0.1, seed=6)
    assert a.shape == (20, 81, 3)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    eps = 1e-9
    assert np.all(a >= WORKSPACE_BOUNDS[0] - eps) and np.all(a <= WORKSPACE_BOUNDS[1] + eps)
    speed = np.linalg.norm(np.diff(a, axis=1), axis=2) / 0.1
    assert speed.max() <= 0.5 + 1e-6


def test_speed_and_velocity_consistent():
    rng = np.random.default_rng(0)
    for kind in ("linear_bounce", "turning", "stop_and_go"):
        m = make_motion({"kind": kind, "speed_mps": [0.1, 0.5]}, rng)
        for _ in range(400):
            p0, v0 = m.position, m.velocity
            m.step(0.005)
            s = float(np.linalg.norm(v0))
            assert s <= 0.5 + 1e-9
            assert kind == "stop_and_go" or s >= 0.1 - 1e-9
            # away from a bounce, the displacement is the velocity times dt
            if np.all(m.velocity == v0):
                np.testing.assert_allclose(m.position - p0, v0 * 0.005, atol=1e-12)


def test_turning_turns_and_stop_and_go_stops():
    rng = np.random.default_rng(1)
    t = make_motion(
        {"kind": "turning", "yaw_rate_radps": 1.0, "bounds": [[-9, -9, 0], [9, 9, 1]]}, rng
    )
    v0 = t.velocity
    for _ in range(100):
        t.step(0.005)  # 0.5 s at 1 rad/s: heading changes by 0.5 rad unless it flipped
    ang = np.arccos(
        np.clip(v0 @ t.velocity / np.linalg.norm(v0) / np.linalg.norm(t.velocity), -1, 1)
    )
    assert ang > 0.05
    s = make_motion({"kind": "stop_and_go", "move_s": 0.5, "stop_s": 0.5}, rng)
    speeds = []
    for _ in range(800):
        s.step(0.005)
        speeds.append(np.linalg.norm(s.velocity))
    speeds = np.array(speeds)
    assert np.any(speeds == 0.0) and np.any(speeds > 0.09)


def test_conveyor_follows_belt_and_wraps():
    path = [[0.3, -0.4, 0.2], [0.3, 0.2, 0.2], [0.7, 0.2, 0.2]]
    m = make_motion(
        {"kind": "conveyor", "path": path, "speed_mps": 0.4, "phase": 0.0}, np.random.default_rng(0)
    )
    np.testing.assert_allclose(m.position, path[0])
    length = m.length_m
    assert 0.9 < length < 1.0  # rounded corner is a bit shorter than 1.0 m
    pos = []
    for _ in range(int(length / 0.4 / 0.005) + 20):
        m.step(0.005)
        pos.append(m.position)
        assert abs(np.linalg.norm(m.velocity) - 0.4) < 1e-9
    pos = np.array(pos)
    assert np.all(np.abs(pos[:, 2] - 0.2) < 1e-12)
    jumps = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    assert jumps.max() > 0.5  # wrapped back to the start once
    assert np.sum(jumps > 0.01) == 1


def test_seeded_reset_reproducible():
    spec = {"kind": "stop_and_go"}
    a = make_motion(spec, np.random.default_rng(3))
    b = make_motion(spec, np.random.default_rng(3))
    for _ in range(300):
        a.step(0.01)
        b.step(0.01)
    np.testing.assert_array_equal(a.position, b.position)


@pytest.mark.parametrize(
    ("spec", "field"),
    [
        ({"kind": "spiral"}, "motion.kind"),
        ({"kind": "linear_bounce", "speed_mps": [0.5, 0.1]}, "motion.speed_mps"),
        ({"kind": "linear_bounce", "speed_mps": "fast"}, "motion.speed_mps"),
        ({"kind": "linear_bounce", "bounds": [[0, 0, 0]]}, "motion.bounds"),
        ({"kind": "conveyor"}, "motion.path"),
        ({"kind": "conveyor", "path": [[0, 0, 0], [1, 0, 0]], "phase": 2}, "motion.phase"),
        ({"kind": "stop_and_go", "move_s": 0}, "move_s"),
        ({"kind": ["turning"]}, "motion.kind"),
        # a typo is refused like any other unknown key, in every kind
        ({"kind": "linear_bounce", "sped_mps": [0.1, 0.5]}, "motion.sped_mps"),
        ({"kind": "turning", "move_s": 1.0}, "motion.move_s"),
        ({"kind": "stop_and_go", "yaw_rate_radps": 1.0}, "motion.yaw_rate_radps"),
        ({"kind": "conveyor", "path": [[0, 0, 0], [1, 0, 0]], "planar": True}, "motion.planar"),
        # caps
        ({"kind": "linear_bounce", "speed_mps": [0.1, 1e6]}, "motion.speed_mps"),
        ({"kind": "stop_and_go", "speed_mps": MAX_SPEED_MPS * 1.01}, "motion.speed_mps"),
        (
            {"kind": "conveyor", "path": [[0, 0, 0], [1, 0, 0]], "speed_mps": 10.0},
            "motion.speed_mps",
        ),
        ({"kind": "turning", "yaw_rate_radps": MAX_YAW_RATE_RADPS + 1}, "motion.yaw_rate_radps"),
        ({"kind": "conveyor", "path": [[0, 0, i] for i in range(MAX_PATH_POINTS + 1)]},
         "motion.path"),
        # flags are booleans, not truthy strings
        ({"kind": "linear_bounce", "planar": "no"}, "motion.planar"),
        ({"kind": "conveyor", "path": [[0, 0, 0], [1, 0, 0]], "closed": 1}, "motion.closed"),
        ({"kind": "stop_and_go", "redirect": "false"}, "motion.redirect"),
    ],
)
def test_bad_specs(spec, field):
    with pytest.raises(MotionSpecError, match=field):
        make_motion(spec, np.random.default_rng(0))


def test_caps_are_inclusive():
    rng = np.random.default_rng(0)
    m = make_motion({"kind": "linear_bounce", "speed_mps": MAX_SPEED_MPS}, rng)
    assert abs(np.linalg.norm(m.velocity) - MAX_SPEED_MPS) < 1e-12
    make_motion({"kind": "turning", "yaw_rate_radps": MAX_YAW_RATE_RADPS}, rng)
    path = [[0.3, 0.0, 0.1 + 0.001 * i] for i in range(MAX_PATH_POINTS)]
    make_motion({"kind": "conveyor", "path": path}, rng)


def test_bad_sample_args():
    with pytest.raises(MotionSpecError, match="unknown kind"):
        sample_trajectories("zigzag", 2, 1.0, 0.1, 0)
    with pytest.raises(MotionSpecError):
        sample_trajectories("turning", 2, -1.0, 0.1, 0)


def _run(m, seconds: float, dt: float = 0.005) -> np.ndarray:
    out = []
    for _ in range(round(seconds / dt)):
        m.step(dt)
        out.append(m.position)
    return np.array(out)


def test_reach_darts_at_the_arm_from_the_far_face_and_comes_back():
    bounds = [[0.3, -0.45, 0.15], [0.8, 0.45, 0.6]]
    spec = {"kind": "reach", "speed_mps": 0.8, "hold_s": 0.3, "pause_s": 0.5,
            "bounds": bounds}
    m = make_motion(spec, np.random.default_rng(3))
    home = m.position
    assert home[0] == bounds[1][0]  # starts on the far face, away from the robot
    arm = np.array([0.4, -0.3, 0.3])
    m.set_targets(arm_m=arm)
    path = _run(m, 0.5 + np.linalg.norm(arm - home) / 0.8 + 0.1)
    assert np.min(np.linalg.norm(path - arm, axis=1)) < 1e-9  # it got there
    speeds = np.linalg.norm(np.diff(path, axis=0), axis=1) / 0.005
    assert speeds.max() <= 0.8 + 1e-9
    back = _run(m, 0.3 + np.linalg.norm(arm - home) / 0.8 + 0.1)
    assert np.min(np.linalg.norm(back - home, axis=1)) < 1e-9  # and back home


def test_dwell_rests_beside_the_goal_for_its_dwell_time():
    spec = {"kind": "dwell", "speed_mps": 0.3, "dwell_s": 2.0, "away_s": 1.0,
            "offset_m": 0.05, "delay_s": 0.0}
    m = make_motion(spec, np.random.default_rng(5))
    goal = np.array([0.5, 0.3, 0.3])
    m.set_targets(goal_m=goal)
    path = _run(m, 6.0)
    d = np.linalg.norm(path - goal, axis=1)
    near = d < 0.05 + 1e-9
    assert near.any()
    first = int(np.argmax(near))
    rest = path[first:first + round(2.0 / 0.005) - 1]
    assert np.ptp(rest, axis=0).max() == 0.0  # still for the whole dwell
    assert abs(np.linalg.norm(rest[0, :2] - goal[:2]) - 0.05) < 1e-9  # 5 cm beside the goal


def test_targeted_kinds_repeat_from_the_same_seed():
    for spec in ({"kind": "reach", "speed_mps": [0.5, 1.0]},
                 {"kind": "dwell", "speed_mps": [0.2, 0.4]}):
        runs = []
        for _ in range(2):
            m = make_motion(spec, np.random.default_rng(11))
            m.set_targets(goal_m=np.array([0.5, 0.3, 0.3]), arm_m=np.array([0.4, -0.2, 0.3]))
            runs.append(_run(m, 4.0))
        np.testing.assert_array_equal(runs[0], runs[1])
