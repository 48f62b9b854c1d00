"""Decisions through the SPI host link, co-simulated on Icarus and compared with hw_model.

Two halves:

* host side, :func:`run_link`: exports :class:`~armreflex.rtl.gateware.board_top.SpiAccelerator`
  (SPI slave + host link + accelerator; no PLL or IO buffers), builds it once
  per distinct Verilog text, runs the testbench and compares every decision's
  action words, status and min_d2 with :func:`armreflex.rtl.harness.vectors.expected`;
* cocotb side, :func:`link_decisions`: an SPI mode-0 master of its own
  (bit-banged with ``Timer``; SCLK asynchronous to the system clock) sends
  each decision as one WRITE_REQUEST transaction, polls READ_STATUS until
  ``done`` and reads the result with READ_RESULT. Every poll loop and the
  whole test have a timeout that fails with a message.
"""

from __future__ import annotations

import json
import os
import re
import tempfile
from pathlib import Path

import cocotb
import numpy as np
from amaranth.back import verilog
from armreflex.hw_model import codec
from armreflex.hw_model.image import AcceleratorImage
from armreflex.rtl.flow.export import _KICK
from armreflex.rtl.gateware.board_top import SpiAccelerator
from armreflex.rtl.gateware.host_link import (
    Command,
    Flag,
    parse_result,
    request_frame,
    response_bytes,
)
from armreflex.rtl.gateware.top import accelerator_latency
from armreflex.rtl.harness import vectors as vecs
from armreflex.rtl.harness.dut import PERIOD_NS, RESET_CYCLES
from armreflex.rtl.harness.runner import (
    TIMESCALE,
    CosimError,
    CosimResult,
    build_verilog,
    failure_reason,
)
from cocotb.clock import Clock
from cocotb.triggers import FallingEdge, Timer

LINK_TOP = "armreflex_spi_accel"
#: SCLK half period in the testbench: 4 system clock periods, the documented
#: maximum f_sys / 8 (spi.py), plus 0.25 ns so that SCLK edges drift against
#: the system clock
HALF_PS = 4 * PERIOD_NS * 1000 + 250
STATUS_POLLS = 200


# ---------------------------------------------------------------------------- host side

_BARE_ALWAYS = re.compile(r"^(\s*)always @\*\n(\s*)(?!begin)([^\n]*;)$", re.MULTILINE)


def _kick_bare_always(module: str) -> str:
    """Make one-statement ``always @*`` blocks wait on the module's start-up trigger too.

    Yosys writes ``always @* token[4:3] = lyr_r;`` without the trigger; when
    ``lyr_r`` never changes after its initialiser, Icarus leaves the target X.
    """
    kick = re.search(r"reg (\\\$auto\$verilog_backend\S*)\s+= 0;", module)
    if kick is None:
        return module
    name = kick.group(1)
    return _BARE_ALWAYS.sub(lambda mo: f"{mo.group(1)}always @* begin\n{mo.group(2)}if ({name} ) "
                            f"begin end\n{mo.group(2)}{mo.group(3)}\n{mo.group(1)}end", module)


def link_verilog_text(image: AcceleratorImage, lanes: int) -> str:
    """Verilog of :class:`SpiAccelerator` for Icarus (start-up triggers toggled at 1 ps)."""
    text = verilog.convert(SpiAccelerator(image, lanes), name=LINK_TOP, emit_src=False)
    text = "\nmodule ".join(_kick_bare_always(m) for m in text.split("\nmodule "))
    return _KICK.sub(lambda mo: f"{mo.group(0)}\n{mo.group(1)}initial #1 {mo.group(2)} = 1;",
                     text)


def build_link(image: AcceleratorImage, lanes: int, build_root: Path | None = None) -> Path:
    """Compile the SPI-linked top with Icarus, once per distinct Verilog text.

    Parameters
    ----------
    image : AcceleratorImage
        The actor built into the memories.
    lanes : int
        MAC lanes.
    build_root : Path, optional
        Cache folder (default ``cache_dir("cosim")``).

    Returns
    -------
    Path
        The build directory.
    """
    return build_verilog(link_verilog_text(image, lanes), LINK_TOP, f"{LINK_TOP}_{lanes}",
                         build_root)


