"""Goal-blocked time limits traced: how far the tool and the obstacles stay from the goal.

Reruns a planner's goal-blocked episodes that hit the time limit more than 20 cm from the goal
(the bench cells' kind, ``scripts/solved_by_any.py``) and prints, per episode, the tool's and
each obstacle's distance to the goal at 21 instants, and the fraction of the episode's samples
in which both dwelling obstacles (the scene's first two) are more than ``--clear`` from it.

    .venv/bin/python scripts/trace_goal_blocked.py --planner apf --episodes 4
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
from paired_outcomes import records
from solved_by_any import KINDS, failure_kind


def main() -> int:
    """Trace the first ``--episodes`` far time limits of a planner's goal-blocked cell."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--planner", default="apf", help="bench planner (default: apf)")
    p.add_argument("--episodes", type=int, default=4, help="episodes to trace (default: 4)")
    p.add_argument("--clear", type=float, default=0.2,
                   help="distance (m) a dwelling obstacle counts as away (default: 0.2)")
    args = p.parse_args()
    try:
        rec = records(f"{args.planner}@goal-blocked")
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    seeds = [s for s in sorted(rec) if not rec[s]["success"]
             and failure_kind(rec[s]) == KINDS[4]][:max(args.episodes, 0)]
    if not seeds:
        print(f"error: {args.planner}@goal-blocked: no far time limit to trace", file=sys.stderr)
        return 2
    from armreflex.sim.scene import load_scene
    from armreflex.sim.world import World, WorldConfig
    from armreflex.sw.episode import make_planner, run_episode

    scene, world = load_scene("goal-blocked"), World(WorldConfig())
    planner = make_planner(args.planner, "fixed")
    try:
        for s in seeds:
            r = run_episode(world, planner, scene, s)
            d_ee = np.linalg.norm(r.ee_path - r.goal_pos, axis=1)
            d_ob = np.linalg.norm(r.obstacle_paths - r.goal_pos, axis=2)
            at = np.linspace(0, len(d_ee) - 1, 21).astype(int)
            away = float((d_ob[:, :2] > args.clear).all(axis=1).mean())
            print(f"seed {s} (success {r.metrics.success}): both dwellers > {args.clear} m from "
                  f"the goal in {100 * away:.0f} % of the samples; tool at least "
                  f"{d_ee.min():.3f} m from it")
            print("  tool     " + " ".join(f"{d_ee[i]:.2f}" for i in at))
            for j in range(d_ob.shape[1]):
                print(f"  obstacle {j} " + " ".join(f"{d_ob[i, j]:.2f}" for i in at))
    finally:
        world.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
