"""DAgger distillation of the MPC teacher (``armreflex train distill``, issue 33)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from armreflex.app import cli
from armreflex.sim.scene import load_scene
from armreflex.sim.world import World, WorldConfig
from armreflex.sw.controller import SPECS, shipped_models_present
from armreflex.sw.episode import run_episode
from armreflex.sw.observation import OBS_DIM
from armreflex.sw.planners import make_planner
from armreflex.sw.policy_io import MLPPolicy, residual_action
from armreflex.training.distill import residual_targets
from armreflex.training.distill_config import CONFIG_FILE, load_distill_config
from armreflex.training.distill_data import HINT, load_labels, plan_round, student_spec
from armreflex.training.envs import TRAIN_SEED_BASE

REPO_MODELS = Path(__file__).resolve().parents[1] / "models"
needs_models = pytest.mark.skipif(not shipped_models_present(), reason="shipped models missing")

TINY = """
[run]
name = "tiny"
rounds = 2
episodes_per_round = 2
holdout_every = 2
[dagger]
beta = [0.5]
[scenes]
dynamic-fast = 1.0
static = 1.0
[sensor]
noise_m = [0.0, 0.01]
dropout = [0.0, 0.1]
[student]
hidden = [16, 16]
[train]
epochs = 2
batch_size = 64
calibration = 64
[world]
kinematic = true
"""


def _distill(tmp_path: Path, *extra: str) -> int:
    return cli.main(["train", "distill", "--teacher", "mpc-cv", "--config",
                     str(tmp_path / "tiny.toml"), "--seed", "3", "--out",
                     str(tmp_path / "out" / "tiny.npz"), "--no-progress", *extra])


@needs_models
def test_distill_end_to_end_and_resume(tmp_path: Path) -> None:
    """Two rounds with the real teacher and PyBullet; a resume redoes only round 1."""
    (tmp_path / "tiny.toml").write_text(TINY)
    assert _distill(tmp_path, "--workers", "1") == 0
    out, ckpt = tmp_path / "out", tmp_path / "out" / "tiny.distill"
    for name in ("labels_r00", "labels_r01", "student_r00", "student_r01",
                 "student_r00_image", "student_r01_image"):
        assert (ckpt / f"{name}.npz").is_file(), name
    student = MLPPolicy.load(out / "tiny.npz")
    assert (student.head, student.obs_dim, student.act_dim) == ("residual", OBS_DIM, 6)
    assert student.residual_index == HINT.start and student.meta["teacher"] == "mpc-cv"
    assert [w.shape[0] for w in student.weights] == [16, 16, 6]
    assert (out / "tiny_image.npz").is_file()
    labels0, header = load_labels(ckpt / "labels_r00.npz")
    assert header["teacher"] == "mpc-cv" and header["decision_hz"] == 25
    assert labels0["teacher_acted"].all()  # round 0: the teacher drives
    labels1, _ = load_labels(ckpt / "labels_r01.npz")
    assert not labels1["teacher_acted"].all()  # beta 0.5: the student acts too
    record = json.loads((out / "tiny_distill.json").read_text())
    n0, n1 = (r["labels"] for r in record["rounds"])
    assert (n0, n1) == (len(labels0["obs"]), len(labels1["obs"]))
    assert record["labels"] == n0 + n1 == record["labels_this_session"]
    first = {p.name: p.read_bytes() for p in (ckpt / "labels_r00.npz", out / "tiny.npz")}

    state = json.loads((ckpt / "state.json").read_text())  # as if stopped during round 1
    state["rounds"] = state["rounds"][:1]
    (ckpt / "state.json").write_text(json.dumps(state))
    assert _distill(tmp_path, "--workers", "0", "--resume") == 0
    record = json.loads((out / "tiny_distill.json").read_text())
    assert record["labels_this_session"] == n1  # round 0 was not labelled again
    assert (ckpt / "labels_r00.npz").read_bytes() == first["labels_r00.npz"]
    # reproducible from the seed, with another number of workers
    assert (out / "tiny.npz").read_bytes() == first["tiny.npz"]
    _runs_as_reflex(tmp_path, out)


def _runs_as_reflex(tmp_path: Path, out: Path) -> None:
    """The student and its image, installed as models/reflex*.npz, are ``reflex``'s."""
    models = tmp_path / "models"
    models.mkdir()
    for name in ("global_ppo.npz", "lstm.pt"):
        (models / name).symlink_to(REPO_MODELS / name)
    (models / "reflex.npz").write_bytes((out / "tiny.npz").read_bytes())
    (models / "reflex_image.npz").write_bytes((out / "tiny_image.npz").read_bytes())
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ARMREFLEX_MODELS", str(models))
        planner = make_planner("reflex", "fixed")
        world = World(WorldConfig(kinematic=True))
        try:
            result = run_episode(world, planner, load_scene("static"), 100_000)
        finally:
            world.close()
            planner.close()
    assert planner.name == "reflex" and planner.backend_name == "fixed"
    assert result.metrics.n_decisions == len(planner.local_latency_s) > 0  # it decided


@needs_models
def test_reflex_without_a_student_says_how_to_train_it(tmp_path: Path, capsys) -> None:
    code = cli.main(["eval", "--planner", "reflex", "--scene", "static", "--episodes", "1",
                     "--models", str(tmp_path), "--quiet"])
    err = [ln for ln in capsys.readouterr().err.strip().splitlines()
           if not ln.startswith("pybullet build")]
    assert code == 2 and len(err) == 1, err
    assert "reflex.npz" in err[0] and "armreflex train distill" in err[0]


