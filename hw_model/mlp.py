"""The quantised actor: the normative integer forward pass, batched.

Per layer ``l`` (``D_in → D_out``), for every vector of the batch::

    acc   = b_l + Σ_i W_l[n, i] · a_l[i]          exact, 40-bit (never wraps)
    a_l+1 = relu(sat16(round_shift(acc, s_l)))    hidden layers
    z     = sat16(round_shift(acc, s_L))          output layer
    y_net = lut[(z >> (16 - lut_bits)) + 2**(lut_bits-1)]
    y     = clip(y_net + h, ±action_limit)

with ``round_shift`` = floor((x + 2^(s-1)) / 2^s) (round half up;
``round_shift(x, 0) = x``). The sums are computed in float64 BLAS, which is
exact here: every partial sum is an integer below 2^39 < 2^53.

**The residual add.** ``h`` is 0 for an image without it (``residual_index
= -1``: exactly the arithmetic before the add existed). A residual image adds
the prior step that the observation carries (``dq_hint``) at inputs
``i = residual_index .. i + D_L - 1``, put into the action format::

    h_j = round_shift(x[i + j] · residual_mul, residual_shift)     j = 0 .. D_L - 1

``x`` is the int16 input word itself (the hint inputs have ``input_offset``
0, so ``x`` is proportional to the hint), ``1 <= residual_mul <= 2**residual_shift``
so ``|h_j| <= 32768`` (int16, and ``y_net + h_j`` fits 17 bits), and the
table holds ``action_max_rad · g · tanh`` (``g`` = ``residual_gain``). The
clip to ``±action_limit`` applies to the sum, once; there is no other
saturation. The interlock gate (:func:`armreflex.hw_model.interlock.gate`)
then scales or zeroes ``y``, so it applies to prior plus correction. The
float meaning (:func:`float_forward`) is ``action_max_rad · clip(hint + g ·
tanh(z), −1, 1)``; with the quantiser's hint scaling
(:func:`armreflex.hw_model.image.residual_input_scale`) ``residual_mul = 1``
and ``residual_shift = 0``, so ``h_j = x[i + j]`` and the add is exact.
"""

from __future__ import annotations

import numpy as np
from armreflex.hw_model import formats as fmt
from armreflex.hw_model.image import AcceleratorImage


def quantize_input(image: AcceleratorImage, x_float: np.ndarray) -> np.ndarray:
    """Encode float observations into the int16 input format.

    Parameters
    ----------
    image : AcceleratorImage
        Supplies ``input_scale`` and ``input_offset``.
    x_float : ndarray (B, D) or (D,)
        Observations (normalised, as from ``armreflex.sw.observation.encode``).

    Returns
    -------
    ndarray of int64, same shape
        ``sat16(floor(x·scale + offset + 0.5))``.
    """
    x = np.asarray(x_float, dtype=np.float64)
    if x.shape[-1] != image.obs_dim:
        raise ValueError(f"observation has {x.shape[-1]} values, image expects {image.obs_dim}")
    if not np.all(np.isfinite(x)):
        raise ValueError("observation contains NaN or Inf")
    v = np.floor(x * image.input_scale + image.input_offset + 0.5)
    return np.clip(v, fmt.INT16_MIN, fmt.INT16_MAX).astype(np.int64)


def _check_int16(x: np.ndarray, what: str) -> np.ndarray:
    x = np.asarray(x)
    if not np.issubdtype(x.dtype, np.integer):
        raise ValueError(f"{what} must be an integer array, got {x.dtype}")
    x = x.astype(np.int64)
    if x.size and (x.min() < fmt.INT16_MIN or x.max() > fmt.INT16_MAX):
        raise ValueError(f"{what} has values outside int16")
    return x


