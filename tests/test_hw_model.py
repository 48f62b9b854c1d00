"""hw_model arithmetic: rounding, saturation, LUT indexing, error against float."""

from __future__ import annotations

import numpy as np
import pytest
from armreflex.hw_model import formats as fmt
from armreflex.hw_model import mlp
from armreflex.hw_model.image import ImageError, random_float_actor, random_image, tanh_lut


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


# -- the residual add --------------------------------------------------------
def _residual_image(scale=4096.0, gain=0.5, index=2, **kw):
    kw = {"n_spheres": 1, "n_obstacles": 1, "act_dim": 3, "lut_bits": 8, **kw}
    return random_image(8, (6,), seed=5, residual_gain=gain, residual_index=index,
                        input_scale=scale, **kw)


def test_residual_term_is_the_hint_in_the_action_format():
    img = _residual_image()  # hint inputs Q3.12: 0.8 action LSB per input LSB
    assert (img.residual_mul, img.residual_shift) == (13107, 14)
    x = np.zeros((4, 8), dtype=np.int64)
    x[:, 2:5] = [[4096, -4096, 0], [1, -1, 2], [32767, -32768, 5], [3, -3, 7]]
    h = mlp.residual_term(img, x)
    want = (x[:, 2:5] * 13107 + (1 << 13)) >> 14  # round half up
    np.testing.assert_array_equal(h, want)
    assert h[0].tolist() == [3277, -3277, 0]  # ±1.0 hint = ±0.1 rad (±3276.75, rounded)
    assert h[2].tolist() == [26213, -26214, 4]  # full scale: ±0.8 rad before the clip
    assert np.abs(h).max() <= 32768
    # the whole action: lut[idx(z)] + h, clipped
    layers = mlp.forward_layers(img, x)
    y_net = img.lut.astype(np.int64)[mlp.lut_index(img, layers[-2])]
    np.testing.assert_array_equal(layers[-1], np.clip(y_net + h, -img.action_limit,
                                                      img.action_limit))
    # the quantiser's hint scale: the hint word is the action word
    exact = _residual_image(scale=np.where(np.arange(8) // 2 == 1, 3276.8, 4096.0),
                            index=2, act_dim=2)
    assert (exact.residual_mul, exact.residual_shift) == (1, 0)
    np.testing.assert_array_equal(mlp.residual_term(exact, x)[:, :2], x[:, 2:4])


def test_residual_clip_saturates_at_the_action_limit():
    """A hint at ±1 (= ±action_limit) plus a correction that pushes the same way: the clip
    holds the sum at ±action_limit. Against the hint, the two cancel and nothing clips."""
    import dataclasses

    img = _residual_image(gain=1.0)
    lim = img.action_limit
    one = 4096  # a hint of 1.0 in Q3.12
    x = np.zeros((2, 8), dtype=np.int64)
    x[0, 2:5], x[1, 2:5] = one, -one
    assert mlp.residual_term(img, x).tolist() == [[lim] * 3, [-lim] * 3]  # ±0.1 rad each

    def pushed(sign):
        """The image with the output bias driving z to its end (tanh = ±1)."""
        biases = [b.copy() for b in img.biases]
        biases[-1][:] = sign * (1 << 30)
        return dataclasses.replace(img, biases=biases)

    for sign in (1, -1):
        push = pushed(sign)
        layers = mlp.forward_layers(push, x)
        z, y = layers[-2], layers[-1]
        assert np.all(z == (32767 if sign > 0 else -32768))  # saturated pre-activation
        y_net = push.lut.astype(np.int64)[mlp.lut_index(push, z)]
        assert np.all(np.abs(y_net) >= lim - 1)  # g·tanh(8)·0.1 rad
        row_same = 0 if sign > 0 else 1  # the hint row that points the same way
        total = y_net + mlp.residual_term(push, x)
        assert np.all(np.abs(total[row_same]) > lim)  # the sum is past the limit ...
        assert y[row_same].tolist() == [sign * lim] * 3  # ... and the clip holds it there
        assert np.all(np.abs(y[1 - row_same]) <= 1)  # hint and correction cancel
        np.testing.assert_array_equal(y, np.clip(total, -lim, lim))


def test_residual_gain_two_reverses_a_saturated_hint():
    """At g = 2 (``fmt.RESIDUAL_GAIN_MAX``) a correction can turn a full hint into the opposite
    full step, which g = 1 cannot: the table holds 2 · action_max, inside the action format."""
    import dataclasses

    assert fmt.RESIDUAL_GAIN_MAX == 2.0
    img = _residual_image(gain=fmt.RESIDUAL_GAIN_MAX)
    lim = img.action_limit
    assert abs(int(img.lut.max()) - 2 * lim) <= 1 and abs(int(img.lut.min()) + 2 * lim) <= 1
    x = np.zeros((1, 8), dtype=np.int64)
    x[0, 2:5] = 4096  # the hint at +1.0: +0.1 rad
    biases = [b.copy() for b in img.biases]
    biases[-1][:] = -(1 << 30)  # tanh = -1
    y = mlp.forward_layers(dataclasses.replace(img, biases=biases), x)[-1]
    assert np.all(y <= -lim + 1)  # the step reversed: about -0.1 rad
    with pytest.raises(ImageError, match="residual_gain"):
        _residual_image(gain=fmt.RESIDUAL_GAIN_MAX + 0.5)


def test_residual_off_is_the_plain_actor():
    """residual_index -1: the same arithmetic, bit for bit (residual_term is zero)."""
    plain = random_image(8, (6,), seed=5, n_spheres=1, n_obstacles=1, act_dim=3, lut_bits=8)
    x = np.random.default_rng(0).integers(-32768, 32768, size=(200, 8))
    assert not plain.residual
    np.testing.assert_array_equal(mlp.residual_term(plain, x), 0)
    lut = plain.lut.astype(np.int64)
    z = mlp.forward_layers(plain, x)[-2]
    np.testing.assert_array_equal(mlp.forward_int(plain, x),
                                  np.clip(lut[mlp.lut_index(plain, z)], -plain.action_limit,
                                          plain.action_limit))


def test_residual_error_against_float():
    """Integer residual actor against the float meaning amax·clip(hint + g·tanh, ±1)."""
    sizes = (69, 64, 64, 6)
    Ws, bs = random_float_actor(sizes, seed=0)
    scale = np.full(69, 4096.0)
    scale[9:15] = 3276.8
    img = random_image(69, (64, 64), seed=0, residual_gain=0.5, residual_index=9,
                       input_scale=scale)
    rng = np.random.default_rng(0)
    x = np.clip(rng.normal(0.0, 1.0, size=(5000, 69)), -4.0, 4.0)
    x[:, 9:15] = rng.uniform(-1.0, 1.0, size=(5000, 6))
    x[:100, 9:15] = rng.choice([-1.0, 1.0], size=(100, 6))  # hints at the bound
    y = mlp.dequantize_action(img, mlp.forward_int(img, mlp.quantize_input(img, x)))
    ref = mlp.float_forward((Ws, bs), x, 0.1, residual_gain=0.5, residual_index=9)
    err = np.abs(y - ref)
    assert err.max() < 1e-3 and err.mean() < 2e-4
    assert np.abs(y).max() <= img.action_limit / 2**15
    np.testing.assert_allclose(mlp.float_forward(img, x), ref, atol=1e-3)
