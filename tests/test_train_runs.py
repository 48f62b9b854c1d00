"""Training runs you can trust: learning steps apart from the warm start, checkpoints from
the start, resume (or a clear refusal), Ctrl-C messages, a compressed replay buffer that
restores exactly, SB3 logs in the run's folder, errors on stderr."""

from __future__ import annotations

import json
import logging
import os
import signal
import tempfile
from pathlib import Path

import numpy as np
import pytest
from armreflex.training import checkpoint as ck
from armreflex.training import cli, learners
from armreflex.training.per import PrioritizedReplayBuffer
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer

RUN = """
[run]
name = "run"
algo = "sac"
env = "local"
total_steps = {steps}
n_envs = 2
checkpoint_every = {every}
checkpoint_every_s = {every_s}
log_every = 1000

[env]
scenes = ["static"]
predictor = "cv"
time_limit_s = 1.0

[algo]
buffer_size = 4000
learning_starts = 0
batch_size = 16
gradient_steps = 1
prior_alpha = 2.5

[policy]
pi = [8]
qf = [8]

[per]
enabled = true
mode = "td"

[warmstart]
prefill_steps = {prefill}
bc_steps = 5
critic_steps = 2

[eval]
episodes = 0
"""


@pytest.fixture(autouse=True)
def _user_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))


def _config(tmp_path: Path, steps: int = 40, every: int = 10**6, every_s: float = 0.0,
            prefill: int = 20) -> Path:
    p = tmp_path / "run.toml"
    p.write_text(RUN.format(steps=steps, every=every, every_s=every_s, prefill=prefill))
    return p


def _checkpoint_steps(caplog) -> list[int]:
    return [r.args[1] for r in caplog.records if r.msg.startswith("%s: checkpoint at")]


def _fill(buffer: ReplayBuffer, n: int, rng: np.random.Generator) -> None:
    """Episodes of 5 steps: next_obs is the following obs except at episode ends."""
    obs = rng.normal(size=(buffer.n_envs, 3)).astype(np.float32)
    for t in range(n):
        nxt = rng.normal(size=obs.shape).astype(np.float32)
        done = np.full(buffer.n_envs, t % 5 == 4)
        buffer.add(obs, nxt, rng.normal(size=(buffer.n_envs, 2)).astype(np.float32),
                   rng.normal(size=buffer.n_envs), done, [{} for _ in range(buffer.n_envs)])
        obs = rng.normal(size=obs.shape).astype(np.float32) if done[0] else nxt


