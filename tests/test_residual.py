"""The residual formulation: a zero residual is exactly the prior, end to end.

The policy head (sw.policy_io), the local env's ``action_mode = "residual"``,
the learner's warm start (which zeroes the actor's output layer) and the
exported actor agree on one rule: Δq = scale · clip(hint + g · a, −1, 1).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from armreflex.sw.observation import FIELDS, OBS_DIM
from armreflex.sw.policy_io import MLPPolicy, PolicyFileError, residual_action
from armreflex.training import learners
from armreflex.training.envs import EnvConfigError, LocalAvoidEnv, LocalEnvConfig

HINT = FIELDS["dq_hint"].slice
FAST = {"scenes": ["dynamic"], "predictor": "cv", "time_limit_s": 1.0,
        "action_mode": "residual", "residual_gain": 0.5}


def _policy(rng: np.random.Generator, zero_out: bool = False) -> MLPPolicy:
    w = [rng.normal(size=(8, OBS_DIM)), rng.normal(size=(6, 8))]
    b = [rng.normal(size=8), rng.normal(size=6)]
    if zero_out:
        w[-1][:] = 0.0
        b[-1][:] = 0.0
    return MLPPolicy(w, b, head="residual", action_scale=0.1, residual_gain=0.5,
                     residual_index=HINT.start)


def test_zero_residual_is_the_prior_and_the_sum_is_clipped():
    rng = np.random.default_rng(0)
    obs = rng.uniform(-1, 1, size=(5, OBS_DIM))
    np.testing.assert_array_equal(_policy(rng, zero_out=True)(obs), 0.1 * obs[:, HINT])
    got = residual_action(np.full((1, OBS_DIM), 0.9), np.ones((1, 6)), 0.5, HINT.start)
    np.testing.assert_array_equal(got, np.ones((1, 6)))  # 0.9 + 0.5 saturates at 1
    got = residual_action(np.full((1, OBS_DIM), -0.2), -np.ones((1, 6)), 0.5, HINT.start)
    np.testing.assert_allclose(got, np.full((1, 6), -0.7))


def test_residual_policy_round_trips_and_refuses_bad_fields(tmp_path: Path):
    rng = np.random.default_rng(1)
    pol = _policy(rng)
    back = MLPPolicy.load(pol.save(tmp_path / "p.npz"))
    assert (back.head, back.residual_gain, back.residual_index) == ("residual", 0.5, HINT.start)
    obs = rng.uniform(-1, 1, size=(3, OBS_DIM))
    np.testing.assert_array_equal(back(obs), pol(obs))
    with pytest.raises(PolicyFileError, match="residual_gain"):
        MLPPolicy(pol.weights, pol.biases, head="residual", residual_gain=0.0, residual_index=9)
    with pytest.raises(PolicyFileError, match="residual_index"):
        MLPPolicy(pol.weights, pol.biases, head="residual", residual_gain=0.5,
                  residual_index=OBS_DIM - 3)


def test_residual_env_with_zero_action_steps_the_hint():
    direct = LocalAvoidEnv({**FAST, "action_mode": "direct"})
    resid = LocalAvoidEnv(FAST)
    try:
        o1, _ = direct.reset(seed=3)
        o2, _ = resid.reset(seed=3)
        np.testing.assert_array_equal(o1, o2)
        for _ in range(10):
            o1, r1, *_ = direct.step(o1[HINT])
            o2, r2, *_ = resid.step(np.zeros(6))
            np.testing.assert_array_equal(o1, o2)
            assert r1 == r2
        # a residual moves the arm away from the hint step, bounded by the gain
        a = np.array([1.0, -1.0, 0.5, 0.0, 0.0, 0.0])
        want = np.clip(o2[HINT] + 0.5 * a, -1, 1)
        np.testing.assert_array_equal(resid.unit_action(a), want)
    finally:
        direct.close()
        resid.close()


def test_global_waypoints_are_the_deployed_layers():
    from armreflex.common.files import models_dir
    from armreflex.sim.task import ReachTask
    from armreflex.sw.global_plan import GlobalLayer

    env = LocalAvoidEnv({**FAST, "waypoints": "global", "scenes": ["cluttered"]})
    try:
        env.reset(seed=5, options={"episode_seed": 1_234_567})
        layer = GlobalLayer(MLPPolicy.load(models_dir() / "global_ppo.npz"))
        task = ReachTask()
        env.world.reset("cluttered", seed=1_234_567)  # the same episode, from its start
        layer.reset(env.world, task)
        np.testing.assert_array_equal(env.task.waypoints, task.waypoints)
        assert len(task.waypoints) >= 3  # a route: the start-goal segment is blocked here
    finally:
        env.close()


@pytest.mark.parametrize("bad", [{"action_mode": "delta"}, {"residual_gain": 0.0},
                                 {"residual_gain": 1.5}, {"sensor_noise_m": [0.02, 0.01]},
                                 {"sensor_noise_m": [0.0]}, {"waypoints": "rrt"},
                                 {"stall_s": -1.0}])
def test_bad_residual_settings_are_refused(bad):
    with pytest.raises(EnvConfigError):
        LocalEnvConfig.from_mapping(bad)


def test_config_base_merges_key_by_key(tmp_path: Path):
    (tmp_path / "base.toml").write_text(
        '[run]\nname = "base"\nalgo = "sac"\nenv = "local"\n[env]\nscenes = ["static"]\n'
        'predictor = "cv"\n[algo]\nbatch_size = 16\n')
    (tmp_path / "child.toml").write_text('base = "base.toml"\n[run]\nname = "child"\n'
                                         '[env]\npredictor = "none"\n')
    cfg = learners.load_config(tmp_path / "child.toml")
    assert cfg["run"]["name"] == "child" and cfg["run"]["algo"] == "sac"
    assert cfg["env"] == {"scenes": ["static"], "predictor": "none"}
    assert cfg["algo"]["batch_size"] == 16
    (tmp_path / "loop.toml").write_text('base = "loop.toml"\n')
    with pytest.raises(learners.TrainConfigError, match="include each other"):
        learners.load_config(tmp_path / "loop.toml")
    (tmp_path / "orphan.toml").write_text('base = "missing.toml"\n')
    with pytest.raises(learners.TrainConfigError, match=r"missing\.toml: no such config"):
        learners.load_config(tmp_path / "orphan.toml")


def test_shipped_configs_share_the_local_layers_settings():
    cfgs = {n: learners.load_config(Path("training/configs") / f"{n}.toml")
            for n in ("local", "sac_only", "local_nolstm", "local_fixed", "ddpg")}
    for name, cfg in cfgs.items():
        assert cfg["run"]["total_steps"] == cfgs["local"]["run"]["total_steps"], name
        assert cfg["run"]["stop_at"] == cfgs["local"]["run"]["stop_at"], name
        assert cfg["policy"]["pi"] == [64, 64], name
        assert cfg["env"]["action_mode"] == "residual", name
        assert cfg["env"]["scenes"] == cfgs["local"]["env"]["scenes"], name
    # DDPG is written out in full (no base: it takes no ent_coef); every key it shares with
    # local.toml but the planner's own (goal, no predictor) has local.toml's value
    local, ddpg = cfgs["local"], cfgs["ddpg"]
    own = {("run", "name"), ("run", "algo"), ("run", "env"), ("env", "predictor"),
           ("env", "waypoints")}
    for section in ("run", "env", "algo", "policy", "eval", "warmstart"):
        for key, value in ddpg[section].items():
            if (section, key) not in own and key in local[section]:
                assert value == local[section][key], (section, key)


def test_the_envs_goal_fade_is_the_hints():
    """``env.apf_goal_fade_m`` sets the APF step behind ``dq_hint``; 0 is the deployed default."""
    from armreflex.sw.apf import APFGains, apf_step

    env = LocalAvoidEnv({**FAST, "apf_goal_fade_m": 0.1})
    try:
        assert env._observer.gains == APFGains(goal_fade_m=0.1)
        obs, _ = env.reset(seed=3)
        st = env.world.snapshot()
        hint = apf_step(st.q, st.ee_pos, env.task.waypoint, st.goal_pos, st.arm_points_m,
                        st.obstacle_points_m, APFGains(goal_fade_m=0.1), frames=st.dh_frames,
                        spheres_m=st.spheres_m, table=(st.table_arm_point_m, st.table_point_m))
        np.testing.assert_allclose(obs[HINT], hint / 0.1, atol=1e-6)
    finally:
        env.close()
    default = LocalAvoidEnv(FAST)
    try:
        assert default._observer.gains is None  # the deployed APFGains()
    finally:
        default.close()
    with pytest.raises(EnvConfigError, match="apf_goal_fade_m"):
        LocalEnvConfig.from_mapping({"apf_goal_fade_m": -0.1})


def test_each_finetune_config_is_its_stage_one_behind_the_deployed_prior():
    """finetune/<c>.toml = <c>.toml + 50k steps + the deployed goal fade, nothing else."""
    root = Path("training/configs")
    block = {("run", "total_steps"): 450000,
             ("run", "milestones"): [100000, 200000, 300000, 400000, 450000],
             ("env", "apf_goal_fade_m"): 0.0}
    names = sorted(p.stem for p in (root / "finetune").glob("*.toml"))
    assert names == ["ddpg", "local", "local_fixed", "local_nolstm", "sac_only"]
    for name in names:
        stage1 = learners.load_config(root / f"{name}.toml")
        stage2 = learners.load_config(root / "finetune" / f"{name}.toml")
        assert stage1["env"]["apf_goal_fade_m"] == 0.1, name  # the earlier prior
        assert stage1["run"]["total_steps"] == 400000, name
        for section in set(stage1) | set(stage2):
            if not isinstance(stage1.get(section), dict):
                continue
            for key in set(stage1[section]) | set(stage2[section]):
                want = block.get((section, key), stage1[section].get(key))
                assert stage2[section].get(key) == want, (name, section, key)
