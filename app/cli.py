"""The ``armreflex`` command line.

Sub-commands import what they need inside their handlers, so ``armreflex demo``
never loads the SB3 training code and ``armreflex scenes`` loads no torch.
Every handler returns an exit code. Bad input raises a ``ValueError``
subclass (or ``OSError`` for files) somewhere below; :func:`main` turns it
into one ``error: …`` line and exit status 2.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence

PLANNERS = (
    "hrl", "sac-only", "ddpg", "astar-apf", "hrl-nointerlock", "hrl-nolstm", "hrl-fixed"
)
BACKENDS = ("fixed", "float", "rtl")


def _non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} is negative; give a count ≥ 0")
    return value


def _positive_int(text: str) -> int:
    value = _non_negative_int(text)
    if value == 0:
        raise argparse.ArgumentTypeError("must be at least 1")
    return value


def _cmd_scenes(args: argparse.Namespace) -> int:
    from armreflex.sim.scene import list_scenes, load_scene

    for name in list_scenes():
        scene = load_scene(name)
        lo, hi = scene.dynamic_count
        dyn = str(lo) if lo == hi else f"{lo}-{hi}"
        print(f"{name:<10} {len(scene.static)} static + {dyn} dynamic   {scene.description}")
    return 0


def _cmd_eval(args: argparse.Namespace) -> int:
    from armreflex.app.evaluate import evaluate, format_table
    from armreflex.common.files import write_json

    summary = evaluate(
        args.planner,
        args.scene,
        episodes=args.episodes,
        seed=args.seed,
        backend=args.backend,
        workers=args.workers,
        progress=not args.quiet,
    )
    print(format_table({args.planner: summary}, title=f"{args.planner} on {args.scene}"))
    if args.json:
        write_json(args.json, summary)
        print(f"wrote {args.json}")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from armreflex.app.demo import run_demo

    return run_demo(
        scene=args.scene, seed=args.seed, planner=args.planner, backend=args.backend, out=args.out
    )


def _cmd_lazy(module: str, attr: str):
    def handler(args: argparse.Namespace) -> int:
        import importlib

        return importlib.import_module(module).__getattribute__(attr)(args)

    return handler


def build_parser() -> argparse.ArgumentParser:
    """Build the ``armreflex`` argument parser with every sub-command."""
    parser = argparse.ArgumentParser(
        prog="armreflex",
        description="Hierarchical RL (PPO + SAC) for a UR5 among moving obstacles, "
        "with an FPGA accelerator for the local layer.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("demo", help="one seeded episode: metrics table, PNG plot and GIF")
    p.add_argument("--scene", default="dynamic", help="scene name or TOML path")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--planner", choices=PLANNERS, default=None,
                   help="default: hrl when trained models exist, else astar-apf")
    p.add_argument("--backend", choices=BACKENDS, default="fixed")
    p.add_argument("--out", default="out", help="output folder")
    p.set_defaults(func=_cmd_demo)

    p = sub.add_parser("scenes", help="list the shipped scenes")
    p.set_defaults(func=_cmd_scenes)

    p = sub.add_parser("eval", help="aggregate metrics over seeded episodes")
    p.add_argument("--planner", choices=PLANNERS, required=True)
    p.add_argument("--scene", required=True, help="scene name or TOML path")
    p.add_argument("--episodes", type=_positive_int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--backend", choices=BACKENDS, default="float",
                   help="accelerator backend for learned planners")
    p.add_argument("--workers", type=_positive_int, default=1)
    p.add_argument("--json", default=None, help="write the aggregate metrics here")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_eval)

    p = sub.add_parser("bench", help="reproduce the paper's experiments under reports/")
    p.add_argument("--episodes", type=_positive_int, default=20)
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument("--workers", type=_positive_int, default=1)
    p.add_argument("--out", default="reports")
    p.add_argument("--only", default=None, help="comma-separated table names to run")
    p.add_argument("--target-episodes", type=_non_negative_int, default=0,
                   help="episodes of the HRL static/dynamic cells behind the targets "
                   "(default: --episodes)")
    p.add_argument("--fresh", action="store_true", help="ignore cached cells under OUT/cells")
    p.set_defaults(func=_cmd_lazy("armreflex.app.bench", "main"))

    p = sub.add_parser("quantize", help="turn a trained SAC actor into an accelerator image")
    p.add_argument("model", help="SB3 SAC .zip")
    p.add_argument("--out", required=True, help="accelerator image (.npz)")
    p.add_argument("--episodes", type=_non_negative_int, default=20,
                   help="closed-loop episodes for the float-vs-fixed comparison")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=_cmd_lazy("armreflex.training.quantize", "main"))

    try:
        from armreflex.training.cli import add_train_parser
    except ImportError:  # training extras missing: the command says so when used
        add_train_parser = None
    if add_train_parser is not None:
        add_train_parser(sub)

    try:
        from armreflex.app.hw_cli import add_hw_parser
    except ImportError:
        add_hw_parser = None
    if add_hw_parser is not None:
        add_hw_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``armreflex`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except (ValueError, OSError, KeyError) as exc:
        if args.verbose:
            raise
        message = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        print(f"error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
