"""scripts/apf_gain_probe.py: the APF step's gains set for one evaluation."""

from __future__ import annotations

import importlib
import json
import sys
from pathlib import Path

from armreflex.sw import apf

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


def test_gains_reach_the_evaluation_and_bad_values_fail(tmp_path, monkeypatch, capsys):
    monkeypatch.syspath_prepend(str(SCRIPTS))
    probe = importlib.import_module("apf_gain_probe")
    monkeypatch.setattr(apf, "_DEFAULT_GAINS", apf._DEFAULT_GAINS)  # restored afterwards
    seen = {}

    def fake_evaluate(planner, scene, **kw):
        seen.update(planner=planner, scene=scene, gains=apf._DEFAULT_GAINS, **kw)
        return {"aggregate": {"success_rate": 0.5, "collision_moving_rate": 0.0,
                              "n_episodes": kw["episodes"]}}

    monkeypatch.setattr(probe, "evaluate", fake_evaluate)
    out = tmp_path / "row.json"
    monkeypatch.setattr(sys, "argv", ["apf_gain_probe.py", "--goal-fade-m", "0.2",
                                      "--episodes", "4", "--json", str(out)])
    assert probe.main() == 0
    assert seen["gains"].goal_fade_m == 0.2 and seen["gains"].d0_m == apf.APFGains().d0_m
    assert seen["backend"] == "fixed" and seen["episodes"] == 4
    assert json.loads(out.read_text())["apf_gains"]["goal_fade_m"] == 0.2
    capsys.readouterr()
    monkeypatch.setattr(sys, "argv", ["apf_gain_probe.py", "--d0-m", "0"])
    assert probe.main() == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: --d0-m 0")
