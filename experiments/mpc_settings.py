"""The sampling MPC's settings, one change at a time, on validation seeds: an experiment.

``sw/configs/mpc.toml`` says its settings were tuned on validation seeds (100000 and up).
This is the record of that: it evaluates the shipped settings and variants that change
one or more of them (``--variant NAME SECTION.KEY=VALUE ...``), each a copy of the
shipped file with those values replaced, run as a planner registered under its own name
(:func:`armreflex.sw.planners.register_planner`; nothing in the library is patched):

    .venv/bin/python experiments/mpc_settings.py --scenes dynamic-fast goal-blocked \\
        --episodes 40 --seed 100000 --workers 2 \\
        --variant K32 sampler.samples=32 --variant K128 sampler.samples=128 \\
        --variant H8 sampler.horizon_steps=8 --variant H18 sampler.horizon_steps=18 \\
        --json reports/learning/mpc_settings/validation.json

Per scene and row it prints success, moving-arm collisions and the split against the
shipped row on the same seeds (episodes only the variant solved, only the shipped one
did, and the sign test's p). Decision times are not compared: they depend on the load.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import tomllib
from pathlib import Path
from typing import Any

from armreflex.app.evaluate import evaluate
from armreflex.app.report.paired import paired
from armreflex.common.files import write_json
from armreflex.sw.mpc_config import CONFIG_FILE, load_settings
from armreflex.sw.planners import MPCFactory, register_planner


def parse_change(text: str, shipped: dict[str, dict[str, Any]]) -> tuple[str, str, Any]:
    """``SECTION.KEY=VALUE`` of the shipped file, the value typed like the shipped one."""
    name, sep, value = text.partition("=")
    section, dot, key = name.partition(".")
    if not sep or not dot or key not in shipped.get(section, {}):
        raise ValueError(f"--variant {text!r}: give SECTION.KEY=VALUE with a key of "
                         f"{CONFIG_FILE.name} (e.g. sampler.samples=32)")
    old = shipped[section][key]
    try:
        if isinstance(old, bool):
            if value.lower() not in ("true", "false"):
                raise ValueError
            return section, key, value.lower() == "true"
        return section, key, type(old)(value)
    except ValueError:
        raise ValueError(f"--variant {text!r}: {value!r} is not a {type(old).__name__}") from None


def toml_text(data: dict[str, dict[str, Any]]) -> str:
    """The settings as TOML (sections of numbers and booleans, as the shipped file)."""
    lines = []
    for section, values in data.items():
        lines.append(f"[{section}]")
        for key, value in values.items():
            text = str(value).lower() if isinstance(value, bool) else repr(value)
            lines.append(f"{key} = {text}")
        lines.append("")
    return "\n".join(lines)


def register_rows(args: argparse.Namespace, folder: Path) -> list[tuple[str, str]]:
    """Write each row's settings file, validate it, register its planner; (label, name)."""
    shipped = tomllib.loads(CONFIG_FILE.read_text(encoding="utf-8"))
    rows = [("shipped", {})]
    for label, *changes in args.variant or []:
        edits: dict[tuple[str, str], Any] = {}
        for c in changes:
            section, key, value = parse_change(c, shipped)
            edits[(section, key)] = value
        rows.append((label, edits))
    out = []
    for i, (label, edits) in enumerate(rows):
        data = {s: dict(v) for s, v in shipped.items()}
        for (section, key), value in edits.items():
            data[section][key] = value
        path = folder / f"row{i}.toml"
        path.write_text(toml_text(data), encoding="utf-8")
        try:  # a bad value: one line naming the row, before any episode
            load_settings(path)
        except ValueError as exc:
            raise ValueError(f"--variant {label}: {str(exc).split(': ', 1)[-1]}") from None
        name = f"mpc-settings-{i}"
        register_planner(name, MPCFactory(args.planner, str(path)), replace=True)
        out.append((label, name))
    return out


def run(args: argparse.Namespace, folder: Path) -> dict[str, Any]:
    """Evaluate every row on every scene; print a line each; the JSON record."""
    rows = register_rows(args, folder)
    result: dict[str, Any] = {"planner": args.planner, "episodes": args.episodes,
                              "seed": args.seed, "decision_hz": args.decision_hz,
                              "interlock": args.interlock, "variants": args.variant or [],
                              "rows": []}
    for scene in args.scenes:
        base = None
        for label, name in rows:
            res = evaluate(name, scene, episodes=args.episodes, seed=args.seed,
                           backend="fixed", workers=args.workers, progress=False,
                           decision_hz=args.decision_hz, interlock=args.interlock)
            a, per = res["aggregate"], {r["seed"]: r for r in res["per_episode"]}
            base = per if base is None else base
            split = paired(per, base, (label, "shipped"))
            print(f"{scene} {label}: success {100 * a['success_rate']:.1f} %, moving-arm "
                  f"collisions {100 * a['collision_moving_rate']:.1f} %; against shipped "
                  f"{split.only_a}/{split.only_b}, p = {split.p:.3f}", flush=True)
            result["rows"].append({"scene": scene, "label": label, "aggregate": a,
                                   "only_variant": split.only_a, "only_shipped": split.only_b,
                                   "p": split.p, "per_episode": res["per_episode"]})
    return result


def main(argv: list[str] | None = None) -> int:
    """Parse the options, evaluate, write the record."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--planner", default="mpc", choices=("mpc", "mpc-cv", "mpc-oracle"))
    p.add_argument("--scenes", nargs="+", default=["dynamic-fast", "goal-blocked"])
    p.add_argument("--episodes", type=int, default=40)
    p.add_argument("--seed", type=int, default=100000, help="first seed (validation: 100000+)")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--decision-hz", type=int, default=25, choices=(25, 50, 100))
    p.add_argument("--interlock", default="image", choices=("image", "radii", "ssm"),
                   help="the interlock the rows run under (default: the floor image's radii)")
    p.add_argument("--variant", nargs="+", action="append", metavar=("NAME", "SECTION.KEY=V"),
                   help="a row: its name and the settings it changes")
    p.add_argument("--json", default=None, help="write every row here (atomically)")
    args = p.parse_args(argv)
    try:
        if args.episodes < 1:
            raise ValueError(f"--episodes {args.episodes}: must be at least 1")
        if args.seed < 1200 and args.seed + args.episodes > 1000:
            raise ValueError(f"--seed {args.seed}: the bench's seeds 1000-1199 are not for "
                             "tuning; use validation seeds (100000+)")
        with tempfile.TemporaryDirectory(prefix="mpc-settings-") as tmp:
            result = run(args, Path(tmp))
    except ValueError as exc:  # MPCConfigError, a bad option, an unknown scene
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        write_json(args.json, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
