"""armreflex.app.experiment: the experiments' one-line cell summary and loop body."""

from __future__ import annotations

import json

from armreflex.app import experiment

AGG = {"success_rate": 0.835, "collision_moving_rate": 0.06, "n_episodes": 200}


def test_the_summary_line():
    assert experiment.summary(AGG) == "success 83.5 %, moving-arm collisions 6.0 % (n = 200)"


def test_a_cell_prints_its_label_and_writes_its_json(monkeypatch, tmp_path, capsys):
    seen = {}

    def fake(planner, scene, **kwargs):
        seen.update(planner=planner, scene=scene, **kwargs)
        return {"aggregate": AGG, "per_episode": []}

    monkeypatch.setattr(experiment, "evaluate", fake)
    res = experiment.evaluate_cell("apf", "static", "static apf", tmp_path / "a" / "c.json",
                                   episodes=3, seed=7)
    assert res["aggregate"] is AGG
    assert seen == {"planner": "apf", "scene": "static", "episodes": 3, "seed": 7}
    assert capsys.readouterr().out == f"static apf: {experiment.summary(AGG)}\n"
    assert json.loads((tmp_path / "a" / "c.json").read_text())["aggregate"] == AGG
    experiment.evaluate_cell("apf", "static", "again", episodes=1, seed=0)  # no JSON: none
    assert sorted(p.name for p in tmp_path.rglob("*.json")) == ["c.json"]
