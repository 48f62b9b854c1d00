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


def _residual_actor(gain=0.5):
    from armreflex.sw.observation import FIELDS

    hint = FIELDS["dq_hint"].slice
    w, b = random_float_actor((OBS_DIM, 64, 64, 6), seed=12)
    return MLPPolicy(w, b, head="residual", action_scale=0.1, residual_gain=gain,
                     residual_index=hint.start, meta={"source": "local_sac.zip"}), hint


def test_residual_actor_quantises_within_tolerance(tmp_path):
    """A residual actor: the image carries the add (hint index, gain, no multiplier), and the
    fixed-point action stays within the float-vs-fixed tolerance of the float actor's
    0.1·clip(hint + g·tanh(z), ±1), hints at ±1 included."""
    actor, hint = _residual_actor()
    rng = np.random.default_rng(0)

    def observations(n):
        x = np.clip(rng.normal(0, 1, (n, OBS_DIM)), -4, 4)
        x[:, hint] = rng.uniform(-1, 1, (n, 6))
        x[: n // 10, hint] = rng.choice([-1.0, 1.0], (n // 10, 6))  # the hint at its bound
        return x

    image = qz.quantize(actor, observations(2000), "test")
    assert image.residual and image.format_version == 2
    assert image.residual_index == hint.start == 9 and image.residual_gain == 0.5
    assert (image.residual_mul, image.residual_shift) == (1, 0)  # h = the hint word
    np.testing.assert_array_equal(image.input_offset[hint], 0.0)
    back = load_image(image.save(tmp_path / "residual_image.npz"))
    assert back.sha256() == image.sha256()
    held = observations(1000)
    err = qz.action_error(actor, back, held)
    assert err["max_abs_rad"] < 1e-3 and err["mean_abs_rad"] < 2e-4, err
    # a zero network gives the prior
    fixed = hwm.dequantize_action(back, hwm.forward_int(back, hwm.quantize_input(back, held)))
    assert np.max(np.abs(fixed)) <= back.action_limit / 2**15
    zero = MLPPolicy([w * 0 for w in actor.weights], [b * 0 for b in actor.biases],
                     head="residual", action_scale=0.1, residual_gain=0.5,
                     residual_index=hint.start)
    zimg = qz.quantize(zero, held, "zero")
    prior = hwm.dequantize_action(zimg, hwm.forward_int(zimg, hwm.quantize_input(zimg, held)))
    # to the hint's rounding (half an action LSB) and the table's value at z = 0, which
    # holds 0.1·g·tanh at its bin centre, half a bin (8 z-codes at Q3.12) above 0
    table_at_zero = 0.1 * 0.5 * np.tanh(8 / 4096)
    np.testing.assert_allclose(prior, np.clip(0.1 * held[:, hint], -0.1, 0.1),
                               atol=table_at_zero + 0.5 / 2**15)


def test_residual_of_reads_either_policy_form():
    """residual_of works on an MLPPolicy and on an object with only the attributes."""
    actor, hint = _residual_actor(0.25)
    assert qz.residual_of(actor) == (0.25, hint.start)
    w, b = random_float_actor((OBS_DIM, 8, 6), seed=1)
    assert qz.residual_of(MLPPolicy(w, b, head="tanh", action_scale=0.1)) == (0.0, -1)

    class Bare:  # a policy object from before residual_gain / residual_index existed
        head = "tanh"

    assert qz.residual_of(Bare()) == (0.0, -1)
    np.testing.assert_array_equal(qz.input_scale(actor)[hint], 3276.8)
    np.testing.assert_array_equal(np.delete(qz.input_scale(actor), np.r_[hint]), 4096.0)


def test_calibration_episodes_set_the_image_and_closed_loop_episodes_do_not(tmp_path, actor,
                                                                             monkeypatch):
    """``--calibration-episodes`` picks the calibration set apart from the closed-loop check:
    an image calibrated on 6 episodes is the same with or without a closed-loop check, and
    the same from an actor file in another folder."""
    import json

    from armreflex.app import cli

    calls = []

    def observations(actor, episodes, seed):  # distinct observations per episode count
        calls.append(episodes)
        return np.clip(np.random.default_rng(episodes).normal(0, 1, (50 * episodes, OBS_DIM)),
                       -4, 4) * (1 + episodes / 10)

    def closed_loop(model, actor, image, episodes, seed):
        return {"episodes": episodes, "success_difference": 0.0,
                "float": {"success_rate": 1.0}, "fixed": {"success_rate": 1.0}}

    monkeypatch.setattr(qz, "calibration_observations", observations)
    monkeypatch.setattr(qz, "closed_loop", closed_loop)
    actor.save(tmp_path / "local_sac.npz")
    shas = {}
    for name, extra in (("a", ["--episodes", "0"]),
                        ("b", ["--episodes", "20", "--calibration-episodes", "6"]),
                        ("c", ["--episodes", "20"])):
        calls.clear()
        out = tmp_path / f"{name}_image.npz"
        assert cli.main(["quantize", str(tmp_path / "local_sac.npz"), "--out", str(out),
                         *extra]) == 0
        report = json.loads(out.with_suffix(".json").read_text())
        shas[name] = report["sha256"]
        assert calls[0] == report["calibration_episodes"]
        assert ("closed_loop" in report) == (name != "a")
    assert shas["a"] == shas["b"] != shas["c"]  # c calibrates on its 20 episodes
    other = tmp_path / "elsewhere"  # the same actor in another folder: the same image
    other.mkdir()
    (other / "local_sac.npz").write_bytes((tmp_path / "local_sac.npz").read_bytes())
    assert cli.main(["quantize", str(other / "local_sac.npz"), "--out",
                     str(other / "img.npz"), "--episodes", "0"]) == 0
    assert json.loads((other / "img.json").read_text())["sha256"] == shas["a"]
