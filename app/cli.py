"""The ``armreflex`` command line.

Sub-commands import what they need inside their handlers, so ``armreflex demo``
never loads the SB3 training code and ``armreflex scenes`` loads no torch.

Every input is checked before any work starts: options by the argument
parser (with the caps below), output paths by :func:`check_writable` and scene
files by :func:`armreflex.sim.scene.load_scene`. Bad input raises a
``ValueError`` subclass (or ``OSError`` for files) somewhere below, and
:func:`main` turns it into one ``error: …`` line on stderr naming the option
or field and the value. Progress bars and errors go to stderr; results go to
stdout.

Exit status
-----------
0
    Success.
1
    Verification mismatch (``hw verify``: the RTL and hw_model disagree).
2
    Bad input: an option, a file or a field was refused; nothing was run.
130
    Interrupted (Ctrl-C); worker processes are stopped.

Caps
----
``--episodes`` at most :data:`MAX_EPISODES`; ``--workers`` at most the CPUs
this process may use (:func:`available_cpus`), and never more processes than
episodes; seeds in ``[0, MAX_SEED]``, including the last episode's seed
``--seed + --episodes - 1``. Scene caps (obstacles, speeds, time limit,
sampling tries) are in :mod:`armreflex.sim.scene` and
:mod:`armreflex.sim.motion`.

Models
------
``--models DIR`` (on the commands that load trained models) names the models
folder; it must exist, and it is exported as ``$ARMREFLEX_MODELS`` so that
:func:`armreflex.common.files.models_dir` (``--models``, then
``$ARMREFLEX_MODELS``, then the packaged models) finds it in every process.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import sys
import tempfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, NoReturn

from armreflex.app.version import __version__
from armreflex.common.distributed import DistributedError
from armreflex.sim.rates import (  # light: no numpy, no simulator
    DEFAULT_DECISION_HZ,
    SUPPORTED_DECISION_HZ,
    RateError,
    check_decision_hz,
)

PLANNERS = (
    "hrl", "apf", "sac-only", "ddpg", "astar-apf", "ompl", "hrl-nointerlock", "hrl-nolstm",
    "hrl-fixed", "astar-attract", "mpc", "mpc-cv", "mpc-oracle", "reflex", "reflex-oracle",
    "reflex-nolstm", "reflex-goal",
)
"""Planner names (``armreflex.sw.episode.PLANNERS``, kept here so ``--help`` needs no import)."""
BACKENDS = ("fixed", "float", "rtl")
INTERLOCKS = ("image", "radii", "ssm")
"""``--interlock`` choices (``armreflex.hw_model.interlock.INTERLOCK_CHOICES``, kept here so
``--help`` needs no numpy)."""

EXIT_OK = 0
"""Success."""
EXIT_MISMATCH = 1
"""A verification mismatch (RTL against hw_model)."""
EXIT_BAD_INPUT = 2
"""Bad input, refused before any work started."""
EXIT_INTERRUPTED = 130
"""Interrupted by SIGINT (128 + 2, the shell's convention)."""

MAX_EPISODES = 100_000
"""Most episodes of one ``eval`` or ``bench`` cell (days of compute; rows stay ~100 MB)."""
MAX_SEED = 2**32 - 1
"""Largest episode seed (an unsigned 32-bit integer, which every RNG below accepts)."""

EXIT_CODES_EPILOG = """exit status:
  0    success
  1    verification mismatch (hw verify: RTL and hw_model disagree)
  2    bad input (an option, file or field refused before any work started)
  130  interrupted (Ctrl-C)"""


class OptionError(ValueError):
    """A refused option value; ``str()`` is one line naming the option and the value."""


def available_cpus() -> int:
    """CPUs this process may run on (its affinity mask, else ``os.cpu_count()``)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not on Linux
        return os.cpu_count() or 1


# --- argument types: each message names the value; argparse adds the option ------


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None


def _non_negative_int(text: str) -> int:
    value = _int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} is negative; give a count >= 0")
    return value


def _episodes(text: str) -> int:
    value = _int(text)
    if not 1 <= value <= MAX_EPISODES:
        raise argparse.ArgumentTypeError(
            f"{value} is {'negative' if value < 0 else 'out of range'}; "
            f"give 1 to {MAX_EPISODES} episodes"
        )
    return value


def _workers(text: str) -> int:
    value = _int(text)
    cap = available_cpus()
    if not 1 <= value <= cap:
        raise argparse.ArgumentTypeError(
            f"{value} is out of range; give 1 to {cap} (the CPUs available here)"
        )
    return value


def _seed(text: str) -> int:
    value = _int(text)
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(
            f"{value} is {'negative' if value < 0 else 'too large'}; give a seed in [0, {MAX_SEED}]"
        )
    return value


def _decision_hz(text: str) -> int:
    try:
        return check_decision_hz(_int(text), "decision rate")
    except RateError as exc:
        raise argparse.ArgumentTypeError(str(exc).partition(": ")[2]) from None


def _check_seed_range(seed: int, episodes: int) -> None:
    last = seed + episodes - 1
    if last > MAX_SEED:
        raise OptionError(
            f"--seed {seed} with --episodes {episodes}: the last episode's seed {last} "
            f"is above {MAX_SEED}"
        )


# --- output paths --------------------------------------------------------------------


def check_writable(option: str, path: str | os.PathLike, *, folder: bool = False) -> None:
    """Refuse an output path that cannot be written, before any work starts.

    The nearest existing folder on the way to ``path`` must be a folder in
    which a file can be created (tried, then removed), and an existing
    target must be of the right kind and writable.

    Parameters
    ----------
    option : str
        The option that named the path (``--json``), for the message.
    path : path-like
        The output file, or the output folder when ``folder``.
    folder : bool
        ``path`` is a folder that will hold the outputs.

    Raises
    ------
    OptionError
        One line naming the option, the path and the reason.
    """
    try:
        reason = _unwritable_reason(Path(path), folder)
    except OSError as e:  # e.g. a folder on the way that cannot be searched
        reason = e.strerror or type(e).__name__
    if reason:
        raise OptionError(f"{option} {path}: {reason}")


def _unwritable_reason(target: Path, folder: bool) -> str | None:
    """Why ``target`` cannot be written, or None when it can."""
    if target.exists():
        if folder and not target.is_dir():
            return "exists and is not a folder"
        if not folder and target.is_dir():
            return "is a folder; give a file name"
        if not folder and not os.access(target, os.W_OK):
            return "the file is not writable"
    probe_dir = target if folder else target.parent
    while not probe_dir.exists():
        probe_dir = probe_dir.parent
    if not probe_dir.is_dir():
        return f"{probe_dir} is not a folder"
    try:
        with tempfile.TemporaryFile(dir=probe_dir):
            pass
    except OSError as e:  # reported without the probe's temporary name
        return f"cannot write in {probe_dir}: {e.strerror or type(e).__name__}"
    return None


@contextlib.contextmanager
def _models_option(args: argparse.Namespace) -> Iterator[None]:
    """Make ``--models DIR`` (on any sub-command that has it) the one models folder.

    For the command's run it is exported as ``$ARMREFLEX_MODELS``, which
    :func:`armreflex.common.files.models_dir` reads in this process and in
    every worker process, so the order stays ``--models``, then the
    environment, then the packaged models. The environment is restored after,
    so an in-process :func:`main` leaves no trace.
    """
    folder = getattr(args, "models", None)
    if folder is None:
        yield
        return
    if not Path(folder).is_dir():
        raise OptionError(f"--models {folder}: no such folder")
    # deferred: the evaluation module loads numpy and the simulator; --help needs neither
    from armreflex.app.evaluate import models_override

    with models_override(folder):
        yield


def _add_models_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--models", default=None, metavar="DIR",
                   help="trained-models folder (default: $ARMREFLEX_MODELS, else the packaged "
                   "models)")


def _add_ray_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                   help="run the episodes as Ray tasks: alone, on a private Ray instance on "
                   "this machine; with ADDRESS (HOST:PORT or 'auto'), on that cluster "
                   "(default: local worker processes)")


def _add_rate_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--decision-hz", type=_decision_hz, default=None, metavar="HZ",
                   help="decision rate of the loop ("
                   + ", ".join(str(hz) for hz in SUPPORTED_DECISION_HZ) + " Hz); the "
                   "joint-step bound (2.5 rad/s x period), the sensor rate and the watchdog "
                   f"deadline follow it (default: the scene's [world] decision_hz, else "
                   f"{DEFAULT_DECISION_HZ})")


def _add_interlock_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--interlock", choices=INTERLOCKS, default="image",
                   help="the interlock the planner's accelerator image runs under: its own "
                   "(image; the shipped images: the fixed radii), the fixed radii, or "
                   "speed-and-separation monitoring (ssm; the scene's [interlock] "
                   "min_closing_speed_mps is its closing-speed floor)")


def _loop_hz(args: argparse.Namespace, scene: str) -> int:
    """``--decision-hz``, else the scene's ``[world] decision_hz``, else 25 Hz."""
    if args.decision_hz is not None:
        return int(args.decision_hz)
    from armreflex.sim.scene import load_scene  # deferred: numpy, for the episode commands

    return load_scene(scene).decision_hz or DEFAULT_DECISION_HZ


def _add_sensor_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sensor-rate-hz", type=float, default=None, metavar="HZ",
                   help="obstacle sensor rate; planners see positions sampled at this rate "
                   "and velocities estimated from them (default: the decision rate)")
    p.add_argument("--sensor-noise-m", type=float, default=0.0, metavar="M",
                   help="Gaussian noise of each sensed position, per axis")
    p.add_argument("--dropout", type=float, default=0.0, metavar="P",
                   help="probability that a sensor sample is lost (the last one is held)")


