"""Seeded evaluation: episode i has seed K + i, in order, whatever the number of workers."""

from __future__ import annotations

from armreflex.app.evaluate import evaluate


def test_parallel_evaluation_keeps_seed_order_and_results():
    one = evaluate("astar-apf", "static", episodes=3, seed=7, workers=1, progress=False)
    two = evaluate("astar-apf", "static", episodes=3, seed=7, workers=2, progress=False)
    assert [e["seed"] for e in two["per_episode"]] == [7, 8, 9]

    def strip(res):  # latency is wall time, the rest is deterministic
        return [{k: v for k, v in e.items() if not k.startswith("latency")}
                for e in res["per_episode"]]

    assert strip(one) == strip(two)
