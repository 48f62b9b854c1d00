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

**The per-decision form.** :func:`forward_layers` is the reference (every
intermediate, any batch). The fixed backend's one vector per decision goes
through :func:`forward_one` instead: the same integers, bit for bit, from
float64 weights cast once per image (:func:`fast_actor`, :class:`_FastActor`).
"""

from __future__ import annotations

import weakref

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
    if not np.isfinite(x).all():
        raise ValueError("observation contains NaN or Inf")
    v = x * image.input_scale
    v += image.input_offset  # the same operations in the same order, in place
    v += 0.5
    np.floor(v, out=v)
    # np.clip's values (v is finite) without its wrapper: this runs every decision
    np.maximum(v, fmt.INT16_MIN, out=v)
    np.minimum(v, fmt.INT16_MAX, out=v)
    return v.astype(np.int64)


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


EXACT_FLOAT_BOUND = float(1 << 53)
"""Integers of smaller magnitude are exact in float64, and so is every sum of them
that stays below it."""


class _FastActor:
    """:func:`forward_int` of one image on one input vector, in float64 holding integers.

    Built once per image (:func:`fast_actor`): the weights cast to float64 and
    transposed, each layer's bias with its rounding constant folded in, and the
    shifts as power-of-two factors. Every value is an integer (or, after the
    factor, an integer over a power of two) below ``2**53`` in magnitude, so each
    float64 operation is exact and the result is :func:`forward_int`'s, bit for
    bit (``tests/test_host_fast_path.py`` checks it):

    * ``a @ W.T``: products of two int16 values (``< 2**30``) summed over at most
      the fan-in; the constructor checks that every row's worst case, plus its
      bias and rounding constant, stays below ``2**53``, whatever order BLAS
      adds in (else :func:`fast_actor` gives None and the caller takes
      :func:`forward_int`);
    * ``round_shift(acc, s)`` is ``floor((acc + 2**(s-1)) · 2**-s)``: the sum is
      exact, the scaling by a power of two is exact, and ``floor`` is exact;
    * ``relu(sat16(v))`` is ``min(max(v, 0), 32767)``, ``sat16`` of the output
      layer ``min(max(v, -32768), 32767)``;
    * the table index ``(z >> (16 - lut_bits)) + 2**(lut_bits - 1)`` is
      ``floor(z · 2**(lut_bits - 16))`` plus the offset; the residual term and the
      clip run in int64 as :func:`residual_term` defines them.
    """

    def __init__(self, image: AcceleratorImage) -> None:
        self.obs_dim = image.obs_dim
        self.layers: list[tuple[np.ndarray, np.ndarray, float, float]] = []
        shifts = image.shifts
        self.exact = True
        for i in range(image.n_layers):
            w = np.asarray(image.weights[i], dtype=np.int64)
            b = np.asarray(image.biases[i], dtype=np.int64)
            rc = fmt.rounding_constant(shifts[i])
            worst = np.abs(w).sum(axis=1) * (1 << 15) + np.abs(b) + rc
            self.exact &= bool(w.size == 0 or worst.max() < EXACT_FLOAT_BOUND)
            lo = 0.0 if i < image.n_layers - 1 else float(fmt.INT16_MIN)
            self.layers.append((np.ascontiguousarray(w.T, dtype=np.float64),
                                b.astype(np.float64) + float(rc), 2.0 ** -shifts[i], lo))
        bits = image.lut_bits
        self.lut = np.asarray(image.lut, dtype=np.int64)
        self.lut_scale = 2.0 ** (bits - fmt.ACT_BITS)
        self.lut_offset = 1 << (bits - 1)
        self.residual = image.residual_slice if image.residual else None
        self.residual_mul = int(image.residual_mul)
        self.residual_shift = int(image.residual_shift)
        self.limit = int(image.action_limit)

    def __call__(self, x_int: np.ndarray) -> np.ndarray:
        """The actor output (int64, (D_L,)) of one int16 input vector (int64, (D_0,)).

        ``x_int`` is not checked: the caller quantised it (:func:`quantize_input`).
        """
        a = x_int.astype(np.float64)
        maximum, minimum, floor = np.maximum, np.minimum, np.floor
        for wt, bias, scale, lo in self.layers:
            acc = a @ wt
            acc += bias
            acc *= scale
            floor(acc, out=acc)
            maximum(acc, lo, out=acc)
            minimum(acc, fmt.INT16_MAX, out=acc)
            a = acc
        a *= self.lut_scale
        floor(a, out=a)
        y = self.lut[a.astype(np.intp) + self.lut_offset]
        if self.residual is not None:
            h = x_int[self.residual] * self.residual_mul
            if self.residual_shift:
                h += fmt.rounding_constant(self.residual_shift)
                h >>= self.residual_shift
            y += h
        maximum(y, -self.limit, out=y)
        minimum(y, self.limit, out=y)
        return y


_FAST: dict[int, tuple[weakref.ref, tuple, _FastActor, tuple]] = {}


def fast_actor(image: AcceleratorImage) -> _FastActor | None:
    """The per-decision form of :func:`forward_int` for ``image`` (cached), or None.

    The cache holds one :class:`_FastActor` per live image, keyed by the image
    and the identity of its weight, bias and table arrays (an array replaced,
    or :func:`dataclasses.replace`, builds a new one). The arrays it was built
    from are made read-only, so an in-place edit after the first decision
    fails loudly instead of leaving a stale cache. None when the image's
    sums could leave float64's exact range (:class:`_FastActor`): the caller
    takes :func:`forward_int`.

    Parameters
    ----------
    image : AcceleratorImage
        The actor.

    Returns
    -------
    _FastActor or None
    """
    key = (*map(id, image.weights), *map(id, image.biases), id(image.lut))
    hit = _FAST.get(id(image))
    if hit is not None and hit[0]() is image and hit[1] == key:
        actor = hit[2]
    else:
        actor = _FastActor(image)
        arrays = (*image.weights, *image.biases, image.lut)
        for a in arrays:
            if isinstance(a, np.ndarray):
                a.setflags(write=False)
        ident = id(image)
        ref = weakref.ref(image, lambda _, ident=ident: _FAST.pop(ident, None))
        # the arrays are kept with the key, so that no other array can take one's id
        _FAST[ident] = (ref, key, actor, arrays)
    return actor if actor.exact else None


def forward_one(image: AcceleratorImage, x_int: np.ndarray) -> np.ndarray:
    """:func:`forward_int` of one quantised input vector (D_0,) → (D_L,), the fast way.

    Bit for bit ``forward_int(image, x_int[None])[0]`` (:class:`_FastActor`),
    with the image's float64 weights cast once (:func:`fast_actor`) and no
    intermediate kept. ``x_int`` must be int16 values, as :func:`quantize_input`
    gives (they are not checked here).
    """
    actor = fast_actor(image)
    x = np.asarray(x_int, dtype=np.int64)
    if actor is None:
        return forward_int(image, x[None])[0]
    return actor(x)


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