def layer_accumulate(x: np.ndarray, w: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Exact ``b + x @ w.T`` for int16 operands (B, D_in) × (D_out, D_in) → int64 (B, D_out)."""
    acc = x.astype(np.float64) @ w.astype(np.float64).T + b.astype(np.float64)[None, :]
    return acc.astype(np.int64)


def lut_index(image: AcceleratorImage, z: np.ndarray) -> np.ndarray:
    """Index of the output table for saturated int16 pre-activations ``z``."""
    bits = image.lut_bits
    return (np.asarray(z, dtype=np.int64) >> (fmt.ACT_BITS - bits)) + (1 << (bits - 1))


def residual_term(image: AcceleratorImage, x_int: np.ndarray) -> np.ndarray:
    """The residual add's hint term ``h`` in the action format (zeros without the add).

    Parameters
    ----------
    image : AcceleratorImage
        Supplies ``residual_index``, ``residual_mul`` and ``residual_shift``.
    x_int : ndarray (B, D) of int16 values
        Input words.

    Returns
    -------
    ndarray of int64 (B, D_L)
        ``round_shift(x[:, i:i+D_L] · residual_mul, residual_shift)``.
    """
    x = np.atleast_2d(np.asarray(x_int, dtype=np.int64))
    if not image.residual:
        return np.zeros((x.shape[0], image.act_dim), dtype=np.int64)
    hint = x[:, image.residual_slice]
    return fmt.round_shift(hint * int(image.residual_mul), int(image.residual_shift))


def forward_layers(image: AcceleratorImage, x_int: np.ndarray) -> list[np.ndarray]:
    """Integer forward pass keeping every intermediate.

    Parameters
    ----------
    image : AcceleratorImage
        The actor.
    x_int : ndarray (B, D) of int16 values

    Returns
    -------
    list of ndarray (int64)
        ``[x, a_1, ..., a_{L-1}, z, y]``: the input, hidden activations, the
        output pre-activation and the clipped action (with the residual add:
        ``clip(lut[idx(z)] + h, ±action_limit)``, :func:`residual_term`).
    """
    x = _check_int16(x_int, "x_int")
    squeeze = x.ndim == 1
    x = np.atleast_2d(x)
    if x.shape[1] != image.obs_dim:
        raise ValueError(f"x_int has {x.shape[1]} values, image expects {image.obs_dim}")
    outs = [x]
    a = x
    shifts = image.shifts
    for i in range(image.n_layers):
        acc = layer_accumulate(a, image.weights[i], image.biases[i])
        a = fmt.requantize(acc, shifts[i])
        if i < image.n_layers - 1:
            a = np.maximum(a, 0)
        outs.append(a)
    lut = image.lut.astype(np.int64)
    y = lut[lut_index(image, a)]
    if image.residual:
        y = y + residual_term(image, x)
    y = np.clip(y, -image.action_limit, image.action_limit)
    outs.append(y)
    if squeeze:
        outs = [o[0] for o in outs]
    return outs


def forward_int(image: AcceleratorImage, x_int: np.ndarray) -> np.ndarray:
    """Integer actor output (before the interlock gate).

    Parameters
    ----------
    image : AcceleratorImage
        The actor.
    x_int : ndarray (B, D)
        int16 input vectors.

    Returns
    -------
    ndarray of int64 (B, D_L)
        Action in the action format (``action_frac`` fraction bits, rad).
    """
    return forward_layers(image, x_int)[-1]


def dequantize_action(image: AcceleratorImage, y_int: np.ndarray) -> np.ndarray:
    """Convert an integer action to radians."""
    return np.asarray(y_int, dtype=np.float64) / float(1 << image.action_frac)


def float_forward(
    image_or_weights: AcceleratorImage | tuple[list[np.ndarray], list[np.ndarray]],
    x: np.ndarray,
    action_max_rad: float = 0.1,
    residual_gain: float = 0.0,
    residual_index: int = -1,
) -> np.ndarray:
    """Float reference actor: ``action_max · tanh(MLP(x))`` with ReLU hidden layers.

    A residual actor gives ``action_max · clip(x[i:i+A] + g · tanh(MLP(x)), −1, 1)``.

    Parameters
    ----------
    image_or_weights : AcceleratorImage or (weights, biases)
        With an image, its dequantised weights are used and ``x`` is scaled by
        the image's input scaling (without rounding): this isolates the error
        of the integer arithmetic; the residual add, if the image has it, uses
        the hint as the image scales it (``x·scale·mul/2**shift``, in rad after
        ``/2**action_frac``). With float ``(weights, biases)`` (PyTorch
        layout) ``x`` is used as is: this is the end-to-end reference.
    x : ndarray (B, D)
        Float observations.
    action_max_rad : float
        Action bound for the float-weights form (an image uses its own).
    residual_gain, residual_index : float, int
        The residual head of the float-weights form (``residual_index`` -1:
        a plain tanh actor); an image uses its own.

    Returns
    -------
    ndarray (B, D_L), rad
    """
    x = np.atleast_2d(np.asarray(x, dtype=np.float64))
    if isinstance(image_or_weights, AcceleratorImage):
        img = image_or_weights
        Ws = [w.astype(np.float64) / (1 << img.w_frac[i]) for i, w in enumerate(img.weights)]
        bs = [b.astype(np.float64) / (1 << (img.act_frac[i] + img.w_frac[i]))
              for i, b in enumerate(img.biases)]
        scaled = x * img.input_scale + img.input_offset
        h = scaled / float(1 << img.act_frac[0])
        amax = img.action_max_rad
        hint_rad = None
        if img.residual:
            hint_rad = (scaled[:, img.residual_slice] * img.residual_mul
                        / float(1 << (img.residual_shift + img.action_frac)))
            gain = img.residual_gain
    else:
        Ws = [np.asarray(w, dtype=np.float64) for w in image_or_weights[0]]
        bs = [np.asarray(b, dtype=np.float64) for b in image_or_weights[1]]
        h, amax = x, action_max_rad
        hint_rad = None
        if residual_index is not None and residual_index >= 0:
            a = Ws[-1].shape[0]
            hint_rad = amax * x[:, residual_index:residual_index + a]
            gain = residual_gain
    for i in range(len(Ws)):
        h = h @ Ws[i].T + bs[i]
        if i < len(Ws) - 1:
            h = np.maximum(h, 0.0)
    if hint_rad is None:
        return amax * np.tanh(h)
    return np.clip(hint_rad + amax * gain * np.tanh(h), -amax, amax)
