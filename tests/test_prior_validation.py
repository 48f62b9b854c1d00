"""scripts/prior_validation.py: the zero residual validated as the learner validates."""

from __future__ import annotations

import importlib
from pathlib import Path

import numpy as np
import pytest
from armreflex.sw.observation import FIELDS
from armreflex.training import learners

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"
HINT = FIELDS["dq_hint"].slice
CONFIG = """
[run]
name = "run"
algo = "sac"
env = "local"
total_steps = 10

[env]
scenes = ["static"]
predictor = "cv"
time_limit_s = 1.0
action_mode = "{mode}"
apf_goal_fade_m = {fade}

[eval]
seed = 100000
validate_episodes = 2
validate_scenes = ["static", "dynamic"]
"""


@pytest.fixture()
def probe(monkeypatch):
    monkeypatch.syspath_prepend(str(SCRIPTS))
    return importlib.import_module("prior_validation")


def test_the_row_is_the_hint_followers_validation(tmp_path, probe, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text(CONFIG.format(mode="residual", fade=0.1))
    out = tmp_path / "prior.csv"
    assert probe.main([str(cfg), "--at", "400000", "--csv", str(out)]) == 0
    lines = out.read_text().splitlines()
    assert lines[0] == probe.COLUMNS and lines[1].startswith("400000,0.0,")

    class HintFollower:  # a direct-action policy that steps the observation's APF step
        def predict(self, obs, deterministic=True):
            return np.asarray(obs, dtype=np.float32)[HINT], None

    direct = tmp_path / "direct.toml"
    direct.write_text(CONFIG.format(mode="direct", fade=0.1))
    want = learners.validate_policy(HintFollower(), learners.load_config(direct))
    assert lines[1].split(",")[2:] == [f"{want[k]:.4f}" for k in
                                       ("success_rate", "collision_rate", "score")]
    assert probe.main([str(cfg), "--csv", str(out)]) == 0  # appends
    assert len(out.read_text().splitlines()) == 3
    capsys.readouterr()


@pytest.mark.parametrize(("mode", "fade", "needle"), [("direct", 0.1, "action_mode"),
                                                      ("residual", -1.0, "apf_goal_fade_m")])
def test_bad_configs_fail_in_one_line(tmp_path, probe, capsys, mode, fade, needle):
    cfg = tmp_path / "c.toml"
    cfg.write_text(CONFIG.format(mode=mode, fade=fade))
    assert probe.main([str(cfg)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and needle in err[0]
