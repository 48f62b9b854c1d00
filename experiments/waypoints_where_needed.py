"""The global layer with and without its where-needed step, and the goal handover: an experiment.

The deployed global layer (:class:`armreflex.sw.global_plan.GlobalLayer`) hands the local
layer the goal alone whenever the straight segment from the plan's start to the goal is
free on the clearance grid, at the first plan and at every replan, and its shortened PPO
roll-out, resampled every 0.1 m, otherwise (its ``where_needed`` step). Before that step
it handed over the roll-out on every scene: on an open map a straight line of close
waypoints, where the floor given the goal directly did better (``experiments/direct_floor.py``).
This script runs each planner behind both layers on the same seeds: ``dense``
(``where_needed=False``, the layer before the step; named ``deployed`` in the rows written
before it was adopted, e.g. ``reports/learning/waypoints_where_needed.json``) and
``where-needed`` (the deployed one), chosen by the planner option
:attr:`armreflex.sw.planners.PlannerOptions.where_needed`. ``--models`` evaluates another
models folder, e.g. one with a local layer trained behind the where-needed layer
(``experiments/where_needed_trained.sh``).

The controller's goal handover (:class:`armreflex.sw.controller.HRLController`, step 4 of
its module docstring: on the last waypoint, within R of the goal, no millimetre of progress
for the hold time, the APF step acts for the rest of the episode) is off here unless
``--goal-handover R`` turns it on (the options ``goal_handover_m``, ``handover_hold_s``), as
in the rows written before it was adopted; each row then counts its handovers
(``goal_handovers``).

    .venv/bin/python experiments/waypoints_where_needed.py --planners apf hrl \
        --scenes dynamic-fast warehouse cluttered --episodes 100 --seed 100000 \
        --json reports/learning/waypoints_where_needed.json
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path
from typing import Any

from armreflex.app.evaluate import evaluate, models_override
from armreflex.common.files import write_json
from armreflex.sw.planners import PlannerOptions

VARIANTS = ("dense", "where-needed")


def options_for(variant: str, goal_handover_m: float | None,
                handover_hold_s: float) -> PlannerOptions:
    """The planner options of one global layer (a :data:`VARIANTS` name) and goal handover."""
    return PlannerOptions(where_needed=variant == "where-needed",
                          goal_handover_m=goal_handover_m, handover_hold_s=handover_hold_s)


def main(argv: list[str] | None = None) -> int:
    """Evaluate each planner on each scene behind the dense and the where-needed layer."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--planners", nargs="+", default=["apf", "hrl"])
    p.add_argument("--scenes", nargs="+", default=["dynamic-fast", "warehouse", "cluttered"])
    p.add_argument("--variants", nargs="+", choices=VARIANTS, default=list(VARIANTS),
                   help="global layers to run (default: both)")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=100000)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--models", default=None,
                   help="models folder to evaluate (default: the shipped one)")
    p.add_argument("--goal-handover", type=float, default=None, metavar="R",
                   help="hand the last R metres to the prior on a stall (default: off)")
    p.add_argument("--handover-hold-s", type=float, default=0.8,
                   help="--goal-handover: seconds without 1 mm of progress (default: 0.8, "
                        "the controller's stall advance)")
    p.add_argument("--json", default=None, help="write the aggregates here")
    p.add_argument("--eval-dir", default=None,
                   help="write each row as an `armreflex eval --json` file here, "
                        "PLANNER_VARIANT[_handoverR]_SCENE.json; a row whose file exists "
                        "(same seed and episodes) is read, not rerun: one folder per models "
                        "folder")
    args = p.parse_args(argv)
    if args.goal_handover is not None:
        if args.goal_handover <= 0 or args.handover_hold_s <= 0:
            print(f"error: --goal-handover {args.goal_handover}, --handover-hold-s "
                  f"{args.handover_hold_s}: must be > 0", file=sys.stderr)
            return 2
    rows: dict[str, Any] = {}
    try:
        with models_override(args.models) if args.models else contextlib.nullcontext():
            for scene in args.scenes:
                for planner in args.planners:
                    for variant in args.variants:
                        agg = _row(planner, scene, variant, args)
                        rows.setdefault(scene, {}).setdefault(planner, {})[variant] = agg
                        print(f"{scene} {planner} {variant}: success "
                              f"{100 * agg['success_rate']:.1f} %, moving-arm collisions "
                              f"{100 * agg['collision_moving_rate']:.1f} %, path "
                              f"{agg['path_length_m_mean_success']:.2f} m, energy "
                              f"{agg['energy_j_mean_success']:.0f} J "
                              f"(n = {agg['n_episodes']})"
                              + (f", {agg['goal_handovers']} handed over"
                                 if "goal_handovers" in agg else ""), flush=True)
    except (ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.json:
        write_json(args.json, {"seed": args.seed, "episodes": args.episodes,
                               "models": args.models or "models",
                               "goal_handover_m": args.goal_handover,
                               "handover_hold_s": args.handover_hold_s, "scenes": rows})
    return 0


def _row(planner: str, scene: str, variant: str, args: argparse.Namespace) -> dict[str, Any]:
    """One row's aggregate: evaluated, or read from ``--eval-dir`` where it was written.

    With ``--goal-handover`` the aggregate also counts the episodes handed to the prior.
    """
    tag = variant if args.goal_handover is None else f"{variant}_handover{args.goal_handover:g}"
    path = Path(args.eval_dir) / f"{planner}_{tag}_{scene}.json" if args.eval_dir else None
    res = None
    if path is not None and path.is_file():
        try:
            done = json.loads(path.read_text())
            kept = (done["seed"], done["aggregate"]["n_episodes"]) == (args.seed, args.episodes)
        except (ValueError, KeyError, TypeError) as e:
            raise ValueError(f"{path}: not an `armreflex eval --json` file ({e}); "
                             "delete it to rerun the row") from None
        res = done if kept else None
    if res is None:
        res = evaluate(planner, scene, episodes=args.episodes, seed=args.seed,
                       backend="fixed", workers=args.workers,
                       options=options_for(variant, args.goal_handover, args.handover_hold_s))
        if path is not None:
            write_json(path, res)
    agg = dict(res["aggregate"])
    if args.goal_handover is not None:
        agg["goal_handovers"] = sum(int(e.get("goal_handovers", 0)) for e in res["per_episode"])
    return agg


if __name__ == "__main__":
    raise SystemExit(main())
