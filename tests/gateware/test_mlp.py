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
     ((9, (10, 3), 2), 7), ((13, (11,), 1), 5),
     ((13, (20, 20), 3), 6)],  # row + multi-pass split segments, as the shipped shape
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
    x = np.random.default_rng(2).integers(-20000, 20000, size=(10, 7))
    _assert_backpressure_and_reload(img, img2, x)


def test_engine_segments_under_backpressure_and_reload():
    """Row and multi-pass split segments (13-20-20-3 on 6 lanes) with stalls and a reload."""
    img = random_image(13, (20, 20), seed=6, n_spheres=1, n_obstacles=1, act_dim=3, lut_bits=8)
    img2 = random_image(13, (20, 20), seed=7, n_spheres=1, n_obstacles=1, act_dim=3, lut_bits=8)
    assert len(sch.plan(img, 6)) == 4
    x = np.random.default_rng(3).integers(-32768, 32768, size=(6, 13))
    _assert_backpressure_and_reload(img, img2, x, lanes=6)


def _assert_backpressure_and_reload(img, img2, x, lanes: int = 4) -> None:
    """Bit-exact under random backpressure, then again after reloading ``img2`` at run time."""
    assert sch.reload_compatible(img, img2)
    got, cycles, dut = run_engine(img, lanes, x, seed=9)
    np.testing.assert_array_equal(got, mlp.forward_int(img, x))
    assert min(cycles) >= dut.latency
    got2, _, _ = run_engine(img, lanes, x, cfg_writes=sch.config_writes(img2, lanes),
                            init=False)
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


def _residual(obs, hidden, act, hint_scale, seed=3, gain=0.6, index=1, **kw):
    scale = np.full(obs, 4096.0)
    scale[index:index + act] = hint_scale
    kw = {"n_spheres": 1, "n_obstacles": 1, "lut_bits": 8, **kw}
    return random_image(obs, hidden, seed=seed, act_dim=act, residual_gain=gain,
                        residual_index=index, input_scale=scale, **kw)


def _hint_vectors(img, n, seed):
    """Full-range words, hints at ±1 and at the int16 ends (the sum clips both ways)."""
    rng = np.random.default_rng(seed)
    x = rng.integers(-32768, 32768, size=(n, img.obs_dim))
    sl = img.residual_slice
    one = round(img.input_scale[sl.start])
    rows = [np.full(img.obs_dim, 32767), np.full(img.obs_dim, -32768)]
    for hint in (one, -one, rng.choice([-one, one], size=sl.stop - sl.start)):
        rows.append(x[0].copy())
        rows[-1][sl] = hint
    x[:min(n, 5)] = rows[:n]
    return x


@pytest.mark.parametrize(("hint_scale", "mul_shift"), [
    (4096.0, (13107, 14)),  # Q3.12 hints: the shared multiplier
    (3276.8, (1, 0)),  # the quantiser's: the hint word is the action word
    (6553.6, (1, 1)),  # a power of two: a shift
    (32767.0, (26215, 18)),
])
@pytest.mark.parametrize(("sizes", "lanes"), [((7, (9, 5), 2), 4), ((6, (8,), 3), 2)])
def test_residual_engine_matches_model(hint_scale, mul_shift, sizes, lanes):
    obs, hidden, act = sizes
    img = _residual(obs, hidden, act, hint_scale)
    assert (img.residual_mul, img.residual_shift) == mul_shift
    x = _hint_vectors(img, 10, seed=1)
    got, cycles, dut = run_engine(img, lanes, x)
    want = mlp.forward_int(img, x)
    np.testing.assert_array_equal(got, want)
    assert np.any(np.abs(want) == img.action_limit)  # the clip of the sum fires
    plain = random_image(obs, hidden, seed=3, n_spheres=1, n_obstacles=1, act_dim=act,
                         lut_bits=8)
    assert dut.latency == sch.latency_cycles(img, lanes) == sch.latency_cycles(plain, lanes) + 1
    assert cycles == [dut.latency] * len(x)


def test_residual_engine_backpressure_and_reload():
    img = _residual(7, (9, 5), 2, 4096.0, seed=4)
    img2 = _residual(7, (9, 5), 2, 4096.0, seed=5)
    _assert_backpressure_and_reload(img, img2, _hint_vectors(img, 10, seed=2))


def test_residual_engine_new_shipped_shape():
    """69-64-64-6 with the hint at the observation's dq_hint (inputs 9..14), 24 lanes."""
    img = _residual(69, (64, 64), 6, 3276.8, seed=0, index=9, lut_bits=12)
    x = _hint_vectors(img, 5, seed=8)[[0, 4]]  # saturating words; ±1 hints
    got, cycles, dut = run_engine(img, sch.DEFAULT_LANES, x)
    np.testing.assert_array_equal(got, mlp.forward_int(img, x))
    assert cycles == [dut.latency] * 2 == [393] * 2  # 392 without the add
