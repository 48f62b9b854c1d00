"""``armreflex train distill``: its parser and handler (nothing heavy is imported here).

Examples::

    armreflex train distill --teacher mpc --config training/configs/distill.toml --seed 0
    armreflex train distill --teacher mpc-oracle --seed 0 --out models/reflex_oracle.npz
    armreflex train distill --teacher mpc --seed 0 --resume        # after the last round

Exit codes: 0 done, 2 bad input (teacher, config, option, a checkpoint that is missing or
of another run), 130 interrupted (the rounds completed are kept; go on with ``--resume``).
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

TEACHER_CHOICES = ("mpc", "mpc-oracle", "mpc-cv")
"""``--teacher`` (:data:`armreflex.training.distill.TEACHERS`, kept here for ``--help``)."""


def add_distill_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``distill`` on the ``train`` parser's subparsers; returns its parser."""
    p = sub.add_parser("distill", help="distil the MPC teacher into the accelerator's actor "
                                       "(DAgger): the reflex planner's student")
    p.add_argument("--teacher", choices=TEACHER_CHOICES, default="mpc",
                   help="the teacher (mpc-oracle: the privileged one; default: mpc)")
    p.add_argument("--config", type=Path, default=None,
                   help="distillation config (default: training/configs/distill.toml)")
    p.add_argument("--seed", type=int, default=0, help="the run's seed (default: 0)")
    p.add_argument("--out", type=Path, default=None,
                   help="the student's policy file (default: <models dir>/<config name>.npz)")
    p.add_argument("--workers", type=int, default=2,
                   help="labelling processes (0: this process; default: 2)")
    p.add_argument("--resume", action="store_true",
                   help="go on after the last completed round; exit 2 if there is none")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run_distill, train_target="distill")
    return p


def run_distill(args: argparse.Namespace) -> int:
    """Handler of ``armreflex train distill``; returns the process exit code."""
    logger = logging.getLogger("armreflex")
    if logger.getEffectiveLevel() > logging.INFO:
        logger.setLevel(logging.INFO)
    if not logging.getLogger().handlers and not logger.handlers:
        handler = logging.StreamHandler()
        handler.setFormatter(logging.Formatter("%(asctime)s %(name)s: %(message)s"))
        logger.addHandler(handler)
    try:
        from armreflex.training.distill import distill  # deferred: the training stack

        record = distill(args.teacher, args.config, args.seed, args.out, args.workers,
                         args.resume, progress=not args.no_progress)
    except (ValueError, FileNotFoundError) as exc:  # DistillError, DistillConfigError, ...
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted: the rounds completed are kept in the checkpoint; continue with "
              "--resume", file=sys.stderr)
        return 130
    last = record["rounds"][-1]
    print(f"distilled {record['file']} from {record['teacher']}: {len(record['rounds'])} rounds, "
          f"{record['labels']} labels ({record['label_s']:.0f} s labelling), last round "
          f"val mse {last['val_mse']}, clipped {100 * last['clipped_share']:.1f} %; "
          f"image {record['image']}")
    return 0
