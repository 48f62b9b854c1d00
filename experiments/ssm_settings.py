"""The speed-and-separation interlock's settings, tried on a planner: an experiment.

``--interlock ssm`` runs a planner under the shipped SSM configuration
(:func:`armreflex.hw_model.interlock.shipped_config`: reaction time ``max(20 ms, 2
periods)``, stop time 40 ms, margin 2 cm, slow band 8 cm, the retreat rule on). This
evaluates a planner under the fixed radii (the images' own), the shipped SSM, and SSM
variants that change one field of :class:`~armreflex.hw_model.interlock.InterlockConfig`
each (``--variant NAME FIELD=VALUE``), through the backend hook of
:class:`~armreflex.sw.planners.PlannerOptions` (nothing in the library is patched):

    .venv/bin/python experiments/ssm_settings.py --planner apf --scene dynamic-fast \\
        --rates 25 100 --episodes 20 --seed 1000 --workers 2 \\
        --variant no-retreat retreat=false --variant reaction-20ms reaction_time_s=0.02 \\
        --json reports/learning/ssm/apf_dynamic-fast.json

It prints one line per row (success, moving-arm and struck-while-stopped collisions,
interlock stops) and writes every row's aggregate.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import sys
from typing import Any

from armreflex.app.evaluate import evaluate
from armreflex.common.files import write_json
from armreflex.hw_model.interlock import InterlockConfig
from armreflex.sw.planners import PlannerOptions

FIELDS = {f.name: f.type for f in dataclasses.fields(InterlockConfig)}


@dataclasses.dataclass(frozen=True)
class Retune:
    """A backend hook: the backend's image with some interlock fields changed (picklable)."""

    changes: tuple[tuple[str, Any], ...]

    def __call__(self, backend: Any) -> Any:
        out = copy.copy(backend)
        cfg = dataclasses.replace(backend.image.interlock, **dict(self.changes))
        out.image = backend.image.with_interlock(cfg)
        return out


def parse_change(text: str) -> tuple[str, Any]:
    """``FIELD=VALUE`` of :class:`InterlockConfig` (a bool, an int or a float)."""
    name, sep, value = text.partition("=")
    if not sep or name not in FIELDS:
        raise ValueError(f"--variant {text!r}: give FIELD=VALUE with FIELD one of "
                         f"{sorted(FIELDS)}")
    if value.lower() in ("true", "false"):
        return name, value.lower() == "true"
    try:
        return name, float(value) if "." in value or "e" in value.lower() else int(value)
    except ValueError:
        raise ValueError(f"--variant {text!r}: {value!r} is not a number or true/false") from None


def rows(args: argparse.Namespace) -> list[tuple[str, int, str, PlannerOptions]]:
    """(label, rate, interlock, options) of every row to evaluate."""
    variants = [(name, Retune(tuple(parse_change(c) for c in changes)))
                for name, *changes in args.variant or []]
    out = []
    for hz in args.rates:
        out.append(("radii", hz, "image", PlannerOptions()))
        out.append(("ssm", hz, "ssm", PlannerOptions()))
        out += [(f"ssm, {name}", hz, "ssm", PlannerOptions(wrap_backend=hook))
                for name, hook in variants]
    return out


def main(argv: list[str] | None = None) -> int:
    """Evaluate every row and print one line each."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--planner", default="apf")
    p.add_argument("--scene", default="dynamic-fast")
    p.add_argument("--rates", type=int, nargs="+", default=[25, 100])
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--variant", nargs="+", action="append", metavar=("NAME", "FIELD=VALUE"),
                   help="an SSM variant: its name and the fields it changes")
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    try:
        if args.episodes < 1:
            raise ValueError(f"--episodes {args.episodes}: must be at least 1")
        todo = rows(args)
        result: dict[str, Any] = {"planner": args.planner, "scene": args.scene,
                                  "episodes": args.episodes, "seed": args.seed, "rows": []}
        for label, hz, interlock, options in todo:
            res = evaluate(args.planner, args.scene, episodes=args.episodes, seed=args.seed,
                           backend="fixed", workers=args.workers, progress=False,
                           decision_hz=hz, interlock=interlock, options=options)
            a = res["aggregate"]
            stops = sum(r.get("interlock_stops", 0) for r in res["per_episode"])
            print(f"{args.scene} {args.planner} {hz} Hz {label}: success "
                  f"{100 * a['success_rate']:.1f} %, moving-arm collisions "
                  f"{100 * a['collision_moving_rate']:.1f} %, struck while stopped "
                  f"{100 * (a.get('collision_stopped_rate') or 0.0):.1f} %, {stops} stops")
            result["rows"].append({"label": label, "decision_hz": hz, "aggregate": a,
                                   "interlock_stops": stops, "per_episode": res["per_episode"]})
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        write_json(args.json, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
