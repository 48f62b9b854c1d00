"""SB3 learners: config checks, a smoke training of each learner, save / load / resume, export."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from armreflex.sw.policy_io import MLPPolicy
from armreflex.training import building, cli, learners
from armreflex.training.learners import TrainConfigError, load_config

SAC_SMOKE = """
[run]
name = "smoke_{algo}"
algo = "{algo}"
env = "{env}"
total_steps = 200
n_envs = 2
checkpoint_every = 100
log_every = 50
milestones = [100]

[env]
scenes = ["dynamic", "static"]
predictor = "{predictor}"
time_limit_s = 1.0

[algo]
buffer_size = 2000
learning_starts = 0
batch_size = 32
gradient_steps = 1

[policy]
pi = [16, 16]
qf = [16, 16]

[per]
{per}

[warmstart]
prefill_steps = 40
bc_steps = 20
critic_steps = 5

[eval]
episodes = 1
scenes = ["static"]
time_limit_s = 0.4
"""

PPO_SMOKE = """
[run]
name = "smoke_ppo"
algo = "ppo"
env = "global"
total_steps = 256
n_envs = 2
checkpoint_every = 128

[env]
scenes = []
random_map_fraction = 1.0

[algo]
n_steps = 64
batch_size = 32
n_epochs = 1
gae_lambda = 0.95

[policy]
pi = [16]
vf = [16]

