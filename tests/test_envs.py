"""The registered gymnasium envs: checkers, action scale, eq. 1, rewards, ablation switches."""

from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from armreflex.sim.occupancy import OccupancyGrid
from armreflex.sw.fuzzy import FIXED_WEIGHTS
from armreflex.sw.global_plan import MOVES, global_observation, plan_with_policy
from armreflex.sw.observation import FIELDS, OBS_DIM
from armreflex.training import envs, registration, train_config
from armreflex.training.envs import (
    EnvConfigError,
    GlobalPlanEnv,
    LocalAvoidEnv,
    LocalEnvConfig,
    geodesic_distance,
)
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

FAST = {"scenes": ["dynamic", "static"], "predictor": "cv", "time_limit_s": 1.0}


@pytest.fixture(scope="module")
def local_env():
    env = LocalAvoidEnv(FAST)
    yield env
    env.close()


def test_registered_ids():
    for env_id in registration.ENTRY_POINTS:
        assert env_id in gym.registry


@pytest.mark.parametrize("env_id", [registration.LOCAL_ENV_ID, registration.END_TO_END_ENV_ID])
def test_local_envs_pass_checkers(env_id):
    env = gym.make(env_id, config=dict(FAST))
    try:
        gym_check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env.unwrapped, warn=False)
    finally:
        env.close()


def test_global_env_passes_checkers():
    env = gym.make(registration.GLOBAL_ENV_ID, config={"scenes": [], "random_map_fraction": 1.0})
    gym_check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped, warn=False)


def test_spaces_and_action_scale(local_env):
    assert local_env.observation_space.shape == (OBS_DIM,)
    assert local_env.action_space.low.tolist() == [-1.0] * 6
    obs, _ = local_env.reset(seed=3)
    assert local_env.observation_space.contains(obs)
    q0 = local_env.world.q.copy()
    a = np.array([1.0, -1.0, 0.5, 0.0, -0.5, 2.0], dtype=np.float32)  # 2.0 clipped to 1
    local_env.step(a)
    np.testing.assert_allclose(local_env.world.q - q0, [0.1, -0.1, 0.05, 0.0, -0.05, 0.1],
                               atol=1e-9)


def test_reset_is_seeded(local_env):
    o1, i1 = local_env.reset(seed=11)
    s1 = local_env.step(np.full(6, 0.3, dtype=np.float32))
    o2, i2 = local_env.reset(seed=11)
    s2 = local_env.step(np.full(6, 0.3, dtype=np.float32))
    assert i1["scene"] == i2["scene"] and i1["episode_seed"] == i2["episode_seed"]
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(s1[0], s2[0])
    assert s1[1] == s2[1]


def test_hint_follower_reaches_goal_with_bonus():
    """Following dq_hint in the (reachable, clear) welding scene advances waypoints to the goal."""
    env = LocalAvoidEnv({"scenes": ["welding"], "predictor": "cv", "waypoints": "line",
                         "time_limit_s": 10.0})
    try:
        obs, info = env.reset(seed=0, options={"episode_seed": 0})
        n_wp = info["n_waypoints"]
        assert n_wp >= 2
        passed, done, steps = 0, False, 0
        while not done:
            obs, _reward, term, trunc, step_info = env.step(obs[FIELDS["dq_hint"].slice])
            passed += step_info["waypoints_passed"]
            done = term or trunc
            steps += 1
        assert step_info["is_success"] and term and not step_info["collision"]
        assert passed == n_wp - 1  # every waypoint but the goal was passed (eq. 1)
        assert step_info["dist_goal_m"] < 0.02
        assert step_info["reward_terms"]["terminal"] == env.config.reach_bonus
    finally:
        env.close()


def test_reward_is_eq9_plus_documented_extras(local_env):
    local_env.reset(seed=5)
    _, reward, _, _, info = local_env.step(np.zeros(6, dtype=np.float32))
    t = info["reward_terms"]
    expected = local_env.config.reward_scale * (
        t["total"] + max(t["repel"], -local_env.config.repel_cap) + t["terminal"] + t["shaping"])
    assert reward == pytest.approx(expected, rel=1e-12)
    assert t["energy"] == 0.0  # zero action, zero eq.-5 term
    assert t["w1"] + t["w2"] + t["w3"] == pytest.approx(1.0)