def _sensor(args: argparse.Namespace, decision_hz: int) -> Any:
    # deferred: the sensor module loads numpy, for the episode commands only
    from armreflex.sim.sensor import SensorConfig, SensorConfigError

    options = {"rate_hz": "--sensor-rate-hz", "noise_m": "--sensor-noise-m",
               "dropout": "--dropout"}
    rate = float(decision_hz) if args.sensor_rate_hz is None else args.sensor_rate_hz
    try:
        return SensorConfig(rate, args.sensor_noise_m, args.dropout)
    except SensorConfigError as exc:
        field = str(exc).split()[1]
        raise OptionError(f"{options.get(field, field)}: {exc}") from None


def _write_output(option: str, path: str, write: Callable[[str], Any]) -> None:
    """Run ``write(path)``, reporting a failure by the option and path (never a temp name)."""
    try:
        write(path)
    except OSError as e:
        raise OptionError(f"{option} {path}: cannot write: {e.strerror or e}") from None


# --- handlers ----------------------------------------------------------------------


def _cmd_scenes(args: argparse.Namespace) -> int:
    # deferred: the scene module loads numpy
    from armreflex.sim.scene import list_scenes, load_scene

    for name in list_scenes():
        scene = load_scene(name)
        lo, hi = scene.dynamic_count
        dyn = str(lo) if lo == hi else f"{lo}-{hi}"
        print(f"{name:<10} {len(scene.static)} static + {dyn} dynamic   {scene.description}")
    return EXIT_OK


