"""The learned residual with its direction randomised: a control experiment.

Behind the 0.3 m goal fade the learned local layer is level with its prior-only floor on
most scenes, yet it changes the outcome of many episodes (paired against the floor: 11 /
13 on dynamic-fast, 20 / 6 on cluttered). This asks whether the learned correction's
*direction* carries what it adds, or whether any correction of its size would do as well:
HRL runs on the float backend with each decision's residual ``g · tanh(z)`` (the network's
correction of the APF step, before the clip to ±1 and the action scale) given random signs,
joint by joint. The magnitude of every joint's correction at every decision is the learned
one's; only its sign is a coin flip, seeded by the CRC-32 of the observation (the same
episodes on every run). Compare the rows with the bench's ``hrl@SCENE/float`` and
``apf@SCENE`` cells (``armreflex report paired``). The actor is wrapped through the
planner's backend hook (:attr:`armreflex.sw.planners.PlannerOptions.wrap_backend`,
:class:`armreflex.sw.backends.WrapFloatActor`).

    .venv/bin/python experiments/random_residual.py --scenes dynamic-fast cluttered goal-blocked \
        --episodes 200 --seed 1000 --workers 2 --json-dir reports/learning/random_residual
"""

from __future__ import annotations

import argparse
import sys
import zlib
from pathlib import Path

import numpy as np
from armreflex.app.experiment import evaluate_cell
from armreflex.sw.backends import WrapFloatActor
from armreflex.sw.planners import PlannerOptions
from armreflex.sw.policy_io import MLPPolicy, residual_action


class SignFlipped:
    """A residual actor whose correction gets a random sign per joint and decision.

    Parameters
    ----------
    actor : MLPPolicy
        A ``residual``-head actor.
    """

    def __init__(self, actor: MLPPolicy) -> None:
        if actor.head != "residual":
            raise ValueError(f"the local actor's head is {actor.head!r}, not 'residual'")
        self.actor = actor
        self.obs_dim = actor.obs_dim

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """The actor's action with its correction's signs drawn from the observation's CRC."""
        x = np.asarray(obs, dtype=np.float32)
        net = np.tanh(self.actor.logits(x).astype(np.float64))
        rng = np.random.default_rng(zlib.crc32(np.ascontiguousarray(x).tobytes()))
        signs = rng.choice(np.array([-1.0, 1.0]), size=net.shape)
        return self.actor.action_scale * residual_action(
            x, signs * net, self.actor.residual_gain, self.actor.residual_index)


def main(argv: list[str] | None = None) -> int:
    """Evaluate HRL with the sign-flipped residual on each scene."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenes", nargs="+", default=["dynamic-fast", "cluttered", "goal-blocked"])
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--json-dir", default=None,
                   help="write each scene's eval JSON here (hrl_signflip_<scene>.json)")
    args = p.parse_args(argv)
    if args.episodes < 1:
        print(f"error: --episodes {args.episodes}: must be at least 1", file=sys.stderr)
        return 2
    options = PlannerOptions(wrap_backend=WrapFloatActor(SignFlipped))
    try:
        for scene in args.scenes:
            out = Path(args.json_dir) / f"hrl_signflip_{scene}.json" if args.json_dir else None
            evaluate_cell("hrl", scene, f"{scene} hrl float, residual signs random", out,
                          episodes=args.episodes, seed=args.seed, backend="float",
                          workers=args.workers, options=options)
    except (ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
