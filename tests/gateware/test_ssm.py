"""The Amaranth SSM interlock against hw_model, bit exact, at every boundary of every branch."""

from __future__ import annotations

import numpy as np
import pytest
from amaranth.sim import Simulator
from armreflex.hw_model import codec
from armreflex.hw_model import interlock as il
from armreflex.hw_model.image import random_image
from armreflex.hw_model.interlock import InterlockConfig, Status
from armreflex.rtl.gateware.interlock import image_interlock_latency, make_interlock
from armreflex.rtl.gateware.ssm import SsmInterlock, ssm_latency
from armreflex.rtl.harness import vectors
from armreflex.rtl.harness.streams import StreamDriver, amaranth_decision


def ssm_image(n_spheres=3, n_obstacles=2, **kw):
    radii = tuple(0.06 + 0.01 * i for i in range(n_spheres))
    cfg = InterlockConfig(mode="ssm", n_spheres=n_spheres, n_obstacles=n_obstacles,
                          sphere_radii_m=radii, **kw)
    return random_image(4, (4,), 0, act_dim=2, interlock=cfg)


def run_ssm(img, vec, seed=None):
    """Every vector through the block; per decision (status, min_d2, cycles)."""
    dut = SsmInterlock(img)
    geo = vectors.geometry(img, vec)
    rng = None if seed is None else np.random.default_rng(seed)
    got = []

    async def tb(ctx):
        for b in range(len(geo)):
            driver = StreamDriver({"geo": geo[b]}, 1, rng=rng, timeout_cycles=10 * dut.latency)
            n = await amaranth_decision(ctx, driver, {"geo": dut.geo}, dut.result)
            res = driver.got[0]
            got.append((int(res.status), int(res.min_d2), n))

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(tb)
    sim.run()
    return got, dut.latency


def _want(img, vec):
    return il.ssm_interlock(img, vec["spheres"], vec["sphere_reach"], vec["obstacles"],
                            vec["obstacle_reach"], vec["valid"])


@pytest.mark.parametrize("kw", [{"min_closing_speed_mps": 1.6}, {"retreat": False}],
                         ids=["floor-retreat", "no-retreat"])
def test_rtl_ssm_matches_model_at_every_boundary(kw):
    img = ssm_image(**kw)
    vec = vectors.ssm_vectors(img, 2 * len(vectors.SSM_CASES) + 12, seed=3)
    assert min(vectors.ssm_case_statuses(img, vec).values()) >= 1
    want_st, want_d2 = _want(img, vec)
    if img.ssm.retreat:  # the cases' own statuses (retreat on)
        for k, (_, status) in enumerate(vectors.SSM_CASES.items()):
            assert set(want_st[vec["case"] == k].tolist()) == {int(status)}
    assert len(set(want_st.tolist())) == 3
    got, latency = run_ssm(img, vec)
    assert [g[0] for g in got] == want_st.tolist()
    assert [g[1] for g in got] == want_d2.tolist()
    assert {g[2] for g in got} == {latency}
    assert latency == ssm_latency(img) == image_interlock_latency(img)
    geo_words = codec.image_geometry_length(img)
    assert latency == geo_words + 3 + 3 * 3 * 2 + 5 + 17 + 4


def test_rtl_ssm_under_backpressure_extreme_words():
    img = ssm_image(n_spheres=2, n_obstacles=17)  # two valid words
    vec = vectors.ssm_vectors(img, 10, seed=5, boundary_every=3)
    vec["spheres"][0] = 32767
    vec["obstacles"][0] = -32768  # the largest differences and squares
    vec["sphere_reach"][0] = -32768
    vec["obstacle_reach"][0] = 32767
    vec["valid"][0] = True
    want_st, want_d2 = _want(img, vec)
    got, latency = run_ssm(img, vec, seed=9)
    assert [g[0] for g in got] == want_st.tolist()
    assert [g[1] for g in got] == want_d2.tolist()
    assert min(g[2] for g in got) >= latency


@pytest.mark.filterwarnings("ignore:.*created but never used")
def test_make_interlock_picks_the_mode():
    made = [make_interlock(ssm_image()), make_interlock(random_image(4, (4,), 0, act_dim=2))]
    for block in made:
        block._MustUse__silence = True  # built to look at, never elaborated
    assert isinstance(made[0], SsmInterlock) and not isinstance(made[1], SsmInterlock)
    with pytest.raises(ValueError, match="SSM"):
        SsmInterlock(made[1].image)
    assert Status.STOP == 2
