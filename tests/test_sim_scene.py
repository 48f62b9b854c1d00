"""Scene TOML loading, validation errors and seeded start/goal sampling."""

import numpy as np
import pytest
from armreflex.sim import kinematics as kin
from armreflex.sim.scene import (
    MAX_OBSTACLES,
    MAX_SAMPLING_TRIES,
    MAX_SCENE_FILE_BYTES,
    MAX_TIME_LIMIT_S,
    SceneError,
    arm_clearance_estimate,
    list_scenes,
    load_scene,
    sample_task,
)

EXPECTED = {  # name: (static, dynamic)
    "static": (5, 0),
    "dynamic": (0, 5),
    "assembly": (3, 2),
    "warehouse": (8, 4),
    "narrow": (6, 1),
    "welding": (4, 4),
}

BOX = """[[static_obstacles]]
shape = "box"
position = [0.5, 0.0, 0.15]
half_extents_m = [0.06, 0.06, 0.15]
"""
GOOD = f"""
name = "t"
[sampling]
start_region = [[0.35, -0.5, 0.15], [0.6, -0.3, 0.45]]
goal_region = [[0.35, 0.3, 0.15], [0.6, 0.5, 0.45]]
{BOX}[[dynamic_obstacles]]
radius_m = 0.05
motion = {{ kind = "turning", bounds = [[0.3, -0.3, 0.2], [0.7, 0.3, 0.5]] }}
"""
MOTION = 'motion = { kind = "turning", bounds = [[0.3, -0.3, 0.2], [0.7, 0.3, 0.5]] }'


def test_bundled_scenes_load_with_expected_counts():
    assert set(list_scenes()) >= set(EXPECTED)
    for name, (ns, nd) in EXPECTED.items():
        s = load_scene(name)
        assert (len(s.static), len(s.dynamic)) == (ns, nd), name
    assert load_scene("dynamic").dynamic_count == (3, 5)
    assert len(load_scene("welding").belts) == 2


@pytest.mark.parametrize("name", list(EXPECTED))
def test_sampled_tasks_valid_and_seeded(name):
    scene = load_scene(name)
    counts = set()
    for seed in range(8):
        a = sample_task(scene, np.random.default_rng(seed))
        b = sample_task(scene, np.random.default_rng(seed))
        np.testing.assert_array_equal(a.start_q, b.start_q)
        np.testing.assert_array_equal(a.goal_pos, b.goal_pos)
        np.testing.assert_array_equal(a.dynamic_index, b.dynamic_index)
        for ma, mb in zip(a.motions, b.motions, strict=True):
            np.testing.assert_array_equal(ma.position, mb.position)
        counts.add(len(a.motions))
        lo, hi = scene.dynamic_count
        assert lo <= len(a.motions) <= hi
        start_ee = kin.ee_position(a.start_q)
        assert np.all(start_ee >= scene.sampling.start_region[0] - 2e-3)
        assert np.all(start_ee <= scene.sampling.start_region[1] + 2e-3)
        assert np.linalg.norm(a.goal_pos - start_ee) >= scene.sampling.min_start_goal_m - 2e-3
        np.testing.assert_allclose(kin.ee_position(a.goal_q), a.goal_pos)
        pos = np.array([m.position for m in a.motions]).reshape(-1, 3)
        r = np.array([scene.dynamic[i].radius_m for i in a.dynamic_index])
        clear, table = arm_clearance_estimate(scene, a.start_q, pos, r)
        assert clear >= scene.sampling.clearance_margin_m and table > 0
        assert np.all(a.start_q >= kin.JOINT_LOWER) and np.all(a.start_q <= kin.JOINT_UPPER)
    if name == "dynamic":
        assert len(counts) > 1  # the active count is sampled per episode


def test_different_seeds_differ():
    s = load_scene("static")
    a = sample_task(s, np.random.default_rng(0))
    b = sample_task(s, np.random.default_rng(1))
    assert not np.array_equal(a.goal_pos, b.goal_pos)


