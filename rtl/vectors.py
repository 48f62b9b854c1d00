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
from armreflex.hw_model import interlock as il
from armreflex.hw_model import mlp
from armreflex.hw_model.image import AcceleratorImage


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
    clip. Every third geometry puts one valid pair at exactly a threshold
    ± {0, 1} squared units.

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
    thresholds = [t for t in (*image.stop_sq, *image.slow_sq) if t > 0]
    for b in range(0, n, 3):
        if not thresholds:
            break
        t = thresholds[(b // 3) % len(thresholds)] + int(rng.integers(-1, 2))
        sq = _three_squares(max(t, 0))
        if sq is None:
            continue
        s_i, kind, m_i = int(rng.integers(S)), int(rng.integers(2)), int(rng.integers(M))
        signs = rng.choice([-1, 1], size=3)
        obstacles[b, kind, m_i] = spheres[b, s_i] + signs * np.array(sq)
        valid[b, kind, m_i] = True
    obstacles = np.clip(obstacles, -32768, 32767)
    return {"obs": obs.astype(np.int64), "spheres": spheres.astype(np.int64),
            "obstacles": obstacles.astype(np.int64), "valid": valid}


def expected(image: AcceleratorImage, vec: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """hw_model outputs for a vector set: gated ``action``, ``status``, ``min_d2``."""
    y = mlp.forward_int(image, vec["obs"])
    status, min_d2 = il.interlock(image, vec["spheres"], vec["obstacles"], vec["valid"])
    return {"action": il.gate(image, y, status), "status": status, "min_d2": min_d2}


def geometry_words(image: AcceleratorImage, spheres, obstacles, valid) -> list[int]:
    """Geometry stream of one decision (see :mod:`armreflex.rtl.interlock`)."""
    words = [int(v) for v in np.asarray(spheres).reshape(-1)]
    words += [int(v) for v in np.asarray(obstacles).reshape(-1)]
    bits = np.asarray(valid, dtype=bool).reshape(-1)
    for w in range(-(-2 * image.n_obstacles // 16)):
        v = sum(int(b) << i for i, b in enumerate(bits[16 * w: 16 * w + 16]))
        words.append(v - (1 << 16) if v >= 1 << 15 else v)
    return words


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
    import os
    import tempfile
    from pathlib import Path

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp.npz")
    os.close(fd)
    np.savez(tmp, obs=np.asarray(obs, dtype=np.float64),
             spheres_m=np.asarray(spheres_m, dtype=np.float64),
             obstacles_m=np.asarray(obstacles_m, dtype=np.float64),
             valid=np.asarray(valid, dtype=bool))
    os.chmod(tmp, 0o644)
    os.replace(tmp, path)


def load_recorded(path, image: AcceleratorImage) -> dict[str, np.ndarray]:
    """Read episode vectors and quantise them with ``image``'s formats.

    Raises
    ------
    ValueError
        When the file's shapes do not match the image (D, S, M).
    """
    from armreflex.hw_model.interlock import quantize_positions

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