def run_link(image: AcceleratorImage, lanes: int, vec: dict[str, np.ndarray],
             build_root: Path | None = None) -> CosimResult:
    """Co-simulate decisions through the SPI link and compare them with hw_model.

    Parameters
    ----------
    image : AcceleratorImage
        Built into the memories.
    lanes : int
        MAC lanes.
    vec : dict of ndarray
        From :func:`armreflex.rtl.harness.vectors.random_vectors`.
    build_root : Path, optional
        Cache of Icarus builds.

    Returns
    -------
    CosimResult
        ``got`` also holds ``flags`` and ``decisions`` as read over the link.
    """
    from cocotb_tools.runner import get_runner

    n = len(vec["obs"])
    want = vecs.expected(image, vec)
    bdir = build_link(image, lanes, build_root)
    latency = accelerator_latency(image, lanes)
    geo = codec.encode_geometry(image, vec["spheres"], vec["obstacles"], vec["valid"])
    with tempfile.TemporaryDirectory(dir=bdir) as td:
        inp, outp = Path(td) / "in.npz", Path(td) / "out.npz"
        np.savez(inp, obs=vec["obs"], geo=geo)
        meta = {"act_dim": image.act_dim, "latency": int(latency), "n": n,
                "timeout_ms": 5 + n}
        env = {"ARMREFLEX_LINK_IN": str(inp), "ARMREFLEX_LINK_OUT": str(outp),
               "ARMREFLEX_LINK_META": json.dumps(meta)}
        try:
            get_runner("icarus").test(
                test_module="armreflex.rtl.harness.link_bench", hdl_toplevel=LINK_TOP,
                hdl_toplevel_lang="verilog", build_dir=bdir, test_dir=td, extra_env=env,
                timescale=TIMESCALE, log_file=Path(td) / "sim.log")
        except SystemExit:  # cocotb_tools reports a failed testbench this way
            pass
        if not outp.exists():
            raise CosimError("link co-simulation produced no results "
                             f"({failure_reason(Path(td) / 'sim.log')})")
        with np.load(outp, allow_pickle=False) as z:
            got = {k: z[k] for k in z.files}
    bad = np.any(got["action"] != want["action"], axis=1)
    bad |= got["status"] != want["status"]
    bad |= got["min_d2"] != want["min_d2"]
    return CosimResult(n, int(bad.sum()), got["cycles"], int(latency), 0, got, want)


# ---------------------------------------------------------------------------- cocotb side

class SpiMaster:
    """Mode-0 SPI master on the top's ``sclk``/``cs_n``/``mosi``/``miso`` (cocotb).

    Parameters
    ----------
    dut : cocotb handle
        The top level.
    half_ps : int
        SCLK half period, ps.
    """

    def __init__(self, dut, half_ps: int = HALF_PS) -> None:
        self.dut, self.half_ps = dut, half_ps

    async def transfer(self, data: bytes) -> bytes:
        """One transaction (CS_n low for ``data``); returns the MISO bytes."""
        d, half = self.dut, self.half_ps
        d.cs_n.value = 0
        await Timer(half, unit="ps")
        got = bytearray()
        for byte in data:
            v = 0
            for i in range(8):
                d.mosi.value = (byte >> (7 - i)) & 1
                await Timer(half, unit="ps")
                d.sclk.value = 1
                v = (v << 1) | int(d.miso.value)  # sampled as the master's SCLK rises
                await Timer(half, unit="ps")
                d.sclk.value = 0
            got.append(v)
        await Timer(half, unit="ps")
        d.cs_n.value = 1
        await Timer(half, unit="ps")
        return bytes(got)


@cocotb.test(timeout_time=int(json.loads(os.environ.get("ARMREFLEX_LINK_META", "{}")).get(
    "timeout_ms", 60)), timeout_unit="ms")
async def link_decisions(dut):
    """Every request through WRITE_REQUEST, READ_STATUS polls and READ_RESULT."""
    meta = json.loads(os.environ["ARMREFLEX_LINK_META"])
    with np.load(os.environ["ARMREFLEX_LINK_IN"], allow_pickle=False) as z:
        obs, geo = z["obs"], z["geo"]
    act_dim, n = int(meta["act_dim"]), int(meta["n"])
    dut.sclk.value, dut.cs_n.value, dut.mosi.value, dut.rst.value = 0, 1, 0, 1
    cocotb.start_soon(Clock(dut.clk, PERIOD_NS, unit="ns", impl="gpi").start())
    for _ in range(RESET_CYCLES):
        await FallingEdge(dut.clk)
    dut.rst.value = 0
    spi = SpiMaster(dut)
    n_res = response_bytes(Command.READ_RESULT, act_dim)
    out = {k: np.zeros(n, dtype=np.int64) for k in ("status", "min_d2", "cycles", "flags",
                                                    "decisions", "polls")}
    out["action"] = np.zeros((n, act_dim), dtype=np.int64)
    for b in range(n):
        await spi.transfer(request_frame(obs[b], geo[b]))
        polls = 0
        while polls < STATUS_POLLS:
            polls += 1
            st = await spi.transfer(bytes([Command.READ_STATUS, 0, 0, 0, 0, 0]))
            assert not st[1] & Flag.ERROR, f"decision {b}: error flag set (flags 0x{st[1]:02x})"
            if st[1] & Flag.DONE:
                break
        else:
            raise AssertionError(f"decision {b}: not done after {STATUS_POLLS} READ_STATUS "
                                 f"polls (last reply {st.hex()}; DUT deadlocked?)")
        assert not st[1] & (Flag.INFLIGHT | Flag.ENGINE_BUSY), (
            f"decision {b}: done but inflight/busy (flags 0x{st[1]:02x})")
        r = parse_result((await spi.transfer(bytes([Command.READ_RESULT] + [0] * n_res)))[1:],
                         act_dim)
        out["action"][b] = r["action"]
        out["status"][b], out["min_d2"][b], out["cycles"][b] = r["status"], r["min_d2"], r[
            "cycles"]
        out["flags"][b], out["decisions"][b] = r["flags"], int.from_bytes(st[2:], "big")
        out["polls"][b] = polls
    tmp = os.environ["ARMREFLEX_LINK_OUT"] + ".tmp.npz"
    np.savez(tmp, **out)
    os.replace(tmp, os.environ["ARMREFLEX_LINK_OUT"])


__all__ = ["HALF_PS", "LINK_TOP", "SpiMaster", "build_link", "link_verilog_text", "run_link"]
