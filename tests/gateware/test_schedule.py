"""The engine's static schedule: lane plans, memory contents, latency, reload rules."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from armreflex.hw_model.image import random_image
from armreflex.hw_model.interlock import InterlockConfig
from armreflex.rtl.gateware import schedule as sch


def test_shipped_shape_latency_at_default_lanes():
    img = random_image(69, (96, 96), seed=0)
    assert sch.DEFAULT_LANES == 24
    assert sch.latency_cycles(img, sch.DEFAULT_LANES) == 702  # 714 with full hidden drains
    assert sch.latency_cycles(img, sch.DEFAULT_LANES) <= 1.10 * sch.ideal_cycles(img, 24)


@pytest.mark.parametrize(("sizes", "lanes"), [((7, (9, 5), 2), 4), ((13, (11,), 1), 5),
                                              ((6, (8, 4), 3), 8), ((69, (96, 96), 6), 24)])
def test_weight_words_hold_every_weight_once(sizes, lanes):
    obs, hidden, act = sizes
    img = random_image(obs, hidden, seed=1, act_dim=act, n_spheres=1, n_obstacles=1)
    mem = sch.weight_words(img, lanes)
    plans = sch.plan(img, lanes)
    for lp, w in zip(plans, img.weights, strict=True):
        block = mem[:, lp.weight_base: lp.weight_base + lp.passes * lp.issues]
        # the lanes hold this layer's weights and zeros only (padding)
        assert sorted(block[block != 0].tolist()) == sorted(w[w != 0].tolist())
        if lp.groups > 1:
            assert lp.passes == 1 and lp.issues == -(-lp.d_in // lp.groups)
        else:
            assert lp.passes == -(-lp.d_out // lanes) and lp.issues == lp.d_in


def test_config_map_addresses_are_distinct():
    img = random_image(7, (9, 5), seed=2, act_dim=2, n_spheres=1, n_obstacles=1)
    writes = sch.config_writes(img, 4)
    addrs = [a for a, _ in writes]
    assert len(addrs) == len(set(addrs))
    assert max(addrs) < 1 << sch.config_map(img, 4).addr_bits


def test_reload_compatibility_covers_the_interlock():
    a = random_image(7, (9, 5), seed=4, act_dim=2, n_spheres=1, n_obstacles=1)
    assert sch.reload_compatible(a, random_image(7, (9, 5), seed=5, act_dim=2, n_spheres=1,
                                                 n_obstacles=1))
    other = InterlockConfig(stop_distance_m=0.05, n_spheres=1, n_obstacles=1)
    assert not sch.reload_compatible(a, random_image(7, (9, 5), seed=5, act_dim=2,
                                                     interlock=other))
    assert not sch.reload_compatible(a, dataclasses.replace(a, action_limit=a.action_limit - 1))


def test_lanes_must_be_positive():
    img = random_image(4, (4,), seed=0, act_dim=2, n_spheres=1, n_obstacles=1)
    with pytest.raises(ValueError, match="lanes"):
        sch.plan(img, 0)
    assert np.isclose(sch.ideal_cycles(img, 2), img.total_macs / 2)


def _residual(seed, hint_scale=4096.0, index=9, gain=0.5):
    scale = np.full(69, 4096.0)
    scale[index:index + 6] = hint_scale
    return random_image(69, (64, 64), seed=seed, residual_gain=gain, residual_index=index,
                        input_scale=scale)


def test_residual_add_costs_one_output_cycle():
    """69-64-64-6 (the residual actor's size) at 24 lanes: 433 cycles, 434 with the add."""
    plain = random_image(69, (64, 64), seed=0)
    res = _residual(0)
    assert sch.latency_cycles(plain, 24) == 433
    assert sch.latency_cycles(res, 24) == 433 + sch.RESIDUAL_ADD_CYCLES == 434
    assert sch.output_cycles(res) == sch.output_cycles(plain) + 1 == 3 + 6 + 1
    np.testing.assert_array_equal(sch.weight_words(res, 24), sch.weight_words(plain, 24))


def test_reload_compatibility_covers_the_residual_add():
    a = _residual(1)
    assert sch.reload_compatible(a, _residual(2))
    assert not sch.reload_compatible(a, random_image(69, (64, 64), seed=2))  # no add
    assert not sch.reload_compatible(a, _residual(2, hint_scale=3276.8))  # other mul, shift
    assert not sch.reload_compatible(a, _residual(2, index=10))
    assert not sch.reload_compatible(a, _residual(2, gain=0.25))  # other table


@pytest.mark.parametrize(("sizes", "lanes", "gaps"), [
    ((69, (64, 64), 6), 24, (0, 0, 9)),   # the shipped shape: both hidden drains vanish
    ((69, (96, 96), 6), 24, (0, 0, 9)),
    ((7, (9, 5), 2), 4, (0, 4, 7)),       # pass 1 of layer 1 is read at k = 4 // 2
    ((13, (11,), 1), 5, (4, 10)),         # pass 2 read at k = 10 // 5 = 2: 6 - 2
    ((6, (8, 4), 3), 8, (6, 7, 7)),       # one pass, read at k = 0: the full drain
])
def test_layer_gaps(sizes, lanes, gaps):
    """A row-mode hidden layer waits only until its last pass's neurons are written."""
    obs, hidden, act = sizes
    img = random_image(obs, hidden, seed=0, act_dim=act, n_spheres=1, n_obstacles=1)
    plans = sch.plan(img, lanes)
    assert tuple(lp.wait for lp in plans) == gaps
    assert plans[-1].wait == plans[-1].drain
    issue = sum(lp.passes * lp.issues for lp in plans)
    assert sch.latency_cycles(img, lanes) == issue + sum(gaps) + sch.output_cycles(img)
    with pytest.raises(ValueError, match="row-mode"):
        sch.overlap_gap(dataclasses.replace(plans[0], groups=2), plans[-1], lanes)
