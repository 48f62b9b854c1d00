"""hw_model arithmetic: rounding, saturation, LUT indexing, error against float."""

from __future__ import annotations

import numpy as np
from armreflex.hw_model import formats as fmt
from armreflex.hw_model import mlp
from armreflex.hw_model.image import random_float_actor, random_image, tanh_lut


def test_round_shift_half_up_and_saturation():
    x = np.array([5, 6, 7, -5, -6, -7, 0, -1, 1])
    # shift 2: 5/4 = 1.25 -> 1; 6/4 = 1.5 -> 2 (tie up); -6/4 = -1.5 -> -1 (tie toward +inf)
    assert fmt.round_shift(x, 2).tolist() == [1, 2, 2, -1, -1, -2, 0, 0, 0]
    assert fmt.round_shift(x, 0).tolist() == x.tolist()
    assert fmt.requantize(np.array([1 << 40, -(1 << 40), 70000]), 1).tolist() == [
        32767, -32768, 32767]
    assert fmt.quantize_float(np.array([0.5, -0.5, 1e9, -1e9]), 0, 16).tolist() == [
        1, 0, 32767, -32768]


def test_lut_index_covers_int16():
    img = random_image(4, (4,), 0, n_spheres=1, n_obstacles=1, lut_bits=6)
    z = np.array([-32768, -32768 + 1023, -32768 + 1024, -1, 0, 32767])
    assert mlp.lut_index(img, z).tolist() == [0, 0, 1, 31, 32, 63]
    lut = tanh_lut(6, 12, 15, 0.1)
    assert lut[0] < 0 < lut[-1] and np.all(np.diff(lut) >= 0)
    assert np.max(np.abs(lut)) <= round(0.1 * 2**15)


def test_accumulator_cannot_wrap():
    # the worst case fan-in: every product -32768*-32768 plus the largest bias
    worst = fmt.MAX_FAN_IN * (1 << 30) + (1 << 31) + (1 << 29)
    assert worst < 1 << (fmt.ACC_BITS - 1)
    img = random_image(fmt.MAX_FAN_IN, (), 0, n_spheres=1, n_obstacles=1, act_dim=2)
    img.weights[0][:] = -32768
    x = np.full((1, fmt.MAX_FAN_IN), -32768)
    acc = mlp.layer_accumulate(x, img.weights[0], img.biases[0])
    assert acc[0, 0] == fmt.MAX_FAN_IN * (1 << 30) + int(img.biases[0][0])
    assert mlp.forward_layers(img, x)[1][0, 0] == 32767  # saturated z


def test_error_against_float_shipped_shape():
    """Measured error of the integer actor against the float network (documented)."""
    sizes = (69, 96, 96, 6)
    Ws, bs = random_float_actor(sizes, seed=0)
    img = random_image(69, (96, 96), seed=0)
    rng = np.random.default_rng(0)
    x = np.clip(rng.normal(0.0, 1.0, size=(20000, 69)), -4.0, 4.0)
    y_int = mlp.dequantize_action(img, mlp.forward_int(img, mlp.quantize_input(img, x)))
    err = np.abs(y_int - mlp.float_forward((Ws, bs), x))
    print(f"\n|error| vs float, rad: max {err.max():.2e}, mean {err.mean():.2e}, "
          f"p99 {np.quantile(err, 0.99):.2e} (action range ±0.1)")
    assert err.max() < 1e-3
    assert err.mean() < 2e-4


def test_output_clip_fires_below_the_lut_maximum():
    """With an action limit below the LUT's largest entry the clip, not the table, bounds y."""
    import dataclasses

    img = random_image(4, (4,), 0, n_spheres=1, n_obstacles=1, lut_bits=6)
    small = dataclasses.replace(img, action_limit=int(img.lut.max()) // 2)
    x = np.array([[32767] * 4, [-32768] * 4, [0] * 4])
    y_full, y_small = mlp.forward_int(img, x), mlp.forward_int(small, x)
    assert np.abs(y_small).max() == small.action_limit < np.abs(y_full).max()
    np.testing.assert_array_equal(y_small, np.clip(y_full, -small.action_limit,
                                                   small.action_limit))