def _assert_same_buffer(a: ReplayBuffer, b: ReplayBuffer) -> None:
    assert (a.pos, a.full) == (b.pos, b.full)
    for name in ("observations", "next_observations", "actions", "rewards", "dones",
                 "timeouts"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    if isinstance(a, PrioritizedReplayBuffer):
        n = a.n_filled()
        np.testing.assert_array_equal(a.tree.get(np.arange(n)), b.tree.get(np.arange(n)))
        assert (a.tree.total, a.tree.min, a.max_priority, a._r_min) == (
            b.tree.total, b.tree.min, b.max_priority, b._r_min)


@pytest.mark.parametrize(("cls", "kwargs", "n"), [
    (ReplayBuffer, {}, 7),                                # partly filled
    (PrioritizedReplayBuffer, {"mode": "td"}, 23),        # wrapped around
    (PrioritizedReplayBuffer, {"mode": "reward"}, 16),
])
def test_replay_buffer_round_trip_is_exact(tmp_path, cls, kwargs, n) -> None:
    obs, act = spaces.Box(-5, 5, (3,), np.float32), spaces.Box(-1, 1, (2,), np.float32)
    rng = np.random.default_rng(0)
    src = cls(20, obs, act, device="cpu", n_envs=2, **kwargs)
    _fill(src, n, rng)
    if kwargs.get("mode") == "td":
        src.update_priorities(np.arange(6), rng.normal(size=6))
    path = ck.save_replay_buffer(src, tmp_path / "buf.npz")
    assert oct(path.stat().st_mode & 0o777) == "0o644"
    with np.load(path, allow_pickle=False) as z:  # only episode ends and the newest are kept
        assert 0 < len(z["next_observations_kept"]) < 2 * min(n, 10)
    dst = cls(20, obs, act, device="cpu", n_envs=2, **kwargs)
    _fill(dst, 3, np.random.default_rng(9))  # stale content must not survive
    ck.load_replay_buffer(dst, path)
    _assert_same_buffer(src, dst)
    wrong = ReplayBuffer(30, obs, act, device="cpu", n_envs=2)
    with pytest.raises(ck.CheckpointError, match="buffer_size=10"):
        ck.load_replay_buffer(wrong, path)


def _warm_started(tmp_path: Path, ckpt: Path) -> tuple[dict, object, object]:
    """A small run's config, vec env and model after a 60-step warm start, logged to ``ckpt``."""
    cfg = learners.load_config(_config(tmp_path, prefill=60))
    env = learners.make_vec_env(cfg, 0)
    model = learners.build_model(cfg, env, 0)
    model.set_logger(learners._sb3_logger(ckpt, 0))
    learners.warm_start(model, env, cfg, 0)
    return cfg, env, model


def test_resume_restores_the_checkpointed_buffer_and_is_small(tmp_path) -> None:
    ckpt = tmp_path / "ckpt"
    cfg, env, model = _warm_started(tmp_path, ckpt)
    ck.write_checkpoint(model, ckpt, {"steps": int(model.num_timesteps)})
    model.save_replay_buffer(tmp_path / "sb3.pkl")
    assert (ckpt / "replay_buffer.npz").stat().st_size < (tmp_path / "sb3.pkl").stat().st_size / 4
    resumed = learners._load_for_resume(cfg, ckpt, env)
    _assert_same_buffer(model.replay_buffer, resumed.replay_buffer)
    assert resumed.prior_slice == learners.hint_slice()  # the learner passes the prior slice
    env.close()


def test_resume_applies_the_configs_algo_and_refuses_a_new_buffer_or_network(tmp_path) -> None:
    ckpt = tmp_path / "ckpt"
    cfg, env, model = _warm_started(tmp_path, ckpt)
    ck.write_checkpoint(model, ckpt, {"steps": int(model.num_timesteps)})
    changed = {**cfg, "algo": {**cfg["algo"], "prior_alpha": 7.0, "learning_rate": 3e-5,
                               "tau": 0.01, "train_freq": 2}}
    resumed = learners._load_for_resume(changed, ckpt, env)  # a stage 2 with other settings
    assert (resumed.prior_alpha, resumed.tau, resumed.train_freq.frequency) == (7.0, 0.01, 2)
    assert resumed.lr_schedule(1.0) == 3e-5
    _assert_same_buffer(model.replay_buffer, resumed.replay_buffer)
    bigger = {**cfg, "algo": {**cfg["algo"], "buffer_size": 4001}}
    with pytest.raises(ck.CheckpointError, match=r"buffer_size=4001 is not the checkpoint's 4000"):
        learners._load_for_resume(bigger, ckpt, env)
    wider = {**cfg, "policy": {**cfg["policy"], "pi": [16]}}
    with pytest.raises(ck.CheckpointError, match=r"\[policy\].*a run resumes with its networks"):
        learners._load_for_resume(wider, ckpt, env)
    env.close()


def test_a_checkpoint_is_written_all_or_nothing(tmp_path, monkeypatch) -> None:
    """A signal during the slow writes keeps the previous set; one during the renames is held."""
    ckpt = tmp_path / "ckpt"
    _, env, model = _warm_started(tmp_path, ckpt)
    env.close()
    ck.write_checkpoint(model, ckpt, {"steps": 1})
    before = {f: (ckpt / f).read_bytes() for f in ("model.zip", "replay_buffer.npz", "state.json")}

    def killed(buffer, path):  # SIGTERM while the buffer is compressed, the model written
        raise KeyboardInterrupt

    with monkeypatch.context() as m:
        m.setattr(ck, "save_replay_buffer", killed)
        model.num_timesteps += 1  # a different model file
        with pytest.raises(KeyboardInterrupt):
            ck.write_checkpoint(model, ckpt, {"steps": 2})
    assert {f: (ckpt / f).read_bytes() for f in before} == before  # the previous set, whole
    assert not list(ckpt.glob("*.next.*")) and not list(ckpt.glob(".*.tmp*"))

    written = []

    def signal_meanwhile() -> None:  # a TERM once the files are in place: held, then delivered
        written.append(True)
        os.kill(os.getpid(), signal.SIGTERM)

    handlers = [signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)]
    with learners._sigterm_as_interrupt(), pytest.raises(KeyboardInterrupt):  # as in a run
        ck.write_checkpoint(model, ckpt, {"steps": 3}, on_written=signal_meanwhile)
    assert written and json.loads((ckpt / "state.json").read_text()) == {"steps": 3}
    assert (ckpt / "model.zip").read_bytes() != before["model.zip"]
    assert [signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)] == handlers  # restored
    previous = signal.signal(signal.SIGTERM, signal.SIG_IGN)  # an ignored signal stays ignored
    try:
        ck.write_checkpoint(model, ckpt, {"steps": 4}, on_written=signal_meanwhile)
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert json.loads((ckpt / "state.json").read_text()) == {"steps": 4}