def test_unknown_scene():
    with pytest.raises(SceneError, match="nosuchscene: name: unknown scene"):
        load_scene("nosuchscene")


def test_missing_file(tmp_path):
    with pytest.raises(SceneError, match="file: cannot read"):
        load_scene(tmp_path / "absent.toml")


def _write(tmp_path, text):
    p = tmp_path / "scene.toml"
    p.write_text(text)
    return p


def test_good_custom_file(tmp_path):
    s = load_scene(_write(tmp_path, GOOD))
    assert s.name == "t" and len(s.static) == 1 and len(s.dynamic) == 1
    sample_task(s, np.random.default_rng(0))


def test_malformed_toml(tmp_path):
    p = _write(tmp_path, GOOD + "\nthis is = = not toml\n")
    with pytest.raises(SceneError) as e:
        load_scene(p)
    assert str(p) in str(e.value) and "toml: malformed TOML" in str(e.value)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize(
    ("old", "new", "field"),
    [
        ('shape = "box"', 'shape = "torus"', "static_obstacles[0].shape"),
        ("position = [0.5, 0.0, 0.15]", "position = [0.5, 0.0]", "static_obstacles[0].position"),
        (
            "position = [0.5, 0.0, 0.15]",
            "position = [0.5, 0.0, nan]",
            "static_obstacles[0].position[2]",
        ),
        (
            "half_extents_m = [0.06, 0.06, 0.15]",
            "half_extents_m = [0.06, -1, 0.15]",
            "static_obstacles[0].half_extents_m",
        ),
        ("half_extents_m = [0.06, 0.06, 0.15]", "", "static_obstacles[0].half_extents_m"),
        (
            "position = [0.5, 0.0, 0.15]",
            "position = [0.05, 0.0, 0.15]",
            "static_obstacles[0].position",
        ),  # inside the base keep-out
        ("radius_m = 0.05", "radius_m = 0", "dynamic_obstacles[0].radius_m"),
        ("radius_m = 0.05", 'radius_m = "big"', "dynamic_obstacles[0].radius_m"),
        ('kind = "turning"', 'kind = "spiral"', "dynamic_obstacles[0].motion.kind"),
        (
            'kind = "turning",',
            'kind = "turning", speed_mps = [0.5, 0.1],',
            "dynamic_obstacles[0].motion.speed_mps",
        ),
        ('name = "t"', 'name = "t"\ncolour = 3', "colour"),
        ('name = "t"', 'name = "t"\ndynamic_count = [2, 3]', "dynamic_count"),
        ('name = "t"', 'name = "t"\ntime_limit_s = -1', "time_limit_s"),
        ("goal_region = [[0.35, 0.3, 0.15], [0.6, 0.5, 0.45]]", "", "sampling.goal_region"),
        (
            "goal_region = [[0.35, 0.3, 0.15], [0.6, 0.5, 0.45]]",
            "goal_region = [[0.6, 0.3, 0.15], [0.35, 0.5, 0.45]]",
            "sampling.goal_region",
        ),
        (
            "goal_region = [[0.35, 0.3, 0.15], [0.6, 0.5, 0.45]]",
            "goal_region = [[2.0, 2.0, 0.15], [2.5, 2.5, 0.45]]",
            "sampling.goal_region",
        ),
        ("[sampling]", "[sampling]\nmax_tries = 0", "sampling.max_tries"),
        # caps
        ("[sampling]", f"[sampling]\nmax_tries = {MAX_SAMPLING_TRIES + 1}", "sampling.max_tries"),
        ('name = "t"', f'name = "t"\ntime_limit_s = {MAX_TIME_LIMIT_S + 1}', "time_limit_s"),
        (BOX, BOX * (MAX_OBSTACLES + 1), "static_obstacles"),
        (
            'kind = "turning",',
            'kind = "turning", speed_mps = [0.1, 1e6],',
            "dynamic_obstacles[0].motion.speed_mps",
        ),
        # unknown keys in every table, the motion table included
        (
            'kind = "turning",',
            'kind = "turning", sped_mps = 0.2,',
            "dynamic_obstacles[0].motion.sped_mps",
        ),
        ("[sampling]", "[sampling]\nmax_try = 5", "sampling.max_try"),
        ('shape = "box"', 'shape = "box"\ncolor = 1', "static_obstacles[0].color"),
        # the loop's settings: [world] decision_hz, supported rates only
        (MOTION, MOTION + "\n[world]\ndecision_hz = 30", "world.decision_hz"),
        (MOTION, MOTION + "\n[world]\ndecision_hz = 200", "world.decision_hz"),
        (MOTION, MOTION + '\n[world]\ndecision_hz = "fast"', "world.decision_hz"),
        (MOTION, MOTION + "\n[world]\ndecision_rate = 25", "world.decision_rate"),
        ('name = "t"', 'name = "t"\nworld = 100', "world"),
    ],
)
def test_invalid_fields(tmp_path, old, new, field):
    assert old in GOOD
    p = _write(tmp_path, GOOD.replace(old, new, 1))
    with pytest.raises(SceneError) as e:
        load_scene(p)
    assert e.value.field == field
    assert str(e.value).startswith(f"{p}: {field}: ")
    assert "\n" not in str(e.value)


