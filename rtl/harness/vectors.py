"""Test vectors for the accelerator and their expected outputs (from hw_model).

A vector set is a dict of arrays:

* ``obs`` (B, D) int16 observation words;
* ``spheres`` (B, S, 3), ``obstacles`` (B, 2, M, 3) int16 positions and
  ``valid`` (B, 2, M) bool;

:func:`expected` adds ``action`` (gated, (B, D_L)), ``status`` and ``min_d2``.
"""

from __future__ import annotations

import math

import numpy as np
from armreflex.common.files import write_atomic
from armreflex.hw_model import codec, mlp
from armreflex.hw_model.image import AcceleratorImage
from armreflex.hw_model.interlock import quantize_positions

THRESHOLD_EVERY = 2  # every second vector places one pair at a threshold -1/0/+1


def _three_squares(v: int) -> tuple[int, int, int] | None:
    """Some (a, b, c) with a² + b² + c² == v, or None."""
    a = math.isqrt(v)
    for x in range(a, max(a - 64, -1), -1):
        r = v - x * x
        for y in range(math.isqrt(r), -1, -1):
            z2 = r - y * y
            z = math.isqrt(z2)
            if z * z == z2:
                return x, y, z
            if y * y < r // 2:
                break
    return None


def random_vectors(image: AcceleratorImage, n: int, seed: int) -> dict[str, np.ndarray]:
    """Random vectors: full-range, small-range, saturating extremes and threshold cases.

    A quarter of the observations are full-range int16 (saturating the
    requantisers), a few are all ±32768/32767, the rest lie inside the ±4
    clip. Every second geometry puts one valid pair of the threshold's own
    kind (current or predicted) at exactly that threshold −1, 0 or +1
    squared units (:func:`threshold_coverage` counts them).

    Parameters
    ----------
    image : AcceleratorImage
        Sizes and thresholds.
    n : int
        Number of vectors.
    seed : int
        RNG seed.

    Returns
    -------
    dict of ndarray
    """
    rng = np.random.default_rng(seed)
    D, S, M = image.obs_dim, image.n_spheres, image.n_obstacles
    obs = rng.integers(-16384, 16384, size=(n, D))
    full = rng.random(n) < 0.25
    obs[full] = rng.integers(-32768, 32768, size=(int(full.sum()), D))
    ext = rng.random(n) < 0.04
    obs[ext] = rng.choice([-32768, 32767], size=(int(ext.sum()), D))
    if n > 1:
        obs[0], obs[1] = 32767, -32768
    spheres = rng.integers(-4000, 4000, size=(n, S, 3))
    obstacles = rng.integers(-6000, 6000, size=(n, 2, M, 3))
    valid = rng.random((n, 2, M)) < 0.7
    thresholds = _thresholds(image)
    for b in range(0, n, THRESHOLD_EVERY):
        if not thresholds:
            break
        t, kind = thresholds[(b // THRESHOLD_EVERY) % len(thresholds)]
        sq = _three_squares(max(t + int(rng.integers(-1, 2)), 0))
        if sq is None:
            continue
        s_i, m_i = int(rng.integers(S)), int(rng.integers(M))
        signs = rng.choice([-1, 1], size=3)
        obstacles[b, kind, m_i] = spheres[b, s_i] + signs * np.array(sq)
        valid[b, kind, m_i] = True
    obstacles = np.clip(obstacles, -32768, 32767)
    return {"obs": obs.astype(np.int64), "spheres": spheres.astype(np.int64),
            "obstacles": obstacles.astype(np.int64), "valid": valid}


def _thresholds(image: AcceleratorImage) -> list[tuple[int, int]]:
    """The enabled thresholds as (squared value, kind) pairs, kind 0 current, 1 predicted."""
    return [(t, k) for sq in (image.stop_sq, image.slow_sq) for k, t in enumerate(sq) if t > 0]


def threshold_coverage(image: AcceleratorImage, vec: dict[str, np.ndarray]) -> float:
    """Share of vectors with a valid pair at a threshold of its own kind −1, 0 or +1.

    Parameters
    ----------
    image : AcceleratorImage
        Thresholds.
    vec : dict of ndarray
        A vector set.

    Returns
    -------
    float
        In [0, 1].
    """
    s = np.asarray(vec["spheres"], dtype=np.int64)
    o = np.asarray(vec["obstacles"], dtype=np.int64)
    d2 = np.sum((o[:, :, :, None, :] - s[:, None, None, :, :]) ** 2, axis=-1)  # (B, 2, M, S)
    valid = np.asarray(vec["valid"], dtype=bool)[:, :, :, None]
    hit = np.zeros(len(s), dtype=bool)
    for t, kind in _thresholds(image):
        near = np.abs(d2[:, kind] - t) <= 1
        hit |= np.any(near & valid[:, kind], axis=(1, 2))
    return float(hit.mean()) if len(hit) else 0.0


def expected(image: AcceleratorImage, vec: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """hw_model outputs for a vector set: gated ``action``, ``status``, ``min_d2``."""
    geo = codec.encode_geometry(image, vec["spheres"], vec["obstacles"], vec["valid"])
    out = codec.evaluate(image, vec["obs"], geo)
    return {k: out[k] for k in ("action", "status", "min_d2")}


def save_recorded(path, obs: np.ndarray, spheres_m: np.ndarray, obstacles_m: np.ndarray,
                  valid: np.ndarray) -> None:
    """Write episode vectors (float, as recorded from the sim) atomically.

    Parameters
    ----------
    path : path-like
        Destination ``.npz``.
    obs : ndarray (B, D)
        Normalised observations (``armreflex.sw.observation.encode``).
    spheres_m : ndarray (B, S, 3)
        Arm-sphere centres, m.
    obstacles_m : ndarray (B, 2, M, 3)
        Current and predicted obstacle positions, m.
    valid : ndarray (B, 2, M) of bool
        Valid bits.
    """
    arrays = {"obs": np.asarray(obs, dtype=np.float64),
              "spheres_m": np.asarray(spheres_m, dtype=np.float64),
              "obstacles_m": np.asarray(obstacles_m, dtype=np.float64),
              "valid": np.asarray(valid, dtype=bool)}
    write_atomic(path, lambda tmp: np.savez(tmp, **arrays))


def load_recorded(path, image: AcceleratorImage) -> dict[str, np.ndarray]:
    """Read episode vectors and quantise them with ``image``'s formats.

    Raises
    ------
    ValueError
        When the file's shapes do not match the image (D, S, M).
    """
    with np.load(path, allow_pickle=False) as z:
        obs, sph, ob, valid = z["obs"], z["spheres_m"], z["obstacles_m"], z["valid"]
    S, M = image.n_spheres, image.n_obstacles
    if obs.shape[1:] != (image.obs_dim,) or sph.shape[1:] != (S, 3) or ob.shape[1:] != (2, M, 3):
        raise ValueError(f"{path}: shapes {obs.shape}, {sph.shape}, {ob.shape} do not match the "
                         f"image (D={image.obs_dim}, S={S}, M={M})")
    return {"obs": mlp.quantize_input(image, obs), "spheres": quantize_positions(image, sph),
            "obstacles": quantize_positions(image, ob), "valid": valid.astype(bool)}


def recorded_shapes(path) -> tuple[int, int, int]:
    """(D, S, M) of a recorded vector file."""
    with np.load(path, allow_pickle=False) as z:
        return int(z["obs"].shape[1]), int(z["spheres_m"].shape[1]), int(z["obstacles_m"].shape[2])
