"""The prior-only floor on a training config's validation episodes: a residual run's baseline.

A residual run's first validation row is its warm-started policy, whose residual is zero:
the floor behind the config's APF step. When a run goes on behind another prior (stage 2,
``training/configs/finetune/*.toml``, the APF goal fade at 0.3 m instead of 0.1 m), its
curve needs the floor behind that prior too. This script validates the zero residual under
a config (its ``[eval]`` validation scenes, episodes and seed, exactly as the learner
validates) and prints, or appends to ``--csv``, a row in ``validation.csv``'s columns with
``learning_steps`` set to ``--at`` (the step from which the config's prior holds), so that
``scripts/plot_learning_curve.py --prior`` can draw it::

    .venv/bin/python scripts/prior_validation.py training/configs/finetune/local.toml \\
        --at 400000 --csv reports/learning/prior_validation_local.csv
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

COLUMNS = "learning_steps,wall_s,success_rate,collision_rate,score"


class ZeroResidual:
    """A policy whose action is always the zero residual: the APF step itself."""

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> tuple[np.ndarray, None]:
        """The zero action (the residual env then steps the hint)."""
        return np.zeros(6, dtype=np.float32), None


def main(argv: list[str] | None = None) -> int:
    """Validate the zero residual under the config and print (or append) its row."""
    from armreflex.common.files import write_atomic
    from armreflex.training import learners
    from armreflex.training.envs import EnvConfigError

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("config", type=Path, help="training config (TOML)")
    ap.add_argument("--at", type=int, default=0, help="the row's learning_steps (default 0)")
    ap.add_argument("--csv", type=Path, default=None, help="append the row here")
    args = ap.parse_args(argv)
    try:
        cfg = learners.load_config(args.config)
        if cfg["env"].get("action_mode") != "residual":
            raise learners.TrainConfigError(f"{args.config}: env.action_mode must be "
                                            "'residual' (a zero action is the prior only then)")
        row = learners.validate_policy(ZeroResidual(), cfg)
    except (learners.TrainConfigError, EnvConfigError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    line = (f"{args.at},0.0,{row['success_rate']:.4f},{row['collision_rate']:.4f},"
            f"{row['score']:.4f}")
    if args.csv:
        old = args.csv.read_text() if args.csv.is_file() else COLUMNS + "\n"
        write_atomic(args.csv, old + line + "\n")
    print(COLUMNS)
    print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