def test_steps_are_learning_steps_with_step_checkpoints_and_sb3_log(tmp_path, caplog,
                                                                    monkeypatch) -> None:
    sb3_default = tmp_path / "tmp"
    sb3_default.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(sb3_default))  # SB3's default log folder
    caplog.set_level(logging.INFO, logger="armreflex")
    out = tmp_path / "models" / "run.zip"
    entry = learners.train(_config(tmp_path, every=20), out_path=out, progress=False)
    # 40 learning steps after a 20-step warm start: RL updates happened
    assert (entry["warm_start_steps"], entry["learning_steps"], entry["steps"]) == (20, 40, 60)
    ckpt = out.with_name("run.ckpt")
    # the run's end has its learning-curve row although log_every (1000) never came round
    assert (ckpt / "curve.csv").read_text().splitlines()[-1].split(",")[-1] == "40"
    assert _checkpoint_steps(caplog) == [20, 40]  # every 20 learning steps from the start
    assert any("checkpoint after the warm start" in r.getMessage() for r in caplog.records)
    assert (ckpt / "sb3" / "session_0").is_dir() and not list(sb3_default.glob("SB3-*"))
    assert entry["sb3_log"] == str(ckpt / "sb3")
    assert not list(out.parent.glob("*.lock")) and list((tmp_path / "cache").rglob("*.lock"))
    for f in [out, *(ckpt / n for n in ("model.zip", "replay_buffer.npz", "state.json",
                                        "curve.csv"))]:
        assert f.stat().st_mode & 0o777 == 0o644, f
    # a time interval also checkpoints (here: after every step), a step interval alone does not
    caplog.clear()
    learners.train(_config(tmp_path, every_s=1e-9), out_path=out, progress=False)
    assert len(_checkpoint_steps(caplog)) >= 10
    caplog.clear()
    entry = learners.train(_config(tmp_path), out_path=out, progress=False)
    assert _checkpoint_steps(caplog) == [40]  # the final one only
    assert not (ckpt / "sb3" / "session_1").exists()  # a fresh run cleared the old log