def _cmd_eval(args: argparse.Namespace) -> int:
    _check_seed_range(args.seed, args.episodes)
    if args.json:
        check_writable("--json", args.json)
    decision_hz = _loop_hz(args, args.scene)
    sensor = _sensor(args, decision_hz)
    # deferred: the evaluation loads the simulator and the planners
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
        ray_address=args.ray,
        realtime=args.realtime,
        sensor=sensor,
        decision_hz=decision_hz,
        interlock=args.interlock,
    )
    print(format_table({args.planner: summary}, title=f"{args.planner} on {args.scene}"))
    if args.json:
        _write_output("--json", args.json, lambda p: write_json(p, summary))
        print(f"wrote {args.json}")
    return EXIT_OK


def _cmd_demo(args: argparse.Namespace) -> int:
    check_writable("--out", args.out, folder=True)
    # deferred: the demo loads the simulator, the planners and the renderer
    from armreflex.app.demo import run_demo

    return run_demo(
        scene=args.scene, seed=args.seed, planner=args.planner, backend=args.backend, out=args.out,
        compare=args.compare, decision_hz=args.decision_hz, interlock=args.interlock,
    )


def _cmd_bench(args: argparse.Namespace) -> int:
    _check_seed_range(args.seed, max(args.episodes, args.target_episodes))
    check_writable("--out", args.out, folder=True)
    # deferred: the bench loads the simulator and the planners
    from armreflex.app.bench import main as bench_main

    return bench_main(args)


def _cmd_quantize(args: argparse.Namespace) -> int:
    if not Path(args.model).is_file():
        raise OptionError(f"model {args.model}: no such file")
    check_writable("--out", args.out)
    # deferred: quantisation loads torch and SB3 (the training extras)
    from armreflex.training.quantize import main as quantize_main

    return quantize_main(args)


