"""cocotb co-simulation of the exported accelerator on Icarus, bit exact against hw_model.

One Icarus build per configuration, one simulation run per test with many
vectors. Vector counts: 6,000 + 4,000 on small shapes, 200 on the shipped
69-96-96-6 actor.
"""

from __future__ import annotations

import glob
import shutil
from pathlib import Path

import numpy as np
import pytest
from armreflex.common.files import models_dir
from armreflex.hw_model.image import load_image, random_image
from armreflex.hw_model.interlock import InterlockConfig
from armreflex.rtl.gateware.schedule import DEFAULT_LANES
from armreflex.rtl.harness import runner as cosim
from armreflex.rtl.harness import vectors

pytestmark = pytest.mark.skipif(shutil.which("iverilog") is None, reason="iverilog not installed")
VECTOR_DIR = Path(__file__).parent / "vectors"


def _check(res: cosim.CosimResult) -> None:
    for key in ("action", "status", "min_d2"):
        np.testing.assert_array_equal(res.got[key], res.want[key], err_msg=key)
    assert res.mismatched == 0


def test_small_backpressure_reset_reload():
    """4,000 vectors, random stalls on all streams, 25 mid-decision resets, a weight reload."""
    cfg = InterlockConfig(stop_distance_m=0.6, slow_distance_m=1.0, pred_stop_distance_m=0.4,
                          pred_slow_distance_m=0.9, n_spheres=2, n_obstacles=2)
    kw = dict(act_dim=2, lut_bits=8, interlock=cfg)
    img = random_image(7, (9, 5), seed=11, **kw)
    img2 = random_image(7, (9, 5), seed=12, **kw)
    vec = vectors.random_vectors(img, 4000, seed=1)
    coverage = vectors.threshold_coverage(img, vec)
    print(f"\nthreshold coverage: {coverage:.1%} of 4000 vectors at a threshold -1/0/+1")
    assert coverage >= 0.30
    res = cosim.run(img, 4, vec, seed=2, backpressure=True, resets=25, reload_image=img2,
                    reload_at=2000)
    assert res.compared == 4000
    assert res.resets == 25  # every reset lands inside its decision
    assert set(np.unique(res.want["status"]).tolist()) == {0, 1, 2}
    _check(res)


def test_small_no_stall_latency():
    """6,000 vectors without stalls: the cycle register equals the latency property."""
    cfg = InterlockConfig(stop_distance_m=0.8, slow_distance_m=1.2, n_spheres=1, n_obstacles=1)
    img = random_image(5, (6,), seed=21, act_dim=3, lut_bits=6, interlock=cfg)
    vec = vectors.random_vectors(img, 6000, seed=3)
    res = cosim.run(img, 2, vec, backpressure=False)
    _check(res)
    assert set(res.cycles.tolist()) == {res.latency}


def test_shipped_shape():
    """200 vectors on the shipped 69-96-96-6 shape and interlock, default lanes, stalls, a reset."""
    img = random_image(69, (96, 96), seed=0)
    vec = vectors.random_vectors(img, 200, seed=4)
    res = cosim.run(img, DEFAULT_LANES, vec, seed=5, backpressure=True, resets=1)
    assert res.compared == 200
    assert res.resets == 1
    _check(res)


@pytest.mark.skipif(not glob.glob(str(VECTOR_DIR / "*.npz")),
                    reason="no recorded episode vectors in tests/rtl/vectors/")
def test_recorded_episode_vectors():
    """Decisions recorded from sim episodes (tests/rtl/record_vectors.py).

    They run on a 69-16-6 actor with the recorded interlock sizes (the
    shipped input layout; a narrow hidden layer keeps make test fast), and on
    the shipped image as well when models/local_sac_image.npz exists.
    """
    shipped = models_dir() / "local_sac_image.npz"
    for path in sorted(VECTOR_DIR.glob("*.npz")):
        d, s, m = vectors.recorded_shapes(path)
        configs = [(random_image(d, (16,), seed=0, n_spheres=s, n_obstacles=m), 16)]
        if shipped.exists():
            img = load_image(shipped)
            if (img.obs_dim, img.n_spheres, img.n_obstacles) == (d, s, m):
                configs.append((img, DEFAULT_LANES))
        for img, lanes in configs:
            vec = vectors.load_recorded(path, img)
            res = cosim.run(img, lanes, vec, backpressure=True)
            assert res.compared == len(vec["obs"])
            _check(res)
