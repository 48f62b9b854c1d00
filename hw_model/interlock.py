"""The safety interlock: squared-distance checks and action gating, in integers.

Inputs are int16 positions with ``pos_frac`` fraction bits (m): S arm-sphere
centres and, for each of M obstacles, its current and predicted position with a
valid bit each. For every valid pair the squared distance

    d2 = Σ_axis (o - s)²        (17-bit differences, < 2^34)

is compared with the thresholds of its kind (0 current, 1 predicted):
``d2 < stop_sq[k]`` → stop, ``d2 < slow_sq[k]`` → slow (strictly less, so a
pair exactly at the threshold does not trigger and a threshold of 0 disables).
The thresholds are centre-to-centre distances that already include the
sphere and obstacle radii. Status is the worst over all pairs.

Gate: stop → 0 (hold), slow → ``floor((a·slow_factor + 2^14) / 2^15)``,
ok → ``a``.
"""

from __future__ import annotations

import numpy as np
from armreflex.hw_model import formats as fmt
from armreflex.hw_model.image import (
    D2_BITS,
    SLOW_FRAC,
    STATUS_OK,
    STATUS_SLOW,
    STATUS_STOP,
    AcceleratorImage,
)

D2_NONE = (1 << D2_BITS) - 1
__all__ = ["D2_NONE", "STATUS_OK", "STATUS_SLOW", "STATUS_STOP", "gate", "interlock",
           "quantize_positions"]


def quantize_positions(image: AcceleratorImage, pos_m: np.ndarray) -> np.ndarray:
    """Encode positions (m) as int16 with ``image.pos_frac`` fraction bits (saturating).

    Parameters
    ----------
    image : AcceleratorImage
        Supplies ``pos_frac``.
    pos_m : ndarray (..., 3)
        Positions, m.

    Returns
    -------
    ndarray of int64, same shape
    """
    return fmt.quantize_float(pos_m, image.pos_frac, fmt.ACT_BITS)


def interlock(
    image: AcceleratorImage,
    sphere_centres_int: np.ndarray,
    obstacle_pos_int: np.ndarray,
    obstacle_valid: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Interlock status of a batch.

    Parameters
    ----------
    image : AcceleratorImage
        Supplies S, M and the thresholds.
    sphere_centres_int : ndarray (B, S, 3)
        Arm-sphere centres, int16.
    obstacle_pos_int : ndarray (B, 2, M, 3)
        Obstacle positions, int16: ``[:, 0]`` current, ``[:, 1]`` predicted.
    obstacle_valid : ndarray (B, 2, M) or (B, M) of bool
        Valid bit per obstacle point (a (B, M) mask applies to both kinds).

    Returns
    -------
    status : ndarray of int64 (B,)
        0 ok, 1 slow, 2 stop.
    min_d2 : ndarray of int64 (B,)
        Smallest squared distance over valid pairs, ``D2_NONE`` if none.
    """
    s = np.asarray(sphere_centres_int, dtype=np.int64)
    o = np.asarray(obstacle_pos_int, dtype=np.int64)
    B, S, M = s.shape[0], image.n_spheres, image.n_obstacles
    if s.shape != (B, S, 3) or o.shape != (B, 2, M, 3):
        raise ValueError(
            f"interlock expects spheres (B,{S},3) and obstacles (B,2,{M},3), got {s.shape}, "
            f"{o.shape}"
        )
    for a, what in ((s, "sphere_centres_int"), (o, "obstacle_pos_int")):
        if a.size and (a.min() < fmt.INT16_MIN or a.max() > fmt.INT16_MAX):
            raise ValueError(f"{what} has values outside int16")
    v = np.asarray(obstacle_valid, dtype=bool)
    if v.shape == (B, M):
        v = np.stack([v, v], axis=1)
    if v.shape != (B, 2, M):
        raise ValueError(f"obstacle_valid must be (B,2,{M}) or (B,{M}), got {v.shape}")
    diff = o[:, :, :, None, :] - s[:, None, None, :, :]  # (B, 2, M, S, 3)
    d2 = np.sum(diff * diff, axis=-1)  # (B, 2, M, S)
    valid = v[:, :, :, None]
    stop_t = np.asarray(image.stop_sq, dtype=np.int64)[None, :, None, None]
    slow_t = np.asarray(image.slow_sq, dtype=np.int64)[None, :, None, None]
    stop = np.any(valid & (d2 < stop_t), axis=(1, 2, 3))
    slow = np.any(valid & (d2 < slow_t), axis=(1, 2, 3))
    status = np.where(stop, STATUS_STOP, np.where(slow, STATUS_SLOW, STATUS_OK)).astype(np.int64)
    min_d2 = np.min(np.where(valid, d2, D2_NONE).reshape(B, -1), axis=1)
    return status, min_d2.astype(np.int64)


def gate(image: AcceleratorImage, action_int: np.ndarray, status: np.ndarray) -> np.ndarray:
    """Apply the interlock status to an integer action.

    Parameters
    ----------
    image : AcceleratorImage
        Supplies ``slow_factor`` (Q0.15).
    action_int : ndarray (B, D_L)
        Actor output from :func:`armreflex.hw_model.mlp.forward_int`.
    status : ndarray (B,)
        From :func:`interlock`.

    Returns
    -------
    ndarray of int64 (B, D_L)
    """
    a = np.asarray(action_int, dtype=np.int64)
    st = np.asarray(status, dtype=np.int64)[:, None]
    slowed = fmt.round_shift(a * int(image.slow_factor), SLOW_FRAC)
    return np.where(st == STATUS_STOP, 0, np.where(st == STATUS_SLOW, slowed, a))