# --- the parser ---------------------------------------------------------------------


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Shows each option's default (unless its help already does) and keeps the epilog's lines."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if (
            "default" in text
            or action.default in (None, argparse.SUPPRESS)
            or isinstance(action.default, bool)
        ):
            return text
        return super()._get_help_string(action)


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one ``error:`` line on stderr (exit status 2).

    Sub-parsers made with ``add_subparsers().add_parser`` are of this class too,
    with :class:`HelpFormatter` and the exit-status epilog, including the
    ``train`` and ``hw`` commands registered by other modules.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        kwargs.setdefault("epilog", EXIT_CODES_EPILOG)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        """Print ``error: PROG: MESSAGE (see PROG --help)`` on stderr and exit with 2."""
        self.exit(EXIT_BAD_INPUT, f"error: {self.prog}: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """Build the ``armreflex`` argument parser with every sub-command."""
    parser = Parser(
        prog="armreflex",
        description="Hierarchical RL (PPO + SAC) for a UR5 among moving obstacles,\n"
        "with an FPGA accelerator for the local layer.",
    )
    parser.add_argument("--version", action="version", version=f"armreflex {__version__}",
                        help="print the version and exit")
    parser.add_argument("-v", "--verbose", action="store_true",
                        help="debug logging, and full tracebacks on errors")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_demo_parser(sub)
    p = sub.add_parser("scenes", help="list the shipped scenes")
    p.set_defaults(func=_cmd_scenes)
    _add_eval_parser(sub)
    _add_bench_parser(sub)
    _add_quantize_parser(sub)
    _add_module_parsers(sub)
    return parser


def _add_demo_parser(sub: Any) -> None:
    p = sub.add_parser("demo", help="the floor beside a planner on one hard seed: GIF and PNGs")
    p.add_argument("--scene", default="dynamic-fast", help="scene name or TOML path")
    p.add_argument("--seed", type=_seed, default=2241,
                   help="episode seed, the same for both panels (the showcase: armreflex.app.demo)")
    p.add_argument("--planner", choices=PLANNERS, default=None,
                   help="planner (default: hrl; at a --decision-hz hrl was not trained at, the "
                   "floor at 25 Hz beside the floor at that rate); a missing model is an "
                   "error, never a silent switch")
    p.add_argument("--backend", choices=BACKENDS, default="fixed",
                   help="accelerator backend of the learned local layer")
    _add_rate_option(p)
    _add_interlock_option(p)
    p.add_argument("--compare", action=argparse.BooleanOptionalAction, default=True,
                   help="run the prior-only floor (apf) on the same seed in a panel beside it "
                        "(default: True; --no-compare: the planner alone)")
    p.add_argument("--out", default="out",
                   help="output folder for demo.gif, demo.png and path_<planner>.png")
    _add_models_option(p)
    p.set_defaults(func=_cmd_demo)


def _add_eval_parser(sub: Any) -> None:
    p = sub.add_parser("eval", help="aggregate metrics over seeded episodes")
    p.add_argument("--planner", choices=PLANNERS, required=True, help="planner to evaluate")
    p.add_argument("--scene", required=True, help="scene name or TOML path")
    p.add_argument("--episodes", type=_episodes, default=20,
                   help=f"number of episodes (at most {MAX_EPISODES})")
    p.add_argument("--seed", type=_seed, default=0,
                   help="first episode seed; episode i uses seed + i")
    p.add_argument("--backend", choices=BACKENDS, default="fixed",
                   help="accelerator backend for learned planners (default: fixed, the "
                        "integer model the bench and the accelerator run)")
    p.add_argument("--workers", type=_workers, default=1,
                   help=f"worker processes (at most {available_cpus()}, the CPUs available; "
                   "never more than episodes)")
    p.add_argument("--json", default=None,
                   help="write the aggregate and per-episode metrics to this JSON file")
    _add_ray_option(p)
    _add_rate_option(p)
    _add_interlock_option(p)
    _add_sensor_options(p)
    p.add_argument("--realtime", action="store_true",
                   help="hold decisions that miss their wall-clock deadline (the decision "
                   "period), as on a robot (default: count late decisions, never hold, so the "
                   "rows do not depend on the machine's load)")
    p.add_argument("--no-progress", "--quiet", dest="quiet", action="store_true",
                   help="no progress bar (as `armreflex train --no-progress`)")
    _add_models_option(p)
    p.set_defaults(func=_cmd_eval)


def _add_bench_parser(sub: Any) -> None:
    p = sub.add_parser("bench", help="reproduce the paper's experiments under reports/")
    p.add_argument("--episodes", type=_episodes, default=20,
                   help=f"episodes per table cell (at most {MAX_EPISODES})")
    p.add_argument("--seed", type=_seed, default=1000,
                   help="first episode seed of every cell; episode i uses seed + i")
    p.add_argument("--workers", type=_workers, default=1,
                   help=f"worker processes (at most {available_cpus()}, the CPUs available)")
    p.add_argument("--out", default="reports", help="output folder for bench.md, bench.json, plots")
    p.add_argument("--only", default=None,
                   help="comma-separated table names to run (default: all)")
    p.add_argument("--target-episodes", type=_non_negative_int, default=0,
                   help="episodes of the headline cells (the floor and HRL on the headline scenes) "
                   "(default: 0, meaning --episodes)")
    p.add_argument("--fresh", action="store_true", help="ignore cached cells under OUT/cells")
    _add_rate_option(p)
    _add_interlock_option(p)
    p.add_argument("--prune", action="store_true",
                   help="after a full run, delete the cached blocks under OUT/cells it did not "
                   "use (old code or models, other episode counts)")
    _add_models_option(p)
    _add_ray_option(p)
    p.set_defaults(func=_cmd_bench)


def _add_quantize_parser(sub: Any) -> None:
    p = sub.add_parser("quantize", help="turn a trained SAC actor into an accelerator image")
    p.add_argument("model", help="SB3 SAC .zip")
    p.add_argument("--out", required=True, help="accelerator image (.npz)")
    p.add_argument("--episodes", type=_non_negative_int, default=20,
                   help="closed-loop episodes for the float-vs-fixed comparison")
    p.add_argument("--calibration-episodes", type=_non_negative_int, default=None,
                   metavar="N", help="kinematic episodes whose observations set the formats "
                   "(default: --episodes; at least 6); the image depends on them, the "
                   "closed-loop check does not")
    p.add_argument("--seed", type=_seed, default=0, help="calibration and episode seed")
    p.set_defaults(func=_cmd_quantize)


def _add_module_parsers(sub: Any) -> None:
    """The commands other modules register: ``train`` and ``hw`` (optional extras), ``report``.

    A missing extra drops its command, which then says so when used.
    """
    try:
        # deferred: the training extras (torch, SB3) are optional
        from armreflex.training.cli import add_train_parser
    except ImportError:
        add_train_parser = None
    if add_train_parser is not None:
        add_train_parser(sub)
    try:
        # deferred: the hw extras (Amaranth, the YoWASP flow) are optional
        from armreflex.app.hw_cli import add_hw_parser
    except ImportError:
        add_hw_parser = None
    if add_hw_parser is not None:
        add_hw_parser(sub)
    # deferred: light (no simulator), imported with the other commands' modules
    from armreflex.app.report.commands import add_report_parser

    add_report_parser(sub)
    _add_headroom_parser(sub)


def _add_headroom_parser(sub: Any) -> None:
    p = sub.add_parser("headroom", help="evaluate a planner (default the privileged mpc-oracle) "
                       "and classify each failure by replaying it: struck while stopped, no "
                       "escape within the joint-speed limit, or the planner's failure")
    p.add_argument("--planner", choices=PLANNERS, default="mpc-oracle")
    p.add_argument("--scene", required=True, help="scene name or TOML path")
    p.add_argument("--episodes", type=_episodes, default=20)
    p.add_argument("--seed", type=_seed, default=1000, help="first episode seed")
    _add_rate_option(p)
    p.add_argument("--workers", type=_workers, default=1,
                   help="processes for the evaluation (the replays run in this one)")
    p.add_argument("--json", default=None, help="also write the report here (atomically)")
    p.set_defaults(func=_cmd_headroom)


def _cmd_headroom(args: argparse.Namespace) -> int:
    _check_seed_range(args.seed, args.episodes)
    if args.json:
        check_writable("--json", args.json)
    decision_hz = _loop_hz(args, args.scene)
    # deferred: the classifier loads the simulator and the planners
    from armreflex.app.headroom import format_cases, headroom
    from armreflex.common.files import write_json

    report = headroom(args.planner, args.scene, args.episodes, args.seed, decision_hz,
                      args.workers)
    print(format_cases(report))
    if args.json:
        _write_output("--json", args.json, lambda p: write_json(p, report))
        print(f"wrote {args.json}")
    return EXIT_OK


def _one_line(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.strerror:
        return f"{exc.filename}: {exc.strerror}" if exc.filename else exc.strerror
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``armreflex`` console script.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments without the program name (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status (see the module docstring). A bad option exits with 2
        through :class:`SystemExit`, as argparse does; ``--help`` and
        ``--version`` exit with 0.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        with _models_option(args):
            return int(args.func(args) or EXIT_OK)
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (ValueError, OSError, KeyError, DistributedError) as exc:
        if args.verbose:
            raise
        print(f"error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