def test_ablation_switches():
    env = LocalAvoidEnv({**FAST, "scenes": ["dynamic"], "predictor": "none",
                         "weights": "fixed"})
    try:
        obs, _ = env.reset(seed=1)
        for _ in range(5):
            obs, *_ = env.step(np.zeros(6, dtype=np.float32))
        for k in range(5):
            rel = obs[FIELDS[f"obs{k}_rel"].slice]
            np.testing.assert_array_equal(obs[FIELDS[f"obs{k}_pred_rel"].slice], rel)
        np.testing.assert_allclose(obs[FIELDS["fuzzy_weights"].slice], FIXED_WEIGHTS,
                                   rtol=1e-6)
    finally:
        env.close()


def test_cv_predictor_shifts_moving_obstacles():
    env = LocalAvoidEnv({**FAST, "scenes": ["dynamic"]})
    try:
        obs, _ = env.reset(seed=2)
        for _ in range(5):
            obs, *_ = env.step(np.zeros(6, dtype=np.float32))
        shift = [obs[FIELDS[f"obs{k}_pred_rel"].slice] - obs[FIELDS[f"obs{k}_rel"].slice]
                 for k in range(5)]
        assert max(float(np.abs(s).max()) for s in shift) > 1e-3
    finally:
        env.close()


def test_end_to_end_env_targets_goal():
    env = gym.make(registration.END_TO_END_ENV_ID, config=dict(FAST)).unwrapped
    try:
        obs, info = env.reset(seed=4)
        assert info["n_waypoints"] == 1 and env.config.predictor == "none"
        expected = (env.world.goal_pos - env.world.ee_pos) / 0.5
        np.testing.assert_allclose(obs[FIELDS["ee_to_waypoint"].slice],
                                   np.clip(expected, -4, 4), rtol=1e-5, atol=1e-6)
    finally:
        env.close()


@pytest.mark.parametrize("bad", [{"predictor": "kalman"}, {"weights": "learned"},
                                 {"scenes": []}, {"waypoint_eps_m": -1.0},
                                 {"reward": {"eta": -1.0}}, {"no_such_key": 1}])
def test_bad_local_config_raises(bad):
    with pytest.raises(EnvConfigError):
        LocalEnvConfig.from_mapping(bad)


def test_missing_lstm_file_raises():
    with pytest.raises(EnvConfigError, match="lstm_path"):
        LocalAvoidEnv({**FAST, "predictor": "lstm", "lstm_path": "/nonexistent/lstm.pt"})


def _corridor() -> OccupancyGrid:
    occ = np.ones((7, 3, 3), dtype=bool)
    occ[:, 1, 1] = False  # a straight corridor along x
    occ[3, 1, 1] = True  # blocked in the middle ...
    occ[2:5, 1, 2] = False  # ... with a detour over the top
    return OccupancyGrid(occ, np.zeros(3), 0.1)


def test_geodesic_distance_detour():
    grid = _corridor()
    d = geodesic_distance(grid.occupied, np.array([6, 1, 1]))
    assert d[6, 1, 1] == 0 and d[4, 1, 1] == 2
    assert d[2, 1, 1] == 6  # up, across 2, down, then 2 more
    assert d[0, 1, 1] == 8
    assert np.isinf(d[3, 1, 1]) and np.isinf(d[0, 0, 0])


