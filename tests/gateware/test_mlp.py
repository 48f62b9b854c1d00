"""Amaranth-simulator tests of the MLP engine against hw_model (bit exact)."""

from __future__ import annotations

import numpy as np
import pytest
from amaranth.sim import Simulator
from armreflex.hw_model import mlp
from armreflex.hw_model.image import random_image
from armreflex.rtl.gateware import schedule as sch
from armreflex.rtl.gateware.mlp import MlpEngine
from armreflex.rtl.harness.streams import StreamDriver, amaranth_decision


def run_engine(image, lanes, xs, seed=None, cfg_writes=None, init=True):
    """Feed ``xs`` through an MlpEngine; return outputs, cycle registers and the DUT."""
    dut = MlpEngine(image, lanes, init_weights=init)
    rng = None if seed is None else np.random.default_rng(seed)
    outs, cycles = [], []

    async def tb(ctx):
        for addr, val in cfg_writes or []:
            ctx.set(dut.cfg.en, 1)
            ctx.set(dut.cfg.addr, addr)
            ctx.set(dut.cfg.data, val)
            await ctx.tick()
        ctx.set(dut.cfg.en, 0)
        for k, x in enumerate(xs):
            driver = StreamDriver({"obs": x}, image.act_dim, rng=rng, p_valid=0.7, p_ready=0.6,
                                  timeout_cycles=20 * dut.latency)
            await amaranth_decision(ctx, driver, {"obs": dut.obs}, dut.act)
            await ctx.tick()
            assert not ctx.get(dut.busy), f"decision {k}: busy after the last word"
            assert ctx.get(dut.decisions) == k + 1
            outs.append(driver.got)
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
    got, cycles, dut = run_engine(img, 4, x, seed=9)
    np.testing.assert_array_equal(got, mlp.forward_int(img, x))
    assert min(cycles) >= dut.latency
    got2, _, _ = run_engine(img, 4, x, cfg_writes=sch.config_writes(img2, 4), init=False)
    np.testing.assert_array_equal(got2, mlp.forward_int(img2, x))


def test_engine_shipped_shape_default_lanes():
    img = random_image(69, (96, 96), seed=0)
    x = np.random.default_rng(8).integers(-32768, 32768, size=(3, 69))
    x[0] = 32767
    got, cycles, dut = run_engine(img, sch.DEFAULT_LANES, x)
    np.testing.assert_array_equal(got, mlp.forward_int(img, x))
    assert cycles == [dut.latency] * 3


def test_engine_at_the_accumulator_extremes():
    """An image built to push the 40-bit accumulator to its largest sums (fan-in 128,
    full-scale weights aligned with full-scale inputs, int32 biases at both ends)."""
    import dataclasses

    from armreflex.hw_model import formats as fmt

    base = random_image(fmt.MAX_FAN_IN, (8,), seed=6, act_dim=2, lut_bits=6, n_spheres=1,
                        n_obstacles=1)
    rng = np.random.default_rng(3)
    sign = rng.choice([-1, 1], size=fmt.MAX_FAN_IN)
    w0 = np.where(sign[None, :] > 0, 32767, -32768) * np.array([1, -1] * 4)[:, None]
    b0 = np.array([(1 << 31) - 1, -(1 << 31)] * 4)
    img = dataclasses.replace(base, weights=[w0.astype(np.int16), base.weights[1]],
                              biases=[b0.astype(np.int32), base.biases[1]])
    x = np.stack([np.where(sign > 0, 32767, -32768), np.where(sign > 0, -32768, 32767),
                  np.full(fmt.MAX_FAN_IN, -32768), np.full(fmt.MAX_FAN_IN, 32767)])
    acc = mlp.layer_accumulate(x, img.weights[0], img.biases[0])
    assert np.abs(acc).max() > 1 << 37  # within 4x of the accumulator's range, both signs
    assert acc.min() < -(1 << 37) and acc.max() > 1 << 37
    got, cycles, dut = run_engine(img, 4, x)
    np.testing.assert_array_equal(got, mlp.forward_int(img, x))
    assert cycles == [dut.latency] * len(x)
