"""experiments/apf_gain_probe.py: the APF step's gains set for one evaluation."""

from __future__ import annotations

import json

from armreflex.sw.apf import APFGains
from armreflex.sw.planners import PlannerOptions
from test_experiments import load_experiment


def test_gains_reach_the_evaluation_and_bad_values_fail(tmp_path, monkeypatch, capsys):
    probe = load_experiment("apf_gain_probe")
    seen = {}

    def fake_evaluate(planner, scene, **kw):
        seen.update(planner=planner, scene=scene, **kw)
        return {"aggregate": {"success_rate": 0.5, "collision_moving_rate": 0.0,
                              "n_episodes": kw["episodes"]}}

    monkeypatch.setattr(probe, "evaluate", fake_evaluate)
    out = tmp_path / "row.json"
    assert probe.main(["--goal-fade-m", "0.2", "--episodes", "4", "--json", str(out)]) == 0
    options = seen["options"]
    assert isinstance(options, PlannerOptions) and options.changed() == ("apf_gains",)
    assert options.apf_gains.goal_fade_m == 0.2 and options.apf_gains.d0_m == APFGains().d0_m
    assert seen["backend"] == "fixed" and seen["episodes"] == 4
    assert json.loads(out.read_text())["apf_gains"]["goal_fade_m"] == 0.2
    capsys.readouterr()
    assert probe.main(["--d0-m", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: --d0-m 0")


def test_the_gains_reach_the_floors_prior_only_through_the_option():
    from armreflex.sw.planners import make_planner

    gains = APFGains(goal_fade_m=0.2, d0_m=0.4)
    floor = make_planner("apf", "fixed", options=PlannerOptions(apf_gains=gains))
    deployed = make_planner("apf", "fixed")
    try:
        assert floor.observer.gains == gains and deployed.observer.gains is None
    finally:
        floor.close()
        deployed.close()
