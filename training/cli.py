"""The ``armreflex train lstm|local|global|ddpg|export|ship|promote|distill`` commands.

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
    armreflex train local --seeds 0,1,2 --ray                # three seeds as Ray tasks
    armreflex train export runs/x/local_sac.ckpt/model_100000.zip --out /tmp/cand/local_sac.npz
    armreflex train promote models/candidates/300k           # a staged set over models/
    armreflex train distill --teacher mpc --seed 0           # DAgger (training.distill_cli)

A sweep (``--seeds``) trains one model per seed, ``<out stem>_seed<K>.zip``
(and its ``.npz``), each recorded in the manifest. Locally the runs go one
after another, each with its checkpoint (``--resume`` applies); with
``--ray [ADDRESS]`` they are Ray tasks (:mod:`armreflex.common.distributed`)
on a private instance or a cluster: each trains in a private folder of its
node and sends its model files back, so a sweep task that dies starts over.
"""

from __future__ import annotations

import argparse
import logging
import sys
import tempfile
from pathlib import Path

from armreflex.common.distributed import DistributedError, ray_map
from armreflex.common.files import models_dir, write_atomic
from armreflex.sw.policy_io import MLPPolicy
from armreflex.training.distill_cli import add_distill_parser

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
    train = subparsers.add_parser("train", help="train a model (lstm, local, global, ddpg) "
                                                "or export a saved one")
    sub = train.add_subparsers(dest="train_target",
                               metavar="{lstm,local,global,ddpg,export,ship,promote,distill}")
    sub.required = True
    helps = {
        "lstm": "obstacle trajectory predictor (models/lstm.pt)",
        "local": "local avoidance layer (SAC + PER) or an ablation (--variant)",
        "global": "global planning layer (PPO on the occupancy grid)",
        "ddpg": "end-to-end DDPG baseline",
    }
    for target, text in helps.items():
        _add_training_target(sub, target, text)
    _add_export_parser(sub)
    _add_ship_parser(sub)
    _add_promote_parser(sub)
    add_distill_parser(sub)
    return train


def _add_training_target(sub: argparse._SubParsersAction, target: str, text: str) -> None:
    """The parser of one training target (``lstm``, ``local``, ``global``, ``ddpg``).

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The ``train`` parser's subparsers.
    target : str
        The target's name; ``lstm`` has no sweep or evaluation options, ``local``
        has ``--variant``.
    text : str
        Its help line.
    """
    p = sub.add_parser(target, help=text)
    p.add_argument("--config", type=Path, default=None,
                   help="training config (TOML); default: the shipped one")
    p.add_argument("--seed", type=int, default=None, help="seed (default: the config's)")
    steps_help = ("training steps (default: the config's)" if target == "lstm" else
                  "learning (RL) steps after the warm start, resumed ones included "
                  "(default: the config's [run] total_steps; the run ends at [run] stop_at "
                  "when that is smaller)")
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
        _add_sweep_options(p)
    if target == "local":
        p.add_argument("--variant", choices=sorted(LOCAL_VARIANTS), default="full",
                       help="full system or an ablation (ignored with --config; "
                            "default: full)")
    p.set_defaults(func=run_train, train_target=target)


def _add_sweep_options(p: argparse.ArgumentParser) -> None:
    """The RL targets' ``--seeds``, ``--ray``, ``--eval-episodes`` and ``--manifest``."""
    p.add_argument("--seeds", type=_seed_list, default=None, metavar="K,K,…",
                   help="a sweep: one run per seed, <out stem>_seed<K>.zip "
                   "(default: one run with --seed)")
    p.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                   help="run the sweep's runs as Ray tasks: alone, on a private "
                   "instance; with ADDRESS (HOST:PORT or 'auto'), on that cluster "
                   "(default: one after another here)")
    p.add_argument("--eval-episodes", type=int, default=None,
                   help="evaluation episodes per scene (default: the config's)")
    p.add_argument("--manifest", type=Path, default=None,
                   help="manifest to update (default: <out dir>/manifest.json)")


def _add_export_parser(sub: argparse._SubParsersAction) -> None:
    """``armreflex train export``: a saved model as a policy ``.npz``."""
    p = sub.add_parser("export", help="a saved model (run output, checkpoint, milestone) "
                                      "as a policy .npz, as the run exports it")
    p.add_argument("model", type=Path, help="SB3 .zip (e.g. runs/X/local_sac.ckpt/model.zip)")
    p.add_argument("--config", type=Path, default=CONFIG_DIR / LOCAL_VARIANTS["full"],
                   help="the run's training config (default: the shipped local.toml)")
    p.add_argument("--out", type=Path, required=True, help="policy file to write (.npz)")
    p.add_argument("--residual-gain", type=float, default=None, metavar="G",
                   help="deploy the residual head with gain G in (0, 2] instead of the "
                        "config's (the same weights, a smaller or larger correction)")
    p.set_defaults(func=run_export, train_target="export")


