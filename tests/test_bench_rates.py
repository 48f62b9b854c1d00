"""The bench's rate table: which cells it asks for, and how it renders them."""

from __future__ import annotations

from armreflex.app import bench_rates as br
from armreflex.app.bench import Bench


def _summary(success: float, p99: float) -> dict:
    return {"n": 20, "success": success, "success_ci95": [0.0, 1.0], "moving": 0.05,
            "stopped": 0.0, "time_to_goal_s": 1.5, "stops": 3, "latency_mean_ms": p99 / 2,
            "latency_p99_ms": p99}


def test_the_default_rate_and_interlock_are_the_bench_itself(tmp_path):
    bench = Bench(20, 1000, 1, tmp_path)
    assert br.rate_cache(bench, 25, "radii") is bench
    other = br.rate_cache(bench, 100, "ssm")
    assert other is not bench and other.decision_hz == 100 and other.interlock == "ssm"
    assert other.used is bench.used  # its blocks are the bench's for --prune
    assert br.rate_cache(bench, 50, "radii").interlock is None  # the images' own radii


def test_hrl_only_at_its_trained_rate_and_the_mpc_against_each_period():
    data = {"dynamic-fast": {
        "apf": {f"{hz}/{il}": _summary(0.9, 1.0) for hz in br.RATES for il in br.INTERLOCKS},
        "hrl": {f"25/{il}": _summary(0.9, 2.0) for il in br.INTERLOCKS},
        "mpc": {f"{hz}/{il}": _summary(0.95, 15.0) for hz in br.RATES
                for il in br.INTERLOCKS}}}
    text = "\n".join(br.rate_markdown(data, "armreflex bench --only rates"))
    hrl = next(line for line in text.splitlines() if "HRL" in line and "dynamic-fast" in line)
    assert hrl.count("—") == 4  # 50 and 100 Hz, both interlocks
    mpc = text.splitlines()[-1]
    assert mpc.count("holds the period") == 2  # 15 ms p99 within 40 and 20 ms
    assert mpc.count("**cannot hold**") == 1  # not within 10 ms
