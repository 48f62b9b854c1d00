"""The ``armreflex train lstm|local|global|ddpg`` commands.

:func:`add_train_parser` registers them on the main CLI's subparsers. It
imports nothing heavy: SB3, torch and the envs are imported inside the
handler, only when a train command runs.

``--steps N`` counts learning (RL) steps: a SAC/DDPG run first does its
warm start (``[warmstart] prefill_steps`` env steps of the hint follower,
reported apart), then N learning steps. ``--resume`` continues from the
checkpoint beside ``--out`` and exits 2 when there is none (it never starts
over silently); without it, an earlier checkpoint there is replaced.

Exit codes: 0 done, 2 bad input (config, option, missing or unreadable
checkpoint), 130 interrupted (Ctrl-C; the message says whether a checkpoint
is kept to ``--resume`` from). Errors go to stderr.

Examples::

    armreflex train local --seed 0 --steps 140000            # full SAC layer
    armreflex train local --variant nolstm                   # ablation
    armreflex train global --config training/configs/global.toml --resume
    armreflex train ddpg --steps 500 --out /tmp/ddpg.zip
    armreflex train lstm --out models/lstm.pt
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from armreflex.common.files import models_dir

CONFIG_DIR = Path(__file__).resolve().parent / "configs"

LOCAL_VARIANTS: dict[str, str] = {
    "full": "local.toml",
    "nolstm": "local_nolstm.toml",
    "fixed": "local_fixed.toml",
    "sac_only": "sac_only.toml",
}
DEFAULT_CONFIGS: dict[str, str] = {"global": "global.toml", "ddpg": "ddpg.toml",
                                   "lstm": "lstm.toml"}


def add_train_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``train`` and its sub-commands on the main CLI's subparsers.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        From ``parser.add_subparsers()``.

    Returns
    -------
    argparse.ArgumentParser
        The ``train`` parser (its handler is in ``defaults["func"]``).
    """
    train = subparsers.add_parser("train", help="train a model (lstm, local, global, ddpg)")
    sub = train.add_subparsers(dest="train_target", metavar="{lstm,local,global,ddpg}")
    sub.required = True
    helps = {
        "lstm": "obstacle trajectory predictor (models/lstm.pt)",
        "local": "local avoidance layer (SAC + PER) or an ablation (--variant)",
        "global": "global planning layer (PPO on the occupancy grid)",
        "ddpg": "end-to-end DDPG baseline",
    }
    for target, text in helps.items():
        p = sub.add_parser(target, help=text)
        p.add_argument("--config", type=Path, default=None,
                       help="training config (TOML); default: the shipped one")
        p.add_argument("--seed", type=int, default=None, help="seed (default: the config's)")
        steps_help = ("training steps (default: the config's)" if target == "lstm" else
                      "learning (RL) steps after the warm start, resumed ones included "
                      "(default: the config's [run] total_steps)")
        p.add_argument("--steps", type=int, default=None, help=steps_help)
        out_default = "lstm.pt" if target == "lstm" else "<config [run] name>.zip"
        p.add_argument("--out", type=Path, default=None,
                       help=f"output model file (default: <models dir>/{out_default})")
        p.add_argument("--resume", action="store_true",
                       help="continue from the checkpoint; exit 2 if there is none "
                            "(default: start fresh)")
        p.add_argument("--no-progress", action="store_true",
                       help="no progress bars (default: shown)")
        if target != "lstm":
            p.add_argument("--eval-episodes", type=int, default=None,
                           help="evaluation episodes per scene (default: the config's)")
            p.add_argument("--manifest", type=Path, default=None,
                           help="manifest to update (default: <out dir>/manifest.json)")
        if target == "local":
            p.add_argument("--variant", choices=sorted(LOCAL_VARIANTS), default="full",
                           help="full system or an ablation (ignored with --config; "
                                "default: full)")
        p.set_defaults(func=run_train, train_target=target)
    return train


def _config_path(args: argparse.Namespace) -> Path:
    if args.config is not None:
        return args.config
    if args.train_target == "local":
        return CONFIG_DIR / LOCAL_VARIANTS[args.variant]
    return CONFIG_DIR / DEFAULT_CONFIGS[args.train_target]


