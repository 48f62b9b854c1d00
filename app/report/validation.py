"""A training run's validation rows: success / collisions every N learning steps.

Each run writes ``<model>.ckpt/validation.csv``: one row per validation (48 episodes,
the first at 0 learning steps, i.e. the warm-started policy, the floor), with the
columns ``learning_steps``, ``success_rate`` and ``collision_rate``.
"""

from __future__ import annotations

import csv
from pathlib import Path

from armreflex.app.report.bench_file import ReportError


def rows(path: Path, every: int) -> list[tuple[int, float, float]]:
    """``(learning_steps, success, collisions)`` of ``path`` at multiples of ``every``."""
    try:
        with path.open(newline="") as fh:
            table = list(csv.DictReader(fh))
        got = [(int(r["learning_steps"]), float(r["success_rate"]), float(r["collision_rate"]))
               for r in table]
    except OSError as exc:
        raise ReportError(f"{path}: not readable ({exc.strerror or exc})") from None
    except (KeyError, ValueError, TypeError):
        raise ReportError(f"{path}: not a validation.csv (learning_steps, success_rate, "
                          "collision_rate columns)") from None
    picked = [r for r in got if r[0] % every == 0]
    if not picked:
        raise ReportError(f"{path}: no row at a multiple of {every} learning steps")
    return picked


def line(path: Path, every: int) -> str:
    """One run's line: ``path (0k … 450k): success / collisions %, …``."""
    picked = rows(path, every)
    cells = ", ".join(f"{100 * s:.1f} / {100 * c:.1f} %" for _, s, c in picked)
    return f"{path} ({picked[0][0] // 1000}k … {picked[-1][0] // 1000}k): {cells}"
