"""Test vectors for the accelerator and their expected outputs (from hw_model).

A vector set is a dict of arrays:

* ``obs`` (B, D) int16 observation words;
* ``spheres`` (B, S, 3), ``obstacles`` (B, 2, M, 3) int16 positions and
  ``valid`` (B, 2, M) bool;
* for an SSM image instead: ``spheres`` and ``sphere_reach`` (B, S, 3),
  ``obstacles`` and ``obstacle_reach`` (B, M, 3), ``valid`` (B, M) and
  ``case`` (B,), the boundary case a vector was built for (:data:`SSM_CASES`,
  -1 for a random one);

:func:`expected` adds ``action`` (gated, (B, D_L)), ``status`` and ``min_d2``.
"""

from __future__ import annotations

import math

import numpy as np
from armreflex.common.files import write_atomic
from armreflex.hw_model import codec, mlp
from armreflex.hw_model.image import AcceleratorImage
from armreflex.hw_model.interlock import Status, quantize_positions

THRESHOLD_EVERY = 2  # every second vector places one pair at a threshold -1/0/+1
#: SSM boundary cases: name → the status hw_model must give (one pair, everything else clear)
SSM_CASES = {
    "floor_stop": Status.STOP,        # Q = D_min − 1
    "floor_pass": Status.SLOW,        # Q = D_min
    "floor_slow": Status.SLOW,        # Q − M_s = D_min − 1
    "floor_ok": Status.OK,            # Q − M_s = D_min
    "closing_pass": Status.SLOW,      # Q·L = c
    "closing_stop": Status.STOP,      # c = Q·L + L
    "closing_ok": Status.OK,          # (Q − M_s)·L = c
    "closing_slow": Status.SLOW,      # (Q − M_s)·L < c
    "retreat_pass": Status.SLOW,      # inside S_p, W·E > 0
    "retreat_toward": Status.STOP,    # inside S_p, W·E < 0
    "retreat_tangent": Status.STOP,   # inside S_p, W ≠ 0, W·E = 0
    "retreat_still": Status.STOP,     # inside S_p, W = 0
}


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


def _random_obs(image: AcceleratorImage, n: int, rng) -> np.ndarray:
    obs = rng.integers(-16384, 16384, size=(n, image.obs_dim))
    full = rng.random(n) < 0.25
    obs[full] = rng.integers(-32768, 32768, size=(int(full.sum()), image.obs_dim))
    ext = rng.random(n) < 0.04
    obs[ext] = rng.choice([-32768, 32767], size=(int(ext.sum()), image.obs_dim))
    if n > 1:
        obs[0], obs[1] = 32767, -32768
    return obs.astype(np.int64)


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
    if image.ssm is not None:
        return ssm_vectors(image, n, seed)
    S, M = image.n_spheres, image.n_obstacles
    obs = _random_obs(image, n, rng)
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


def ssm_vectors(image: AcceleratorImage, n: int, seed: int,
                boundary_every: int = THRESHOLD_EVERY) -> dict[str, np.ndarray]:
    """SSM vectors: random geometry, and every ``boundary_every``-th one a boundary case.

    A boundary vector puts one obstacle on a line through one sphere at the
    exact boundary of one branch of the rule (:data:`SSM_CASES`, in turn),
    the other spheres 3 m away and the other obstacles invalid, so its status
    is the case's. Random vectors place obstacles near random spheres, with
    random reaches, so all three statuses occur.

    Parameters
    ----------
    image : AcceleratorImage
        An SSM image.
    n : int
        Number of vectors.
    seed : int
        RNG seed.
    boundary_every : int
        Spacing of the boundary vectors (0: none).

    Returns
    -------
    dict of ndarray
    """
    rng = np.random.default_rng(seed)
    S, M = image.n_spheres, image.n_obstacles
    obs = _random_obs(image, n, rng)
    sph = rng.integers(-3000, 3000, size=(n, S, 3))
    w = rng.integers(-500, 500, size=(n, S, 3))
    o = sph[np.arange(n)[:, None], rng.integers(S, size=(n, M))] + rng.integers(
        -1800, 1800, size=(n, M, 3))
    u = rng.integers(-2500, 2500, size=(n, M, 3))
    valid = rng.random((n, M)) < 0.8
    case = np.full(n, -1)
    names = list(SSM_CASES)
    for k, b in enumerate(range(0, n, boundary_every) if boundary_every else []):
        case[b] = k % len(names)
        _place_case(image, names[case[b]], rng, sph[b], w[b], o[b], u[b], valid[b])
    return {"obs": obs, "spheres": sph.astype(np.int64), "sphere_reach": w.astype(np.int64),
            "obstacles": np.clip(o, -32768, 32767).astype(np.int64),
            "obstacle_reach": u.astype(np.int64), "valid": valid, "case": case}


def _place_case(image, name: str, rng, sph, w, o, u, valid) -> None:
    """Write one boundary case into a vector's arrays (in place)."""
    f = image.ssm
    S = image.n_spheres
    i, j = int(rng.integers(S)), int(rng.integers(image.n_obstacles))
    sph[i] = rng.integers(-2000, 2000, size=3)
    for k in range(S):  # the other spheres 3 m (at pos_frac 12) away along y
        if k != i:
            sph[k] = sph[i] + np.array([0, 12288, 0])
    valid[:] = False
    valid[j] = True
    u[:] = rng.integers(-2500, 2500, size=u.shape)
    u[j] = 0
    w[i] = 0
    dmin, ms = f.floor_reach(image.pos_frac), f.slow_margin
    if name.startswith("retreat"):
        w[i] = {"retreat_pass": [9, 0, 0], "retreat_toward": [-9, 0, 0],
                "retreat_tangent": [0, 9, 0], "retreat_still": [0, 0, 0]}[name]
    a = f.radius_sum()[i] + math.isqrt(int(np.sum(w[i] * w[i])))
    ex = {"floor_stop": a + dmin - 1, "floor_pass": a + dmin, "floor_slow": a + dmin + ms - 1,
          "floor_ok": a + dmin + ms, "closing_pass": a + dmin + 300,
          "closing_stop": a + dmin + 300, "closing_ok": a + dmin + ms + 200,
          "closing_slow": a + dmin + ms + 200}.get(name, max(a - 40, 1))
    o[j] = sph[i] - np.array([ex, 0, 0])  # E = P − O = (ex, 0, 0): L = ex, c = U_x·ex
    q = ex - a
    u[j, 0] = {"closing_pass": q, "closing_stop": q + 1, "closing_ok": q - ms,
               "closing_slow": q - ms + 1}.get(name, 0)


def ssm_case_statuses(image: AcceleratorImage, vec: dict[str, np.ndarray]) -> dict[str, int]:
    """How many vectors of each boundary case the set holds (every case should be there)."""
    names = list(SSM_CASES)
    return {name: int(np.sum(vec["case"] == k)) for k, name in enumerate(names)}


def geometry(image: AcceleratorImage, vec: dict[str, np.ndarray]) -> np.ndarray:
    """The geometry words of a vector set, either interlock mode."""
    if image.ssm is not None:
        return codec.encode_ssm_geometry(image, vec["spheres"], vec["sphere_reach"],
                                         vec["obstacles"], vec["obstacle_reach"], vec["valid"])
    return codec.encode_geometry(image, vec["spheres"], vec["obstacles"], vec["valid"])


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
    if image.ssm is not None:
        return float(np.mean(vec["case"] >= 0)) if len(vec["case"]) else 0.0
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
    out = codec.evaluate(image, vec["obs"], geometry(image, vec))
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
