"""cocotb testbench of the exported accelerator over a vector set (run by :mod:`.runner`).

Every decision goes through the one stream driver
(:class:`~armreflex.rtl.harness.streams.StreamDriver`), with seeded random
gaps on all three streams when backpressure is on. Resets are asserted for
three cycles at a random point of a decision, which is then fed again from
its first word. After every decision the ``busy`` output must be low and
``decisions`` must have counted it.
"""

from __future__ import annotations

import json
import os

import cocotb
import numpy as np
from armreflex.rtl.harness.dut import Dut
from armreflex.rtl.harness.streams import StreamDriver


@cocotb.test()
async def run_vectors(dut):
    """Feed all vectors, write the outputs."""
    meta = json.loads(os.environ["ARMREFLEX_COSIM_META"])
    with np.load(os.environ["ARMREFLEX_COSIM_IN"], allow_pickle=False) as z:
        obs, geo, reset_at = z["obs"], z["geo"], set(z["reset_at"].tolist())
        reload_at = int(z["reload_at"]) if "reload_at" in z.files else -1
        cfg_writes = z["cfg_writes"] if "cfg_writes" in z.files else None
    rng = np.random.default_rng(meta["seed"])
    bp = meta["backpressure"]
    act_dim = meta["act_dim"]
    timeout = int(meta["timeout_cycles"])
    n = len(obs)

    d = Dut(dut)
    await d.start()

    actions = np.zeros((n, act_dim), dtype=np.int64)
    status = np.zeros(n, dtype=np.int64)
    min_d2 = np.zeros(n, dtype=np.int64)
    cycles = np.zeros(n, dtype=np.int64)
    resets_done = counted = 0
    b = 0
    while b < n:
        if b == reload_at and cfg_writes is not None:
            await d.write_config(cfg_writes)
        reset_cycle = int(rng.integers(1, meta["latency"])) if b in reset_at else -1
        reset_at.discard(b)
        driver = StreamDriver({"obs": obs[b], "geo": geo[b]}, act_dim,
                              rng=rng if bp else None, timeout_cycles=timeout)
        if not await d.decision(driver, reset_cycle):
            resets_done += 1
            counted = 0  # the reset clears the decision counter
            continue  # same decision again, from its first word
        counted += 1
        assert d.get("busy") == 0, f"decision {b}: busy still high after the last action word"
        assert d.get("decisions") == counted, (
            f"decision {b}: decisions = {d.get('decisions')}, expected {counted}")
        r = d.reply(driver.got)
        actions[b], status[b], min_d2[b], cycles[b] = r.action, r.status, r.min_d2, r.cycles
        b += 1

    tmp = os.environ["ARMREFLEX_COSIM_OUT"] + ".tmp.npz"
    np.savez(tmp, action=actions, status=status, min_d2=min_d2, cycles=cycles,
             resets_done=np.array(resets_done))
    os.replace(tmp, os.environ["ARMREFLEX_COSIM_OUT"])
