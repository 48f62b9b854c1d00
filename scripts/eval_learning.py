"""Does the learning win? The learned planners against the prior-only floor, per scene.

Runs ``armreflex eval`` (:func:`armreflex.app.evaluate.evaluate`, fixed backend,
deterministic: no hold depends on wall time) for every planner × scene on the
same seeds, keeps each cell's JSON under ``<out>/learning_cells/`` (a rerun
reuses the cells whose planner, scene, seeds and models are unchanged), and
writes ``<out>/learning.md`` and ``<out>/learning.json``: success with its 95 %
Wilson interval, collisions with the arm moving (the planner's fault), path
length and energy over successful episodes, and each learned row's difference
to the floor. Run::

    .venv/bin/python scripts/eval_learning.py --episodes 40 --workers 2 \\
        --planners apf,hrl,sac-only --scenes static,dynamic,dynamic-fast,goal-blocked,cluttered
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np

FLOOR = "apf"


def _models_key(models: Path) -> str:
    """A hash of the models and of the code an episode runs (a changed one reruns the cells)."""
    import armreflex.sw

    root = Path(armreflex.sw.__file__).resolve().parents[1]
    files = sorted(models.glob("*.npz")) + sorted(models.glob("*.pt"))
    for sub in ("sw", "sim", "hw_model"):
        files += sorted((root / sub).rglob("*.py")) + sorted((root / sub).rglob("*.toml"))
    h = hashlib.sha256()
    for p in files:
        h.update(p.name.encode())
        h.update(hashlib.sha256(p.read_bytes()).digest())
    return h.hexdigest()[:16]


def _cell(planner: str, scene: str, args: argparse.Namespace, key: str) -> dict:
    from armreflex.app.evaluate import evaluate
    from armreflex.common.files import write_json

    path = args.out / "learning_cells" / f"{planner}__{scene}.json"
    want = {"episodes": args.episodes, "seed": args.seed, "models": key}
    if path.is_file():
        old = json.loads(path.read_text())
        if {k: old.get(k) for k in want} == want:
            return old
    res = evaluate(planner, scene, episodes=args.episodes, seed=args.seed, backend="fixed",
                   workers=args.workers, progress=not args.quiet)
    res.update(want)
    write_json(path, res)
    return res


def _row(res: dict) -> dict:
    from armreflex.sim.metrics import wilson_interval

    eps = res["per_episode"]
    n = len(eps)
    succ = [e for e in eps if e["success"]]
    moving = sum(bool(e["collision_arm_moving"]) for e in eps)
    lo, hi = wilson_interval(len(succ), n)
    return {"n": n, "success": len(succ) / n, "success_ci95": [lo, hi],
            "moving_collision": moving / n,
            "path_m_success": float(np.mean([e["path_length_m"] for e in succ])) if succ else None,
            "energy_j_success": float(np.mean([e["energy_j"] for e in succ])) if succ else None}


def main() -> int:
    """Run the cells and write the report."""
    from armreflex.common.files import models_dir, write_atomic, write_json

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--planners", default="apf,hrl,sac-only")
    ap.add_argument("--scenes", default="static,dynamic,dynamic-fast,goal-blocked,cluttered")
    ap.add_argument("--episodes", type=int, default=40)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("reports"))
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args()
    planners = args.planners.split(",")
    scenes = args.scenes.split(",")
    key = _models_key(models_dir())
    table = {s: {p: _row(_cell(p, s, args, key)) for p in planners} for s in scenes}
    lines = [f"# Learned planners against the prior-only floor ({args.episodes} episodes per "
             f"cell, seeds {args.seed}–{args.seed + args.episodes - 1}, fixed backend)", "",
             "Success [95 % Wilson interval] / moving-arm collisions; path m and energy J "
             "over successful episodes; Δ = success minus the floor's, points.", "",
             "| scene | " + " | ".join(planners) + " |", "|---|" + "---|" * len(planners)]
    for s in scenes:
        cells = []
        for p in planners:
            r = table[s][p]
            lo, hi = r["success_ci95"]
            cell = (f"{100 * r['success']:.1f} % [{100 * lo:.0f}, {100 * hi:.0f}] / "
                    f"{100 * r['moving_collision']:.1f} %")
            if r["path_m_success"] is not None:
                cell += f"; {r['path_m_success']:.2f} m, {r['energy_j_success']:.0f} J"
            if p != FLOOR and FLOOR in table[s]:
                cell += f"; Δ {100 * (r['success'] - table[s][FLOOR]['success']):+.1f}"
            cells.append(cell)
        lines.append(f"| {s} | " + " | ".join(cells) + " |")
    lines += ["", "```", "python " + " ".join(sys.argv), "```", ""]
    write_atomic(args.out / "learning.md", "\n".join(lines))
    write_json(args.out / "learning.json", {"episodes": args.episodes, "seed": args.seed,
                                            "models": key, "table": table})
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