def test_global_env_rewards_and_oracle_policy():
    grid = _corridor()
    cfg = {"scenes": ["static"], "random_map_fraction": 0.0, "reach_min_m": 0.0,
           "reach_max_m": 10.0, "min_start_goal_cells": 8}
    env = GlobalPlanEnv(cfg, maps=[grid])
    obs, info = env.reset(seed=0)
    assert obs.shape == (5**3 + 6,)
    assert info["geodesic_cells"] == 8  # only the two corridor ends are 8 apart
    start, goal = env._cell.copy(), env._goal.copy()
    # a refused move (into the wall) costs step cost + blocked penalty
    _, r, _, _, step_info = env.step(2)  # +y is a wall everywhere in the corridor
    assert step_info["blocked"] and r == pytest.approx(-0.05 - 1.0)
    np.testing.assert_array_equal(env._cell, start)

    class Oracle:
        def predict(self, o, deterministic=True):
            c = grid.cell_of(o[-3:])
            best = min(range(6), key=lambda a: _dist_after(c, a))
            return best, None

    dist = geodesic_distance(grid.occupied, goal)

    def _dist_after(c, a):
        n = c + MOVES[a]
        if np.any(n < 0) or np.any(n >= grid.occupied.shape) or grid.occupied[tuple(n)]:
            return np.inf
        return dist[tuple(n)]

    path = plan_with_policy(Oracle(), grid, grid.centre_of(start), grid.centre_of(goal))
    assert len(path) == 8
    np.testing.assert_allclose(path[-1], grid.centre_of(goal))
    total = 0.0
    for _ in range(8):
        _, r, term, trunc, _ = env.step(Oracle().predict(env._obs())[0])
        total += r
    assert term and not trunc
    assert total == pytest.approx(8 * (1.0 - 0.05) + 10.0)


def test_global_observation_layout():
    grid = _corridor()
    o = global_observation(grid, np.array([0, 1, 1]), np.array([6, 1, 1]))
    window = o[:125].reshape(5, 5, 5)
    assert window[2, 2, 2] == 0.0  # the current cell is free
    assert window[0, 2, 2] == 1.0  # outside the grid counts as occupied
    np.testing.assert_allclose(o[125:128], [6 * 0.1 / 0.5, 0, 0], rtol=1e-6)


def test_no_revisit_decoding_breaks_oscillation():
    grid = _corridor()

    class Oscillating:
        """Prefers −x on even x and +x on odd x: greedy decoding loops between two cells."""

        def logits(self, o):
            x = int(np.rint(o[-3] / 0.1))
            z = np.zeros(6)
            z[1 if x % 2 == 0 else 0] = 2.0
            z[0 if x % 2 == 0 else 1] = 1.0
            z[4] = 0.5  # then up
            return z

    start, goal = grid.centre_of((1, 1, 1)), grid.centre_of((6, 1, 1))
    greedy = plan_with_policy(Oscillating(), grid, start, goal, max_steps=20,
                              avoid_revisits=False)
    assert not np.allclose(greedy[-1], goal)
    path = plan_with_policy(Oscillating(), grid, start, goal, max_steps=20)
    np.testing.assert_allclose(path[-1], goal)
    assert len({tuple(np.round(p, 6)) for p in path}) == len(path)  # no cell twice


