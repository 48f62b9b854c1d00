"""Goal-blocked time limits traced: how far the tool and the obstacles stay from the goal.

Reruns a planner's goal-blocked episodes that hit the time limit more than 20 cm from the goal
(the bench cells' kind, ``armreflex report solved-by-any``) and prints, per episode, the tool's and
each obstacle's distance to the goal at 21 instants, and the fraction of the episode's samples
in which both dwelling obstacles (the scene's first two) are more than ``--clear`` from it.
The episodes are the bench cell's (``--bench``, through :mod:`armreflex.app.report`), or those
of an ``armreflex eval --json`` file of the planner on goal-blocked (``--rows``).

``--openness`` instead measures every seed's goal itself: the obstacles' motion depends on the
goal, not on the arm, so an arm held still sees the same obstacles as any planner. It prints
each planner's success by the seed's longest open window (both dwellers more than
``--clear`` from the goal) over the 20 s.

    .venv/bin/python experiments/trace_goal_blocked.py --planner apf --episodes 4
    .venv/bin/python experiments/trace_goal_blocked.py --openness --planners apf hrl ddpg
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

import numpy as np
from armreflex.app.report import KINDS, BenchCells, BenchFile, failure_kind, full_cells, records
from armreflex.sim.scene import load_scene
from armreflex.sim.world import World, WorldConfig
from armreflex.sw.episode import run_episode
from armreflex.sw.planners import make_planner

BINS_S = (0.0, 0.5, 1.0, 2.0, 4.0)
"""Lower edges (s) of the longest-open-window bins of ``--openness``."""


class _Hold:
    """A planner that holds the arm still: the obstacles' own motion, for the whole limit."""

    name = "hold"

    def reset(self, world) -> None:
        """Nothing to prepare."""

    def act(self, world) -> np.ndarray:
        """No joint motion."""
        return np.zeros(6)


def longest_open_s(d_dwellers: np.ndarray, dt: float, clear: float) -> float:
    """The longest run (s) of samples with every dweller farther than ``clear`` from the goal."""
    best = run = 0
    for is_open in (d_dwellers > clear).all(axis=1):
        run = run + 1 if is_open else 0
        best = max(best, run)
    return best * dt


def openness(planners: list[str], seeds: range, clear: float,
             cells_of: BenchCells | None = None) -> list[str]:
    """Markdown rows: each planner's goal-blocked success per longest-open-window bin.

    ``cells_of`` is the bench run whose cells are read (default ``reports/bench.json``).
    """
    cells = full_cells("goal-blocked", planners, seeds, cells_of)
    if not cells:
        raise ValueError(f"no planner of {planners} has goal-blocked cells for every seed "
                         f"{seeds.start}-{seeds.stop - 1}")
    config = WorldConfig()
    scene, world = load_scene("goal-blocked"), World(config)
    window, struck = {}, 0
    try:
        for s in seeds:
            r = run_episode(world, _Hold(), scene, s)
            struck += bool(r.metrics.collision)  # the held arm struck: the paths end there
            d = np.linalg.norm(r.obstacle_paths[:, :2] - r.goal_pos, axis=2)
            window[s] = longest_open_s(d, config.decision_period_s, clear)
    finally:
        world.close()
    edges = [*BINS_S, float("inf")]
    rows = []
    for lo, hi in itertools.pairwise(edges):
        group = [s for s in seeds if lo <= window[s] < hi]
        label = f"{lo:g}–{hi:g} s" if hi != float("inf") else f"≥ {lo:g} s"
        rates = " | ".join(
            f"{100 * sum(cells[p][s]['success'] for s in group) / len(group):.0f} %"
            if group else "—" for p in cells)
        rows.append(f"| {label} | {len(group)} | {rates} |")
    head = ["| longest open window | seeds | " + " | ".join(cells) + " |",
            "|---|---|" + "---|" * len(cells)]
    note = (f"{struck} of {len(seeds)} held-still episodes end early, an obstacle striking the "
            "arm: their windows count up to then.")
    return [*head, *rows, "", note]


def main(argv: list[str] | None = None) -> int:
    """Trace the first ``--episodes`` far time limits of a planner's goal-blocked cell."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--planner", default="apf", help="bench planner (default: apf)")
    p.add_argument("--episodes", type=int, default=4, help="episodes to trace (default: 4)")
    p.add_argument("--clear", type=float, default=0.2,
                   help="distance (m) a dwelling obstacle counts as away (default: 0.2)")
    p.add_argument("--bench", type=Path, default=None,
                   help="the bench run whose cells are read (default: reports/bench.json)")
    p.add_argument("--rows", default=None,
                   help="an `armreflex eval --json` file of --planner on goal-blocked, read "
                        "instead of its bench cell")
    p.add_argument("--openness", action="store_true",
                   help="instead: success by each seed's longest open-goal window")
    p.add_argument("--planners", nargs="+", default=["apf", "hrl", "hrl-nolstm", "ddpg"],
                   help="--openness: the planners' bench cells to join")
    p.add_argument("--seed", type=int, default=1000, help="--openness: first seed")
    p.add_argument("--seeds", type=int, default=200, help="--openness: seeds (default: 200)")
    args = p.parse_args(argv)
    try:
        cells = BenchCells(BenchFile.load(args.bench)) if args.bench is not None else None
        if args.openness:
            print("\n".join(openness(args.planners,
                                     range(args.seed, args.seed + max(args.seeds, 1)),
                                     args.clear, cells)))
            return 0
        rec = records(args.rows or f"{args.planner}@goal-blocked", cells)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    seeds = [s for s in sorted(rec) if not rec[s]["success"]
             and failure_kind(rec[s]) == KINDS[4]][:max(args.episodes, 0)]
    if not seeds:
        print(f"error: {args.planner}@goal-blocked: no far time limit to trace", file=sys.stderr)
        return 2
    trace(args.planner, seeds, args.clear)
    return 0


def trace(planner_name: str, seeds: list[int], clear: float) -> None:
    """Rerun ``seeds`` of the planner on goal-blocked and print the distances to the goal."""
    scene, world = load_scene("goal-blocked"), World(WorldConfig())
    planner = make_planner(planner_name, "fixed")
    try:
        for s in seeds:
            r = run_episode(world, planner, scene, s)
            d_ee = np.linalg.norm(r.ee_path - r.goal_pos, axis=1)
            d_ob = np.linalg.norm(r.obstacle_paths - r.goal_pos, axis=2)
            at = np.linspace(0, len(d_ee) - 1, 21).astype(int)
            away = float((d_ob[:, :2] > clear).all(axis=1).mean())
            print(f"seed {s} (success {r.metrics.success}): both dwellers > {clear} m from "
                  f"the goal in {100 * away:.0f} % of the samples; tool at least "
                  f"{d_ee.min():.3f} m from it")
            print("  tool     " + " ".join(f"{d_ee[i]:.2f}" for i in at))
            for j in range(d_ob.shape[1]):
                print(f"  obstacle {j} " + " ".join(f"{d_ob[i, j]:.2f}" for i in at))
    finally:
        world.close()


if __name__ == "__main__":
    raise SystemExit(main())