def _add_ship_parser(sub: argparse._SubParsersAction) -> None:
    """``armreflex train ship``: install a run's milestone in the models folder."""
    p = sub.add_parser("ship", help="install a run's milestone model_<N>.zip in the models "
                                    "folder: model, policy, manifest entry, logs")
    p.add_argument("checkpoint", type=Path, help="the run's checkpoint folder (<out>.ckpt)")
    p.add_argument("--steps", type=int, required=True,
                   help="the milestone, in learning steps (model_<steps>.zip)")
    p.add_argument("--config", type=Path, required=True, help="the run's training config")
    p.add_argument("--out", type=Path, default=None,
                   help="model file to write (default: <models dir>/<config [run] name>.zip)")
    p.add_argument("--eval-episodes", type=int, default=None,
                   help="evaluation episodes per scene (default: the config's)")
    p.add_argument("--resumable", action="store_true",
                   help="also ship the run's last checkpoint and replay buffer "
                        "(default: logs only)")
    p.set_defaults(func=run_ship, train_target="ship")


def _add_promote_parser(sub: argparse._SubParsersAction) -> None:
    """``armreflex train promote``: install a staging folder over the models folder."""
    p = sub.add_parser("promote", help="install a staging folder's models (and seeds/) over "
                                       "the models folder, with their manifest entries")
    p.add_argument("staging", type=Path, help="staging folder, e.g. models/candidates/300k")
    p.add_argument("--models", type=Path, default=None,
                   help="models folder to install into (default: the resolved models folder)")
    p.set_defaults(func=run_promote, train_target="promote")


def run_ship(args: argparse.Namespace) -> int:
    """Handler of ``armreflex train ship``; returns the process exit code."""
    if args.steps < 1:
        return _error(f"--steps {args.steps}: must be >= 1 (learning steps)")
    if args.eval_episodes is not None and args.eval_episodes < 0:
        return _error(f"--eval-episodes {args.eval_episodes}: must be >= 0")
    try:
        # deferred: the training stack (envs, SB3, torch) loads only when a command runs
        from armreflex.training.learners import load_config
        from armreflex.training.ship import ship_milestone

        out = args.out or models_dir() / f"{load_config(args.config)['run']['name']}.zip"
        entry = ship_milestone(args.checkpoint, args.steps, args.config, out,
                               args.eval_episodes, args.resumable)
    except (ValueError, FileNotFoundError) as exc:
        return _error(str(exc))
    _summary(entry, "shipped")
    return 0


def run_promote(args: argparse.Namespace) -> int:
    """Handler of ``armreflex train promote``; returns the process exit code."""
    try:
        from armreflex.training.ship import promote  # deferred: the training stack

        names = promote(args.staging, models_dir(args.models))
    except (ValueError, OSError) as exc:
        return _error(str(exc))
    print(f"promoted {len(names)} models: {', '.join(names)}; quantise their images with "
          "scripts/quantize_all.sh")
    return 0


def run_export(args: argparse.Namespace) -> int:
    """Handler of ``armreflex train export``; returns the process exit code."""
    if args.out.suffix != ".npz":
        return _error(f"--out {args.out}: a policy file ends in .npz")
    try:
        from armreflex.training.learners import export_model  # deferred: the training stack

        path = export_model(args.model, args.config, args.out, args.residual_gain)
    except (ValueError, FileNotFoundError) as exc:
        return _error(str(exc))
    hint = "" if MLPPolicy.load(path).head == "argmax" else (
        f"; quantise it with: armreflex quantize {path} "
        f"--out {path.with_name(path.stem + '_image.npz')}")
    print(f"wrote {path}{hint}")
    return 0


MAX_SWEEP_SEEDS = 64
"""Cap on the runs of one sweep."""


def _seed_list(text: str) -> list[int]:
    try:
        seeds = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of "
                                         "integers") from None
    if not seeds or len(seeds) > MAX_SWEEP_SEEDS or min(seeds) < 0 or len(set(seeds)) != \
            len(seeds):
        raise argparse.ArgumentTypeError(f"{text!r}: need 1 to {MAX_SWEEP_SEEDS} distinct "
                                         "seeds >= 0")
    return seeds


def _sweep_task(config: str, seed: int, steps: int | None, eval_episodes: int | None,
                file_name: str) -> dict:
    """One run of a sweep in a (Ray) worker: train in a private folder, return its files."""
    from armreflex.training.learners import train  # deferred: the training stack, in a worker

    with tempfile.TemporaryDirectory(prefix="armreflex-sweep-") as d:
        out = Path(d) / file_name
        entry = train(config, seed=seed, steps=steps, out_path=out, progress=False,
                      manifest_path="", eval_episodes=eval_episodes)
        files = {p.name: p.read_bytes() for p in (out, out.with_suffix(".npz")) if p.is_file()}
    return {"entry": entry, "files": files}


