"""The README's result tables, printed from a bench run's ``bench.json``.

The README quotes the bench; this prints the tables it quotes, so that they are copied,
not retyped, when the bench is rerun:

* ``headline``: the "Does the learning win?" table (the floor, HRL with its 95 % interval
  and Δ, SAC only, DDPG, A*+APF, OMPL on the seven headline and target scenes);
* ``change OLD``: each learned row and the floor of ``OLD`` (an earlier ``bench.json``,
  e.g. ``git show f3b38ae:reports/bench.json > old.json``) beside this run's, in points.

    .venv/bin/python scripts/readme_tables.py headline [--bench reports/bench.json]
    .venv/bin/python scripts/readme_tables.py change old.json [--bench reports/bench.json]

A file that is missing or not a bench's JSON is a one-line error (exit 2).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

SCENES = ("static", "dynamic", "dynamic-fast", "goal-blocked", "cluttered", "warehouse", "narrow")
COLUMNS = ("sac-only", "ddpg", "astar-apf", "ompl")
CHANGE_ROWS = (("apf", "prior only (floor)"), ("hrl", "HRL-SAC-PPO"), ("sac-only", "SAC only"),
               ("hrl-nolstm", "no-LSTM"), ("hrl-fixed", "fixed weights"))


class BenchFileError(ValueError):
    """A bench JSON that cannot be read or lacks the scene tables."""


def load_cells(path: Path) -> dict[str, dict[str, dict[str, Any]]]:
    """Every scene's cells of a ``bench.json``: ``{scene: {planner: aggregate}}``.

    The scene tables, the industrial table and the ablation table are merged (a planner's
    cell is the same wherever it appears).
    """
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise BenchFileError(f"{path}: not readable as JSON ({exc})") from None
    if not isinstance(data, dict) or "scenes" not in data:
        raise BenchFileError(f"{path}: no 'scenes' table (not a bench.json)")
    cells: dict[str, dict[str, dict[str, Any]]] = {}
    for key in ("table_ablation", "table_industrial", "scenes"):
        for scene, rows in (data.get(key) or {}).items():
            cells.setdefault(scene, {}).update(
                {m: row.get("aggregate", row) for m, row in rows.items()})  # industrial: wrapped
    return cells


def _pct(x: float) -> str:
    """A rate in per cent, one decimal, without a trailing ``.0``."""
    return f"{100 * x:.1f}".removesuffix(".0")


def _short(cell: dict[str, Any]) -> str:
    """``success / collisions %`` as the README's narrow columns write it."""
    return f"{_pct(cell['success_rate'])} / {_pct(cell['collision_moving_rate'])} %"


def _long(cell: dict[str, Any]) -> str:
    """``success % [CI] / collisions %``."""
    lo, hi = cell["success_rate_ci95"]
    return (f"{100 * cell['success_rate']:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}] / "
            f"{100 * cell['collision_moving_rate']:.1f} %")


def headline(cells: dict[str, dict[str, dict[str, Any]]]) -> list[str]:
    """The headline table's lines."""
    rows = ["| scene | prior only (floor) | HRL-SAC-PPO | SAC only | DDPG | A*+APF | OMPL |",
            "|---|---|---|---|---|---|---|"]
    for scene in SCENES:
        c = cells.get(scene, {})
        if "apf" not in c or "hrl" not in c:
            continue
        delta = 100 * (c["hrl"]["success_rate"] - c["apf"]["success_rate"])
        extra = []
        for m in COLUMNS:
            if m not in c:
                extra.append("—")
                continue
            n = c[m]["n_episodes"]
            extra.append(_long(c[m]) + f" (n = {n})" if n >= 200 else _short(c[m]))
        rows.append(f"| {scene} (n = {c['hrl']['n_episodes']}) | {_long(c['apf'])} | "
                    f"{_long(c['hrl'])} (Δ {delta:+.1f}) | " + " | ".join(extra) + " |")
    return rows


def change(old: dict[str, dict[str, dict[str, Any]]],
           new: dict[str, dict[str, dict[str, Any]]]) -> list[str]:
    """Old against new success and moving-arm collisions, per scene and row."""
    rows = ["| scene | row | before: success / collisions (n) | now (n) | Δ success, points |",
            "|---|---|---|---|---|"]
    for scene in SCENES:
        for planner, label in CHANGE_ROWS:
            a, b = old.get(scene, {}).get(planner), new.get(scene, {}).get(planner)
            if a is None or b is None:
                continue
            d = 100 * (b["success_rate"] - a["success_rate"])
            rows.append(f"| {scene} | {label} | {_short(a)} ({a['n_episodes']}) | "
                        f"{_short(b)} ({b['n_episodes']}) | {d:+.1f} |")
    return rows


def main() -> int:
    """Print the asked table; returns the exit code."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("table", choices=("headline", "change"))
    p.add_argument("old", nargs="?", type=Path, help="change: the earlier bench.json")
    p.add_argument("--bench", type=Path, default=Path("reports/bench.json"))
    args = p.parse_args()
    try:
        new = load_cells(args.bench)
        if args.table == "headline":
            lines = headline(new)
        elif args.old is None:
            raise BenchFileError("change: give the earlier bench.json to compare with")
        else:
            lines = change(load_cells(args.old), new)
    except BenchFileError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
