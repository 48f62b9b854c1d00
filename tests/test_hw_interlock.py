"""hw_model interlock semantics and the Amaranth interlock block (bit exact)."""

from __future__ import annotations

import numpy as np
from amaranth.sim import Simulator
from armreflex.hw_model import interlock as il
from armreflex.hw_model.image import random_image
from armreflex.rtl.interlock import Interlock, geometry_words


def geometry_stream(image, spheres, obstacles, valid):
    """Geometry words of one decision: spheres, current, predicted, valid words."""
    M = image.n_obstacles
    words = [int(v) for v in np.asarray(spheres).reshape(-1)]
    words += [int(v) for v in np.asarray(obstacles).reshape(-1)]
    bits = np.asarray(valid, dtype=bool).reshape(-1)
    for w in range(-(-2 * M // 16)):
        chunk = bits[16 * w: 16 * w + 16]
        v = sum(int(b) << i for i, b in enumerate(chunk))
        words.append(v - (1 << 16) if v >= 1 << 15 else v)
    return words


def equality_cases(image, rng, n):
    """Geometry placed exactly at, one below and one above each threshold."""
    S, M = image.n_spheres, image.n_obstacles
    sph = rng.integers(-3000, 3000, size=(n, S, 3))
    obs = rng.integers(-3000, 3000, size=(n, 2, M, 3))
    valid = rng.random((n, 2, M)) < 0.8
    targets = [*image.stop_sq, *image.slow_sq]
    for b in range(n):
        t = targets[b % len(targets)] + (b // len(targets)) % 3 - 1  # t-1, t, t+1
        # find an integer offset (dx, dy, 0) with dx² + dy² == t when possible, else near it
        dx = int(np.sqrt(max(t, 0)))
        dy = int(np.sqrt(max(t - dx * dx, 0)))
        kind, mm = b % 2, rng.integers(M)
        obs[b, kind, mm] = sph[b, 0] + np.array([dx, dy, 0])
        valid[b, kind, mm] = True
    return sph, obs, valid


def test_model_threshold_semantics():
    img = random_image(4, (4,), 0, n_spheres=1, n_obstacles=1, act_dim=2)
    stop = img.stop_sq[0]
    r = int(np.sqrt(stop))
    assert r * r == stop
    sph = np.zeros((3, 1, 3), dtype=np.int64)
    obs = np.full((3, 2, 1, 3), 30000, dtype=np.int64)
    obs[:, 0, 0] = [[r, 0, 0], [r - 1, 0, 0], [r + 1, 0, 0]]
    st, d2 = il.interlock(img, sph, obs, np.array([[[1], [0]]] * 3, dtype=bool))
    assert list(st) == [il.STATUS_SLOW, il.STATUS_STOP, il.STATUS_SLOW]
    assert list(d2) == [r * r, (r - 1) ** 2, (r + 1) ** 2]
    st, d2 = il.interlock(img, sph, obs, np.zeros((3, 2, 1), dtype=bool))
    assert list(st) == [il.STATUS_OK] * 3 and list(d2) == [il.D2_NONE] * 3
    a = np.array([[1000, -1000], [1000, -1000], [1000, -1]])
    g = il.gate(img, a, np.array([il.STATUS_OK, il.STATUS_STOP, il.STATUS_SLOW]))
    assert g.tolist() == [[1000, -1000], [0, 0], [500, 0]]


def test_rtl_interlock_matches_model():
    img = random_image(4, (4,), 0, n_spheres=3, n_obstacles=9, act_dim=2,
                       stop_distance_m=0.2, slow_distance_m=0.4, pred_stop_distance_m=0.1,
                       pred_slow_distance_m=0.3)
    rng = np.random.default_rng(5)
    sph, obs, valid = equality_cases(img, rng, 36)
    want_st, want_d2 = il.interlock(img, sph, obs, valid)
    assert len(set(want_st.tolist())) == 3
    dut = Interlock(img)
    got = []

    async def tb(ctx):
        for b in range(len(sph)):
            words = geometry_stream(img, sph[b], obs[b], valid[b])
            assert len(words) == geometry_words(img.n_spheres, img.n_obstacles)
            ctx.set(dut.result.ready, 1)
            for w in words:
                ctx.set(dut.geo.valid, 1)
                ctx.set(dut.geo.payload, w)
                await ctx.tick().until(dut.geo.ready)
            ctx.set(dut.geo.valid, 0)
            n = len(words)
            while not ctx.get(dut.result.valid):
                await ctx.tick()
                n += 1
            res = dut.result.payload
            got.append((ctx.get(res.status), ctx.get(res.min_d2), n + 1))  # both ends
            await ctx.tick()

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(tb)
    sim.run()
    assert [g[0] for g in got] == want_st.tolist()
    assert [g[1] for g in got] == want_d2.tolist()
    assert {g[2] for g in got} == {dut.latency}