def test_importing_the_training_package_registers_the_envs_with_rgb_array():
    """``import armreflex.training`` registers the envs without loading torch or pybullet;
    the ``module:id`` form works too (gymnasium >= 1.0 has no plugin entry points)."""
    code = (
        "import sys, gymnasium as gym\n"
        "import armreflex.training\n"
        "assert 'armreflex/LocalAvoid-v0' in gym.registry\n"
        "assert 'torch' not in sys.modules and 'pybullet' not in sys.modules, 'heavy import'\n"
        "env = gym.make('armreflex.training.envs:armreflex/LocalAvoid-v0', render_mode='rgb_array',"
        " config={'scenes': ['static'], 'predictor': 'none'})\n"
        "env.reset(seed=0)\n"
        "frame = env.render()\n"
        "assert frame.ndim == 3 and frame.shape[2] == 3, frame.shape\n"
        "assert frame.dtype.name == 'uint8'\n"
        "g = gym.make('armreflex/GlobalPlan-v0', render_mode='rgb_array',"
        " config={'scenes': [], 'random_map_fraction': 1.0})\n"
        "g.reset(seed=0)\n"
        "assert g.render().shape[2] == 3\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and out.stdout.strip().endswith("ok"), out.stderr[-2000:]


def test_unknown_render_mode_raises():
    with pytest.raises(EnvConfigError, match="render_mode"):
        GlobalPlanEnv({"scenes": [], "random_map_fraction": 1.0}, render_mode="human")


def test_random_maps_share_the_scene_grid_convention():
    """Random training maps and World.static_occupancy put cell (i, j, k) at the same place."""
    from armreflex.sim.world import World, WorldConfig

    cfg = envs.GlobalEnvConfig()
    with World(WorldConfig(kinematic=True)) as w:
        w.reset("static", seed=0)
        scene = w.static_occupancy(cfg.resolution_m)
    rand = envs.random_grid(np.random.default_rng(0), cfg.grid_shape,
                            np.array(cfg.grid_origin_m), cfg.resolution_m)
    assert rand.shape == scene.shape
    np.testing.assert_array_equal(rand.origin_m, scene.origin_m)
    np.testing.assert_array_equal(rand.centre_of((3, 4, 5)), scene.centre_of((3, 4, 5)))


# --- the decision rate: [world] decision_hz (issue 34, item 1) ----------------------------

LOCAL_RUN = "[run]\nalgo = 'sac'\nenv = 'local'\n"


def test_the_local_env_runs_at_its_decision_rate():
    env = LocalAvoidEnv({**FAST, "decision_hz": 100, "max_dq_rad": 0.025,
                         "sensor_noise_m": [0.0, 0.005]})
    try:
        assert env.world.config.decision_period_s == 0.01
        assert env._observer.max_dq_rad == 0.025 and env._observer.gains.k_att == 0.125
        env.reset(seed=3)
        assert env.world.config.sensor_config.rate_hz == 100.0  # the sensor follows the rate
        q0 = env.world.q.copy()
        env.step(np.array([1.0, -1.0, 0.5, 0.0, -0.5, 2.0], dtype=np.float32))
        np.testing.assert_allclose(env.world.q - q0, [0.025, -0.025, 0.0125, 0.0, -0.0125,
                                                      0.025], atol=1e-9)
        assert env.world.time_s == pytest.approx(0.01)
    finally:
        env.close()
    assert LocalEnvConfig().decision_hz == 25 and LocalEnvConfig().max_dq_rad == 0.1


@pytest.mark.parametrize(("values", "match"), [
    ({"decision_hz": 100}, r"env\.max_dq_rad=0\.1: must be the joint-step bound at "
                           r"decision_hz = 100, 0\.025 rad"),
    ({"decision_hz": 30}, r"env\.decision_hz: 30 Hz is not a whole number of 200 Hz"),
    ({"decision_hz": 25, "max_dq_rad": 0.05}, r"env\.max_dq_rad=0\.05"),
])
def test_a_rate_and_a_step_bound_that_do_not_fit_are_refused(values, match):
    with pytest.raises(EnvConfigError, match=match):
        LocalEnvConfig.from_mapping(values)


def _config(tmp_path, text):
    path = tmp_path / "run.toml"
    path.write_text(text)
    return path


def test_a_training_config_sets_the_rate_in_its_world_table(tmp_path):
    assert train_config.decision_hz(train_config.load_config(_config(tmp_path, LOCAL_RUN))) == 25
    cfg = train_config.load_config(_config(
        tmp_path, LOCAL_RUN + "[world]\ndecision_hz = 100\n[env]\nmax_dq_rad = 0.025\n"))
    assert train_config.decision_hz(cfg) == 100
    assert train_config.env_config(cfg).decision_hz == 100
    assert train_config.env_config(cfg, evaluation=True).decision_hz == 100


@pytest.mark.parametrize(("text", "match"), [
    ("[world]\ndecision_hz = 30\n", r"run\.toml: \[world\] decision_hz=30: 30 Hz is not a "
                                   r"whole number of 200 Hz physics steps"),
    ("[world]\ndecision_hz = 10\n", r"\[world\] decision_hz=10: .*25-100 Hz"),
    ("[world]\ndecision_rate = 100\n", r"\[world\] unknown key\(s\) \['decision_rate'\]"),
    ("[world]\ndecision_hz = 100\n", r"\[env\] env\.max_dq_rad=0\.1: must be the joint-step"),
    ("[env]\ndecision_hz = 100\n", r"\[env\] decision_hz: .*\[world\] decision_hz"),
])
def test_a_bad_world_table_is_refused_with_one_line(tmp_path, text, match):
    with pytest.raises(train_config.TrainConfigError, match=match) as exc:
        train_config.load_config(_config(tmp_path, LOCAL_RUN + text))
    assert "\n" not in str(exc.value)
