"""``armreflex hw …``: export the accelerator's Verilog, co-simulate it, report synthesis.

Register with :func:`add_hw_parser`; every subcommand sets ``func`` (returns
an exit code: 0 success, 1 ``hw verify`` found mismatches, 2 bad input or a
tool failure, with a one-line message). Without ``--image`` the commands use
``models/local_sac_image.npz`` when it exists, else a seeded random image of
the shipped shape, and say which. ``--interlock ssm`` (or ``radii``) runs the
image's actor under that interlock instead of its own (SSM: the shipped SSM
settings with the arm's sphere radii); an image whose interlock checks less
than the shipped one is refused unless ``--allow-weak-interlock`` asks for it.
``hw build`` places one nextpnr seed by default (the report's packed seed,
``board.DEFAULT_BUILD_SEED``), ``hw report`` three (``board.DEFAULT_SEEDS``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from armreflex.common.files import models_dir, write_atomic, write_json
from armreflex.hw_model.image import AcceleratorImage, ImageError, load_image, random_image
from armreflex.hw_model.interlock import INTERLOCK_CHOICES, image_under
from armreflex.rtl.gateware.schedule import DEFAULT_LANES
from armreflex.rtl.harness import vectors
from armreflex.sim.kinematics import SPHERE_RADII_M
from armreflex.sw.observation import OBS_DIM, OBS_LAYOUT_VERSION

SHIPPED_IMAGE = "local_sac_image.npz"
SHIPPED_HIDDEN = (64, 64)
RANDOM_SEED = 0
DEFAULT_REPORT_OUT = "reports/hw"
"""Where ``hw report`` writes unless ``--out`` says otherwise."""




def default_image(path: str | None, interlock: str = "image",
                  allow_weak_interlock: bool = False) -> tuple[AcceleratorImage, str]:
    """The image named by ``--image``, else the shipped one, else a seeded random one.

    Parameters
    ----------
    path : str or None
        ``--image``.
    interlock : str
        ``"image"`` (its own), ``"radii"`` or ``"ssm"`` (:func:`with_mode`).
    allow_weak_interlock : bool
        Load an image whose interlock checks less than the shipped one.

    Returns
    -------
    (AcceleratorImage, str)
        The image and a one-line note of where it came from.
    """
    if path:
        img = load_image(path, allow_weak_interlock=allow_weak_interlock)
        img, how = with_mode(img, interlock)
        return img, f"image {path}{how}{_layout_note(img)}"
    shipped = models_dir() / SHIPPED_IMAGE
    if shipped.exists():
        img, how = with_mode(load_image(shipped, allow_weak_interlock=allow_weak_interlock),
                             interlock)
        return img, f"shipped image {_shown(shipped)}{how}{_layout_note(img)}"
    img, how = with_mode(random_image(OBS_DIM, SHIPPED_HIDDEN, RANDOM_SEED,
                                      obs_layout_version=OBS_LAYOUT_VERSION), interlock)
    note = (f"no {shipped}: seeded random image "
            f"{OBS_DIM}-{'-'.join(map(str, SHIPPED_HIDDEN))}-6 (seed {RANDOM_SEED}){how}")
    return img, note


def with_mode(img: AcceleratorImage, interlock: str) -> tuple[AcceleratorImage, str]:
    """``img`` under the interlock ``--interlock`` asks for, and a note (empty if unchanged).

    ``"ssm"`` gives an image of another mode the shipped SSM settings
    (:func:`armreflex.hw_model.interlock.shipped_config`, the one construction
    the planners use too) with the arm's sphere radii and the image's counts and
    slow factor; ``"radii"`` the shipped radii.
    """
    return image_under(img, interlock, sphere_radii_m=tuple(float(r) for r in SPHERE_RADII_M))


def _shown(path: Path) -> str:
    """``path`` relative to the working directory when it lies under it (reports stay portable)."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def _layout_note(img: AcceleratorImage) -> str:
    """A note when the image was built for another observation layout than this encoder's.

    The hardware's equivalence does not depend on it, so the hw commands go on;
    the backends refuse such an image.
    """
    if img.obs_layout_version == OBS_LAYOUT_VERSION:
        return ""
    return (f" (observation layout v{img.obs_layout_version}, not this encoder's "
            f"v{OBS_LAYOUT_VERSION}: the backends would refuse it)")