def test_resume_with_nothing_to_resume_exits_2(tmp_path, capsys) -> None:
    cfg = _config(tmp_path)
    out = tmp_path / "run.zip"
    with pytest.raises(learners.TrainConfigError, match="--resume: no checkpoint in"):
        learners.train(cfg, out_path=out, resume=True, progress=False)
    assert cli.main(["local", "--config", str(cfg), "--out", str(out), "--resume"]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1
    assert "--resume: no checkpoint" in captured.err and not out.exists()


class _CtrlCOn(logging.Handler):
    """Sends this process a real signal (SIGINT: Ctrl-C) when a log line contains ``marker``."""

    def __init__(self, marker: str, signum: int = signal.SIGINT) -> None:
        super().__init__()
        self.marker = marker
        self.signum = signum

    def emit(self, record: logging.LogRecord) -> None:
        if self.marker in record.getMessage():
            self.marker = "\0never"
            os.kill(os.getpid(), self.signum)


def _interrupted_cli(tmp_path: Path, marker: str, cfg: Path, out: Path, capsys,
                     signum: int = signal.SIGINT) -> str:
    handler = _CtrlCOn(marker, signum)
    logger = logging.getLogger("armreflex")
    logger.addHandler(handler)
    # a test run started in the background ignores SIGINT (job control): restore Ctrl-C
    saved = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        rc = cli.main(["local", "--config", str(cfg), "--out", str(out), "--no-progress"])
    finally:
        signal.signal(signal.SIGINT, saved)
        logger.removeHandler(handler)
    err = capsys.readouterr().err
    assert rc == 130, err
    return err


def test_ctrl_c_says_whether_a_checkpoint_is_kept(tmp_path, capsys) -> None:
    out = tmp_path / "run.zip"
    # during the warm start: nothing to resume from, and it says so
    cfg = _config(tmp_path, steps=10**6, prefill=10**6)
    err = _interrupted_cli(tmp_path, "warm start,", cfg, out, capsys)
    assert "during the warm start: no checkpoint was written yet" in err
    assert "is kept" not in err
    # during learning: the warm-start checkpoint is kept, and --resume continues from it
    cfg = _config(tmp_path, steps=10**6, prefill=20)
    err = _interrupted_cli(tmp_path, "to go", cfg, out, capsys)
    assert "during the learning: the checkpoint in" in err
    assert "at 0 learning steps is kept; continue with --resume" in err
    state = json.loads((out.with_name("run.ckpt") / "state.json").read_text())
    assert (state["warm_start_steps"], state["learning_steps"]) == (20, 0)
    entry = learners.train(cfg, steps=10, out_path=out, resume=True, progress=False)
    assert (entry["warm_start_steps"], entry["learning_steps"]) == (20, 10)


def test_sigterm_stops_a_background_run_with_its_checkpoint(tmp_path, capsys) -> None:
    """``kill -TERM`` (a background run ignores SIGINT) checkpoints like Ctrl-C."""
    out = tmp_path / "run.zip"
    cfg = _config(tmp_path, steps=10**6, prefill=20)
    err = _interrupted_cli(tmp_path, "to go", cfg, out, capsys, signal.SIGTERM)
    assert "at 0 learning steps is kept; continue with --resume" in err
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the handler is removed


def test_an_interrupt_between_intervals_checkpoints_the_steps_learned_so_far(tmp_path,
                                                                             capsys) -> None:
    """A stop between checkpoint intervals loses nothing: it writes one at the current step."""
    out = tmp_path / "run.zip"
    cfg = _config(tmp_path, steps=10**6, prefill=20)  # checkpoint_every: never
    cfg.write_text(cfg.read_text().replace("log_every = 1000", "log_every = 8"))
    err = _interrupted_cli(tmp_path, "learning steps (+", cfg, out, capsys, signal.SIGTERM)
    state = json.loads((out.with_name("run.ckpt") / "state.json").read_text())
    assert state["learning_steps"] >= 8, state
    assert f"at {state['learning_steps']} learning steps is kept" in err


def test_a_seed_sweep_as_ray_tasks_writes_one_model_per_seed(tmp_path, capsys):
    pytest.importorskip("ray")
    from armreflex.common.distributed import shutdown

    cfg = tmp_path / "run.toml"
    cfg.write_text(RUN.format(steps=40, every=1000, every_s=600, prefill=20))
    out = tmp_path / "models" / "run.zip"
    try:
        code = cli.main(["local", "--config", str(cfg), "--seeds", "3,4", "--ray",
                         "--out", str(out), "--no-progress"])
    finally:
        shutdown()
    assert code == 0, capsys.readouterr().err
    manifest = json.loads((tmp_path / "models" / "manifest.json").read_text())
    for seed in (3, 4):
        assert (tmp_path / "models" / f"run_seed{seed}.zip").is_file()
        assert (tmp_path / "models" / f"run_seed{seed}.npz").is_file()
        assert manifest["models"][f"run_seed{seed}"]["seed"] == seed
    assert oct(os.stat(tmp_path / "models" / "run_seed3.zip").st_mode & 0o777) == "0o644"


def test_ray_without_seeds_and_seed_with_seeds_are_refused(tmp_path, capsys):
    cfg = tmp_path / "run.toml"
    cfg.write_text(RUN.format(steps=40, every=1000, every_s=600, prefill=20))
    assert cli.main(["local", "--config", str(cfg), "--ray"]) == 2
    assert "--ray runs a sweep" in capsys.readouterr().err
    assert cli.main(["local", "--config", str(cfg), "--seeds", "1,2", "--seed", "1"]) == 2
    assert "--seed and --seeds" in capsys.readouterr().err


def test_residual_run_starts_at_the_prior_validates_and_keeps_the_best(tmp_path) -> None:
    """A residual run: the warm start zeroes the actor's output (the prior exactly), the
    validation starts there, and keep = "best" ships the best validated policy."""
    import torch
    from armreflex.sw.policy_io import MLPPolicy

    text = _config(tmp_path, steps=40, prefill=20).read_text()
    text = text.replace('time_limit_s = 1.0', 'time_limit_s = 1.0\naction_mode = "residual"')
    text = text.replace('name = "run"', 'name = "run"\nkeep = "best"')
    text = text.replace('[eval]\nepisodes = 0',
                        '[eval]\nepisodes = 0\nvalidate_every = 20\nvalidate_episodes = 1\n'
                        'validate_scenes = ["static"]')
    cfg = tmp_path / "residual.toml"
    cfg.write_text(text)
    out = tmp_path / "models" / "run.zip"
    entry = learners.train(cfg, out_path=out, progress=False)
    ckpt = out.with_name("run.ckpt")
    rows = (ckpt / learners.VALIDATION_FILE).read_text().splitlines()
    assert [int(r.split(",")[0]) for r in rows[1:]] == [0, 20, 40]
    best = entry["validation"]["best"]
    assert best["score"] == max(float(r.split(",")[4]) for r in rows[1:])
    pol = MLPPolicy.load(out.with_suffix(".npz"))
    assert pol.head == "residual" and pol.residual_gain == 0.5
    state = torch.load(ckpt / learners.BEST_POLICY_FILE)
    shipped = [torch.as_tensor(w) for w in pol.weights]
    assert torch.equal(state["actor.mu.weight"], shipped[-1])
    if best["learning_steps"] == 0:  # the warm-started policy won: it is the prior
        assert not np.any(pol.weights[-1]) and not np.any(pol.biases[-1])


def test_residual_warm_start_zeroes_the_mean_layer(tmp_path) -> None:
    text = _config(tmp_path, prefill=20).read_text().replace(
        'time_limit_s = 1.0', 'time_limit_s = 1.0\naction_mode = "residual"')
    p = tmp_path / "r.toml"
    p.write_text(text)
    cfg = learners.load_config(p)
    env = learners.make_vec_env(cfg, 0)
    try:
        model = learners.build_model(cfg, env, 0)
        learners.warm_start(model, env, cfg, 0)
        obs = env.reset()
        action, _ = model.predict(obs, deterministic=True)
        np.testing.assert_array_equal(action, np.zeros_like(action))
        assert model.replay_buffer.pos == 10  # 20 prefill steps over 2 envs
    finally:
        env.close()


@pytest.mark.parametrize(("edit", "match"), [
    (('name = "run"', 'name = "run"\nkeep = "best"'), "keep='best' needs"),
    (('name = "run"', 'name = "run"\nkeep = "first"'), "keep='first'"),
    (("[eval]\nepisodes = 0", "[eval]\nepisodes = 0\nvalidate_every = -1"), "validate_every"),
])
def test_bad_validation_settings_are_refused(tmp_path, edit, match) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(_config(tmp_path).read_text().replace(*edit))
    with pytest.raises(learners.TrainConfigError, match=match):
        learners.load_config(p)
