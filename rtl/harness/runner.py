"""Run the exported Verilog on Icarus through cocotb and compare with hw_model.

One Icarus build per distinct Verilog text is cached under ``build_root``
(by default the user cache, ``armreflex.common.files.cache_dir("cosim")``);
a run feeds a whole vector set through one simulation. The testbench is
:mod:`armreflex.rtl.harness.batch_bench`; requests are framed by
:mod:`armreflex.hw_model.codec`, and every decision has a cycle budget
(:func:`timeout_cycles`) after which the testbench fails with a message.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import logging
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from armreflex.common.files import cache_dir, write_atomic
from armreflex.hw_model.image import AcceleratorImage
from armreflex.rtl.flow.export import TOP_NAME, verilog_text
from armreflex.rtl.gateware import schedule as sch
from armreflex.rtl.gateware.top import accelerator_latency
from armreflex.rtl.harness import vectors as vecs

log = logging.getLogger(__name__)
TIMESCALE = ("1ns", "1ps")


def default_build_root() -> Path:
    """Where Icarus builds are cached: ``cache_dir("cosim")``."""
    return cache_dir("cosim")


def timeout_cycles(image: AcceleratorImage, lanes: int) -> int:
    """Cycle budget of one decision in the testbenches: 20× the stall-free latency."""
    return 20 * accelerator_latency(image, lanes) + 1000


def failure_reason(log_file: Path) -> str:
    """The last error-like line of a simulator log (one line)."""
    text = log_file.read_text(errors="replace") if log_file.exists() else ""
    keys = ("Error", "error", "FAIL")
    lines = [ln.strip() for ln in text.splitlines() if any(k in ln for k in keys)]
    if text:
        log.error("co-simulation log tail:\n%s", text[-3000:])
    return lines[-1] if lines else "see the simulator log"


class CosimError(RuntimeError):
    """The simulator could not be built or run."""


@dataclass
class CosimResult:
    """Outputs of one co-simulation and their comparison with hw_model.

    Parameters
    ----------
    compared : int
        Decisions compared.
    mismatched : int
        Decisions with any differing action word, status or min_d2.
    cycles : ndarray
        ``cycles`` register after every decision.
    resets : int
        Resets the testbench asserted in the middle of a decision.
    latency : int
        The top's ``latency`` property.
    got, want : dict of ndarray
        DUT outputs and hw_model outputs.
    """

    compared: int
    mismatched: int
    cycles: np.ndarray
    latency: int
    resets: int
    got: dict = field(repr=False)
    want: dict = field(repr=False)


def build(image: AcceleratorImage, lanes: int, build_root: Path | None = None) -> Path:
    """Export Verilog and compile it with Icarus once per distinct Verilog text.

    The cache key is the SHA-256 of the generated Verilog itself, so a stale
    build can never be reused.

    Parameters
    ----------
    image : AcceleratorImage
        The actor built into the memories.
    lanes : int
        MAC lanes.
    build_root : Path, optional
        Cache folder (default :func:`default_build_root`).

    Returns
    -------
    Path
        The build directory.
    """
    return build_verilog(verilog_text(image, lanes, for_icarus=True), TOP_NAME,
                         f"{TOP_NAME}_{lanes}", build_root)


def build_verilog(text: str, top: str, prefix: str, build_root: Path | None = None) -> Path:
    """Compile a Verilog text with Icarus once per distinct text (the cosim builds' one cache).

    The build folder is ``<root>/<prefix>_<sha256 of the text>``; a lock file
    beside it makes parallel workers that need the same build wait for one
    compile.

    Parameters
    ----------
    text : str
        The whole Verilog source.
    top : str
        Its top-level module.
    prefix : str
        Start of the folder name (the top and the lane count).
    build_root : Path, optional
        Cache folder (default :func:`default_build_root`).

    Returns
    -------
    Path
        The build directory, holding ``sim.vvp``.
    """
    from cocotb_tools.runner import get_runner

    if shutil.which("iverilog") is None:
        raise CosimError("Icarus Verilog (iverilog) is not installed: apt-get install iverilog")
    key = hashlib.sha256(text.encode()).hexdigest()[:16]
    root = (default_build_root() if build_root is None else Path(build_root)).resolve()
    bdir = root / f"{prefix}_{key}"
    if (bdir / "sim.vvp").exists():
        return bdir
    bdir.mkdir(parents=True, exist_ok=True)
    with open(root / f"{bdir.name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (bdir / "sim.vvp").exists():
            vfile = write_atomic(bdir / f"{top}.v", text)
            get_runner("icarus").build(sources=[vfile], hdl_toplevel=top, build_dir=bdir,
                                       timescale=TIMESCALE, always=True,
                                       log_file=bdir / "build.log")
    return bdir


def run(
    image: AcceleratorImage,
    lanes: int,
    vec: dict[str, np.ndarray],
    *,
    seed: int = 0,
    backpressure: bool = True,
    resets: int = 0,
    reload_image: AcceleratorImage | None = None,
    reload_at: int | None = None,
    build_root: Path | None = None,
) -> CosimResult:
    """Co-simulate a vector set and compare every output with hw_model.

    Parameters
    ----------
    image : AcceleratorImage
        Built into the memories.
    lanes : int
        MAC lanes.
    vec : dict of ndarray
        From :func:`armreflex.rtl.harness.vectors.random_vectors` (or recorded).
    seed : int
        Testbench RNG seed (backpressure, reset points).
    backpressure : bool
        Random valid/ready gaps on all three streams.
    resets : int
        Number of decisions interrupted by a reset at a random cycle (then re-run).
    reload_image : AcceleratorImage, optional
        Loaded through the write port before decision ``reload_at``; later
        decisions are checked against it.
    reload_at : int, optional
        Decision index of the reload.
    build_root : Path, optional
        Cache of Icarus builds (default :func:`default_build_root`).

    Returns
    -------
    CosimResult
    """
    from cocotb_tools.runner import get_runner

    n = len(vec["obs"])
    want, extra = _expected(image, lanes, vec, reload_image, reload_at)
    bdir = build(image, lanes, build_root)
    latency = accelerator_latency(image, lanes)
    rng = np.random.default_rng(seed)
    reset_at = np.sort(rng.choice(n, size=min(resets, n), replace=False)) if resets else []
    geo = vecs.geometry(image, vec)
    inputs = {"obs": vec["obs"], "geo": geo,
              "reset_at": np.asarray(reset_at, dtype=np.int64), **extra}
    meta = {"seed": int(seed), "backpressure": bool(backpressure),
            "act_dim": image.act_dim, "latency": int(latency),
            "timeout_cycles": timeout_cycles(image, lanes)}
    got = _simulate(get_runner("icarus"), bdir, inputs, meta)
    bad = np.any(got["action"] != want["action"], axis=1)
    bad |= got["status"] != want["status"]
    bad |= got["min_d2"] != want["min_d2"]
    resets_done = int(got.pop("resets_done", 0))
    return CosimResult(n, int(bad.sum()), got["cycles"], int(latency), resets_done, got, want)


def _expected(image: AcceleratorImage, lanes: int, vec: dict[str, np.ndarray],
              reload_image: AcceleratorImage | None, reload_at: int | None
              ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """hw_model's outputs for ``vec``, and the testbench's reload inputs.

    With ``reload_image`` the decisions from ``reload_at`` (default: the
    middle) on expect its outputs, and the extra inputs hold that index and
    the configuration writes that load it.

    Raises
    ------
    ValueError
        ``reload_image`` cannot be loaded into ``image``'s hardware.
    """
    want = vecs.expected(image, vec)
    extra: dict[str, np.ndarray] = {}
    if reload_image is not None:
        if not sch.reload_compatible(image, reload_image):
            raise ValueError("reload image differs in shapes, formats, LUT or interlock")
        at = len(vec["obs"]) // 2 if reload_at is None else reload_at
        w2 = vecs.expected(reload_image, vec)
        for k in want:
            want[k][at:] = w2[k][at:]
        cw = np.array(sch.config_writes(reload_image, lanes), dtype=np.int64).reshape(-1, 2)
        extra = {"reload_at": np.array(at), "cfg_writes": cw}
    return want, extra


def _simulate(runner, bdir: Path, inputs: dict[str, np.ndarray], meta: dict
              ) -> dict[str, np.ndarray]:
    """Run the batch testbench on the build in ``bdir`` and read back what it recorded.

    Parameters
    ----------
    runner : cocotb_tools runner
        Icarus's.
    bdir : Path
        The build (:func:`build`).
    inputs : dict of ndarray
        The testbench's input arrays.
    meta : dict
        Its settings (seed, backpressure, sizes, latency, timeout).

    Raises
    ------
    CosimError
        The testbench wrote no results (the simulator log's reason).
    """
    with tempfile.TemporaryDirectory(dir=bdir) as td:
        inp, outp = Path(td) / "in.npz", Path(td) / "out.npz"
        np.savez(inp, **inputs)
        env = {"ARMREFLEX_COSIM_IN": str(inp), "ARMREFLEX_COSIM_OUT": str(outp),
               "ARMREFLEX_COSIM_META": json.dumps(meta)}
        try:
            runner.test(test_module="armreflex.rtl.harness.batch_bench", hdl_toplevel=TOP_NAME,
                        hdl_toplevel_lang="verilog", build_dir=bdir, test_dir=td, extra_env=env,
                        timescale=TIMESCALE, log_file=Path(td) / "sim.log")
        except SystemExit:  # cocotb_tools reports a failed testbench this way
            pass
        if not outp.exists():
            reason = failure_reason(Path(td) / "sim.log")
            raise CosimError(f"co-simulation produced no results ({reason})")
        with np.load(outp, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}


def clean(build_root: Path | None = None) -> None:
    """Remove cached builds."""
    root = default_build_root() if build_root is None else Path(build_root)
    if root.exists():
        shutil.rmtree(root)


__all__ = ["CosimError", "CosimResult", "build", "clean", "default_build_root", "run",
           "timeout_cycles"]
