"""cocotb server of the exported accelerator: one decision per request, in the control loop.

:class:`armreflex.sw.rtl_backend.RTLBackend` starts this test under Icarus and
talks to it over two named pipes (paths in ``ARMREFLEX_RTL_REQ`` and
``ARMREFLEX_RTL_RESP``), framed by :mod:`armreflex.hw_model.codec`. Reading a
request blocks the simulator, so simulated time stands still while the host
runs physics: every decision starts from the same idle state as in the batch
testbench (:mod:`armreflex.rtl.harness.batch_bench`), through the same stream
driver, with both streams fed every cycle and the action stream always ready.
"""

from __future__ import annotations

import os

import cocotb
from armreflex.hw_model import codec
from armreflex.rtl.harness.dut import Dut
from armreflex.rtl.harness.streams import StreamDriver


def _reader(f):
    def read_exact(n_bytes: int) -> bytes:
        buf = b""
        while len(buf) < n_bytes:
            chunk = f.read(n_bytes - len(buf))
            if not chunk:
                raise EOFError("host closed the request pipe")
            buf += chunk
        return buf

    return read_exact


@cocotb.test()
async def serve(dut):
    """Answer decision requests until the host says stop."""
    act_dim = int(os.environ["ARMREFLEX_RTL_ACT_DIM"])
    timeout = int(os.environ["ARMREFLEX_RTL_TIMEOUT_CYCLES"])
    d = Dut(dut)
    await d.start()
    with open(os.environ["ARMREFLEX_RTL_REQ"], "rb") as req, \
            open(os.environ["ARMREFLEX_RTL_RESP"], "wb") as resp:
        read_exact = _reader(req)
        while True:
            try:
                request = codec.read_request(read_exact)
            except EOFError:
                return
            if request is None:
                return
            driver = StreamDriver({"obs": request.obs, "geo": request.geo}, act_dim,
                                  timeout_cycles=timeout)
            await d.decision(driver)
            resp.write(d.reply(driver.got).to_bytes())
            resp.flush()
