"""Host decision latency of the HRL controller, per backend, beside the paper's figures.

One "full host decision" is what :meth:`armreflex.sw.controller.HRLController.act`
does every 40 ms: the eq.-1 trigger, the clearance query, LSTM prediction of
every moving obstacle, the fuzzy weights, the APF prior, the observation
encoding, the actor and the interlock (through the watchdog). The global
layer's periodic map check is timed separately.

Every backend runs the same seeded dynamic-scene episodes in one process, so
the ratios compare like with like. Usage::

    python benchmarks/bench_decision.py [--episodes 10] [--seed 0] [--backends fixed float]
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
import torch
from armreflex.sim.scene import load_scene
from armreflex.sim.world import World, WorldConfig
from armreflex.sw.controller import HRLController
from armreflex.sw.episode import run_episode

PAPER_MS = (11.3, 23.0)  # the paper's HRL-SAC-PPO mean and peak decision delay


def measure(backend: str, episodes: int, seed: int) -> dict[str, float]:
    """Per-decision host latency (ms) of the shipped HRL planner with one backend."""
    ctl = HRLController.shipped("hrl", backend)
    scene = load_scene("dynamic")
    world = World(WorldConfig())
    observe_s: list[float] = []
    inner = ctl.observer.observe

    def timed_observe(w, wp):
        t0 = time.perf_counter()
        out = inner(w, wp)
        observe_s.append(time.perf_counter() - t0)
        return out

    ctl.observer.observe = timed_observe
    try:
        for k in range(episodes):
            run_episode(world, ctl, scene, seed + k)
    finally:
        world.close()
        ctl.close()
    lat = 1e3 * np.asarray(ctl.local_latency_s)
    obs_ms = 1e3 * np.asarray(observe_s)
    return {
        "decisions": int(lat.size),
        "mean_ms": float(lat.mean()),
        "p99_ms": float(np.percentile(lat, 99)),
        "max_ms": float(lat.max()),
        "perception_encoding_mean_ms": float(obs_ms.mean()),
        "actor_interlock_mean_ms": float(lat.mean() - obs_ms.mean()),
        "global_plan_mean_ms": float(1e3 * np.mean(ctl.global_latency_s)),
    }


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print a table (and JSON with ``--json``)."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--backends", nargs="+", default=["fixed", "float"])
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    if args.episodes < 1:
        print("error: --episodes must be at least 1", file=sys.stderr)
        return 2
    torch.set_num_threads(1)
    res = {b: measure(b, args.episodes, args.seed) for b in args.backends}
    print(f"host decision latency, HRL on the dynamic scene, {args.episodes} episodes, "
          f"seeds {args.seed}..{args.seed + args.episodes - 1}, 1 torch thread")
    print(f"{'backend':<8} {'decisions':>9} {'mean ms':>8} {'p99 ms':>8} {'max ms':>8} "
          f"{'percept+enc':>11} {'actor+ilk':>9} {'vs paper mean':>13}")
    for b, r in res.items():
        print(f"{b:<8} {r['decisions']:>9} {r['mean_ms']:>8.3f} {r['p99_ms']:>8.3f} "
              f"{r['max_ms']:>8.3f} {r['perception_encoding_mean_ms']:>11.3f} "
              f"{r['actor_interlock_mean_ms']:>9.3f} {PAPER_MS[0] / r['mean_ms']:>12.1f}x")
    first = args.backends[0]
    for b in args.backends[1:]:
        print(f"{first} / {b} mean latency: {res[first]['mean_ms'] / res[b]['mean_ms']:.2f}")
    print(f"paper: {PAPER_MS[0]} ms mean, {PAPER_MS[1]} ms peak; targets here: "
          "≤ 1 ms mean, ≤ 2 ms p99 (fixed backend)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"episodes": args.episodes, "seed": args.seed, "results": res}, f,
                      indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
