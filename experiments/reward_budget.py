"""What the local layer's reward pays for, term by term, in the training env.

Runs a policy deterministically in the local layer's training env (the config's
world, waypoints and reward) on seeded episodes of one scene and sums each reward
term per episode: eq. 3-5 weighted by the fuzzy weights (path, safe, energy), eq. 8
as bounded by ``repel_cap`` (repel), the progress shaping and the terminal extras
(collision penalty, reach bonus), all before ``reward_scale``. Episodes are split by
outcome (reached, collided, timed out); for each outcome it prints the mean total of
every term per episode and per decision, and the share of decisions at which eq. 8
was at its bound. ``--floor`` runs the prior-only floor (residual 0). Run::

    .venv/bin/python experiments/reward_budget.py --floor --repel-cap 3 --scene dynamic-fast \\
        --episodes 40 --json reports/learning/reward_budget_floor.json
    .venv/bin/python experiments/reward_budget.py --model models/local_sac.zip --repel-cap 3 \\
        --scene dynamic-fast --episodes 40 --json reports/learning/reward_budget_local_sac.json

Validation seeds (100000 on) by default, disjoint from the bench's and training's.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np
from armreflex.common.files import write_json

TERMS = ("path", "safe", "energy", "repel", "shaping", "terminal")


def _episode(env: Any, policy: Any, scene: str, seed: int) -> dict[str, Any]:
    """One episode's term sums, decisions, outcome and decisions with eq. 8 at its bound."""
    obs, _ = env.reset(seed=seed, options={"scene": scene, "episode_seed": seed})
    sums = dict.fromkeys(TERMS, 0.0)
    n = at_cap = 0
    cap = float(env.config.repel_cap)
    done, info = False, {}
    while not done:
        action, _ = policy.predict(obs, deterministic=True)
        obs, _, term, trunc, info = env.step(action)
        done = term or trunc
        t = info["reward_terms"]
        sums["path"] += t["w1"] * t["path"]
        sums["safe"] += t["w2"] * t["safe"]
        sums["energy"] += t["w3"] * t["energy"]
        sums["repel"] += t["repel_bounded"]
        sums["shaping"] += t["shaping"]
        sums["terminal"] += t["terminal"]
        at_cap += int(cap > 0 and t["repel_bounded"] <= -cap + 1e-9)
        n += 1
    outcome = ("collided" if info.get("collision") else
               "reached" if info.get("is_success") else "timed out")
    return {"seed": seed, "outcome": outcome, "decisions": n, "at_cap": at_cap, **sums}


def budget(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Per outcome: episodes, mean decisions, mean term totals and per-decision means."""
    out: dict[str, Any] = {}
    for outcome in ("reached", "collided", "timed out"):
        sel = [r for r in rows if r["outcome"] == outcome]
        if not sel:
            continue
        dec = sum(r["decisions"] for r in sel)
        out[outcome] = {
            "episodes": len(sel),
            "decisions_mean": dec / len(sel),
            "per_episode": {k: float(np.mean([r[k] for r in sel])) for k in TERMS},
            "per_decision": {k: sum(r[k] for r in sel) / dec for k in TERMS},
            "repel_at_cap_share": sum(r["at_cap"] for r in sel) / dec,
        }
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the episodes, print the budget per outcome, write it with ``--json``."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    who = ap.add_mutually_exclusive_group(required=True)
    who.add_argument("--model", type=Path, help="an SB3 zip of the config's run")
    who.add_argument("--floor", action="store_true", help="the prior-only floor (residual 0)")
    ap.add_argument("--config", type=Path, default=None,
                    help="the run's training config (default: the shipped local.toml)")
    ap.add_argument("--scene", default="dynamic-fast")
    ap.add_argument("--episodes", type=int, default=40)
    ap.add_argument("--seed", type=int, default=100000)
    ap.add_argument("--repel-cap", type=float, default=None, metavar="C",
                    help="eq. 8's bound instead of the config's repel_cap (the shipped "
                         "models were trained with 3)")
    ap.add_argument("--json", type=Path, default=None, help="write the budget here")
    args = ap.parse_args(argv)
    if args.episodes < 1:
        print(f"error: --episodes {args.episodes}: must be >= 1", file=sys.stderr)
        return 2
    # deferred: the learners load SB3 and torch, which --help and bad arguments never need
    from armreflex.training.cli import CONFIG_DIR
    from armreflex.training.learners import (
        HintPolicy,
        TrainConfigError,
        load_config,
        load_model,
        make_env,
    )

    if args.config is None:
        args.config = CONFIG_DIR / "local.toml"
    try:
        cfg = load_config(args.config)
        if args.repel_cap is not None:
            cfg["env"]["repel_cap"] = args.repel_cap
        policy = (HintPolicy(residual=cfg["env"].get("action_mode") == "residual")
                  if args.floor else load_model(args.model, cfg))
        env = make_env(cfg, evaluation=True)
    except (TrainConfigError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.scene not in env.config.scenes and args.scene not in cfg["env"]["scenes"]:
        print(f"error: --scene {args.scene}: not a scene of {args.config}", file=sys.stderr)
        return 2
    try:
        rows = [_episode(env, policy, args.scene, args.seed + i) for i in range(args.episodes)]
    finally:
        env.close()
    result = {"policy": "floor" if args.floor else str(args.model), "config": str(args.config),
              "scene": args.scene, "seed": args.seed, "repel_cap": env.config.repel_cap,
              "budget": budget(rows), "episodes": rows}
    print(f"{result['policy']} on {args.scene}, {args.episodes} episodes from seed {args.seed} "
          f"(reward terms before reward_scale; repel bounded at {env.config.repel_cap})")
    print("| outcome | episodes | decisions | " + " | ".join(TERMS) + " | eq. 8 at bound |")
    print("|---" * (len(TERMS) + 4) + "|")
    for outcome, b in result["budget"].items():
        cells = " | ".join(f"{b['per_episode'][k]:.1f} ({b['per_decision'][k]:+.3f})"
                           for k in TERMS)
        print(f"| {outcome} | {b['episodes']} | {b['decisions_mean']:.0f} | {cells} | "
              f"{100 * b['repel_at_cap_share']:.0f} % |")
    if args.json:
        write_json(args.json, result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
