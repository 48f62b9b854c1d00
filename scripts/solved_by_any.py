"""How the planners fail on each scene, and how many seeds any of them solves.

For each scene, every planner whose bench cells (``reports/cells/``, keyed to the current
code and models, fixed backend) hold all the headline seeds (1000-1199) gets a row: its
successes and its failures by kind (a collision with the arm moving or stopped, or the time
limit with the tool within 5 cm, within 20 cm or farther from the goal). The last row
counts the seeds at least one of them solves: an empirical ceiling on what a planner
combining theirs could reach on those seeds (not a bound on every planner).

    .venv/bin/python scripts/solved_by_any.py                     # the hard scenes, warehouse
    .venv/bin/python scripts/solved_by_any.py --scenes goal-blocked --planners apf hrl
    .venv/bin/python scripts/solved_by_any.py --scenes goal-blocked --means   # how each kind ends
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter

from paired_outcomes import records

PLANNERS = ("apf", "hrl", "hrl-nolstm", "sac-only", "ddpg")
SCENES = ("dynamic-fast", "goal-blocked", "cluttered", "warehouse")
KINDS = ("collision, arm moving", "collision, arm stopped", "time limit < 5 cm",
         "time limit < 20 cm", "time limit, farther")
MEANS = (("final_goal_distance_m", "final distance (m)"), ("path_length_m", "path (m)"),
         ("episode_time_s", "time (s)"), ("interlock_slows", "interlock slows"),
         ("replans", "replans"))
"""Per-episode fields ``--means`` averages over each planner's successes and failure kinds."""


def failure_kind(e: dict) -> str:
    """The kind (one of ``KINDS``) of a failed episode's record."""
    if e["collision"]:
        return KINDS[0] if e["collision_arm_moving"] else KINDS[1]
    d = float(e["final_goal_distance_m"])
    return KINDS[2] if d < 0.05 else KINDS[3] if d < 0.20 else KINDS[4]


def full_cells(scene: str, planners: list[str], seeds: range) -> dict[str, dict[int, dict]]:
    """``{planner: {seed: record}}`` of the planners whose bench cells hold every seed."""
    cells = {}
    for planner in planners:
        try:
            rec = records(f"{planner}@{scene}")
        except ValueError:
            continue
        if all(s in rec for s in seeds):
            cells[planner] = rec
    return cells


def scene_table(scene: str, planners: list[str], seeds: range) -> list[str]:
    """Markdown rows of one scene: each planner holding every seed, then the union."""
    rows, solved = [], set()
    for planner, rec in full_cells(scene, planners, seeds).items():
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


def means_table(scene: str, planners: list[str], seeds: range) -> list[str]:
    """Markdown rows of one scene: the :data:`MEANS` of each planner's outcome kinds."""
    rows = []
    for planner, rec in full_cells(scene, planners, seeds).items():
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


def main() -> int:
    """Print the failure table of the scenes asked for."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenes", nargs="+", default=list(SCENES))
    p.add_argument("--planners", nargs="+", default=list(PLANNERS))
    p.add_argument("--seed", type=int, default=1000, help="first seed (default: 1000)")
    p.add_argument("--episodes", type=int, default=200, help="seeds per scene (default: 200)")
    p.add_argument("--means", action="store_true",
                   help="instead: the mean final distance, path, time, interlock slows and "
                        "replans of each planner's successes and failure kinds")
    args = p.parse_args()
    if args.episodes < 1:
        print(f"error: --episodes {args.episodes}: must be at least 1", file=sys.stderr)
        return 2
    seeds = range(args.seed, args.seed + args.episodes)
    if args.means:
        print("| scene | planner | outcome | episodes | " + " | ".join(m for _, m in MEANS) + " |")
        print("|---|---|---|---|" + "---|" * len(MEANS))
        table = means_table
    else:
        print(f"| scene | planner | successes of {args.episodes} | " + " | ".join(KINDS) + " |")
        print("|---|---|---|" + "---|" * len(KINDS))
        table = scene_table
    found = False
    for scene in args.scenes:
        for row in table(scene, args.planners, seeds):
            print(row)
            found = True
    if not found:
        print(f"error: no planner of {args.planners} has bench cells for every seed "
              f"{seeds.start}-{seeds.stop - 1} of {args.scenes}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