def _error(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return 2


def _interrupted(exc: KeyboardInterrupt, lstm_checkpoint: Path | None) -> int:
    from armreflex.training.learners import TrainingInterrupted

    if isinstance(exc, TrainingInterrupted):
        where, kept = f" during the {exc.phase}", exc.checkpoint
        detail = f" at {exc.learning_steps} learning steps" if kept else ""
    else:
        where, detail = "", ""
        kept = lstm_checkpoint if lstm_checkpoint and lstm_checkpoint.is_file() else None
    if kept is None:
        print(f"interrupted{where}: no checkpoint was written yet; rerun without --resume",
              file=sys.stderr)
    else:
        print(f"interrupted{where}: the checkpoint in {kept}{detail} is kept; continue with "
              "--resume", file=sys.stderr)
    return 130


def run_train(args: argparse.Namespace) -> int:
    """Handler of ``armreflex train …``; returns the process exit code."""
    logger = logging.getLogger("armreflex")
    if logger.getEffectiveLevel() > logging.INFO:
        logger.setLevel(logging.INFO)
    if not logging.getLogger().handlers and not logger.handlers:
        handler = logging.StreamHandler()
        handler.setFormatter(logging.Formatter("%(asctime)s %(name)s: %(message)s"))
        logger.addHandler(handler)
    config = _config_path(args)
    if args.steps is not None and args.steps < 1:
        return _error(f"--steps {args.steps}: must be >= 1")
    if args.seed is not None and args.seed < 0:
        return _error(f"--seed {args.seed}: must be >= 0")
    lstm_checkpoint = None
    try:
        if args.train_target == "lstm":
            from armreflex.training import lstm

            out = args.out or models_dir() / "lstm.pt"
            lstm_config = config if (args.config is not None or config.is_file()) else None
            seed = 0 if args.seed is None else args.seed
            lstm_checkpoint = lstm.checkpoint_path(lstm.load_config(lstm_config), seed)
            lstm.train_lstm(lstm_config, seed, out, resume=args.resume,
                            progress=not args.no_progress)
            print(f"wrote {out}")
            return 0
        from armreflex.training.learners import load_config, train

        cfg = load_config(config)
        expected = {"local": ("local", "end_to_end"), "global": ("global",),
                    "ddpg": ("end_to_end",)}[args.train_target]
        if cfg["run"]["env"] not in expected or (args.train_target == "ddpg") != (
                cfg["run"]["algo"] == "ddpg"):
            return _error(f"{config}: [run] algo={cfg['run']['algo']}, "
                          f"env={cfg['run']['env']} is not a '{args.train_target}' config")
        entry = train(config, seed=args.seed, steps=args.steps, out_path=args.out,
                      resume=args.resume, progress=not args.no_progress,
                      manifest_path=args.manifest, eval_episodes=args.eval_episodes)
    except (ValueError, FileNotFoundError) as exc:  # TrainConfigError, CheckpointError, …
        return _error(str(exc))
    except KeyboardInterrupt as exc:
        return _interrupted(exc, lstm_checkpoint)
    print(f"trained {entry['file']}: {entry['learning_steps']} learning steps after "
          f"{entry['warm_start_steps']} warm-start steps, seed {entry['seed']}, "
          f"{entry['train_wall_s']:.0f} s")
    keys = ("n_episodes", "success_rate", "collision_rate", "path_length_m_mean_success",
            "min_clearance_m_mean", "mean_moves_over_optimum")
    for scene, res in entry["evaluation"].items():
        shown = {k: res[k] for k in keys if res.get(k) is not None}
        print(f"  {scene}: " + ", ".join(f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}"
                                         for k, v in shown.items()))
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m armreflex.training.cli local …`` (same as ``armreflex train local …``)."""
    parser = argparse.ArgumentParser(prog="armreflex")
    add_train_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["train", *(argv if argv is not None else __import__("sys").argv[1:])])
    return args.func(args)


if __name__ == "__main__":
    raise SystemExit(main())