def _run_sweep(args: argparse.Namespace, config: Path) -> list[dict]:
    """Every seed of ``--seeds``: locally one by one, or as Ray tasks."""
    # deferred: the training stack (envs, SB3, torch) loads only when a command runs
    from armreflex.training.checkpoint import update_manifest
    from armreflex.training.learners import load_config, train

    run = load_config(config)["run"]
    base = Path(args.out) if args.out else models_dir() / f"{run['name']}.zip"
    outs = {s: base.with_name(f"{base.stem}_seed{s}.zip") for s in args.seeds}
    manifest = Path(args.manifest) if args.manifest else base.parent / "manifest.json"
    if args.ray is None:
        return [train(config, seed=s, steps=args.steps, out_path=outs[s], resume=args.resume,
                      progress=not args.no_progress, manifest_path=manifest,
                      eval_episodes=args.eval_episodes) for s in args.seeds]
    entries = []
    argsets = [(str(config), s, args.steps, args.eval_episodes, outs[s].name)
               for s in args.seeds]
    for s, result in zip(args.seeds, ray_map(_sweep_task, argsets, args.ray), strict=True):
        for name, data in result["files"].items():
            write_atomic(outs[s].with_name(name), data)
        update_manifest(manifest, outs[s].stem, result["entry"])
        entries.append(result["entry"])
    return entries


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
    from armreflex.training.learners import TrainingInterrupted  # deferred: the training stack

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
            from armreflex.training import lstm  # deferred: torch

            out = args.out or models_dir() / "lstm.pt"
            lstm_config = config if (args.config is not None or config.is_file()) else None
            seed = 0 if args.seed is None else args.seed
            lstm_checkpoint = lstm.checkpoint_path(lstm.load_config(lstm_config), seed)
            lstm.train_lstm(lstm_config, seed, out, resume=args.resume,
                            progress=not args.no_progress)
            print(f"wrote {out}")
            return 0
        from armreflex.training.learners import load_config, train  # deferred: the training stack

        cfg = load_config(config)
        expected = {"local": ("local", "end_to_end"), "global": ("global",),
                    "ddpg": ("end_to_end",)}[args.train_target]
        if cfg["run"]["env"] not in expected or (args.train_target == "ddpg") != (
                cfg["run"]["algo"] == "ddpg"):
            return _error(f"{config}: [run] algo={cfg['run']['algo']}, "
                          f"env={cfg['run']['env']} is not a '{args.train_target}' config")
        if getattr(args, "ray", None) is not None and args.seeds is None:
            return _error("--ray runs a sweep: give --seeds too")
        if getattr(args, "seeds", None) is not None:
            if args.seed is not None:
                return _error("--seed and --seeds: give one of them")
            if args.ray is not None and args.resume:
                return _error("--resume with --ray: Ray sweep runs start over; run the "
                              "sweep without --ray to resume its checkpoints")
            entries = _run_sweep(args, config)
        else:
            entries = [train(config, seed=args.seed, steps=args.steps, out_path=args.out,
                             resume=args.resume, progress=not args.no_progress,
                             manifest_path=args.manifest, eval_episodes=args.eval_episodes)]
    except (ValueError, FileNotFoundError, DistributedError) as exc:  # TrainConfigError, …
        return _error(str(exc))
    except KeyboardInterrupt as exc:
        return _interrupted(exc, lstm_checkpoint)
    for entry in entries:
        _summary(entry)
    return 0


def _summary(entry: dict, verb: str = "trained") -> None:
    print(f"{verb} {entry['file']}: {entry['learning_steps']} learning steps after "
          f"{entry['warm_start_steps']} warm-start steps, seed {entry['seed']}, "
          f"{entry['train_wall_s']:.0f} s")
    keys = ("n_episodes", "success_rate", "collision_rate", "path_length_m_mean_success",
            "min_clearance_m_mean", "mean_moves_over_optimum")
    for scene, res in entry["evaluation"].items():
        shown = {k: res[k] for k in keys if res.get(k) is not None}
        print(f"  {scene}: " + ", ".join(f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}"
                                         for k, v in shown.items()))


def main(argv: list[str] | None = None) -> int:
    """``python -m armreflex.training.cli local …`` (same as ``armreflex train local …``)."""
    parser = argparse.ArgumentParser(prog="armreflex")
    add_train_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["train", *(argv if argv is not None else sys.argv[1:])])
    return args.func(args)


if __name__ == "__main__":
    raise SystemExit(main())
