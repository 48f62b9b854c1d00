"""Quantisation round trip: float actor → image file → integer actor close to float."""

from __future__ import annotations

import numpy as np
import pytest
from armreflex.hw_model import mlp as hwm
from armreflex.hw_model.image import load_image, random_float_actor
from armreflex.hw_model.interlock import InterlockConfig
from armreflex.sim import kinematics as kin
from armreflex.sw.observation import OBS_DIM, OBS_LAYOUT_VERSION
from armreflex.sw.policy_io import MLPPolicy
from armreflex.training import quantize as qz


@pytest.fixture()
def actor():
    w, b = random_float_actor((OBS_DIM, 32, 32, 6), seed=11)
    return MLPPolicy(w, b, head="tanh", action_scale=0.1, meta={"source": "local_sac.zip"})


def test_round_trip_through_the_image_file(tmp_path, actor):
    rng = np.random.default_rng(0)
    calib = np.clip(rng.normal(0, 1, (2000, OBS_DIM)), -4, 4)
    image = qz.quantize(actor, calib, "test")
    path = image.save(tmp_path / "actor_image.npz")
    back = load_image(path)
    assert back.sha256() == image.sha256()
    assert back.obs_layout_version == OBS_LAYOUT_VERSION
    assert back.n_spheres == kin.N_SPHERES and back.n_obstacles == qz.INTERLOCK.n_obstacles
    assert back.interlock == qz.INTERLOCK.on_grid(back.pos_frac)
    held = np.clip(rng.normal(0, 1, (500, OBS_DIM)), -4, 4)
    err = qz.action_error(actor, back, held)
    assert err["n_vectors"] == 500
    assert err["max_abs_rad"] < 1e-3 and err["mean_abs_rad"] < 2e-4
    # the same integers from the saved and the in-memory image
    x = hwm.quantize_input(back, held)
    np.testing.assert_array_equal(hwm.forward_int(back, x), hwm.forward_int(image, x))


def test_missing_or_wrong_models_are_refused(tmp_path, actor):
    with pytest.raises(qz.QuantizeError, match="no such model"):
        qz.load_float_actor(tmp_path / "nope.zip")
    (tmp_path / "lonely.zip").write_bytes(b"PK")
    with pytest.raises(qz.QuantizeError, match="no exported actor"):
        qz.load_float_actor(tmp_path / "lonely.zip")
    w, b = random_float_actor((10, 8, 6), seed=1)
    MLPPolicy(w, b, head="argmax").save(tmp_path / "ppo.npz")
    with pytest.raises(qz.QuantizeError, match="not a continuous tanh actor"):
        qz.load_float_actor(tmp_path / "ppo.npz")


def test_calibration_and_deployment_use_one_interlock(actor):
    """The quantiser, the controller's float-only fallback (calibration runs) and the
    shipped images all carry the one default InterlockConfig."""
    from armreflex.common.files import models_dir
    from armreflex.sw.controller import HRLController, spec_for_actor

    assert qz.INTERLOCK == InterlockConfig()  # the shipped settings are the defaults
    calibrated = qz.quantize(actor, np.zeros((4, OBS_DIM)), "test")
    ctl = HRLController(spec_for_actor(actor), actor, None, backend="float")
    try:
        fallback = ctl.image
    finally:
        ctl.close()
    want = InterlockConfig().on_grid(calibrated.pos_frac)
    assert calibrated.interlock == want
    assert fallback.interlock == want
    assert (fallback.stop_sq, fallback.slow_sq, fallback.slow_factor) == (
        calibrated.stop_sq, calibrated.slow_sq, calibrated.slow_factor)
    shipped = sorted(models_dir().glob("*_image.npz"))
    assert shipped, "no shipped images"
    for path in shipped:
        img = load_image(path)
        assert img.interlock == InterlockConfig().on_grid(img.pos_frac), path.name
        assert (img.stop_sq, img.slow_sq) == (calibrated.stop_sq, calibrated.slow_sq), path.name
