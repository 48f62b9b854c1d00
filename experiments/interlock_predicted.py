"""The interlock also checking the predicted obstacle centres: an experiment.

The shipped images check the moving obstacles' current centres only: the
predicted-centre thresholds are 0 (off), chosen on a 20-episode probe of the
dynamic scene with the first predictor (``training/quantize.py``). So the
obstacle predictor reaches nothing but the learned actor's observation: the APF
step uses the current positions, and the floor does not depend on the predictor
at all. This writes a copy of a models folder whose ``local_sac_image.npz`` (read
by HRL and by the floor, whose backend uses its interlock) also checks the
predicted centres, 0.5 s ahead, against ``--pred-stop`` and ``--pred-slow`` (m,
centre to centre, as the current-centre thresholds), then evaluates planners in
it on the fixed backend. Nothing in the source folder is changed.

    .venv/bin/python experiments/interlock_predicted.py --models out/lstm_targeted/models_lstm \
        --pred-slow 0.20 --planners apf hrl --scenes dynamic-fast --episodes 200 \
        --seed 1000 --workers 2 --json reports/learning/interlock_predicted.json
"""

from __future__ import annotations

import argparse
import dataclasses
import shutil
import sys
from pathlib import Path
from typing import Any

from armreflex.app.evaluate import models_override
from armreflex.app.experiment import evaluate_cell
from armreflex.common.files import write_json
from armreflex.hw_model.image import load_image

IMAGE = "local_sac_image.npz"


def with_predicted_checks(src: Path, dst: Path, pred_stop_m: float, pred_slow_m: float) -> str:
    """Copy ``src``'s top-level files to ``dst`` with the image's predicted checks set.

    Returns the image's interlock, described.
    """
    dst.mkdir(parents=True, exist_ok=True)
    for f in src.iterdir():
        if f.is_file():
            shutil.copy2(f, dst / f.name)
    img = load_image(src / IMAGE)
    cfg = dataclasses.replace(img.interlock, pred_stop_distance_m=pred_stop_m,
                              pred_slow_distance_m=pred_slow_m)
    img = dataclasses.replace(img, stop_sq=cfg.stop_sq(img.pos_frac),
                              slow_sq=cfg.slow_sq(img.pos_frac))
    img.save(dst / IMAGE)
    return load_image(dst / IMAGE).interlock.summary()


def main(argv: list[str] | None = None) -> int:
    """Evaluate each planner on each scene with the predicted checks on."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--models", default="models", help="source models folder (default models)")
    p.add_argument("--pred-stop", type=float, default=0.0, help="predicted stop distance, m")
    p.add_argument("--pred-slow", type=float, default=0.20, help="predicted slow distance, m")
    p.add_argument("--planners", nargs="+", default=["apf", "hrl"])
    p.add_argument("--scenes", nargs="+", default=["dynamic-fast"])
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--out", default="out/interlock_predicted/models",
                   help="the models folder to write (default out/interlock_predicted/models)")
    p.add_argument("--json", default=None, help="write the aggregates here")
    args = p.parse_args(argv)
    src, dst = Path(args.models), Path(args.out)
    if not (src / IMAGE).is_file():
        print(f"error: --models {src}: no {IMAGE} there", file=sys.stderr)
        return 2
    if dst.resolve() == src.resolve():
        print(f"error: --out {dst}: must differ from --models", file=sys.stderr)
        return 2
    try:
        interlock = with_predicted_checks(src, dst, args.pred_stop, args.pred_slow)
    except (ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"interlock in {dst / IMAGE}: {interlock}")
    rows: dict[str, Any] = {}
    try:
        with models_override(dst):
            for scene in args.scenes:
                for planner in args.planners:
                    rows[f"{planner}@{scene}"] = evaluate_cell(
                        planner, scene, f"{scene} {planner}", episodes=args.episodes,
                        seed=args.seed, backend="fixed", workers=args.workers)["aggregate"]
    except (ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.json:
        write_json(args.json, {"models": str(src), "interlock": interlock, "seed": args.seed,
                               "episodes": args.episodes, "cells": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
