"""cocotb co-simulation of the exported accelerator on Icarus, bit exact: small shapes.

One Icarus build per configuration, one simulation run per test with many
vectors, sized for ``make test`` (``armreflex hw verify --vectors N`` runs any
number): 600 vectors with stalls, resets and a reload, 2,000 without stalls.
The actor shapes and the residual add are in ``test_cosim_actors.py``.
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from armreflex.hw_model.image import random_image
from armreflex.hw_model.interlock import InterlockConfig
from armreflex.rtl.harness import runner as cosim
from armreflex.rtl.harness import vectors

pytestmark = pytest.mark.skipif(shutil.which("iverilog") is None, reason="iverilog not installed")


def test_small_backpressure_reset_reload(bit_exact):
    """600 vectors, random stalls on all streams, 25 mid-decision resets, a weight reload."""
    cfg = InterlockConfig(stop_distance_m=0.6, slow_distance_m=1.0, pred_stop_distance_m=0.4,
                          pred_slow_distance_m=0.9, n_spheres=2, n_obstacles=2)
    kw = dict(act_dim=2, lut_bits=8, interlock=cfg)
    img = random_image(7, (9, 5), seed=11, **kw)
    img2 = random_image(7, (9, 5), seed=12, **kw)
    vec = vectors.random_vectors(img, 600, seed=1)
    coverage = vectors.threshold_coverage(img, vec)
    print(f"\nthreshold coverage: {coverage:.1%} of 600 vectors at a threshold -1/0/+1")
    assert coverage >= 0.30
    res = cosim.run(img, 4, vec, seed=2, backpressure=True, resets=25, reload_image=img2,
                    reload_at=300)
    assert res.compared == 600
    assert res.resets == 25  # every reset lands inside its decision
    assert set(np.unique(res.want["status"]).tolist()) == {0, 1, 2}
    bit_exact(res)


def test_small_no_stall_latency(bit_exact):
    """2,000 vectors without stalls: the cycle register equals the latency property."""
    cfg = InterlockConfig(stop_distance_m=0.8, slow_distance_m=1.2, n_spheres=1, n_obstacles=1)
    img = random_image(5, (6,), seed=21, act_dim=3, lut_bits=6, interlock=cfg)
    vec = vectors.random_vectors(img, 2000, seed=3)
    res = cosim.run(img, 2, vec, backpressure=False)
    bit_exact(res)
    assert set(res.cycles.tolist()) == {res.latency}