@needs_models
def test_resume_needs_a_matching_checkpoint(tmp_path: Path, capsys) -> None:
    (tmp_path / "tiny.toml").write_text(TINY)
    assert _distill(tmp_path, "--resume") == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no checkpoint" in err


@pytest.mark.parametrize("edit, words", [
    (("rounds = 2", "rounds = 1"), ["run.rounds", "1"]),
    (("beta = [0.5]", "beta = [0.5, 0.2]"), ["dagger.beta", "[0.5, 0.2]", "needs 1"]),
    (("beta = [0.5]", "beta = [1.5]"), ["dagger.beta", "1.5"]),
    (("static = 1.0", "statik = 1.0"), ["scenes.statik", "unknown scene"]),
    (("static = 1.0", "static = -1.0"), ["scenes.static", "-1.0"]),
    (("hidden = [16, 16]", "hidden = [16, 0]"), ["student.hidden", "[16, 0]"]),
    (("dropout = [0.0, 0.1]", "dropout = [0.0, 1.0]"), ["sensor.dropout", "1.0"]),
    (("epochs = 2", "epocs = 2"), ["train.epocs", "unknown key"]),
    (("kinematic = true", "decision_hz = 33"), ["world.decision_hz", "33"]),
])
def test_bad_config_value_is_refused_with_one_line(tmp_path: Path, capsys, edit, words) -> None:
    (tmp_path / "tiny.toml").write_text(TINY.replace(*edit))
    assert _distill(tmp_path) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert all(w in err for w in words), err
    assert not (tmp_path / "out").exists()


def test_shipped_config_and_round_plan() -> None:
    """The shipped config loads; episodes come from the training seeds, drawn by weight."""
    cfg = load_distill_config(CONFIG_FILE)
    assert cfg.rounds >= 5 and cfg.hidden == (64, 64) and len(cfg.scenes) == 9
    tasks = plan_round(cfg, 7, 1)
    assert tasks == plan_round(cfg, 7, 1) and tasks != plan_round(cfg, 7, 2)
    seeds = np.array([t.world_seed for t in tasks])
    assert seeds.min() >= TRAIN_SEED_BASE and len(set(seeds)) == len(seeds)
    counts = {s: sum(t.scene == s for t in tasks) for s in cfg.scenes}
    assert counts["dynamic-fast"] > 2 * counts["static"]  # weighted 3:1
    assert all(cfg.noise_m[0] <= t.noise_m <= cfg.noise_m[1] for t in tasks)
    assert all(t.beta == cfg.beta[0] for t in tasks)
    assert sum(t.holdout for t in tasks) == len(tasks) // cfg.holdout_every


@pytest.mark.parametrize(("config", "planner", "predictor", "hierarchical"), [
    ("distill.toml", "reflex", "lstm", True),
    ("distill_nolstm.toml", "reflex-nolstm", "cv", True),
    ("distill_goal.toml", "reflex-goal", "lstm", False),
])
def test_ablation_configs_pick_their_students_observer(config, planner, predictor,
                                                       hierarchical) -> None:
    """Each ablation config is the shipped one but for its name, and its name selects the
    planner spec whose observer the student is trained on (and the floor of round 0)."""
    cfg = load_distill_config(CONFIG_FILE.with_name(config))
    spec = student_spec(cfg.name)
    assert spec == SPECS[planner] and spec.actor == f"{cfg.name}.npz"
    assert (spec.predictor, spec.hierarchical, spec.prior_only) == (predictor, hierarchical,
                                                                   False)
    shipped = dataclasses.asdict(load_distill_config(CONFIG_FILE))
    mine = dataclasses.asdict(cfg)
    assert {k for k in shipped if shipped[k] != mine[k]} <= {"name", "path"}  # equal budget
    assert student_spec("somebody_else").predictor == SPECS["apf"].predictor


def test_residual_target_reproduces_the_teachers_step() -> None:
    """Unclipped targets give back the teacher's step through the residual head; the
    clipped share counts the others; a stopped decision is left out."""
    cfg = dataclasses.replace(load_distill_config(CONFIG_FILE), residual_gain=0.5)
    rng = np.random.default_rng(0)
    n, max_dq = 50, 0.1
    obs = rng.uniform(-1, 1, (n, OBS_DIM)).astype(np.float32)
    hint = obs[:, HINT]
    plan = np.clip(hint * max_dq + rng.normal(0, 0.01, (n, 6)), -max_dq, max_dq)
    plan[0, 0] = hint[0, 0] * max_dq + 0.09  # beyond the 0.05 rad bound: clipped
    plan[1] = np.nan  # the gate stopped it
    cols = {"hint": hint, "teacher_plan": plan.astype(np.float32),
            "teacher_dq": np.zeros((n, 6), np.float32)}
    y, usable, shares = residual_targets(cols, cfg, max_dq)
    assert not usable[1] and usable.sum() == n - 1
    ok = usable & (np.abs((plan - hint * max_dq) / (max_dq * cfg.residual_gain)) <= 1).all(1)
    back = max_dq * residual_action(obs[ok], y[ok], cfg.residual_gain, HINT.start)
    assert np.allclose(back, plan[ok], atol=1e-6)
    assert shares["clipped_share"] == pytest.approx((usable & ~ok).sum() / (n - 1))
    assert shares["clipped_share"] > 0 and y[0, 0] == 1.0
