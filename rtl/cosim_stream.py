"""cocotb server of the exported accelerator: one decision per request, in the control loop.

:class:`armreflex.sw.rtl_backend.RTLBackend` starts this test under Icarus and
talks to it over two named pipes (paths in ``ARMREFLEX_RTL_REQ`` and
``ARMREFLEX_RTL_RESP``). A request is a little-endian int64 vector:
``[n_obs, n_geo, obs words…, geometry words…]``; ``n_obs = -1`` ends the
session. The reply is ``[status, min_d2, cycles, action words…]``. Reading
a request blocks the simulator, so simulated time stands still while the host
runs physics: every decision starts from the same idle state as in the
batch testbench (:mod:`armreflex.rtl.cosim_bench`), with both streams fed
every cycle and the action stream always ready.
"""

from __future__ import annotations

import os

import cocotb
import numpy as np
from armreflex.rtl.cosim_bench import start_dut
from cocotb.handle import Immediate
from cocotb.triggers import FallingEdge, RisingEdge

HEADER = 2


def _read_exact(f, n_bytes: int) -> bytes:
    buf = b""
    while len(buf) < n_bytes:
        chunk = f.read(n_bytes - len(buf))
        if not chunk:
            raise EOFError("host closed the request pipe")
        buf += chunk
    return buf


@cocotb.test()
async def serve(dut):
    """Answer decision requests until the host says stop."""
    act_dim = int(os.environ["ARMREFLEX_RTL_ACT_DIM"])
    h = await start_dut(dut)

    with open(os.environ["ARMREFLEX_RTL_REQ"], "rb") as req, \
            open(os.environ["ARMREFLEX_RTL_RESP"], "wb") as resp:
        while True:
            try:
                n_obs, n_geo = np.frombuffer(_read_exact(req, 8 * HEADER), dtype="<i8")
            except EOFError:
                return
            if n_obs < 0:
                return
            words = np.frombuffer(_read_exact(req, 8 * int(n_obs + n_geo)), dtype="<i8")
            ow, gw = words[:n_obs], words[n_obs:]
            io = ig = 0
            got: list[int] = []
            while len(got) < act_dim:
                await FallingEdge(h["clk"])
                act_valid = int(h["act__valid"].value)
                if io == len(ow) and ig == len(gw) and not act_valid:
                    h["obs__valid"].value = Immediate(0)
                    h["geo__valid"].value = Immediate(0)
                    await RisingEdge(h["act__valid"])
                    continue
                obs_ready = int(h["obs__ready"].value)
                geo_ready = int(h["geo__ready"].value)
                sv, sg = io < len(ow), ig < len(gw)
                h["obs__valid"].value = Immediate(int(sv))
                if sv:
                    h["obs__payload"].value = Immediate(int(ow[io]))
                h["geo__valid"].value = Immediate(int(sg))
                if sg:
                    h["geo__payload"].value = Immediate(int(gw[ig]))
                h["act__ready"].value = Immediate(1)
                io += int(sv and obs_ready)
                ig += int(sg and geo_ready)
                if act_valid:
                    got.append(h["act__payload"].value.to_signed())
            await FallingEdge(h["clk"])
            h["obs__valid"].value = Immediate(0)
            h["geo__valid"].value = Immediate(0)
            h["act__ready"].value = Immediate(0)
            out = [int(h["status"].value), int(h["min_d2"].value), int(h["cycles"].value), *got]
            resp.write(np.asarray(out, dtype="<i8").tobytes())
            resp.flush()
