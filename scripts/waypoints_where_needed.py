"""A global layer that lays waypoints only where the static map needs them: an experiment.

The deployed global layer (:class:`armreflex.sw.global_plan.GlobalLayer`) hands the
local layer its shortened PPO roll-out, resampled every 0.1 m, on every scene. On an
open map that is a straight line of close waypoints, and the floor given the goal
directly does better there (``scripts/direct_floor.py``). The variant evaluated here
(:class:`WhereNeeded`) hands over the goal alone whenever the straight segment from
the plan's start to the goal is free on the clearance grid (the shortened path is that
one segment), at the first plan and at every replan, and the layer's waypoints
otherwise. Each planner runs with the deployed layer and with the variant on the same
seeds. The variant (:class:`armreflex.training.where_needed.WhereNeeded`) is patched
into the controller in this process and its (forked) workers only: the shipped
planners and the bench are unchanged. The shipped local layers were trained on the
deployed layer's waypoints; ``--models`` evaluates another models folder, e.g. one with
a local layer trained behind the variant (``training/configs/local_where_needed.toml``,
``scripts/where_needed_trained.sh``).

``--goal-handover R`` adds a second experiment, also patched in this process only: once
the arm is on the last waypoint, within R of the goal, and its best goal distance has not
improved by 1 mm for ``--handover-hold-s``, the prior (the APF step, through the same
interlock: :class:`armreflex.sw.prior.PriorBackend`) acts for the rest of the episode.
It aims at the learned layers' last-centimetres stall (the residual cancelling the hint
next to the goal); each row counts its handovers (``goal_handovers``).

    .venv/bin/python scripts/waypoints_where_needed.py --planners apf hrl \
        --scenes dynamic-fast warehouse cluttered --episodes 100 --seed 100000 \
        --json reports/learning/waypoints_where_needed.json
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path
from typing import Any

from armreflex.app.evaluate import evaluate, models_override
from armreflex.common.files import write_json
from armreflex.sw import controller
from armreflex.training.where_needed import WhereNeeded

VARIANTS = ("deployed", "where-needed")
IMPROVE_M = 0.001  # --goal-handover: a goal distance this much below the best is progress


def patch_goal_handover(radius_m: float, hold_s: float) -> None:
    """Make every :class:`~armreflex.sw.controller.HRLController` of this process hand the
    last centimetres to the prior (see the module docstring)."""
    from armreflex.sw.prior import PriorBackend

    base_reset = controller.HRLController.reset
    base_act = controller.HRLController.act
    base_stats = controller.HRLController.episode_stats

    def reset(self: Any, world: Any) -> None:
        base_reset(self, world)
        self._handover = {"best_m": float("inf"), "best_t": 0.0, "on": False}

    def act(self: Any, world: Any) -> Any:
        dq = base_act(self, world)
        h = self._handover
        if not h["on"] and self.task.index == len(self.task.waypoints) - 1:
            dist, t = float(self.last_state.dist_goal), float(world.time_s)
            if dist < h["best_m"] - IMPROVE_M:
                h["best_m"], h["best_t"] = dist, t
            elif dist <= radius_m and t - h["best_t"] >= hold_s:
                h["on"] = True
                self._prior = getattr(self, "_prior", None) or PriorBackend(self.image)
        if h["on"]:
            dq = self._prior.decide(self.last_obs, self.last_safety).dq_rad
        return dq

    def episode_stats(self: Any) -> dict[str, int]:
        return {**base_stats(self), "goal_handovers": int(self._handover["on"])}

    controller.HRLController.reset = reset
    controller.HRLController.act = act
    controller.HRLController.episode_stats = episode_stats


def main() -> int:
    """Evaluate each planner on each scene with the deployed layer and with :class:`WhereNeeded`."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--planners", nargs="+", default=["apf", "hrl"])
    p.add_argument("--scenes", nargs="+", default=["dynamic-fast", "warehouse", "cluttered"])
    p.add_argument("--variants", nargs="+", choices=VARIANTS, default=list(VARIANTS),
                   help="global layers to run (default: both)")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=100000)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--models", default=None,
                   help="models folder to evaluate (default: the shipped one)")
    p.add_argument("--goal-handover", type=float, default=None, metavar="R",
                   help="hand the last R metres to the prior on a stall (default: off)")
    p.add_argument("--handover-hold-s", type=float, default=0.8,
                   help="--goal-handover: seconds without 1 mm of progress (default: 0.8, "
                        "the controller's stall advance)")
    p.add_argument("--json", default=None, help="write the aggregates here")
    p.add_argument("--eval-dir", default=None,
                   help="write each row as an `armreflex eval --json` file here, "
                        "PLANNER_VARIANT[_handoverR]_SCENE.json; a row whose file exists "
                        "(same seed and episodes) is read, not rerun: one folder per models "
                        "folder")
    args = p.parse_args()
    if args.goal_handover is not None:
        if args.goal_handover <= 0 or args.handover_hold_s <= 0:
            print(f"error: --goal-handover {args.goal_handover}, --handover-hold-s "
                  f"{args.handover_hold_s}: must be > 0", file=sys.stderr)
            return 2
        patch_goal_handover(args.goal_handover, args.handover_hold_s)
    deployed = controller.GlobalLayer
    layers = {"deployed": deployed, "where-needed": WhereNeeded}
    rows: dict[str, Any] = {}
    try:
        with models_override(args.models) if args.models else contextlib.nullcontext():
            for scene in args.scenes:
                for planner in args.planners:
                    for variant in args.variants:
                        controller.GlobalLayer = layers[variant]
                        agg = _row(planner, scene, variant, args)
                        rows.setdefault(scene, {}).setdefault(planner, {})[variant] = agg
                        print(f"{scene} {planner} {variant}: success "
                              f"{100 * agg['success_rate']:.1f} %, moving-arm collisions "
                              f"{100 * agg['collision_moving_rate']:.1f} %, path "
                              f"{agg['path_length_m_mean_success']:.2f} m, energy "
                              f"{agg['energy_j_mean_success']:.0f} J "
                              f"(n = {agg['n_episodes']})"
                              + (f", {agg['goal_handovers']} handed over"
                                 if "goal_handovers" in agg else ""), flush=True)
    except (ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    finally:
        controller.GlobalLayer = deployed
    if args.json:
        write_json(args.json, {"seed": args.seed, "episodes": args.episodes,
                               "models": args.models or "models",
                               "goal_handover_m": args.goal_handover,
                               "handover_hold_s": args.handover_hold_s, "scenes": rows})
    return 0


def _row(planner: str, scene: str, variant: str, args: argparse.Namespace) -> dict[str, Any]:
    """One row's aggregate: evaluated, or read from ``--eval-dir`` where it was written.

    With ``--goal-handover`` the aggregate also counts the episodes handed to the prior.
    """
    tag = variant if args.goal_handover is None else f"{variant}_handover{args.goal_handover:g}"
    path = Path(args.eval_dir) / f"{planner}_{tag}_{scene}.json" if args.eval_dir else None
    res = None
    if path is not None and path.is_file():
        try:
            done = json.loads(path.read_text())
            kept = (done["seed"], done["aggregate"]["n_episodes"]) == (args.seed, args.episodes)
        except (ValueError, KeyError, TypeError) as e:
            raise ValueError(f"{path}: not an `armreflex eval --json` file ({e}); "
                             "delete it to rerun the row") from None
        res = done if kept else None
    if res is None:
        res = evaluate(planner, scene, episodes=args.episodes, seed=args.seed,
                       backend="fixed", workers=args.workers)
        if path is not None:
            write_json(path, res)
    agg = dict(res["aggregate"])
    if args.goal_handover is not None:
        agg["goal_handovers"] = sum(int(e.get("goal_handovers", 0)) for e in res["per_episode"])
    return agg


if __name__ == "__main__":
    raise SystemExit(main())