[eval]
episodes = 3
"""


@pytest.fixture(autouse=True)
def _user_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))  # the manifest lock goes here


def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    ("algo", "env", "predictor", "per"),
    [("sac", "local", "cv", "enabled = true\nmode = \"reward\"\nreward_eps = 1.0"),
     ("sac", "end_to_end", "none", "enabled = true\nmode = \"td\""),
     ("ddpg", "end_to_end", "none", "")],
)
def test_off_policy_smoke_save_load_resume(tmp_path, algo, env, predictor, per):
    cfg = _write(tmp_path, f"{algo}.toml",
                 SAC_SMOKE.format(algo=algo, env=env, predictor=predictor, per=per))
    out = tmp_path / "models" / f"{algo}.zip"
    entry = learners.train(cfg, seed=1, out_path=out, progress=False)
    ckpt = out.with_name(out.stem + ".ckpt")
    assert out.is_file() and (ckpt / "model.zip").is_file()
    assert (ckpt / "replay_buffer.npz").is_file() and (ckpt / "model_100.zip").is_file()
    assert not (ckpt / "replay_buffer.pkl").exists()
    # total_steps = 200 learning steps after the 40 warm-start steps
    assert entry["learning_steps"] == 200 and entry["warm_start_steps"] == 40
    assert entry["steps"] == 240 and entry["seed"] == 1
    assert entry["warm_start"]["prefill_steps"] == 40
    res = entry["evaluation"]["static"]
    assert res["n_episodes"] == 1 and 0.0 <= res["success_rate"] <= 1.0
    manifest = json.loads((out.parent / "manifest.json").read_text())
    assert manifest["models"][out.stem]["steps"] == entry["steps"]
    state = json.loads((ckpt / "state.json").read_text())
    assert state["steps"] == entry["steps"] and state["learning_steps"] == 200
    assert not list(out.parent.glob("*.lock"))  # no stray manifest lock

    # resume continues from the checkpoint (and its replay buffer) up to the new total
    entry2 = learners.train(cfg, seed=1, steps=300, out_path=out, resume=True,
                            progress=False, eval_episodes=0)
    assert entry2["learning_steps"] == 300 and entry2["warm_start_steps"] == 40
    assert entry2["train_wall_s"] >= entry["train_wall_s"]

    if env == "local":  # the 100-step milestone shipped as a finished run would be
        shipped = tmp_path / "shipped"
        name = f"shipped_{algo}"
        assert cli.main(["ship", str(ckpt), "--steps", "100", "--config", str(cfg),
                         "--out", str(shipped / f"{name}.zip"), "--eval-episodes", "1"]) == 0
        entry3 = json.loads((shipped / "manifest.json").read_text())["models"][name]
        assert entry3["learning_steps"] == 100 and entry3["steps"] == 140
        assert "last checkpoint holds 300 learning steps" in entry3["note"]  # not "stopped"
        assert (shipped / f"{name}.ckpt" / "curve.csv").is_file()
        assert not (shipped / f"{name}.ckpt" / "model.zip").exists()  # not --resumable
        # its source is the config's run, not the file name: planners treat it as that run's
        assert MLPPolicy.load(shipped / f"{name}.npz").meta["source"] == \
            f"{load_config(cfg)['run']['name']}.zip"
        milestone = building.algo_class(algo, bool(per)).load(ckpt / "model_100.zip")
        obs = np.random.default_rng(1).uniform(-1, 1, (4, 69)).astype(np.float32)
        np.testing.assert_allclose(MLPPolicy.load(shipped / f"{name}.npz")(obs),
                                   0.1 * milestone.predict(obs, deterministic=True)[0],
                                   atol=1e-5)
        assert cli.main(["ship", str(ckpt), "--steps", "150", "--config", str(cfg),
                         "--out", str(shipped / f"{name}.zip")]) == 2  # no milestone at 150
        # shipped into its own run's folder: the checkpoint stays, model and entry are new
        assert cli.main(["ship", str(ckpt), "--steps", "100", "--config", str(cfg),
                         "--out", str(out), "--eval-episodes", "0"]) == 0
        assert (ckpt / "replay_buffer.npz").is_file() and (ckpt / "model_100.zip").is_file()
        assert json.loads((out.parent / "manifest.json").read_text())["models"][out.stem][
            "learning_steps"] == 100

    # the exported float policy is the model's deterministic action, in rad
    model = building.algo_class(algo, bool(per)).load(out)
    policy = MLPPolicy.load(out.with_suffix(".npz"))
    obs = np.random.default_rng(0).uniform(-1, 1, (8, 69)).astype(np.float32)
    action, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(policy(obs), 0.1 * action, atol=1e-5)


def _staged(folder: Path, name: str, tag: str) -> dict:
    """A model ``name`` in ``folder`` (files holding ``tag``) and its manifest entry."""
    folder.mkdir(parents=True, exist_ok=True)
    for suffix in (".zip", ".npz", "_image.npz"):
        (folder / f"{name}{suffix}").write_text(tag)
    (folder / f"{name}.ckpt").mkdir(exist_ok=True)
    (folder / f"{name}.ckpt" / f"{tag}.csv").write_text(tag)
    entry = {"file": f"{name}.zip", "tag": tag, "learning_curve": str(
        folder / f"{name}.ckpt" / f"{tag}.csv"), "validation": {"file": str(folder / "v.csv")}}
    manifest = folder / "manifest.json"
    data = json.loads(manifest.read_text()) if manifest.is_file() else {"models": {}}
    data["models"][name] = entry
    manifest.write_text(json.dumps(data))
    return entry


def test_promote_installs_a_staged_set_with_its_entries(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    models, staging = Path("models"), Path("models/candidates/300k")
    _staged(models, "local_sac", "old")
    _staged(models, "ddpg", "old")
    _staged(models / "seeds", "local_sac_seed1", "old")
    _staged(staging, "local_sac", "new")
    _staged(staging / "seeds", "local_sac_seed1", "new")
    (staging / "sac_only.zip").write_text("new")  # an entry without its policy file:
    data = json.loads((staging / "manifest.json").read_text())
    data["models"]["sac_only"] = {"file": "sac_only.zip"}
    (staging / "manifest.json").write_text(json.dumps(data))
    assert cli.main(["promote", str(staging), "--models", str(models)]) == 2
    err = capsys.readouterr().err
    assert "sac_only.npz: missing" in err and err.count("\n") == 1
    assert (models / "local_sac.zip").read_text() == "old"  # nothing written
    del data["models"]["sac_only"]
    (staging / "manifest.json").write_text(json.dumps(data))

    assert cli.main(["promote", str(staging), "--models", str(models)]) == 0
    assert "local_sac, seeds/local_sac_seed1" in capsys.readouterr().out
    for folder, name in ((models, "local_sac"), (models / "seeds", "local_sac_seed1")):
        assert all((folder / f"{name}{s}").read_text() == "new"
                   for s in (".zip", ".npz", "_image.npz"))
        assert [p.name for p in (folder / f"{name}.ckpt").iterdir()] == ["new.csv"]
        entry = json.loads((folder / "manifest.json").read_text())["models"][name]
        assert entry["tag"] == "new" and entry["file"] == f"{name}.zip"
        assert entry["learning_curve"] == str(folder / f"{name}.ckpt" / "new.csv")
        assert entry["validation"]["file"] == str(folder / "v.csv")
    kept = json.loads((models / "manifest.json").read_text())["models"]["ddpg"]
    assert kept["tag"] == "old" and (models / "ddpg.zip").read_text() == "old"
    assert cli.main(["promote", "nowhere", "--models", str(models)]) == 2
    assert "nowhere/manifest.json: missing" in capsys.readouterr().err


def test_stop_at_ends_the_run_early_on_the_whole_schedule(tmp_path):
    # stop_at = 100 of total_steps = 200: the run's model is its 100-step one, while PER's β
    # (annealed over the schedule) is only part-way, as at 100 steps of a 200-step run
    text = SAC_SMOKE.format(algo="sac", env="local", predictor="cv",
                            per='enabled = true\nmode = "reward"')
    cfg = _write(tmp_path, "stop.toml", text.replace("milestones = [100]",
                                                     "milestones = [100]\nstop_at = 100"))
    out = tmp_path / "stop.zip"
    entry = learners.train(cfg, seed=1, out_path=out, progress=False, eval_episodes=0,
                           manifest_path="")
    ckpt = out.with_name("stop.ckpt")
    assert entry["learning_steps"] == 100 and entry["steps"] == 140
    assert json.loads((ckpt / "state.json").read_text())["learning_steps"] == 100
    meta = json.loads(str(np.load(ckpt / "replay_buffer.npz")["meta"]))
    assert 0.6 < meta["beta"] < 0.9  # 0.4 + 0.6 * 136/240: not the 1.0 of a run's end
    stopped = building.algo_class("sac", True).load(out)
    milestone = building.algo_class("sac", True).load(ckpt / "model_100.zip")
    for a, b in zip(stopped.policy.state_dict().values(),
                    milestone.policy.state_dict().values(), strict=True):
        assert a.equal(b)
    with pytest.raises(TrainConfigError, match="stop_at"):
        load_config(_write(tmp_path, "bad.toml", text.replace("milestones = [100]",
                                                              "stop_at = -1")))


def test_ppo_smoke_and_export(tmp_path):
    cfg = _write(tmp_path, "ppo.toml", PPO_SMOKE)
    out = tmp_path / "ppo.zip"
    entry = learners.train(cfg, seed=0, out_path=out, progress=False, manifest_path="")
    assert entry["steps"] >= 256
    assert not (tmp_path / "manifest.json").exists()
    assert entry["evaluation"]["greedy"]["n_episodes"] == 3
    assert 0.0 <= entry["evaluation"]["no_revisit"]["success_rate"] <= 1.0
    from stable_baselines3 import PPO

    model = PPO.load(out)
    policy = MLPPolicy.load(out.with_suffix(".npz"))
    obs = np.random.default_rng(0).uniform(0, 1, (16, 131)).astype(np.float32)
    action, _ = model.predict(obs, deterministic=True)
    np.testing.assert_array_equal(policy(obs), action)


@pytest.mark.parametrize(
    ("text", "match"),
    [("[run]\nalgo = 'a2c'\nenv = 'local'\n", "algo"),
     ("[run]\nalgo = 'sac'\nenv = 'global'\n", "cannot train"),
     ("[run]\nalgo = 'sac'\nenv = 'local'\n[bogus]\n", "unknown section"),
     ("[run]\nalgo = 'sac'\nenv = 'local'\ntotal_steps = -5\n", "total_steps"),
     ("[run]\nalgo = 'sac'\nenv = 'local'\n[env]\npredictor = 'oracle'\n", "predictor"),
     ("[run\n", "invalid TOML")],
)
def test_bad_configs(tmp_path, text, match):
    with pytest.raises(TrainConfigError, match=match):
        load_config(_write(tmp_path, "bad.toml", text))


def test_shipped_configs_load():
    for name in ("local", "local_nolstm", "local_fixed", "sac_only", "ddpg", "global",
                 "local_where_needed"):  # experiment configs: tests/test_experiments.py
        cfg = load_config(cli.CONFIG_DIR / f"{name}.toml")
        assert cfg["run"]["algo"] in learners.ALGOS
    full = load_config(cli.CONFIG_DIR / "local.toml")
    # the shipped runs go to their schedule's end, which is their last milestone
    assert full["run"]["stop_at"] == 0 and full["run"]["milestones"][-1] == \
        full["run"]["total_steps"] == 400000
    assert full["policy"]["pi"] == [64, 64] and full["per"]["mode"] == "reward"
    assert load_config(cli.CONFIG_DIR / "global.toml")["algo"]["gae_lambda"] == 0.95


def test_cli_errors_are_one_line_on_stderr(tmp_path, capsys):
    for argv in (["local", "--config", str(tmp_path / "missing.toml")],
                 ["ddpg", "--config", str(cli.CONFIG_DIR / "global.toml")],
                 ["local", "--steps", "0"], ["lstm", "--seed", "-1"]):
        assert cli.main(argv) == 2
        captured = capsys.readouterr()
        err = captured.err.strip().splitlines()
        assert captured.out == "" and len(err) == 1 and err[0].startswith("error:"), argv


def test_export_reproduces_the_runs_actor_and_refuses_bad_input(tmp_path, capsys):
    residual = SAC_SMOKE.replace("[env]\n",
                                 '[env]\naction_mode = "residual"\nresidual_gain = 0.5\n')
    cfg = _write(tmp_path, "sac.toml", residual.format(algo="sac", env="local", predictor="cv",
                                                       per="enabled = false"))
    run = tmp_path / "run" / "local_sac.zip"
    learners.train(cfg, seed=1, out_path=run, progress=False, eval_episodes=0)
    out = tmp_path / "local_sac.npz"
    assert cli.main(["export", str(run), "--config", str(cfg), "--out", str(out)]) == 0
    got, written = MLPPolicy.load(out), MLPPolicy.load(run.with_suffix(".npz"))
    assert (got.head, got.residual_gain, got.residual_index, got.action_scale) == (
        written.head, written.residual_gain, written.residual_index, written.action_scale)
    for a, b in zip([*got.weights, *got.biases], [*written.weights, *written.biases],
                    strict=True):
        assert np.array_equal(a, b)
    assert got.meta["source"] == "smoke_sac.zip"  # the config's run, not the file name
    small = tmp_path / "small.npz"
    assert cli.main(["export", str(run), "--config", str(cfg), "--out", str(small),
                     "--residual-gain", "0.25"]) == 0
    smaller = MLPPolicy.load(small)
    assert smaller.residual_gain == 0.25 and np.array_equal(smaller.weights[0], got.weights[0])
    capsys.readouterr()
    (tmp_path / "bad.zip").write_text("not a zip")
    with zipfile.ZipFile(tmp_path / "other.zip", "w") as z:  # a zip, but no SB3 model
        z.writestr("data", "{}")
    shipped = Path(__file__).resolve().parents[1] / "models" / "local_sac.zip"  # not kept
    for argv in (["export", str(tmp_path / "missing.zip"), "--out", str(out)],
                 ["export", str(tmp_path / "bad.zip"), "--out", str(out)],
                 ["export", str(tmp_path / "other.zip"), "--out", str(out)],
                 ["export", str(shipped), "--out", str(out)],
                 ["export", str(run), "--config", str(cfg), "--out", str(tmp_path / "x.zip")],
                 ["export", str(run), "--config", str(cfg), "--out", str(out),
                  "--residual-gain", "2.5"]):  # past RESIDUAL_GAIN_MAX
        assert cli.main(argv) == 2, argv
        captured = capsys.readouterr()
        err = captured.err.strip().splitlines()
        assert captured.out == "" and len(err) == 1 and err[0].startswith("error:"), argv
        if argv[1] == str(shipped):  # the shipped model's SB3 zip: how to get it back
            assert "retrain it with scripts/train_all.sh" in err[0]


def test_add_train_parser_imports_no_sb3():
    import subprocess
    import sys

    code = ("import argparse, sys; from armreflex.training.cli import add_train_parser; "
            "p = argparse.ArgumentParser(); add_train_parser(p.add_subparsers()); "
            "print('stable_baselines3' in sys.modules, 'torch' in sys.modules)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.split() == ["False", "False"]


def test_reference_hint_follower_in_manifest(tmp_path):
    cfg = _write(tmp_path, "ref.toml", SAC_SMOKE.format(algo="sac", env="local", predictor="cv",
                                                      per="enabled = false"))
    manifest = tmp_path / "manifest.json"
    entry = learners.evaluate_reference(cfg, manifest, episodes=1)
    data = json.loads(manifest.read_text())
    assert data["references"]["hint_follower"]["eval_episodes_per_scene"] == 1
    assert entry["evaluation"]["static"]["n_episodes"] == 1
    assert data["models"] == {}


@pytest.mark.timeout(120)
def test_an_interrupted_subproc_step_does_not_hang_close():
    import gymnasium as gym
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = SubprocVecEnv([lambda: gym.make("CartPole-v1")] * 2)
    venv.reset()
    venv.step_async(np.zeros(2, dtype=np.int64))
    venv.remotes[0].recv()  # the interrupt lands after the first reply was read
    learners._forget_pending_steps(venv)
    venv.close()  # without the fix: waits on remote 0 forever
    assert all(not p.is_alive() for p in venv.processes)


def test_ship_wall_time_of_a_resumed_run_end(tmp_path):
    # a resumed run logs every log_every from where it resumed: no row need fall on its end
    from armreflex.training.ship import _wall_at

    curve = tmp_path / "curve.csv"
    curve.write_text("steps,wall_s,episodes,success,collision,return,learning_steps\n"
                     "114,1.0,1,0,0,0,104\n214,2.0,2,0,0,0,204\n")
    state = {"learning_steps": 300, "wall_s": 3.5}
    assert _wall_at(curve, 150, state) == 2.0
    assert _wall_at(curve, 300, state) == 3.5  # the run's end: the checkpoint's wall time
    with pytest.raises(TrainConfigError, match="no row at 250"):
        _wall_at(curve, 250, state)


def test_the_learner_is_split_by_concern_and_keeps_its_names():
    """One module per concern (config, building, callbacks, warm start, evaluation, export,
    manifest); ``armreflex.training.learners`` still gives what its importers use."""
    import inspect

    from armreflex.training import (
        callbacks,
        evaluation,
        export,
        manifest,
        train_config,
        warm_start,
    )

    assert inspect.isclass(callbacks.TrainCallback)  # a top-level class, not a closure
    assert callbacks.TrainCallback.__qualname__ == "TrainCallback"
    for module, names in ((train_config, ("load_config", "TrainConfigError", "hint_slice")),
                          (building, ("make_env", "make_vec_env", "build_model", "load_model")),
                          (warm_start, ("warm_start", "HintPolicy")),
                          (evaluation, ("evaluate_model", "validate_policy")),
                          (export, ("export_model", "export_policy")),
                          (manifest, ("manifest_entry", "evaluate_reference"))):
        for name in names:
            assert getattr(learners, name) is getattr(module, name), name
    for name in ("VALIDATION_FILE", "BEST_POLICY_FILE", "ALGOS", "TrainingInterrupted",
                 "_load_for_resume", "_sb3_logger", "_sigterm_as_interrupt",
                 "_export_with_config", "_forget_pending_steps"):
        assert hasattr(learners, name), name
