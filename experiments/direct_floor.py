"""The prior-only floor without the global layer: is SAC only's lead learning or the goal?

SAC only (``sac-only``) is steered to the goal directly, while the bench's floor
(``apf``) follows the global layer's waypoints. This script evaluates the floor of
SAC only's own controller — the same spec (no waypoints, constant-velocity
prediction) with the APF step as the action — on the bench's seeds, so the two
differ only in the learned residual. The planner is a variant this script
registers under the name ``apf-direct`` (:func:`armreflex.sw.planners.register_spec`;
it is not a shipped planner, so the bench does not run it).

    .venv/bin/python experiments/direct_floor.py --scenes dynamic-fast warehouse narrow \
        --episodes 200 --seed 1000 --workers 2 --json reports/learning/direct_floor.json
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

from armreflex.app.evaluate import evaluate
from armreflex.common.files import write_json
from armreflex.sw.controller import SPECS
from armreflex.sw.planners import register_spec

NAME = "apf-direct"


def main(argv: list[str] | None = None) -> int:
    """Evaluate ``apf-direct`` on each scene and print success / moving-arm collisions."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenes", nargs="+", default=["dynamic-fast", "warehouse", "narrow"])
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--json", default=None, help="write the aggregates here")
    args = p.parse_args(argv)
    register_spec(NAME, dataclasses.replace(SPECS["sac-only"], prior_only=True), replace=True)
    out = {}
    try:
        for scene in args.scenes:
            res = evaluate(NAME, scene, episodes=args.episodes, seed=args.seed,
                           backend="fixed", workers=args.workers)
            agg = res["aggregate"]
            out[scene] = agg
            print(f"{scene}: success {100 * agg['success_rate']:.1f} %, moving-arm collisions "
                  f"{100 * agg['collision_moving_rate']:.1f} %, path "
                  f"{agg['path_length_m_mean_success']:.2f} m (n = {agg['n_episodes']})")
    except (ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.json:
        write_json(args.json, {"planner": NAME, "seed": args.seed, "episodes": args.episodes,
                               "scenes": out})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
