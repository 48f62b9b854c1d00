"""cocotb testbench of the exported accelerator (run by :mod:`armreflex.rtl.cosim`).

One coroutine does everything once per clock, at the falling edge: it reads
the DUT's handshake outputs (which depend on registers only), decides this
cycle's valid/ready with the seeded RNG, and counts the transfers that the
next rising edge will make. Resets are asserted for three cycles at a random
point of a decision, which is then fed again from its first word.
"""

from __future__ import annotations

import json
import os

import cocotb
import numpy as np
from cocotb.clock import Clock
from cocotb.handle import Immediate
from cocotb.triggers import ClockCycles, FallingEdge, First, RisingEdge
from cocotb.utils import get_sim_time

PERIOD_NS = 10


def _s16(v: int) -> int:
    return v - (1 << 16) if v >= 1 << 15 else v


async def start_dut(dut) -> dict:
    """Drive every input from time 0, start the clock, reset for three cycles.

    Returns the DUT's handles by port name. Reset is released on a falling
    edge (Amaranth's Verilog starts with X under Icarus ``-g2012``).
    """
    h = {name: getattr(dut, name) for name in (
        "clk", "rst", "obs__valid", "obs__payload", "obs__ready", "geo__valid", "geo__payload",
        "geo__ready", "act__valid", "act__payload", "act__ready", "cfg__en", "cfg__addr",
        "cfg__data", "status", "min_d2", "cycles")}
    for name in ("obs__valid", "obs__payload", "geo__valid", "geo__payload", "act__ready",
                 "cfg__en", "cfg__addr", "cfg__data"):
        h[name].value = 0
    h["rst"].value = 1
    cocotb.start_soon(Clock(h["clk"], PERIOD_NS, unit="ns", impl="gpi").start())
    for _ in range(3):
        await FallingEdge(h["clk"])
    h["rst"].value = 0
    return h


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
    n = len(obs)

    h = await start_dut(dut)

    shadow: dict[str, int] = {}

    def put(name: str, value: int) -> None:
        # handle writes dominate the per-cycle cost: skip unchanged ones
        if shadow.get(name) != value:
            h[name].value = Immediate(value)
            shadow[name] = value

    actions = np.zeros((n, act_dim), dtype=np.int64)
    status = np.zeros(n, dtype=np.int64)
    min_d2 = np.zeros(n, dtype=np.int64)
    cycles = np.zeros(n, dtype=np.int64)
    p_in, p_out = (0.75, 0.7) if bp else (1.0, 1.0)

    resets_done = 0
    b = 0
    while b < n:
        if b == reload_at and cfg_writes is not None:
            for addr, data in cfg_writes:
                await FallingEdge(h["clk"])
                put("cfg__en", 1)
                put("cfg__addr", int(addr))
                put("cfg__data", int(data))
            await FallingEdge(h["clk"])
            put("cfg__en", 0)
        ow, gw = obs[b], geo[b]
        io = ig = 0
        got: list[int] = []
        reset_cycle = int(rng.integers(1, meta["latency"])) if b in reset_at else -1
        reset_at.discard(b)
        start = get_sim_time("ns")
        interrupted = False
        while len(got) < act_dim:
            await FallingEdge(h["clk"])
            t = round((get_sim_time("ns") - start) / PERIOD_NS)
            if 0 <= reset_cycle <= t:
                put("obs__valid", 0)
                put("geo__valid", 0)
                put("act__ready", 0)
                put("rst", 1)
                for _ in range(3):
                    await FallingEdge(h["clk"])
                put("rst", 0)
                resets_done += 1
                interrupted = True
                break
            act_valid = int(h["act__valid"].value)
            if io == len(ow) and ig == len(gw) and not act_valid:
                # computing: skip ahead to the first action word (or the reset point)
                put("obs__valid", 0)
                put("geo__valid", 0)
                put("act__ready", 0)
                trig = RisingEdge(h["act__valid"])
                if reset_cycle >= 0:
                    trig = First(trig, ClockCycles(h["clk"], max(1, reset_cycle - t)))
                await trig
                continue
            obs_ready = int(h["obs__ready"].value)
            geo_ready = int(h["geo__ready"].value)
            act_payload = h["act__payload"].value.to_signed() if act_valid else 0
            sv = io < len(ow) and (not bp or rng.random() < p_in)
            sg = ig < len(gw) and (not bp or rng.random() < p_in)
            rd = (not bp) or rng.random() < p_out
            put("obs__valid", int(sv))
            if sv:
                put("obs__payload", int(ow[io]))
            put("geo__valid", int(sg))
            if sg:
                put("geo__payload", int(gw[ig]))
            put("act__ready", int(rd))
            io += int(sv and obs_ready)
            ig += int(sg and geo_ready)
            if rd and act_valid:
                got.append(act_payload)
        if interrupted:
            continue  # same decision again, from its first word
        await FallingEdge(h["clk"])
        put("obs__valid", 0)
        put("geo__valid", 0)
        put("act__ready", 0)
        actions[b] = got
        status[b] = int(h["status"].value)
        min_d2[b] = int(h["min_d2"].value)
        cycles[b] = int(h["cycles"].value)
        b += 1

    tmp = os.environ["ARMREFLEX_COSIM_OUT"] + ".tmp.npz"
    np.savez(tmp, action=actions, status=status, min_d2=min_d2, cycles=cycles,
             resets_done=np.array(resets_done))
    os.replace(tmp, os.environ["ARMREFLEX_COSIM_OUT"])
