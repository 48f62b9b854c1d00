"""Where one episode parts between the fixed and the float backend: a diagnostic.

Runs HRL on one scene and seed with each backend and prints, per backend, the outcome
and the interlock counts, then the first decision at which the end effectors are more
than 0.01, 0.1, 1 and 10 mm apart, and the interlock's slow and stop counts of both
runs around the first millimetre::

    .venv/bin/python experiments/trace_backends.py dynamic-fast 1065
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
from armreflex.hw_model.interlock import Status
from armreflex.sim.scene import load
from armreflex.sim.sensor import SensorConfig
from armreflex.sim.world import World, WorldConfig
from armreflex.sw.episode import run_episode
from armreflex.sw.planners import make_planner


def _run(scene: str, seed: int, backend: str) -> list[tuple[np.ndarray, int, int]]:
    """End-effector position and cumulative slow / stop counts after every decision."""
    world = World(WorldConfig(sensor=SensorConfig()))
    planner = make_planner("hrl", backend)
    log: list[tuple[np.ndarray, int, int]] = []

    def on_step(w: World) -> None:
        log.append((w.ee_pos.copy(), int(planner.status_counts[Status.SLOW]),
                    int(planner.status_counts[Status.STOP])))

    try:
        r = run_episode(world, planner, load(scene), seed, on_step=on_step)
    finally:
        world.close()
    print(f"{backend}: success {r.metrics.success}, {len(log)} decisions, interlock slows "
          f"{log[-1][1] if log else 0}, stops {log[-1][2] if log else 0}")
    return log


def main(argv: list[str] | None = None) -> int:
    """Trace one episode on both backends and print where they part."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("scene")
    p.add_argument("seed", type=int)
    args = p.parse_args(argv)
    try:
        fixed, flt = _run(args.scene, args.seed, "fixed"), _run(args.scene, args.seed, "float")
    except (ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    n = min(len(fixed), len(flt))
    apart = np.array([np.linalg.norm(fixed[k][0] - flt[k][0]) for k in range(n)])
    for mm in (0.01, 0.1, 1.0, 10.0):
        hit = np.flatnonzero(apart > mm * 1e-3)
        print(f"first decision with the hands > {mm:g} mm apart: "
              f"{int(hit[0]) if hit.size else 'none'}")
    hit = np.flatnonzero(apart > 1e-3)
    k0 = int(hit[0]) if hit.size else 0
    for k in range(max(k0 - 3, 0), min(k0 + 3, n)):
        print(f"decision {k}: slows fixed / float {fixed[k][1]} / {flt[k][1]}, stops "
              f"{fixed[k][2]} / {flt[k][2]}, hands {1e3 * apart[k]:.2f} mm apart")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
