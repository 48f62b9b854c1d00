"""The float actor with its output perturbed by small noise: an experiment.

The bench's fixed-against-float check finds the fixed backend 1.5-2.0 points below
float on the crowded headline scenes, although both gate with the same integer
interlock and the actions differ by about 5e-5 rad. This asks whether that is the
cost of *any* perturbation of that size (a trained policy sits at an optimum of its
own exact dynamics) or something particular to the fixed-point arithmetic: HRL runs
on the float backend with zero-mean Gaussian noise of ``--sigma`` rad added to every
actor output (before the interlock gate), on the bench's seeds. The noise is
deterministic: each decision's draw is seeded by the CRC-32 of its observation. The
perturbed backend is patched into this process and its (forked) workers only.

    .venv/bin/python scripts/float_perturbed.py --scenes dynamic-fast goal-blocked \
        warehouse --episodes 200 --seed 1000 --sigma 6e-5 --workers 2 \
        --json reports/learning/float_perturbed.json
"""

from __future__ import annotations

import argparse
import sys
import zlib
from typing import Any

import numpy as np
from armreflex.common.files import write_json
from float_patch import wrapped_float_actor
from probe_eval import evaluate_cell

SIGMA = [0.0]
"""The noise's standard deviation, rad (set by :func:`main` before the workers fork)."""


class _Noisy:
    """A float actor whose outputs get deterministic Gaussian noise of ``SIGMA[0]`` rad."""

    def __init__(self, actor: Any) -> None:
        self.actor = actor

    def __call__(self, x: np.ndarray) -> np.ndarray:
        y = np.asarray(self.actor(x))
        rng = np.random.default_rng(zlib.crc32(np.ascontiguousarray(x).tobytes()))
        return y + rng.normal(0.0, SIGMA[0], y.shape).astype(y.dtype)


def main() -> int:
    """Evaluate HRL on the perturbed float backend on each scene."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenes", nargs="+", default=["dynamic-fast", "goal-blocked", "warehouse"])
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument("--sigma", type=float, default=6e-5, help="noise std, rad (default 6e-5)")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--json", default=None, help="write the aggregates here")
    args = p.parse_args()
    if not 0.0 <= args.sigma <= 0.01:
        print(f"error: --sigma {args.sigma}: must lie in [0, 0.01] rad", file=sys.stderr)
        return 2
    SIGMA[0] = args.sigma
    rows: dict[str, Any] = {}
    try:
        with wrapped_float_actor(_Noisy):
            for scene in args.scenes:
                rows[scene] = evaluate_cell(
                    "hrl", scene, f"{scene} hrl float + noise {args.sigma:g} rad",
                    episodes=args.episodes, seed=args.seed, backend="float",
                    workers=args.workers)["aggregate"]
    except (ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.json:
        write_json(args.json, {"seed": args.seed, "episodes": args.episodes,
                               "sigma_rad": args.sigma, "scenes": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
