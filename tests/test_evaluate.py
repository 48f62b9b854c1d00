"""Seeded evaluation: episode i has seed K + i, in order, whatever the number of workers."""

from __future__ import annotations

import pytest
from armreflex.app.evaluate import evaluate


@pytest.mark.parametrize(("planner", "scene"), [("astar-apf", "static"), ("apf", "dynamic")])
def test_parallel_evaluation_keeps_seed_order_and_results(planner, scene):
    # workers=1 runs seeds 7-9 in one world and controller, workers=2 runs [7, 9] and [8]:
    # a row must not depend on the episodes run before it (the LSTM tracker, the global
    # layer and the task are reset per episode)
    one = evaluate(planner, scene, episodes=3, seed=7, workers=1, progress=False)
    two = evaluate(planner, scene, episodes=3, seed=7, workers=2, progress=False)
    assert [e["seed"] for e in two["per_episode"]] == [7, 8, 9]
    assert _strip(one) == _strip(two)


def _strip(res):  # latency is wall time (and so is a decision's lateness), the rest is seeded
    return [{k: v for k, v in e.items() if not k.startswith("latency") and k != "late_decisions"}
            for e in res["per_episode"]]


def test_a_slowed_backend_changes_nothing_outside_realtime_and_holds_under_it(monkeypatch):
    """Evaluation is a measurement: no hold depends on wall time unless --realtime asks."""
    import time

    from armreflex.sw.backends import FixedBackend

    kwargs = {"episodes": 1, "seed": 1003, "backend": "fixed", "workers": 1, "progress": False}
    idle = evaluate("hrl", "static", **kwargs)
    decide = FixedBackend.decide
    calls = [0]

    def slow(self, obs, safety):
        calls[0] += 1
        if calls[0] % 5 == 0:  # every fifth decision misses the 40 ms deadline
            time.sleep(0.06)
        return decide(self, obs, safety)

    monkeypatch.setattr(FixedBackend, "decide", slow)
    busy = evaluate("hrl", "static", **kwargs)
    assert _strip(busy) == _strip(idle)
    assert busy["per_episode"][0]["late_decisions"] >= 1
    assert busy["per_episode"][0]["holds"] == 0

    calls[0] = 0
    real = evaluate("hrl", "static", realtime=True, **kwargs)
    row = real["per_episode"][0]
    assert row["holds"] >= 1 and row["holds"] == row["late_decisions"]
    assert _strip(real) != _strip(idle)
