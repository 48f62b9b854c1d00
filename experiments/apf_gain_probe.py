"""A planner evaluated with other APF gains: an experiment on the shared prior, not a setting.

Every planner on the controller takes the APF step (:func:`armreflex.sw.apf.apf_step`) as its
prior, the floor as its action. This script builds the planner with other gains
(:attr:`armreflex.sw.planners.PlannerOptions.apf_gains`: the deployed
:class:`~armreflex.sw.apf.APFGains` with ``--goal-fade-m``, the distance to the goal within
which the repulsion fades, and ``--d0-m``, its influence radius, changed) and evaluates it on
one scene with the fixed backend, so its rows can be paired with the bench's cells on the
same seeds (``armreflex report paired ROW.json PLANNER@SCENE``). A learned actor was trained
with the default gains: its rows show the prior's change under an actor that never saw it.

    .venv/bin/python experiments/apf_gain_probe.py --planner apf --scene goal-blocked \\
        --goal-fade-m 0.3 --episodes 200 --seed 1000 --workers 2 --json out/fade03.json
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

from armreflex.app.evaluate import evaluate
from armreflex.app.experiment import summary
from armreflex.common.files import write_json
from armreflex.sw.apf import APFGains
from armreflex.sw.planners import PlannerOptions


def main(argv: list[str] | None = None) -> int:
    """Evaluate the planner under the given gains and print (and write) its aggregate."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--planner", default="apf")
    p.add_argument("--scene", default="goal-blocked")
    p.add_argument("--goal-fade-m", type=float, default=None,
                   help=f"default {APFGains.goal_fade_m}")
    p.add_argument("--d0-m", type=float, default=None, help=f"default {APFGains.d0_m}")
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--json", default=None, help="write the eval rows here")
    args = p.parse_args(argv)
    changes = {k: v for k, v in (("goal_fade_m", args.goal_fade_m), ("d0_m", args.d0_m))
               if v is not None}
    bad = [f"--{k.replace('_', '-')} {v}" for k, v in changes.items() if not v > 0]
    if bad or args.episodes < 1:
        print(f"error: {', '.join(bad) or f'--episodes {args.episodes}'}: must be positive",
              file=sys.stderr)
        return 2
    gains = dataclasses.replace(APFGains(), **changes)
    try:
        res = evaluate(args.planner, args.scene, episodes=args.episodes, seed=args.seed,
                       backend="fixed", workers=args.workers,
                       options=PlannerOptions(apf_gains=gains))
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    res["apf_gains"] = dataclasses.asdict(gains)
    if args.json:
        write_json(args.json, res)
    print(f"{args.planner}@{args.scene} gains {changes or 'default'}: "
          f"{summary(res['aggregate'])}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
