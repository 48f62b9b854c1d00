"""The float actor with its output perturbed by small noise: an experiment.

The bench's fixed-against-float check finds the fixed backend 1.5-2.0 points below
float on the crowded headline scenes, although both gate with the same integer
interlock and the actions differ by about 5e-5 rad. This asks whether that is the
cost of *any* perturbation of that size (a trained policy sits at an optimum of its
own exact dynamics) or something particular to the fixed-point arithmetic: HRL runs
on the float backend with zero-mean Gaussian noise of ``--sigma`` rad added to every
actor output (before the interlock gate), on the bench's seeds. The noise is
deterministic: each decision's draw is seeded by the CRC-32 of its observation. The
actor is wrapped through the planner's backend hook
(:attr:`armreflex.sw.planners.PlannerOptions.wrap_backend`,
:class:`armreflex.sw.backends.WrapFloatActor`).

    .venv/bin/python experiments/float_perturbed.py --scenes dynamic-fast goal-blocked \
        warehouse --episodes 200 --seed 1000 --sigma 6e-5 --workers 2 \
        --json reports/learning/float_perturbed.json
"""

from __future__ import annotations

import argparse
import sys
import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np
from armreflex.app.experiment import evaluate_cell
from armreflex.common.files import write_json
from armreflex.sw.backends import WrapFloatActor
from armreflex.sw.planners import PlannerOptions


class Noisy:
    """A float actor whose outputs get deterministic Gaussian noise of ``sigma_rad``.

    Parameters
    ----------
    actor : callable
        The float actor.
    sigma_rad : float
        The noise's standard deviation, rad.
    """

    def __init__(self, actor: Any, sigma_rad: float) -> None:
        self.actor = actor
        self.sigma_rad = float(sigma_rad)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """The actor's output plus noise drawn from the observation's CRC-32."""
        y = np.asarray(self.actor(x))
        rng = np.random.default_rng(zlib.crc32(np.ascontiguousarray(x).tobytes()))
        return y + rng.normal(0.0, self.sigma_rad, y.shape).astype(y.dtype)


@dataclass(frozen=True)
class Noise:
    """Wraps a float actor in :class:`Noisy` (picklable, for the worker processes)."""

    sigma_rad: float

    def __call__(self, actor: Any) -> Noisy:
        """The noisy actor."""
        return Noisy(actor, self.sigma_rad)


def main(argv: list[str] | None = None) -> int:
    """Evaluate HRL on the perturbed float backend on each scene."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenes", nargs="+", default=["dynamic-fast", "goal-blocked", "warehouse"])
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument("--sigma", type=float, default=6e-5, help="noise std, rad (default 6e-5)")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--json", default=None, help="write the aggregates here")
    args = p.parse_args(argv)
    if not 0.0 <= args.sigma <= 0.01:
        print(f"error: --sigma {args.sigma}: must lie in [0, 0.01] rad", file=sys.stderr)
        return 2
    options = PlannerOptions(wrap_backend=WrapFloatActor(Noise(args.sigma)))
    rows: dict[str, Any] = {}
    try:
        for scene in args.scenes:
            rows[scene] = evaluate_cell(
                "hrl", scene, f"{scene} hrl float + noise {args.sigma:g} rad",
                episodes=args.episodes, seed=args.seed, backend="float",
                workers=args.workers, options=options)["aggregate"]
    except (ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.json:
        write_json(args.json, {"seed": args.seed, "episodes": args.episodes,
                               "sigma_rad": args.sigma, "scenes": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