def _image_of(args: argparse.Namespace) -> tuple[AcceleratorImage, str]:
    """The command's image (:func:`default_image`), checked against ``--lanes``."""
    img, note = default_image(args.image, args.interlock, args.allow_weak_interlock)
    if img.ssm is not None and args.lanes > MAX_LANES - 1:
        raise ValueError(f"--lanes {args.lanes}: with SSM the interlock takes four of the 28 "
                         f"MULT18, so at most {MAX_LANES - 1} lanes")
    return img, note


def _export(args: argparse.Namespace) -> int:
    # deferred: Amaranth (the export elaborates the gateware)
    from armreflex.rtl.flow.export import export_verilog

    img, note = _image_of(args)
    print(f"using {note}")
    path = export_verilog(img, args.out, lanes=args.lanes)
    print(f"wrote {path} ({args.lanes} lanes, actor {'-'.join(map(str, img.layer_sizes))})")
    return 0


def _verify(args: argparse.Namespace) -> int:
    # deferred: Amaranth and cocotb (the co-simulation runner)
    from armreflex.rtl.harness import runner as cosim

    img, note = _image_of(args)
    print(f"using {note}")
    print(f"interlock: {img.interlock.summary()}")
    vec = vectors.random_vectors(img, args.vectors, args.seed)
    print(f"interlock threshold coverage: {vectors.threshold_coverage(img, vec):.1%} of vectors "
          "have a pair at a threshold -1/0/+1")
    res = cosim.run(img, args.lanes, vec, seed=args.seed, backpressure=not args.no_backpressure,
                    resets=min(2, args.vectors // 50))
    print(f"compared {res.compared} vectors, mismatched {res.mismatched} "
          f"(lanes {args.lanes}, latency {res.latency} cycles, "
          f"mean cycles {res.cycles.mean():.1f} with stalls)")
    return 0 if res.mismatched == 0 else 1


def _report(args: argparse.Namespace) -> int:
    # deferred: Amaranth and the YoWASP flow (synthesis, place and route)
    from armreflex.rtl.flow import board, synth

    img, note = _image_of(args)
    print(f"using {note}")
    out = Path(args.out)
    seeds, clk = _board_args(args)
    command = (f"armreflex hw report --board {args.board} --lanes {args.lanes} --seeds "
               f"{' '.join(map(str, seeds))} --sys-clk-mhz {clk / 1e6:g}"
               + (f" --interlock {args.interlock}" if args.interlock != "image" else "")
               + (f" --image {args.image}" if args.image else "")
               + (f" --out {args.out}" if args.out != DEFAULT_REPORT_OUT else ""))
    print(f"placing and routing {args.board} in context: {args.lanes} lanes, nextpnr seeds "
          f"{' '.join(map(str, seeds))} (cached with `hw build`; minutes per seed)...",
          flush=True)
    rep, _ = board.place_and_route(args.board, img, args.lanes, seeds, sys_clk_hz=clk)
    rep["image"] = note
    md = board.markdown_report(rep, command=command)
    write_atomic(out / "report.md", md)
    write_json(out / "report.json", rep)
    print(md)
    print(f"wrote {out / 'report.md'} and {out / 'report.json'}")
    if args.baseline:
        print("synthesising the drift-test configuration for the baseline...", flush=True)
        drift = synth.synthesize(synth.drift_image(), synth.DRIFT_LANES)
        base = {"tolerance_note": "tests/test_hw_synth.py: resources ±15 %, Fmax ±20 % "
                                  "(drift); exact structure keys, cells ±15 % (shipped)",
                "drift": synth.result_dict(drift),
                "shipped": {"image": note, **synth.structure(img, args.lanes)},
                "board": {k: rep[k] for k in ("board", "lanes", "layer_sizes", "sys_clk_mhz",
                                              "fmax_mhz", "fmax_mhz_median", "resources",
                                              "cycles")}}
        path = out / "synth_baseline.json"
        write_json(path, base)
        print(f"wrote {path}")
    return 0


MAX_LANES = 25
"""Cap on MAC lanes: each takes a MULT18, the LFE5U-25F has 28 and the interlock needs three
(four with SSM: 24 lanes at most then)."""
MAX_VECTORS = 100_000
"""Cap on co-simulation vectors (about an hour of Icarus)."""
BOARDS = ("ulx3s-25f",)


def _lanes(text: str) -> int:
    return _bounded_int(text, 1, MAX_LANES, "the LFE5U-25F has 28 MULT18 and the interlock "
                        "needs three")


def _seed(text: str) -> int:
    return _bounded_int(text, 0, 1 << 31, "a nextpnr seed")


def _interlock_options(p: argparse.ArgumentParser) -> None:
    """``--interlock`` and ``--allow-weak-interlock`` (every hw command)."""
    p.add_argument("--interlock", choices=INTERLOCK_CHOICES, default="image",
                   help="run the actor under its own interlock (default), the shipped fixed "
                        "radii, or speed-and-separation monitoring")
    p.add_argument("--allow-weak-interlock", action="store_true",
                   help="load an image whose interlock checks less than the shipped one "
                        "(an ablation)")


def _vectors(text: str) -> int:
    return _bounded_int(text, 1, MAX_VECTORS, "about an hour of Icarus")


def _bounded_int(text: str, lo: int, hi: int, why: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if not lo <= value <= hi:
        raise argparse.ArgumentTypeError(f"{value} is outside {lo}..{hi} ({why})")
    return value


def _build(args: argparse.Namespace) -> int:
    # deferred: Amaranth and the YoWASP flow (synthesis, place and route)
    from armreflex.rtl.flow import board

    img, note = _image_of(args)
    print(f"using {note}")
    seeds, clk = _board_args(args, build=True)
    print(f"building {args.board}: {args.lanes} lanes at {clk / 1e6:g} MHz, nextpnr seeds "
          f"{' '.join(map(str, seeds))} (synthesis and each seed take minutes)...",
          flush=True)
    rep = board.build_board(args.board, Path(args.out), img, args.lanes, seeds,
                            sys_clk_hz=clk)
    print(board.markdown_report(rep))
    print(f"wrote {Path(args.out) / rep['bitstream']}, board_report.json and board_report.md "
          f"in {args.out}")
    return 0


def _board_options(p: argparse.ArgumentParser, board_required: bool = False) -> None:
    """The ``--board``, ``--lanes``, ``--seeds`` and ``--sys-clk-mhz`` options.

    The seed and clock defaults are the flow's (``board.DEFAULT_SEEDS``,
    ``board_top.DEFAULT_SYS_CLK_HZ``), resolved by :func:`_board_args` so that
    the CLI does not import Amaranth before a hardware command runs.
    """
    p.add_argument("--board", required=board_required, default=BOARDS[0], choices=BOARDS,
                   help="the board" + ("" if board_required else f" (default {BOARDS[0]})"))
    p.add_argument("--lanes", type=_lanes, default=DEFAULT_LANES,
                   help=f"MAC lanes, 1..{MAX_LANES} (default {DEFAULT_LANES})")
    p.add_argument("--seeds", type=_seed, nargs="+", default=None,
                   help="nextpnr seeds, placed side by side on the cores; Fmax is reported as "
                        "min/median/max (default: " + ("one, the shipped report's packed seed "
                        "3)" if board_required else "1 2 3)"))
    p.add_argument("--sys-clk-mhz", type=float, default=None,
                   help="system clock made by the PLL from 25 MHz, exact dividers only "
                        "(default: the board top's, 81.25)")


def _board_args(args: argparse.Namespace, build: bool = False) -> tuple[list[int], float]:
    """The nextpnr seeds and the system clock in Hz, the flow's defaults filled in.

    ``hw build`` places one seed by default (``board.DEFAULT_BUILD_SEED``, the
    shipped report's packed seed): one placement makes a bitstream. ``hw
    report`` places ``board.DEFAULT_SEEDS`` for the median.
    """
    # deferred: Amaranth (the flow's defaults live beside the gateware)
    from armreflex.rtl.flow.board import DEFAULT_BUILD_SEED, DEFAULT_SEEDS
    from armreflex.rtl.gateware.board_top import DEFAULT_SYS_CLK_HZ

    default = [DEFAULT_BUILD_SEED] if build else list(DEFAULT_SEEDS)
    seeds = list(dict.fromkeys(args.seeds)) if args.seeds else default
    clk = args.sys_clk_mhz * 1e6 if args.sys_clk_mhz else DEFAULT_SYS_CLK_HZ
    return seeds, clk


def _guard(func):
    def run(args: argparse.Namespace) -> int:
        # deferred: Amaranth (the flow's and the runner's error types live beside it)
        from armreflex.rtl.flow.synth import SynthError
        from armreflex.rtl.harness.runner import CosimError

        try:
            return func(args)
        except (ImageError, ValueError, CosimError, SynthError, OSError) as exc:
            print(f"error: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}",
                  file=sys.stderr)
            return 2

    return run


def add_hw_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``hw export``, ``hw verify``, ``hw report`` and ``hw build``.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        From the main parser's ``add_subparsers()``.

    Returns
    -------
    argparse.ArgumentParser
        The ``hw`` parser.
    """
    hw = subparsers.add_parser("hw", help="FPGA accelerator: export, verify, report")
    sub = hw.add_subparsers(dest="hw_command", required=True)

    p = sub.add_parser("export", help="write the accelerator's Verilog for an image")
    p.add_argument("image", help="accelerator image (.npz)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--lanes", type=_lanes, default=DEFAULT_LANES,
                   help=f"MAC lanes, 1..{MAX_LANES} (default {DEFAULT_LANES})")
    _interlock_options(p)
    p.set_defaults(func=_guard(_export))

    p = sub.add_parser("verify", help="co-simulate on Icarus and compare bit for bit")
    p.add_argument("--vectors", type=_vectors, default=1000,
                   help=f"random vectors, 1..{MAX_VECTORS} (default 1000)")
    p.add_argument("--seed", type=int, default=0, help="vector and stall seed")
    p.add_argument("--image", default=None, help="image (default: shipped or seeded random)")
    p.add_argument("--lanes", type=_lanes, default=DEFAULT_LANES,
                   help=f"MAC lanes, 1..{MAX_LANES} (default {DEFAULT_LANES})")
    p.add_argument("--no-backpressure", action="store_true", help="no random stalls")
    _interlock_options(p)
    p.set_defaults(func=_guard(_verify))

    p = sub.add_parser("report", help="in-context synthesis + timing report over nextpnr "
                                      "seeds (Markdown and JSON), no bitstream")
    p.add_argument("--image", default=None, help="image (default: shipped or seeded random)")
    p.add_argument("--out", default=DEFAULT_REPORT_OUT,
                   help=f"output folder (default {DEFAULT_REPORT_OUT})")
    _board_options(p)
    p.add_argument("--baseline", action="store_true",
                   help="also rewrite synth_baseline.json (the drift tests' reference)")
    _interlock_options(p)
    p.set_defaults(func=_guard(_report))

    p = sub.add_parser("build", help="bitstream for a board with the SPI host link, "
                                     "utilisation and timing report")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--image", default=None, help="image (default: shipped or seeded random)")
    _board_options(p, board_required=True)
    _interlock_options(p)
    p.set_defaults(func=_guard(_build))
    return hw


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry point (``python -m armreflex.app.hw_cli hw …``)."""
    parser = argparse.ArgumentParser(prog="armreflex")
    add_hw_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    raise SystemExit(main())