def test_binary_file_names_the_file(tmp_path):
    p = tmp_path / "scene.toml"
    p.write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe" * 10)
    with pytest.raises(SceneError) as e:
        load_scene(p)
    assert str(e.value).startswith(f"{p}: file: not UTF-8")


def test_oversized_file_is_refused_before_parsing(tmp_path):
    p = _write(tmp_path, GOOD + "#" * MAX_SCENE_FILE_BYTES)
    with pytest.raises(SceneError, match="file: larger than the cap"):
        load_scene(p)


def test_caps_admit_their_limits(tmp_path):
    text = GOOD.replace('name = "t"', f'name = "t"\ntime_limit_s = {MAX_TIME_LIMIT_S}')
    text = text.replace("[sampling]", f"[sampling]\nmax_tries = {MAX_SAMPLING_TRIES}")
    s = load_scene(_write(tmp_path, text))
    assert s.time_limit_s == MAX_TIME_LIMIT_S and s.sampling.max_tries == MAX_SAMPLING_TRIES


def test_goal_region_inside_obstacle_is_unreachable(tmp_path):
    text = GOOD.replace(
        "goal_region = [[0.35, 0.3, 0.15], [0.6, 0.5, 0.45]]",
        "goal_region = [[0.48, -0.02, 0.05], [0.52, 0.02, 0.25]]\nmax_tries = 30",
    )
    s = load_scene(_write(tmp_path, text))
    with pytest.raises(SceneError, match=r"sampling\.goal_region: no collision-free"):
        sample_task(s, np.random.default_rng(0))


def test_start_region_too_far_for_ik(tmp_path):
    # within the coarse reach bound but beyond every IK solution at this height
    text = GOOD.replace(
        "start_region = [[0.35, -0.5, 0.15], [0.6, -0.3, 0.45]]",
        "start_region = [[0.93, -0.05, 0.05], [0.95, 0.0, 0.06]]\nmax_tries = 20",
    )
    s = load_scene(_write(tmp_path, text))
    with pytest.raises(SceneError, match=r"sampling\.start_region"):
        sample_task(s, np.random.default_rng(0))


def test_a_scene_sets_its_decision_rate_in_its_world_table(tmp_path):
    assert load_scene(_write(tmp_path, GOOD)).decision_hz is None  # the default: 25 Hz
    s = load_scene(_write(tmp_path, GOOD.replace(MOTION, MOTION + "\n[world]\ndecision_hz = 100")))
    assert s.decision_hz == 100
    assert all(load_scene(n).decision_hz is None for n in list_scenes())  # shipped: 25 Hz
