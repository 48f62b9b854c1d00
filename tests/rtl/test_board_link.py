"""Whole decisions through the SPI host link on Icarus, bit exact against hw_model.

The shipped image (69-64-64-6, residual) on 24 lanes, SCLK at the documented maximum
(f_sys / 8) and asynchronous to the system clock.
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from armreflex.common.files import models_dir
from armreflex.hw_model.image import load_image
from armreflex.rtl.gateware.host_link import Flag
from armreflex.rtl.gateware.schedule import DEFAULT_LANES
from armreflex.rtl.harness import vectors
from armreflex.rtl.harness.link_bench import run_link

pytestmark = pytest.mark.skipif(shutil.which("iverilog") is None, reason="iverilog not installed")
N_DECISIONS = 2  # ~20k system clock cycles each at the top SCLK; Icarus runs ~1k cycles/s here


def test_shipped_image_decisions_over_spi():
    img = load_image(models_dir() / "local_sac_image.npz")
    vec = vectors.random_vectors(img, N_DECISIONS, seed=2026)
    res = run_link(img, DEFAULT_LANES, vec)
    for key in ("action", "status", "min_d2"):
        np.testing.assert_array_equal(res.got[key], res.want[key], err_msg=key)
    assert res.mismatched == 0
    np.testing.assert_array_equal(res.got["cycles"], np.full(N_DECISIONS, res.latency))
    np.testing.assert_array_equal(res.got["decisions"], np.arange(1, N_DECISIONS + 1))
    flags = res.got["flags"]
    assert np.all(flags & Flag.DONE) and not np.any(flags & (Flag.ERROR | Flag.INFLIGHT))
    assert np.all(res.got["polls"] >= 1)
