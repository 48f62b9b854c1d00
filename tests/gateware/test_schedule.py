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
    for li, w in enumerate(img.weights):
        segs = [lp for lp in plans if lp.layer == li]
        assert sum(lp.d_out for lp in segs) == w.shape[0]
        block = np.concatenate([mem[:, lp.weight_base: lp.weight_base + lp.passes * lp.issues]
                                for lp in segs], axis=1)
        # the lanes hold this layer's weights and zeros only (padding)
        assert sorted(block[block != 0].tolist()) == sorted(w[w != 0].tolist())
        for lp in segs:
            width = lp.lanes_per_group(lanes)
            assert lp.groups * width <= lanes
            assert lp.passes == -(-lp.d_out // width) and lp.issues == -(-lp.d_in // lp.groups)
            if lp.groups > 1 and lp.passes > 1:
                assert lanes % width == 0 and lp.issues >= lp.groups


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
    """69-64-64-6 (the residual actor's size) at 24 lanes: 392 cycles, 393 with the add."""
    plain = random_image(69, (64, 64), seed=0)
    res = _residual(0)
    assert sch.latency_cycles(plain, 24) == 392
    assert sch.latency_cycles(res, 24) == 392 + sch.RESIDUAL_ADD_CYCLES == 393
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
    # the shipped shape: each hidden layer is a row pass and 5 split passes (G=3, W=8);
    # no hidden drain is left
    ((69, (64, 64), 6), 24, (0, 0, 0, 0, 9)),
    ((69, (96, 96), 6), 24, (0, 0, 9)),
    ((7, (9, 5), 2), 4, (2, 5, 7)),       # layer 1 (G=2) reads layer 0's pass 2 at k = 8 // 2
    ((13, (11,), 1), 5, (4, 10)),         # pass 2 read at k = 10 // 5 = 2: 6 - 2
    ((6, (8, 4), 3), 8, (6, 7, 7)),       # one pass, read at k = 0: the full drain
])
def test_layer_gaps(sizes, lanes, gaps):
    """A hidden layer waits only until the neurons its next layer reads are written."""
    obs, hidden, act = sizes
    img = random_image(obs, hidden, seed=0, act_dim=act, n_spheres=1, n_obstacles=1)
    plans = sch.plan(img, lanes)
    assert tuple(lp.wait for lp in plans) == gaps
    assert plans[-1].wait == plans[-1].drain
    issue = sum(lp.passes * lp.issues for lp in plans)
    assert sch.latency_cycles(img, lanes) == issue + sum(gaps) + sch.output_cycles(img)


def test_shipped_shape_segments():
    """69-64-64-6 on 24 lanes: 393 issue + wait cycles less the output, near the 371 ideal."""
    img = random_image(69, (64, 64), seed=0)
    plans = sch.plan(img, 24)
    got = [(lp.layer, lp.n0, lp.d_out, lp.groups, lp.lanes_per_group(24), lp.passes, lp.issues)
           for lp in plans]
    assert got == [(0, 0, 24, 1, 24, 1, 69), (0, 24, 40, 3, 8, 5, 23),
                   (1, 0, 24, 1, 24, 1, 64), (1, 24, 40, 3, 8, 5, 22),
                   (2, 0, 6, 4, 6, 1, 16)]
    assert sum(lp.passes * lp.issues for lp in plans) == 374  # ideal 8896 / 24 = 370.7
    assert sch.latency_cycles(img, 24) == 374 + 9 + sch.output_cycles(img) == 392


def test_overlap_gap_counts_every_segment_and_the_reduction():
    """A split-mode segment after a short one: the earlier segment's late writes and the
    snapshot reduction (gap >= G - I_next) both bound the gap."""
    lanes = 24
    a = sch.LayerPlan(8, 24, 1, 1, 8, 0, 0, 0, gap=0, width=24, layer=0, n0=0)
    b = sch.LayerPlan(8, 8, 3, 1, 3, 8, 1, 0, width=8, layer=0, n0=24)
    nxt = sch.LayerPlan(32, 6, 4, 1, 2, 11, 2, 0, width=6, layer=1)
    # same layer: only the reduction counts (G_a = 1 <= I_b)
    assert sch.overlap_gap([a], b, lanes) == 0
    # a ends 3 cycles (b's issues) before b: its neuron 0, read at k = 0, needs 6 - 3 - 0;
    # b's neuron 24 is read at k = 24 // 4: 8 - 0 - 6; the reduction: G_b - I_nxt = 3 - 2
    assert sch.overlap_gap([a, b], nxt, lanes) == max(6 - 3 - 0, 8 - 0 - 6, 3 - 2) == 3
