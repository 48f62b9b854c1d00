"""The accelerator top (engine + interlock + gate) in the Amaranth simulator, bit exact."""

from __future__ import annotations

import numpy as np
import pytest
from amaranth.sim import Simulator
from armreflex.hw_model import codec
from armreflex.hw_model.image import random_image
from armreflex.hw_model.interlock import InterlockConfig
from armreflex.rtl.gateware import schedule as sch
from armreflex.rtl.gateware.interlock import image_interlock_latency, interlock_latency
from armreflex.rtl.gateware.top import Accelerator, accelerator_latency
from armreflex.rtl.harness import vectors
from armreflex.rtl.harness.streams import StreamDriver, amaranth_decision


def run_top(image, lanes, vec, seed=None):
    """Every vector through the top; per decision the reply and the ``cycles`` register."""
    dut = Accelerator(image, lanes)
    geo = vectors.geometry(image, vec)
    rng = None if seed is None else np.random.default_rng(seed)
    replies = []

    async def tb(ctx):
        for b in range(len(vec["obs"])):
            driver = StreamDriver({"obs": vec["obs"][b], "geo": geo[b]}, image.act_dim, rng=rng,
                                  timeout_cycles=20 * dut.latency)
            await amaranth_decision(ctx, driver, {"obs": dut.obs, "geo": dut.geo}, dut.act)
            await ctx.tick()
            assert not ctx.get(dut.busy), f"decision {b}: busy after the last action word"
            assert ctx.get(dut.decisions) == b + 1
            replies.append(codec.Reply(np.array(driver.got), ctx.get(dut.status),
                                       ctx.get(dut.min_d2), ctx.get(dut.cycles)))

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(tb)
    sim.run()
    return replies, dut.latency


def _check(image, vec, replies):
    want = vectors.expected(image, vec)
    np.testing.assert_array_equal(np.array([r.action for r in replies]), want["action"])
    np.testing.assert_array_equal([r.status for r in replies], want["status"])
    np.testing.assert_array_equal([r.min_d2 for r in replies], want["min_d2"])


CFG = InterlockConfig(stop_distance_m=0.6, slow_distance_m=1.0, pred_stop_distance_m=0.4,
                      pred_slow_distance_m=0.9, n_spheres=2, n_obstacles=2)


@pytest.mark.parametrize("seed", [None, 7], ids=["no-stall", "backpressure"])
def test_engine_bound_top_matches_model(seed):
    img = random_image(12, (16, 8), seed=2, act_dim=3, lut_bits=8, interlock=CFG)
    assert sch.latency_cycles(img, 4) > interlock_latency(2, 2) + img.act_dim  # engine-bound
    vec = vectors.random_vectors(img, 30, seed=1)
    replies, latency = run_top(img, 4, vec, seed)
    _check(img, vec, replies)
    assert latency == accelerator_latency(img, 4) == sch.latency_cycles(img, 4)
    assert set(vectors.expected(img, vec)["status"].tolist()) == {0, 1, 2}
    if seed is None:
        assert {r.cycles for r in replies} == {latency}


def test_interlock_bound_top_matches_model():
    """A small actor beside many spheres: the interlock sets the latency."""
    cfg = InterlockConfig(stop_distance_m=0.6, slow_distance_m=1.0, n_spheres=4, n_obstacles=3)
    img = random_image(4, (4,), seed=3, act_dim=2, lut_bits=6, interlock=cfg)
    il_bound = interlock_latency(4, 3) + img.act_dim
    assert il_bound > sch.latency_cycles(img, 2)
    vec = vectors.random_vectors(img, 12, seed=2)
    replies, latency = run_top(img, 2, vec)
    _check(img, vec, replies)
    assert latency == accelerator_latency(img, 2) == il_bound
    assert {r.cycles for r in replies} == {latency}


@pytest.mark.parametrize("seed", [None, 5], ids=["no-stall", "backpressure"])
def test_residual_top_gates_the_sum(seed):
    """The interlock gate scales or zeroes prior + correction (the add is before the gate)."""
    scale = np.full(12, 4096.0)
    scale[4:7] = 4096.0 * 1.25  # Q3.12 hints need the multiplier; 1.25× does too
    img = random_image(12, (16, 8), seed=2, act_dim=3, lut_bits=8, interlock=CFG,
                       residual_gain=0.5, residual_index=4, input_scale=scale)
    assert img.residual_mul > 1
    vec = vectors.random_vectors(img, 16, seed=3)
    replies, latency = run_top(img, 4, vec, seed)
    _check(img, vec, replies)
    geo = codec.encode_geometry(img, vec["spheres"], vec["obstacles"], vec["valid"])
    want = codec.evaluate(img, vec["obs"], geo)
    assert set(want["status"].tolist()) == {0, 1, 2}
    assert np.any(np.abs(want["actor"]) == img.action_limit)  # the sum's clip fired
    assert latency == accelerator_latency(img, 4) == sch.latency_cycles(img, 4)
    if seed is None:
        assert {r.cycles for r in replies} == {latency}


def _ssm_cfg(n_spheres: int, n_obstacles: int) -> InterlockConfig:
    return InterlockConfig(mode="ssm", n_spheres=n_spheres, n_obstacles=n_obstacles,
                           sphere_radii_m=tuple(0.05 + 0.01 * i for i in range(n_spheres)),
                           min_closing_speed_mps=0.8)


@pytest.mark.parametrize("seed", [None, 4], ids=["no-stall", "backpressure"])
def test_ssm_top_engine_bound(seed):
    """SSM beside a residual actor: the gate acts on the SSM status, the engine sets the time."""
    img = random_image(12, (16, 8), seed=2, act_dim=3, lut_bits=8, interlock=_ssm_cfg(2, 2),
                       residual_gain=0.5, residual_index=4,
                       input_scale=np.full(12, 3276.8))
    assert sch.latency_cycles(img, 4) > image_interlock_latency(img) + img.act_dim
    vec = vectors.random_vectors(img, 30, seed=6)
    replies, latency = run_top(img, 4, vec, seed)
    _check(img, vec, replies)
    assert set(vectors.expected(img, vec)["status"].tolist()) == {0, 1, 2}
    assert latency == accelerator_latency(img, 4) == sch.latency_cycles(img, 4)
    if seed is None:
        assert {r.cycles for r in replies} == {latency}


def test_ssm_top_interlock_bound():
    img = random_image(4, (4,), seed=3, act_dim=2, lut_bits=6, interlock=_ssm_cfg(4, 3))
    il_bound = image_interlock_latency(img) + img.act_dim
    assert il_bound > sch.latency_cycles(img, 2)
    vec = vectors.random_vectors(img, 16, seed=2)
    replies, latency = run_top(img, 2, vec)
    _check(img, vec, replies)
    assert latency == accelerator_latency(img, 2) == il_bound
    assert {r.cycles for r in replies} == {latency}
