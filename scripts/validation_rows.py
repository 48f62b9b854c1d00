"""The README's validation rows: a run's validation success / collisions every N learning steps.

Each argument is a run's ``validation.csv`` (``<model>.ckpt/validation.csv``: 48 episodes per
row, the first at 0 learning steps, i.e. the warm-started policy, the floor); one line per
file, with the rows at multiples of ``--every`` (default 50000) up to the last.

    .venv/bin/python scripts/validation_rows.py models/local_sac.ckpt/validation.csv \
        models/seeds/local_sac_seed{1,2}.ckpt/validation.csv

A missing or malformed file is a one-line error (exit 2).
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path


def rows(path: Path, every: int) -> list[tuple[int, float, float]]:
    """``(learning_steps, success, collisions)`` of ``path`` at multiples of ``every``."""
    try:
        with path.open(newline="") as fh:
            table = list(csv.DictReader(fh))
        got = [(int(r["learning_steps"]), float(r["success_rate"]), float(r["collision_rate"]))
               for r in table]
    except OSError as exc:
        raise ValueError(f"{path}: not readable ({exc.strerror})") from None
    except (KeyError, ValueError, TypeError):
        raise ValueError(f"{path}: not a validation.csv (learning_steps, success_rate, "
                         "collision_rate columns)") from None
    picked = [r for r in got if r[0] % every == 0]
    if not picked:
        raise ValueError(f"{path}: no row at a multiple of {every} learning steps")
    return picked


def line(path: Path, every: int) -> str:
    """One run's line: ``path: steps k: success / collisions %, …``."""
    picked = rows(path, every)
    cells = ", ".join(f"{100 * s:.1f} / {100 * c:.1f} %" for _, s, c in picked)
    return f"{path} ({picked[0][0] // 1000}k … {picked[-1][0] // 1000}k): {cells}"


def main() -> int:
    """Print one line per validation file."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("files", nargs="+", type=Path)
    p.add_argument("--every", type=int, default=50000, help="learning steps (default: 50000)")
    args = p.parse_args()
    if args.every < 1:
        print(f"error: --every {args.every}: must be at least 1", file=sys.stderr)
        return 2
    try:
        lines = [line(f, args.every) for f in args.files]
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
