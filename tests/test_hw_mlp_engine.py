"""Amaranth-simulator tests of the MLP engine against hw_model (bit exact)."""

from __future__ import annotations

import numpy as np
import pytest
from amaranth.sim import Simulator
from armreflex.hw_model import mlp
from armreflex.hw_model.image import random_image
from armreflex.rtl import schedule as sch
from armreflex.rtl.mlp import MlpEngine


def run_engine(image, lanes, xs, seed=0, backpressure=False, cfg_writes=None, init=True):
    """Feed ``xs`` through an MlpEngine; return outputs and per-decision cycle counts."""
    dut = MlpEngine(image, lanes, init_weights=init)
    rng = np.random.default_rng(seed)
    outs, cycles = [], []

    async def tb(ctx):
        for addr, val in cfg_writes or []:
            ctx.set(dut.cfg.en, 1)
            ctx.set(dut.cfg.addr, addr)
            ctx.set(dut.cfg.data, val)
            await ctx.tick()
        ctx.set(dut.cfg.en, 0)
        for x in xs:
            i, got = 0, []
            while len(got) < image.act_dim:
                send = i < len(x) and (not backpressure or rng.random() < 0.7)
                ctx.set(dut.obs.valid, int(send))
                if send:
                    ctx.set(dut.obs.payload, int(x[i]))
                take = (not backpressure) or rng.random() < 0.6
                ctx.set(dut.act.ready, int(take))
                in_fire = send and ctx.get(dut.obs.ready)
                out_fire = take and ctx.get(dut.act.valid)
                if out_fire:
                    got.append(ctx.get(dut.act.payload))
                await ctx.tick()
                if in_fire:
                    i += 1
            ctx.set(dut.obs.valid, 0)
            ctx.set(dut.act.ready, 0)
            outs.append(got)
            cycles.append(ctx.get(dut.cycles))

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(tb)
    sim.run()
    return np.array(outs, dtype=np.int64), cycles, dut


@pytest.mark.parametrize(
    ("sizes", "lanes"),
    [((7, (9, 5), 2), 4), ((5, (3,), 2), 1), ((6, (8, 4), 3), 8), ((4, (), 6), 3),
     ((9, (10, 3), 2), 7), ((13, (11,), 1), 5)],
)
def test_engine_matches_model(sizes, lanes):
    obs, hidden, act = sizes
    img = random_image(obs, hidden, seed=3, n_spheres=1, n_obstacles=1, act_dim=act,
                       lut_bits=8)
    rng = np.random.default_rng(1)
    x = rng.integers(-32768, 32768, size=(12, obs))
    x[0] = 32767
    x[1] = -32768
    x[2:6] = rng.integers(-8192, 8192, size=(4, obs))
    got, cycles, dut = run_engine(img, lanes, x)
    np.testing.assert_array_equal(got, mlp.forward_int(img, x))
    assert all(c == dut.latency for c in cycles), (cycles, dut.latency)
    assert dut.latency == sch.latency_cycles(img, lanes)


def test_engine_backpressure_and_reload():
    img = random_image(7, (9, 5), seed=4, n_spheres=1, n_obstacles=1, act_dim=2, lut_bits=8)
    img2 = random_image(7, (9, 5), seed=5, n_spheres=1, n_obstacles=1, act_dim=2, lut_bits=8)
    assert sch.reload_compatible(img, img2)
    rng = np.random.default_rng(2)
    x = rng.integers(-20000, 20000, size=(10, 7))
    got, _, _ = run_engine(img, 4, x, backpressure=True, seed=9)
    np.testing.assert_array_equal(got, mlp.forward_int(img, x))
    got2, _, _ = run_engine(img, 4, x, cfg_writes=sch.config_writes(img2, 4), init=False)
    np.testing.assert_array_equal(got2, mlp.forward_int(img2, x))


def test_engine_shipped_shape_24_lanes():
    img = random_image(69, (96, 96), seed=0)
    x = np.random.default_rng(8).integers(-32768, 32768, size=(3, 69))
    x[0] = 32767
    got, cycles, dut = run_engine(img, 24, x)
    np.testing.assert_array_equal(got, mlp.forward_int(img, x))
    assert cycles == [dut.latency] * 3
