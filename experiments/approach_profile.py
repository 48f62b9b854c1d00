"""Where a planner loses its episodes: the approach to the goal, planner against planner.

For each planner and scene, over seeded episodes, it reports the success rate,
the median time at which the end effector first comes within 10 cm and 5 cm of
the goal, the median time from 5 cm to success, the share of failed episodes
that had already come within 5 cm (near misses: the arm was there and lost
it), and, over the timed-out episodes, the share of decisions in which the end
effector moved less than 1 mm (held in place, e.g. in an APF equilibrium).
Same episodes, world and controller as ``armreflex eval`` (backend ``fixed``
by default). ``--trace K`` instead prints one episode (seed K) decision by
decision: the goal distance, the APF hint's size, the waypoint, the nearest
obstacle centre to the end effector and the interlock status. Run::

    .venv/bin/python experiments/approach_profile.py --planners apf hrl \\
        --scenes static dynamic-fast --episodes 40 --seed 100000 \\
        --json reports/learning/approach_profile.json
    .venv/bin/python experiments/approach_profile.py --scenes dynamic-fast --trace 100016
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np
from armreflex.common.files import write_json
from armreflex.sim.scene import load_scene
from armreflex.sim.world import World, WorldConfig
from armreflex.sw.episode import run_episode
from armreflex.sw.planners import make_planner
from armreflex.sw.prior import HINT

RADII_M = (0.10, 0.05)
STILL_M = 0.001


def _first_within(dist: np.ndarray, radius: float, period_s: float) -> float | None:
    """Time of the first decision at which ``dist`` ≤ ``radius``, s (None if never)."""
    hit = np.flatnonzero(dist <= radius)
    return float(hit[0] * period_s) if hit.size else None


def _median(values: list[float]) -> float | None:
    return float(np.median(values)) if values else None


def profile(planner: str, scene: str, episodes: int, seed: int, backend: str) -> dict[str, Any]:
    """Run the episodes and summarise their final approach (see the module docstring)."""
    src = load_scene(scene)
    world, pl = World(WorldConfig()), make_planner(planner, backend)
    period = world.config.decision_period_s
    t_in: dict[float, list[float]] = {r: [] for r in RADII_M}
    finish, near_miss, n_fail, n_ok = [], 0, 0, 0
    still, timed_out_steps = 0, 0
    try:
        for s in range(seed, seed + episodes):
            res = run_episode(world, pl, src, s)
            dist = np.linalg.norm(res.ee_path - res.goal_pos, axis=1)
            first = {r: _first_within(dist, r, period) for r in RADII_M}
            for r, t in first.items():
                if t is not None:
                    t_in[r].append(t)
            if res.metrics.success:
                n_ok += 1
                if first[0.05] is not None:
                    finish.append(res.metrics.episode_time_s - first[0.05])
            else:
                n_fail += 1
                near_miss += first[0.05] is not None
                if not res.metrics.collision:
                    moved = np.linalg.norm(np.diff(res.ee_path, axis=0), axis=1)
                    still += int(np.sum(moved < STILL_M))
                    timed_out_steps += moved.size
    finally:
        world.close()
        close = getattr(pl, "close", None)
        if close is not None:
            close()
    return {"planner": planner, "scene": scene, "episodes": episodes, "seed": seed,
            "backend": backend, "success": n_ok / episodes,
            "t_first_10cm_s": _median(t_in[0.10]), "t_first_5cm_s": _median(t_in[0.05]),
            "t_5cm_to_success_s": _median(finish),
            "failures": n_fail, "failures_within_5cm": near_miss,
            "timed_out_still_share": still / timed_out_steps if timed_out_steps else None}


def trace(planner: str, scene: str, seed: int, backend: str, every: int) -> None:
    """Print one learned planner's episode every ``every`` decisions (see the module docstring)."""
    pl = make_planner(planner, backend)
    if not hasattr(pl, "last_obs"):
        raise ValueError(f"--trace: {planner} has no local observation to trace")
    world = World(WorldConfig())
    scale = pl.observer.max_dq_rad  # the observation's normalisation of dq_hint
    print(f"{planner} on {scene}, seed {seed}:")

    names, seen = ("ok", "slow", "stop"), [pl.status_counts.copy()]

    def row(w: Any) -> None:
        status = names[int(np.argmax(pl.status_counts - seen[0]))]
        seen[0] = pl.status_counts.copy()
        if w.n_decisions % every == 0:
            hint = float(np.linalg.norm(pl.last_obs[HINT])) * scale
            obs = np.asarray(w.obstacle_positions).reshape(-1, 3)
            near = float(np.min(np.linalg.norm(obs - w.ee_pos, axis=1))) if len(obs) else np.inf
            print(f"  t {w.time_s:5.2f} s  goal {np.linalg.norm(w.ee_pos - w.goal_pos):.3f} m  "
                  f"|hint| {hint:.4f} rad  waypoint {pl.index + 1}/{len(pl.waypoints)}  "
                  f"nearest obstacle centre {near:.2f} m  interlock {status}")

    try:
        res = run_episode(world, pl, load_scene(scene), seed, on_step=row)
    finally:
        world.close()
        pl.close()
    m = res.metrics
    print(f"  -> success {m.success}, collision {m.collision}, "
          f"{m.final_goal_distance_m:.3f} m from the goal at {m.episode_time_s:.2f} s")


