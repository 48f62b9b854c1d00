"""A global layer that lays waypoints only where the static map needs them: an experiment.

The deployed global layer (:class:`armreflex.sw.global_plan.GlobalLayer`) hands the
local layer its shortened PPO roll-out, resampled every 0.1 m, on every scene. On an
open map that is a straight line of close waypoints, and the floor given the goal
directly does better there (``scripts/direct_floor.py``). The variant evaluated here
(:class:`WhereNeeded`) hands over the goal alone whenever the straight segment from
the plan's start to the goal is free on the clearance grid (the shortened path is that
one segment), at the first plan and at every replan, and the layer's waypoints
otherwise. Each planner runs with the deployed layer and with the variant on the same
seeds. The variant is patched into the controller in this process and its (forked)
workers only: the shipped planners, their training and the bench are unchanged, and
the local layers evaluated were trained on the deployed layer's waypoints.

    .venv/bin/python scripts/waypoints_where_needed.py --planners apf hrl \
        --scenes dynamic-fast warehouse cluttered --episodes 100 --seed 100000 \
        --json reports/learning/waypoints_where_needed.json
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

import numpy as np
from armreflex.app.evaluate import evaluate
from armreflex.common.files import write_json
from armreflex.sw import controller
from armreflex.sw.global_plan import GlobalLayer, shorten_path


class WhereNeeded(GlobalLayer):
    """The deployed global layer, but the goal alone where the start–goal segment is free."""

    def waypoints(self, world: Any, start: np.ndarray) -> np.ndarray:
        """The layer's waypoints, or the goal alone when a free segment reaches it, m (W, 3)."""
        wps = super().waypoints(world, start)
        clearance = self.clearance_map(world)
        if self.policy is None or clearance is None:
            return wps
        fine, free = clearance
        path = shorten_path(np.array([np.asarray(start, dtype=np.float64), *wps]), fine, free,
                            margin_m=self.inflate_m + fine.resolution_m)
        if len(path) > 2:
            return wps
        return wps[-1:].copy()


def main() -> int:
    """Evaluate each planner on each scene with the deployed layer and with :class:`WhereNeeded`."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--planners", nargs="+", default=["apf", "hrl"])
    p.add_argument("--scenes", nargs="+", default=["dynamic-fast", "warehouse", "cluttered"])
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=100000)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--json", default=None, help="write the aggregates here")
    args = p.parse_args()
    deployed = controller.GlobalLayer
    rows: dict[str, Any] = {}
    try:
        for scene in args.scenes:
            for planner in args.planners:
                for variant, layer in (("deployed", deployed), ("where-needed", WhereNeeded)):
                    controller.GlobalLayer = layer
                    agg = evaluate(planner, scene, episodes=args.episodes, seed=args.seed,
                                   backend="fixed", workers=args.workers)["aggregate"]
                    rows.setdefault(scene, {}).setdefault(planner, {})[variant] = agg
                    print(f"{scene} {planner} {variant}: success "
                          f"{100 * agg['success_rate']:.1f} %, moving-arm collisions "
                          f"{100 * agg['collision_moving_rate']:.1f} %, path "
                          f"{agg['path_length_m_mean_success']:.2f} m, energy "
                          f"{agg['energy_j_mean_success']:.0f} J (n = {agg['n_episodes']})")
    except (ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    finally:
        controller.GlobalLayer = deployed
    if args.json:
        write_json(args.json, {"seed": args.seed, "episodes": args.episodes, "scenes": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
