"""Number formats of the accelerator: the one definition of rounding and saturation.

Every integer operation of the accelerator is defined here and used by
:mod:`armreflex.hw_model.mlp` and :mod:`armreflex.hw_model.interlock`; the RTL
in :mod:`armreflex.rtl` implements exactly these functions.

Formats (all two's complement):

* activations: ``int16`` with a per-layer number of fraction bits
  (inputs Q3.12: ±8 covers the observation clip of ±4 with 2⁻¹² resolution);
* weights: ``int16`` with a per-layer number of fraction bits (``w_frac``),
  one 16×16 product per MULT18X18D;
* biases: ``int32`` in the accumulator's scale (``act_frac + w_frac``);
* accumulator: ``ACC_BITS`` = 40 bits. 16×16 products summed over at most
  ``MAX_FAN_IN`` inputs plus a 32-bit bias cannot leave that range, so the
  sum never wraps and its value does not depend on the order in which the
  MAC lanes add. Saturation happens once, at requantisation;
* requantisation: ``sat16(floor((acc + 2^(s-1)) / 2^s))`` for shift
  ``s ≥ 1`` (round half up, i.e. ties toward +∞), ``sat16(acc)`` for ``s = 0``.
"""

from __future__ import annotations

import numpy as np

ACT_BITS = 16
WEIGHT_BITS = 16
BIAS_BITS = 32
ACC_BITS = 40
MAX_FAN_IN = 128
#: Largest residual gain ``g``: the residual head's correction ``g · tanh`` may reach
#: ``g`` action bounds, so at 2 it can turn any joint's prior step into any step in the
#: bound (the MPC teacher often reverses a saturated APF step). The table then holds
#: ``action_max_rad · g · tanh``, which must stay inside the action format.
RESIDUAL_GAIN_MAX = 2.0
INT16_MIN = -(1 << 15)
INT16_MAX = (1 << 15) - 1


def int_range(bits: int) -> tuple[int, int]:
    """Range of a signed ``bits``-bit integer.

    Parameters
    ----------
    bits : int
        Width in bits.

    Returns
    -------
    (int, int)
        Minimum and maximum value.
    """
    return -(1 << (bits - 1)), (1 << (bits - 1)) - 1


def saturate(x: np.ndarray, bits: int) -> np.ndarray:
    """Clip an integer array to the signed ``bits``-bit range.

    Parameters
    ----------
    x : ndarray of int64
        Values.
    bits : int
        Target width.

    Returns
    -------
    ndarray of int64
    """
    lo, hi = int_range(bits)
    return np.clip(np.asarray(x, dtype=np.int64), lo, hi)


def round_shift(x: np.ndarray, shift: int) -> np.ndarray:
    """Arithmetic right shift with round half up (``floor((x + 2^(s-1)) / 2^s)``).

    Parameters
    ----------
    x : ndarray of int64
        Values.
    shift : int
        Shift ``s ≥ 0``; ``s = 0`` returns ``x`` unchanged.

    Returns
    -------
    ndarray of int64
    """
    x = np.asarray(x, dtype=np.int64)
    if shift < 0:
        raise ValueError(f"shift must be >= 0, got {shift}")
    if shift == 0:
        return x
    return (x + (1 << (shift - 1))) >> shift


def rounding_constant(shift: int) -> int:
    """The constant added before a right shift by ``shift`` (0 when ``shift`` is 0)."""
    return (1 << (shift - 1)) if shift > 0 else 0


def requantize(acc: np.ndarray, shift: int, bits: int = ACT_BITS) -> np.ndarray:
    """Requantise accumulator values to ``bits``-bit activations.

    Parameters
    ----------
    acc : ndarray of int64
        Accumulator values (exact sums).
    shift : int
        Right shift, ``act_frac_in + w_frac - act_frac_out``.
    bits : int
        Output width; the result saturates to it.

    Returns
    -------
    ndarray of int64
    """
    return saturate(round_shift(acc, shift), bits)


def quantize_float(x: np.ndarray, frac: int, bits: int) -> np.ndarray:
    """Quantise floats to signed fixed point: ``sat(floor(x·2^frac + 0.5))``.

    Parameters
    ----------
    x : ndarray
        Float values (NaN is refused).
    frac : int
        Fraction bits.
    bits : int
        Width; the result saturates.

    Returns
    -------
    ndarray of int64
    """
    x = np.asarray(x, dtype=np.float64)
    if not np.all(np.isfinite(x)):
        raise ValueError("cannot quantise non-finite values")
    lo, hi = int_range(bits)
    scaled = np.clip(np.floor(x * float(1 << frac) + 0.5), lo, hi)
    return scaled.astype(np.int64)


def isqrt(x: np.ndarray) -> np.ndarray:
    """Exact integer square root ``floor(sqrt(x))`` of non-negative integers below ``2**52``.

    The float64 root is within one of the answer there; one correction each
    way makes it exact (the RTL's digit-by-digit root gives the same value).

    Parameters
    ----------
    x : ndarray of int64
        Values, ``0 <= x < 2**52``.

    Returns
    -------
    ndarray of int64
    """
    x = np.asarray(x, dtype=np.int64)
    if x.size and (int(x.min()) < 0 or int(x.max()) >= 1 << 52):
        raise ValueError("isqrt needs integers in [0, 2**52)")
    r = np.floor(np.sqrt(x.astype(np.float64))).astype(np.int64)
    r = np.where(r * r > x, r - 1, r)
    return np.where((r + 1) * (r + 1) <= x, r + 1, r)
