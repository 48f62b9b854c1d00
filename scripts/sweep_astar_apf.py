#!/usr/bin/env python3
"""Tune the A*+APF baseline's repulsion on training seeds, so the bench shows it at its best.

Grid: the repulsion scale ``rep_scale``, the influence radius ``d0_m`` and the goal
fade ``goal_fade_m`` of :class:`armreflex.sw.apf.APFGains` (the other gains stay at
their defaults).
Every grid point runs the same training-range seeds (at or above
``armreflex.training.envs.TRAIN_SEED_BASE``, never an evaluation seed) on the
static and the dynamic scene, and is scored by success minus moving-arm
collisions, summed over the scenes; a tie keeps the paper's d0 = 0.5 m, then the
smaller repulsion, then the deployed goal fade. The table goes to
``reports/astar_sweep.md`` (and ``.json``); the best point is what
``armreflex.sw.astar_apf.TUNED_GAINS`` must hold (the script says whether it
does).

    .venv/bin/python scripts/sweep_astar_apf.py [--episodes 40] [--workers 2]
    .venv/bin/python scripts/sweep_astar_apf.py --from-json reports/astar_sweep.json  # re-render
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

REP_SCALES = (1e-5, 2e-5, 4e-5, 8e-5)
D0S_M = (0.3, 0.5)
GOAL_FADES_M = (0.1, 0.3)
SCENES = ("static", "dynamic")
PAPER_D0_M = 0.5


def _run(rep_scale: float, d0_m: float, fade_m: float, scene: str, seeds: list[int]) -> dict:
    from armreflex.sim.scene import load_scene
    from armreflex.sim.world import World, WorldConfig
    from armreflex.sw.apf import APFGains
    from armreflex.sw.astar_apf import AStarAPFPlanner
    from armreflex.sw.episode import run_episode

    sc = load_scene(scene)
    world = World(WorldConfig())
    planner = AStarAPFPlanner(gains=replace(APFGains(), rep_scale=rep_scale, d0_m=d0_m,
                                            goal_fade_m=fade_m))
    ok = moving = stopped = 0
    try:
        for s in seeds:
            m = run_episode(world, planner, sc, s).metrics
            ok += m.success
            moving += m.collision and m.collision_arm_moving
            stopped += m.collision and not m.collision_arm_moving
    finally:
        world.close()
    return {"rep_scale": rep_scale, "d0_m": d0_m, "goal_fade_m": fade_m, "scene": scene,
            "episodes": len(seeds),
            "success": ok, "collisions_moving": moving, "collisions_stopped": stopped}


def main(argv: list[str] | None = None) -> int:
    """Run the sweep and write the report."""
    from armreflex.common.files import write_atomic, write_json
    from armreflex.sw.apf import APFGains
    from armreflex.sw.astar_apf import TUNED_GAINS
    from armreflex.training.envs import TRAIN_SEED_BASE
    from tqdm import tqdm

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=40, help="episodes per grid point and scene")
    ap.add_argument("--workers", type=int, default=2, help="processes")
    ap.add_argument("--out", default="reports", help="output folder")
    ap.add_argument("--from-json", default=None, metavar="PATH",
                    help="re-render the report from a previous run's astar_sweep.json")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    if args.from_json:
        old = json.loads(Path(args.from_json).read_text())
        rows, seeds, wall_s = old["rows"], list(range(old["seeds"][0], old["seeds"][1] + 1)), \
            old["wall_time_s"]
        for r in rows:  # the runs before the fade was swept had 0.1 m
            r.setdefault("goal_fade_m", 0.1)
        args.episodes = len(seeds)
    else:
        seeds = list(range(TRAIN_SEED_BASE, TRAIN_SEED_BASE + args.episodes))
        jobs = list(itertools.product(REP_SCALES, D0S_M, GOAL_FADES_M, SCENES))
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            futures = [pool.submit(_run, *job, seeds) for job in jobs]
            rows = [f.result() for f in tqdm(futures, desc="A*+APF sweep", unit="cell")]
        wall_s = time.perf_counter() - t0
    deployed = APFGains().goal_fade_m
    score: dict[tuple[float, float, float], int] = {}
    for r in rows:
        key = (r["rep_scale"], r["d0_m"], r["goal_fade_m"])
        score[key] = score.get(key, 0) + r["success"] - r["collisions_moving"]
    best = max(score, key=lambda k: (score[k], k[1] == PAPER_D0_M, -k[0], k[2] == deployed))
    lines = [
        "# A*+APF repulsion sweep (training seeds)", "",
        f"Seeds {seeds[0]}–{seeds[-1]} (training range, disjoint from every evaluation seed), "
        f"{args.episodes} episodes per cell, dynamic physics. Score = successes − moving-arm "
        f"collisions over {', '.join(SCENES)}; a tie keeps the paper's d0 = {PAPER_D0_M} m, then "
        f"the smaller repulsion, then the deployed goal fade ({deployed:g} m, the learned "
        f"planners' prior). Wall time {wall_s / 60:.1f} min.", "",
        "Rerun: `.venv/bin/python scripts/sweep_astar_apf.py "
        f"--episodes {args.episodes} --workers {args.workers}`", "",
        "| rep_scale | d0 (m) | goal fade (m) | "
        + " | ".join(f"{s} success / moving coll." for s in SCENES)
        + " | score |", "|---|---|---|" + "---|" * len(SCENES) + "---|",
    ]
    for key, sc in sorted(score.items()):
        cells = [next(f"{r['success']}/{r['episodes']} / {r['collisions_moving']}"
                      for r in rows
                      if (r["rep_scale"], r["d0_m"], r["goal_fade_m"], r["scene"]) == (*key, s))
                 for s in SCENES]
        mark = " **best**" if key == best else ""
        lines.append("| " + " | ".join(f"{v:g}" for v in key) + " | " + " | ".join(cells)
                     + f" | {sc}{mark} |")
    shipped = (TUNED_GAINS.rep_scale, TUNED_GAINS.d0_m, TUNED_GAINS.goal_fade_m)

    def point(k: tuple[float, float, float]) -> str:
        return f"rep_scale = {k[0]:g}, d0 = {k[1]:g} m, goal fade = {k[2]:g} m"

    lines += ["", f"Best: {point(best)}. `armreflex.sw.astar_apf.TUNED_GAINS` holds "
              f"{point(shipped)}" + (" (the best point)." if shipped == best
                                     else " — **not** the best point; update it."), ""]
    out = Path(args.out)
    write_atomic(out / "astar_sweep.md", "\n".join(lines))
    write_json(out / "astar_sweep.json", {"seeds": [seeds[0], seeds[-1]], "rows": rows,
                                          "wall_time_s": round(wall_s, 1),
                                          "best": {"rep_scale": best[0], "d0_m": best[1],
                                                   "goal_fade_m": best[2]}})
    print("\n".join(lines))
    return 0 if shipped == best else 1


if __name__ == "__main__":
    sys.exit(main())
