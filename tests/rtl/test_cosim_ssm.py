"""cocotb co-simulation of the accelerator with the speed-and-separation interlock, bit exact.

Every boundary of every branch of hw_model's SSM rule (the floor, the
closing term, the slow band, the retreat rule: :data:`vectors.SSM_CASES`)
recurs in the vector sets, and each decision's action words, status and
``min_d2`` are compared with hw_model by equality. The shipped actor under
SSM on 24 lanes measures the cycles of a decision at the shipped shape.
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from armreflex.common.files import models_dir
from armreflex.hw_model.image import load_image, random_image
from armreflex.hw_model.interlock import InterlockConfig
from armreflex.rtl.gateware.interlock import image_interlock_latency
from armreflex.rtl.gateware.schedule import DEFAULT_LANES
from armreflex.rtl.harness import runner as cosim
from armreflex.rtl.harness import vectors

pytestmark = pytest.mark.skipif(shutil.which("iverilog") is None, reason="iverilog not installed")


def _cases_hit(img, res, vec) -> None:
    """Each boundary case is in the set, and (retreat on) has its own status."""
    counts = vectors.ssm_case_statuses(img, vec)
    assert min(counts.values()) >= 1, counts
    if img.ssm.retreat:
        for k, want in enumerate(vectors.SSM_CASES.values()):
            assert set(res.want["status"][vec["case"] == k].tolist()) == {int(want)}
    assert set(np.unique(res.want["status"]).tolist()) == {0, 1, 2}


@pytest.mark.parametrize("kw", [{"min_closing_speed_mps": 1.6}, {"retreat": False}],
                         ids=["floor-retreat", "no-retreat"])
def test_small_ssm_backpressure_resets(bit_exact, kw):
    """240 vectors, random stalls on all streams, 6 mid-decision resets."""
    cfg = InterlockConfig(mode="ssm", n_spheres=3, n_obstacles=2,
                          sphere_radii_m=(0.1, 0.08, 0.064), **kw)
    img = random_image(7, (9, 5), seed=11, act_dim=2, lut_bits=8, interlock=cfg)
    vec = vectors.random_vectors(img, 240, seed=4)
    res = cosim.run(img, 4, vec, seed=2, backpressure=True, resets=6)
    assert res.compared == 240 and res.resets == 6
    bit_exact(res)
    _cases_hit(img, res, vec)


def test_shipped_actor_under_ssm_cycles(bit_exact):
    """The shipped 69-64-64-6 actor with SSM (12 spheres, 5 obstacles) on 24 lanes.

    No stalls: every decision's ``cycles`` is the latency, the engine's 393;
    the SSM interlock (load, spheres, pairs, drain) and the action words take
    fewer, beside it.
    """
    from armreflex.app.hw_cli import with_mode

    shipped = models_dir() / "local_sac_image.npz"
    if not shipped.exists():
        pytest.skip("no shipped image")
    img, _ = with_mode(load_image(shipped), "ssm")
    assert img.ssm is not None and img.n_spheres == 12 and img.n_obstacles == 5
    vec = vectors.random_vectors(img, 2 * len(vectors.SSM_CASES) + 6, seed=7)
    res = cosim.run(img, DEFAULT_LANES, vec, backpressure=False)
    bit_exact(res)
    _cases_hit(img, res, vec)
    assert image_interlock_latency(img) + img.act_dim == 103 + 12 + 3 * 60 + 26 + 6 == 327
    assert set(res.cycles.tolist()) == {res.latency} == {393}
