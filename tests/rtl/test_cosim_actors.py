"""cocotb co-simulation on Icarus, bit exact against hw_model: actor shapes and the residual add.

The previous 69-96-96-6 actor (40 vectors, stalls, a reset), the residual
add on a small shape (300 vectors: the shared multiplier) and on the shipped
69-64-64-6 residual actor (80 vectors: the quantiser's hint scaling), and
decisions recorded from sim episodes on the shipped image.
"""

from __future__ import annotations

import glob
import shutil
from pathlib import Path

import numpy as np
import pytest
from armreflex.common.files import models_dir
from armreflex.hw_model.image import load_image, random_image, residual_input_scale
from armreflex.hw_model.interlock import InterlockConfig
from armreflex.rtl.gateware.schedule import DEFAULT_LANES
from armreflex.rtl.harness import runner as cosim
from armreflex.rtl.harness import vectors

pytestmark = pytest.mark.skipif(shutil.which("iverilog") is None, reason="iverilog not installed")
VECTOR_DIR = Path(__file__).parent / "vectors"


def test_previous_actor_shape(bit_exact):
    """40 vectors on the 69-96-96-6 shape and interlock, default lanes, stalls, a reset."""
    img = random_image(69, (96, 96), seed=0)
    vec = vectors.random_vectors(img, 40, seed=4)
    res = cosim.run(img, DEFAULT_LANES, vec, seed=5, backpressure=True, resets=1)
    assert res.compared == 40
    assert res.resets == 1
    bit_exact(res)


def _residual_image(obs, hidden, act, index, hint_scale, seed, **kw):
    scale = np.full(obs, 4096.0)
    scale[index:index + act] = hint_scale
    return random_image(obs, hidden, seed=seed, act_dim=act, residual_gain=0.5,
                        residual_index=index, input_scale=scale, **kw)


def _with_hints(img, vec, seed):
    """A third of the vectors get hints at exactly ±1 (the bound the clip meets)."""
    rng = np.random.default_rng(seed)
    sl, one = img.residual_slice, round(img.input_scale[img.residual_index])
    rows = rng.random(len(vec["obs"])) < 1 / 3
    vec["obs"][rows, sl] = rng.choice([-one, one], size=(int(rows.sum()), sl.stop - sl.start))
    return vec


def test_residual_small_backpressure_reset_reload(bit_exact):
    """300 vectors on a residual 7-9-5-2 actor with Q3.12 hints (the shared multiplier,
    13107/2**14), stalls on all streams, 3 resets and a weight reload."""
    cfg = InterlockConfig(stop_distance_m=0.6, slow_distance_m=1.0, n_spheres=2, n_obstacles=2)
    kw = dict(lut_bits=8, interlock=cfg)
    img = _residual_image(7, (9, 5), 2, 3, 4096.0, seed=11, **kw)
    img2 = _residual_image(7, (9, 5), 2, 3, 4096.0, seed=12, **kw)
    assert (img.residual_mul, img.residual_shift) == (13107, 14)
    vec = _with_hints(img, vectors.random_vectors(img, 300, seed=6), seed=7)
    res = cosim.run(img, 4, vec, seed=8, backpressure=True, resets=3, reload_image=img2,
                    reload_at=150)
    assert res.compared == 300 and res.resets == 3
    assert set(np.unique(res.want["status"]).tolist()) == {0, 1, 2}
    assert np.any(np.abs(res.want["action"]) == img.action_limit)  # the clip of the sum
    bit_exact(res)


def test_residual_new_shipped_shape(bit_exact):
    """80 vectors on a residual 69-64-64-6 actor (hint at dq_hint, inputs 9..14, scaled
    as the quantiser does: no multiplier), default lanes, a reset; no stalls (the small
    residual test has them), so every ``cycles`` equals the latency: the engine's 393
    (row and multi-pass split segments), above the interlock's 192 + 6 action words
    (12 spheres, 5 obstacles, three squarers)."""
    img = _residual_image(69, (64, 64), 6, 9, residual_input_scale(0.1), seed=0)
    assert (img.residual_mul, img.residual_shift) == (1, 0)
    vec = _with_hints(img, vectors.random_vectors(img, 80, seed=9), seed=10)
    res = cosim.run(img, DEFAULT_LANES, vec, seed=11, backpressure=False, resets=1)
    assert res.compared == 80 and res.resets == 1
    bit_exact(res)
    assert set(res.cycles.tolist()) == {res.latency} == {393}


@pytest.mark.skipif(not glob.glob(str(VECTOR_DIR / "*.npz")),
                    reason="no recorded episode vectors in tests/rtl/vectors/")
def test_recorded_episode_vectors(bit_exact):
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
            bit_exact(res)
