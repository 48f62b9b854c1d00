"""The MLP engine's pipeline stages on their own: latencies, the MAC array, the output clip."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from amaranth.hdl import Fragment
from amaranth.sim import Simulator
from armreflex.hw_model import mlp
from armreflex.hw_model.image import random_image
from armreflex.rtl.gateware import schedule as sch
from armreflex.rtl.gateware.mlp import drain_cycles
from armreflex.rtl.gateware.mlp_stages import (
    MacArray,
    OperandStage,
    OutputStage,
    ResidualHint,
    WriteBack,
)
from armreflex.rtl.harness.streams import StreamDriver, amaranth_decision


@pytest.mark.parametrize(("sizes", "lanes"), [((7, (9, 5), 2), 4), ((69, (96, 96), 6), 24),
                                              ((9, (10, 3), 2), 7), ((69, (64, 64), 6), 24)])
def test_stage_latencies_make_the_drain(sizes, lanes):
    obs, hidden, act = sizes
    img = random_image(obs, hidden, seed=0, act_dim=act, n_spheres=1, n_obstacles=1)
    for lp in sch.plan(img, lanes):
        assert drain_cycles(lp.groups) == lp.drain == 5 + lp.groups
    assert OperandStage.latency + MacArray.latency + WriteBack.latency == 6


def test_mac_array_accumulates_exactly():
    """Row mode, one pass of 5 issues on 3 lanes, extreme operands: exact 40-bit sums."""
    img = random_image(5, (3,), seed=0, act_dim=2, n_spheres=1, n_obstacles=1)
    plans = sch.plan(img, 3)
    dut = MacArray(plans, 3)
    rng = np.random.default_rng(0)
    x = rng.choice([-32768, 32767], size=(5, 3))
    w = rng.choice([-32768, 32767], size=(5, 3))
    bias = np.array([(1 << 31) - 1, -(1 << 31), 12345])
    want = bias + np.sum(x * w, axis=0)
    got = {}

    async def tb(ctx):
        for k in range(5):
            ctx.set(dut.token.valid, 1)
            ctx.set(dut.token.first, int(k == 0))
            ctx.set(dut.token.last, int(k == 4))
            for j in range(3):
                ctx.set(dut.x[j], int(x[k, j]))
                ctx.set(dut.w[j], int(w[k, j]))
                ctx.set(dut.b[j], int(bias[j]))
            await ctx.tick()
        ctx.set(dut.token.valid, 0)
        for cycle in range(1, 6):
            if ctx.get(dut.done):
                got["cycle"] = cycle
                got["acc"] = [ctx.get(dut.acc[j]) for j in range(3)]
                break
            await ctx.tick()

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(tb)
    sim.run()
    assert got["acc"] == want.tolist()
    assert got["cycle"] == MacArray.latency  # done two edges after the last issue


def test_output_stage_clip_fires():
    """An action limit below the LUT's maximum: the clip, not the table, bounds the output."""
    img = random_image(4, (4,), seed=1, act_dim=3, lut_bits=6, n_spheres=1, n_obstacles=1)
    img = dataclasses.replace(img, action_limit=int(img.lut.max()) // 2)
    z = [32767, -32768, 0]
    lut_idx = mlp.lut_index(img, np.array(z))
    want = np.clip(img.lut[lut_idx].astype(np.int64), -img.action_limit, img.action_limit)
    assert want[0] == img.action_limit and want[1] == -img.action_limit  # it fires
    dut = OutputStage(img)
    got, cycles = _run_output_stage(dut, z)
    assert got == want.tolist()
    assert cycles == dut.latency


def _run_output_stage(dut: OutputStage, z, h=None) -> tuple[list[int], int]:
    """One decision through the output stage: the words it streams and its cycle count."""
    res = {}

    async def tb(ctx):
        for o, v in enumerate(z):
            ctx.set(dut.z[o], v)
        for o, v in enumerate(h or ()):
            ctx.set(dut.h[o], v)
        ctx.set(dut.en, 1)
        driver = StreamDriver({}, len(z), timeout_cycles=100)
        res["cycles"] = await amaranth_decision(ctx, driver, {}, dut.act)
        res["got"] = driver.got

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(tb)
    sim.run()
    return res["got"], res["cycles"]


def _residual_image(hint_scale=4096.0, gain=1.0):
    scale = np.full(5, 4096.0)
    scale[1:4] = hint_scale
    return random_image(5, (4,), seed=1, act_dim=3, lut_bits=6, n_spheres=1, n_obstacles=1,
                        residual_gain=gain, residual_index=1, input_scale=scale)


def test_output_stage_residual_add_and_clip():
    """The hint terms join the table output before the clip, one cycle more: ±1 hints with
    the table at its ends clip both ways, and a hint against the table cancels."""
    img = _residual_image()
    lim = img.action_limit
    z = [32767, -32768, 32767]
    h = [lim, -lim, -lim]  # hints at +1, -1, -1 (the action format)
    y_net = img.lut[mlp.lut_index(img, np.array(z))].astype(np.int64)
    want = np.clip(y_net + np.array(h), -lim, lim)
    assert want[0] == lim and want[1] == -lim and abs(want[2]) < 10
    dut = OutputStage(img)
    got, cycles = _run_output_stage(dut, z, h)
    assert got == want.tolist()
    assert cycles == dut.latency == 3 + 3 + sch.RESIDUAL_ADD_CYCLES
    plain = random_image(4, (4,), seed=1, act_dim=3, lut_bits=6, n_spheres=1, n_obstacles=1)
    stage = OutputStage(plain)
    assert stage.latency == 3 + 3 and "h" not in stage.signature.members
    Fragment.get(stage, None)  # elaborates without the add


@pytest.mark.parametrize("hint_scale", [4096.0, 3276.8, 6553.6])
def test_residual_hint_captures_the_hint_words(hint_scale):
    """Words 1..3 of a 5-word stream, with gaps, become h = round_shift(x·mul, shift),
    ResidualHint.latency cycles after the last of them; the next decision overwrites them."""
    img = _residual_image(hint_scale)
    dut = ResidualHint(img)
    decisions = [[7, 32767, -32768, 4097, 5], [-1, -3, 3, 1, 0]]
    res = []

    async def tb(ctx):
        for words in decisions:
            for k, w in enumerate(words):
                ctx.set(dut.take, 0)
                await ctx.tick()  # a gap before every word
                ctx.set(dut.take, 1)
                ctx.set(dut.first, int(k == 0))
                ctx.set(dut.word, w)
                await ctx.tick()
                if k == 3:
                    ctx.set(dut.take, 0)
                    for _ in range(ResidualHint.latency - 1):
                        await ctx.tick()
                    res.append([ctx.get(dut.h[j]) for j in range(3)])
            ctx.set(dut.take, 0)

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(tb)
    sim.run()
    want = mlp.residual_term(img, np.array(decisions))
    assert res == want.tolist()
