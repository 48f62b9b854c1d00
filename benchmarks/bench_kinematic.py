"""Kinematic fast-path step rate beside panda-gym's PandaReach-v3, same machine, same run.

Ours: ``World(WorldConfig(kinematic=True))`` on the ``dynamic`` scene with all
5 moving obstacles active, random Δq in ±0.1 rad, one ``World.step`` plus one
``World.clearance()`` query per decision (what the training env does).
Two figures: steady stepping (collisions do not end the episode) and
episodic (the default rules: collision, goal or time limit end the episode
and ``reset`` is included in the time).

panda-gym: ``PandaReach-v3`` (its own PyBullet DIRECT client), random actions,
``env.step`` timed alone; ``reset`` on termination/truncation is excluded
from the step figure and reported separately.

The process is pinned to one CPU core. Run::

    .venv/bin/python benchmarks/bench_kinematic.py [--decisions 20000] [--json out.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import sys
import time

import numpy as np


def _pin_one_core() -> str:
    try:
        cpu = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
        return f"pinned to CPU {cpu}"
    except (AttributeError, OSError):
        return "not pinned (no sched_setaffinity)"


def bench_ours(n: int, seed: int, episodic: bool) -> dict[str, float]:
    from armreflex.sim.scene import load_scene
    from armreflex.sim.world import World, WorldConfig

    scene = load_scene("dynamic")
    scene = dataclasses.replace(scene, dynamic_count=(5, 5))
    if episodic:
        cfg = WorldConfig(kinematic=True)
    else:
        cfg = WorldConfig(kinematic=True, stop_on_collision=False, time_limit_s=1e9)
    world = World(cfg)
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-cfg.max_dq_rad, cfg.max_dq_rad, (n, 6))
    ep_seed = seed
    world.reset(scene, ep_seed)
    assert world.n_obstacles == 5
    resets = 0
    t0 = time.perf_counter()
    for a in actions:
        world.step(a)
        world.clearance()
        if episodic and world.done:
            ep_seed += 1
            world.reset(scene, ep_seed)
            resets += 1
    el = time.perf_counter() - t0
    world.close()
    return {"decisions": n, "seconds": el, "per_s": n / el, "resets": resets}


def bench_panda(n: int, seed: int) -> dict[str, float]:
    import gymnasium as gym
    import panda_gym  # noqa: F401  (registers the envs)

    env = gym.make("PandaReach-v3")
    env.reset(seed=seed)
    env.action_space.seed(seed)
    step_s = reset_s = 0.0
    resets = 0
    for _ in range(n):
        a = env.action_space.sample()
        t0 = time.perf_counter()
        _, _, term, trunc, _ = env.step(a)
        step_s += time.perf_counter() - t0
        if term or trunc:
            t0 = time.perf_counter()
            env.reset()
            reset_s += time.perf_counter() - t0
            resets += 1
    env.close()
    return {
        "steps": n,
        "seconds": step_s,
        "per_s": n / step_s,
        "resets": resets,
        "reset_ms": 1e3 * reset_s / max(resets, 1),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--decisions", type=int, default=20000, help="decisions/steps per figure")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="also write the figures to this JSON file")
    args = ap.parse_args(argv)
    if args.decisions <= 0:
        print(f"error: --decisions must be > 0, got {args.decisions}", file=sys.stderr)
        return 2
    pin = _pin_one_core()
    n = args.decisions
    bench_ours(min(n, 500), args.seed, episodic=False)  # warm-up (imports, caches)
    steady = bench_ours(n, args.seed, episodic=False)
    episodic = bench_ours(n, args.seed, episodic=True)
    try:
        panda = bench_panda(n, args.seed)
    except ImportError as e:
        print(f"error: panda-gym is not installed ({e}); pip install panda-gym", file=sys.stderr)
        return 1
    ratio = steady["per_s"] / panda["per_s"]
    cpu = platform.processor() or platform.machine()
    print(f"machine: {cpu}, python {platform.python_version()}, {pin}")
    print(
        "armreflex kinematic, 5 obstacles, step+clearance, steady : "
        f"{steady['per_s']:8.0f} decisions/s"
    )
    print(
        f"armreflex kinematic, episodic (incl. {episodic['resets']} resets)   : "
        f"{episodic['per_s']:8.0f} decisions/s"
    )
    print(
        f"panda-gym PandaReach-v3 env.step                         : {panda['per_s']:8.0f} steps/s"
        f"  (reset {panda['reset_ms']:.1f} ms, excluded)"
    )
    print(f"ratio (armreflex steady / PandaReach-v3)                 : {ratio:8.1f}x")
    print(f"target >= 2000 decisions/s: {'met' if steady['per_s'] >= 2000 else 'NOT met'}")
    if args.json:
        out = {
            "armreflex_steady": steady,
            "armreflex_episodic": episodic,
            "panda_reach_v3": panda,
            "ratio": ratio,
            "pinning": pin,
        }
        from armreflex.common.files import write_json

        write_json(args.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
