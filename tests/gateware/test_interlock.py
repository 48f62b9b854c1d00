"""The Amaranth interlock block against hw_model, bit exact, at and beside every threshold."""

from __future__ import annotations

import numpy as np
from amaranth.sim import Simulator
from armreflex.hw_model import codec
from armreflex.hw_model import interlock as il
from armreflex.hw_model.image import random_image
from armreflex.hw_model.interlock import InterlockConfig
from armreflex.rtl.gateware.interlock import Interlock, interlock_latency
from armreflex.rtl.harness.streams import StreamDriver, amaranth_decision


def equality_cases(image, rng, n):
    """Geometry placed exactly at, one below and one above each threshold, per kind."""
    S, M = image.n_spheres, image.n_obstacles
    sph = rng.integers(-3000, 3000, size=(n, S, 3))
    obs = rng.integers(-3000, 3000, size=(n, 2, M, 3))
    valid = rng.random((n, 2, M)) < 0.8
    targets = [(t, k) for sq in (image.stop_sq, image.slow_sq) for k, t in enumerate(sq)]
    for b in range(n):
        t, kind = targets[b % len(targets)]
        t += (b // len(targets)) % 3 - 1  # t-1, t, t+1
        # an integer offset (dx, dy, 0) with dx² + dy² == t when possible, else near it
        dx = int(np.sqrt(max(t, 0)))
        dy = int(np.sqrt(max(t - dx * dx, 0)))
        mm = rng.integers(M)
        obs[b, kind, mm] = sph[b, 0] + np.array([dx, dy, 0])
        valid[b, kind, mm] = True
    return sph, obs, valid


def run_interlock(img, sph, obs, valid, seed=None):
    """Stream every case through the block; return (status, min_d2, cycles) per case."""
    dut = Interlock(img)
    rng = None if seed is None else np.random.default_rng(seed)
    got = []

    async def tb(ctx):
        for b in range(len(sph)):
            words = codec.encode_geometry(img, sph[b], obs[b], valid[b])
            driver = StreamDriver({"geo": words}, 1, rng=rng, timeout_cycles=10 * dut.latency)
            n = await amaranth_decision(ctx, driver, {"geo": dut.geo}, dut.result)
            res = driver.got[0]
            got.append((int(res.status), int(res.min_d2), n))

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(tb)
    sim.run()
    return got, dut.latency


def test_rtl_interlock_matches_model():
    cfg = InterlockConfig(stop_distance_m=0.2, slow_distance_m=0.4, pred_stop_distance_m=0.1,
                          pred_slow_distance_m=0.3, n_spheres=3, n_obstacles=9)
    img = random_image(4, (4,), 0, act_dim=2, interlock=cfg)
    sph, obs, valid = equality_cases(img, np.random.default_rng(5), 36)
    want_st, want_d2 = il.interlock(img, sph, obs, valid)
    assert len(set(want_st.tolist())) == 3
    got, latency = run_interlock(img, sph, obs, valid)
    assert [g[0] for g in got] == want_st.tolist()
    assert [g[1] for g in got] == want_d2.tolist()
    assert {g[2] for g in got} == {latency}
    assert latency == interlock_latency(3, 9) == codec.geometry_length(3, 9) + 3 * 18 + 5


def test_rtl_interlock_under_backpressure_and_shipped_thresholds():
    img = random_image(4, (4,), 0, act_dim=2, interlock=InterlockConfig(n_spheres=2,
                                                                        n_obstacles=3))
    sph, obs, valid = equality_cases(img, np.random.default_rng(6), 24)
    want_st, want_d2 = il.interlock(img, sph, obs, valid)
    got, latency = run_interlock(img, sph, obs, valid, seed=3)
    assert [g[0] for g in got] == want_st.tolist()
    assert [g[1] for g in got] == want_d2.tolist()
    assert min(g[2] for g in got) >= latency
