"""How the planners fail on each scene, and how many seeds any of them solves.

For each scene, every planner whose bench cell holds all the asked seeds gets a row:
its successes and its failures by kind (a collision with the arm moving or stopped, or
the time limit with the tool within 5 cm, within 20 cm or farther from the goal). The
last row counts the seeds at least one of them solves: an empirical ceiling on what a
planner combining theirs could reach on those seeds, not a bound on every planner (a
union of planners also counts luck).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence

from armreflex.app.report.bench_file import BenchFile, ReportError
from armreflex.app.report.cells import DEFAULT_BENCH, BenchCells, CellName, Rows

PLANNERS = ("apf", "hrl", "hrl-nolstm", "sac-only", "ddpg")
"""Planners of the table unless ``--planners`` names others."""
SCENES = ("dynamic-fast", "goal-blocked", "cluttered", "warehouse")
"""Scenes of the table unless ``--scenes`` names others."""
KINDS = ("collision, arm moving", "collision, arm stopped", "time limit < 5 cm",
         "time limit < 20 cm", "time limit, farther")
"""The failure kinds, in column order."""
MEANS = (("final_goal_distance_m", "final distance (m)"), ("path_length_m", "path (m)"),
         ("episode_time_s", "time (s)"), ("interlock_slows", "interlock slows"),
         ("replans", "replans"))
"""Per-episode fields ``--means`` averages over each planner's successes and failure kinds."""


def failure_kind(e: dict) -> str:
    """The kind (one of :data:`KINDS`) of a failed episode's row."""
    if e["collision"]:
        return KINDS[0] if e["collision_arm_moving"] else KINDS[1]
    d = float(e["final_goal_distance_m"])
    return KINDS[2] if d < 0.05 else KINDS[3] if d < 0.20 else KINDS[4]


def full_cells(scene: str, planners: Sequence[str], seeds: range,
               cells: BenchCells | None = None) -> dict[str, Rows]:
    """``{planner: {seed: row}}`` of the planners whose bench cell on ``scene`` holds every seed.

    A planner the bench run did not measure on ``scene``, or measured on fewer seeds, is
    left out (never evaluated here).
    """
    if cells is None:
        cells = BenchCells(BenchFile.load(DEFAULT_BENCH))
    out: dict[str, Rows] = {}
    first = cells.file.seed
    for planner in planners:
        cell = CellName(planner, scene)
        n = cells.episodes(cell) if planner in cells.planners() else None
        if n is None or seeds.start < first or seeds.stop > first + n:
            continue
        rows = cells.rows(cell)
        if all(s in rows for s in seeds):
            out[planner] = rows
    return out


def scene_table(scene: str, planners: Sequence[str], seeds: range,
                cells: BenchCells | None = None) -> list[str]:
    """Markdown rows of one scene: each planner holding every seed, then the union."""
    rows, solved = [], set()
    for planner, rec in full_cells(scene, planners, seeds, cells).items():
        ok = {s for s in seeds if rec[s]["success"]}
        solved |= ok
        kinds = Counter(failure_kind(rec[s]) for s in seeds if s not in ok)
        rows.append(f"| {scene} | {planner} | {len(ok)} | "
                    + " | ".join(str(kinds[k]) for k in KINDS) + " |")
    if rows:
        n = len(seeds)
        rows.append(f"| {scene} | **any of them** | {len(solved)} ({100 * len(solved) / n:.1f} %)"
                    f" | {n - len(solved)} solved by none |" + " |" * (len(KINDS) - 1))
    return rows


def means_table(scene: str, planners: Sequence[str], seeds: range,
                cells: BenchCells | None = None) -> list[str]:
    """Markdown rows of one scene: the :data:`MEANS` of each planner's outcome kinds."""
    rows = []
    for planner, rec in full_cells(scene, planners, seeds, cells).items():
        groups: dict[str, list[dict]] = {}
        for s in seeds:
            kind = "success" if rec[s]["success"] else failure_kind(rec[s])
            groups.setdefault(kind, []).append(rec[s])
        for kind in ("success", *KINDS):
            if kind in groups:
                es = groups[kind]
                rows.append(f"| {scene} | {planner} | {kind} | {len(es)} | " + " | ".join(
                    f"{sum(float(e.get(k) or 0.0) for e in es) / len(es):.2f}" for k, _ in MEANS)
                    + " |")
    return rows


def solved_by_any(cells: BenchCells, scenes: Sequence[str], planners: Sequence[str],
                  seeds: range, means: bool = False) -> list[str]:
    """The whole table (header included); no planner holding the seeds is a :class:`ReportError`."""
    if means:
        lines = ["| scene | planner | outcome | episodes | " + " | ".join(m for _, m in MEANS)
                 + " |", "|---|---|---|---|" + "---|" * len(MEANS)]
        table = means_table
    else:
        lines = [f"| scene | planner | successes of {len(seeds)} | " + " | ".join(KINDS) + " |",
                 "|---|---|---|" + "---|" * len(KINDS)]
        table = scene_table
    body = [row for scene in scenes for row in table(scene, planners, seeds, cells)]
    if not body:
        raise ReportError(f"no planner of {list(planners)} has bench cells in {cells.file.path} "
                          f"for every seed {seeds.start}-{seeds.stop - 1} of {list(scenes)}")
    return lines + body
