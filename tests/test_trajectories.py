"""Predictor data from the targeted motions and the scenes' own obstacles."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from armreflex.sim.motion import WORKSPACE_BOUNDS, make_motion
from armreflex.sim.scene import load_scene, sample_task
from armreflex.sw.predictor import ConstantVelocityPredictor
from armreflex.training import lstm as lstm_training
from armreflex.training.trajectories import (
    TrajectoryError,
    _roll_out,
    scene_trajectories,
    targeted_trajectories,
)

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("kind", ["reach", "dwell"])
def test_targeted_trajectories_are_seeded_bounded_and_at_speed(kind: str) -> None:
    a = targeted_trajectories(kind, 6, 10.0, 0.1, 4, speed_mps=(0.8, 1.0))
    b = targeted_trajectories(kind, 6, 10.0, 0.1, 4, speed_mps=(0.8, 1.0))
    c = targeted_trajectories(kind, 6, 10.0, 0.1, 5, speed_mps=(0.8, 1.0))
    assert a.shape == (6, 101, 3) and np.array_equal(a, b) and not np.array_equal(a, c)
    lo, hi = WORKSPACE_BOUNDS
    assert np.all(a >= lo - 1e-9) and np.all(a <= hi + 1e-9)
    speed = np.linalg.norm(np.diff(a, axis=1), axis=2) / 0.1
    assert speed.max() <= 1.0 + 1e-6 and speed.max() > 0.7  # moves, never above its range
    assert (speed < 1e-9).mean() > 0.05                       # and holds or dwells


def test_a_reach_goes_to_where_the_arm_is() -> None:
    arm = np.array([0.4, 0.1, 0.3])
    reach = make_motion({"kind": "reach", "bounds": WORKSPACE_BOUNDS.tolist(),
                         "speed_mps": [0.5, 0.5]}, np.random.default_rng(0))
    traj = _roll_out([reach], arm, arm.copy(), 0.0, 8.0, 0.1)[0]
    assert np.linalg.norm(traj - arm, axis=1).min() < 1e-6
    dwell = make_motion({"kind": "dwell", "bounds": WORKSPACE_BOUNDS.tolist(),
                         "speed_mps": [0.5, 0.5], "offset_m": [0.0, 0.0]},
                        np.random.default_rng(0))
    goal = np.array([0.5, -0.2, 0.4])
    traj = _roll_out([dwell], arm, goal, 0.1, 8.0, 0.1)[0]
    assert np.linalg.norm(traj - goal, axis=1).min() < 1e-6


def test_scene_trajectories_follow_the_sampled_tasks() -> None:
    scene = load_scene("dynamic-fast")
    traj = scene_trajectories(scene, 3, 4.0, 0.1, 77)
    n = sum(len(sample_task(scene, np.random.default_rng(77 + i)).motions) for i in range(3))
    assert traj.shape == (n, 41, 3)
    assert np.array_equal(traj, scene_trajectories(scene, 3, 4.0, 0.1, 77))


def test_bad_arguments_fail_cleanly() -> None:
    with pytest.raises(TrajectoryError, match="'turning' is not one of"):
        targeted_trajectories("turning", 2, 1.0, 0.1, 0)
    with pytest.raises(TrajectoryError, match="duration_s > 0"):
        targeted_trajectories("reach", 2, -1.0, 0.1, 0)
    with pytest.raises(TrajectoryError, match="arm_speed_mps"):
        targeted_trajectories("reach", 2, 1.0, 0.1, 0, arm_speed_mps=(0.3, 0.1))


def test_targeted_config_loads_and_its_data_holds_every_kind(tmp_path: Path) -> None:
    cfg = lstm_training.load_config(REPO / "experiments" / "configs" / "lstm_targeted.toml")
    assert {"reach", "dwell"} <= set(cfg.data.kinds) and cfg.data.speed_mps[1] >= 1.0
    bad = tmp_path / "bad.toml"
    bad.write_text("[data]\narm_speed_mps = [0.3, 0.1]\n")
    with pytest.raises(lstm_training.LSTMTrainError, match=r"bad.toml \[data\].arm_speed_mps"):
        lstm_training.load_config(bad)
    w = lstm_training.heldout_windows("reach", 3, 6.0, 5, 6, (0.8, 1.0))
    assert w.shape[1:] == (11, 3) and len(w) > 0


def test_scene_evaluation_scores_both_predictors() -> None:
    res = lstm_training.evaluate_scenes(ConstantVelocityPredictor(), ("goal-blocked",),
                                        n_episodes=2, duration_s=5.0)
    r = res["goal-blocked"]
    assert r["lstm"] == r["cv"] and r["cv"]["n_windows"] > 0  # CV against itself


def test_scene_scores_from_the_command_line(capsys) -> None:
    model = str(REPO / "models" / "lstm.pt")
    assert lstm_training.main(["--out", model, "--scenes", "goal-blocked"]) == 0
    out = capsys.readouterr().out
    assert "goal-blocked" in out and "FDE lstm" in out
    assert lstm_training.main(["--out", model, "--scenes", "nowhere"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: nowhere") and "Traceback" not in err