def _fmt(v: float | None) -> str:
    return "—" if v is None else f"{v:.2f}"


def _pct(v: float | None) -> str:
    return "—" if v is None else f"{100 * v:.0f}%"


def main(argv: list[str] | None = None) -> int:
    """Profile every planner on every scene; print a Markdown table, write JSON atomically."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--planners", nargs="+", default=["apf", "hrl"])
    ap.add_argument("--scenes", nargs="+", default=["static", "dynamic-fast"])
    ap.add_argument("--episodes", type=int, default=40)
    ap.add_argument("--seed", type=int, default=100000, help="first episode seed")
    ap.add_argument("--backend", default="fixed", choices=["fixed", "float"])
    ap.add_argument("--json", type=Path, default=None, help="also write the rows here")
    ap.add_argument("--trace", type=int, default=None, metavar="K",
                    help="print episode K of each planner on the first scene instead")
    ap.add_argument("--every", type=int, default=10, help="--trace: every N decisions")
    args = ap.parse_args(argv)
    if args.trace is not None:
        try:
            for planner in args.planners:
                trace(planner, args.scenes[0], args.trace, args.backend, max(1, args.every))
        except (OSError, ValueError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        return 0
    if args.episodes < 1:
        print(f"error: --episodes {args.episodes}: give at least one", file=sys.stderr)
        return 2
    rows = []
    print("| planner | scene | n | success | first ≤10 cm s | first ≤5 cm s | "
          "5 cm → success s | failures (came within 5 cm) | timed out: still |")
    print("|---|---|---|---|---|---|---|---|---|")
    for scene in args.scenes:
        for planner in args.planners:
            try:
                r = profile(planner, scene, args.episodes, args.seed, args.backend)
            except (OSError, ValueError) as exc:
                print(f"error: {planner} on {scene}: {exc}", file=sys.stderr)
                return 2
            rows.append(r)
            print(f"| {planner} | {scene} | {r['episodes']} | {100 * r['success']:.1f}% | "
                  f"{_fmt(r['t_first_10cm_s'])} | {_fmt(r['t_first_5cm_s'])} | "
                  f"{_fmt(r['t_5cm_to_success_s'])} | {r['failures']} "
                  f"({r['failures_within_5cm']}) | {_pct(r['timed_out_still_share'])} |",
                  flush=True)
    if args.json is not None:
        command = sys.argv if argv is None else ["approach_profile.py", *argv]
        write_json(args.json, {"command": " ".join(command), "rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
