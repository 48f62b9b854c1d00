"""The per-decision fast paths (issue 34 item 3) give the reference forms' values bit for bit.

The fixed backend's actor (:func:`armreflex.hw_model.mlp.forward_one`), its request and
reply (:func:`armreflex.hw_model.codec.quantize_request`, :func:`~armreflex.hw_model.codec.reply_of`
without decoding the words), the snapshot's kinematics (:func:`armreflex.sim.kinematics.arm_frames`)
and its clearance of the moving spheres (``armreflex.sim.snapshot._moving_clearance``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from armreflex.hw_model import codec, mlp
from armreflex.hw_model import formats as fmt
from armreflex.hw_model import interlock as il
from armreflex.hw_model.image import random_image
from armreflex.hw_model.interlock import InterlockConfig, Status
from armreflex.sim import geometry, snapshot
from armreflex.sim import kinematics as kin
from armreflex.sim.collision import CLEARANCE_QUERY_M


def _inputs(img, rng, n=200):
    """Random int16 input vectors, quantised observations and both int16 ends."""
    return np.concatenate([
        rng.integers(-32768, 32768, (n, img.obs_dim)),
        mlp.quantize_input(img, np.clip(rng.normal(0.0, 1.5, (n, img.obs_dim)), -4, 4)),
        np.full((1, img.obs_dim), fmt.INT16_MIN), np.full((1, img.obs_dim), fmt.INT16_MAX)])


def _images():
    yield random_image(9, (7,), seed=1, act_dim=4)
    yield random_image(69, (64, 64), seed=2)
    base = random_image(12, (16, 16), seed=3)
    # a residual add with a real shift (round half up of x·3/4) and one without
    yield dataclasses.replace(base, residual_index=2, residual_gain=0.5, residual_mul=3,
                              residual_shift=2)
    yield dataclasses.replace(base, residual_index=5, residual_gain=0.5, residual_mul=1,
                              residual_shift=0)
    # hidden layers that saturate (the largest weights, a large bias)
    loud = random_image(20, (8,), seed=4)
    yield dataclasses.replace(loud, weights=[np.full_like(w, 32767) for w in loud.weights],
                              biases=[b + (1 << 20) for b in loud.biases])


@pytest.mark.parametrize("k", range(5))
def test_forward_one_is_forward_int_bit_for_bit(k):
    img = list(_images())[k]
    x = _inputs(img, np.random.default_rng(k))
    want = mlp.forward_int(img, x)
    got = np.stack([mlp.forward_one(img, row) for row in x])
    assert got.dtype == np.int64
    np.testing.assert_array_equal(got, want)
    assert mlp.fast_actor(img) is mlp.fast_actor(img)  # built once


def test_fast_actor_follows_replaced_arrays_and_refuses_in_place_edits():
    img = random_image(9, (7,), seed=5, act_dim=4)
    x = _inputs(img, np.random.default_rng(5), 20)
    first = mlp.fast_actor(img)
    img.weights[0] = img.weights[0] // 2  # a new array: a new actor
    assert mlp.fast_actor(img) is not first
    np.testing.assert_array_equal(np.stack([mlp.forward_one(img, r) for r in x]),
                                  mlp.forward_int(img, x))
    with pytest.raises(ValueError, match="read-only"):
        img.biases[0][0] = 1  # the cached arrays cannot go stale silently


def test_fast_actor_declines_sums_beyond_float64s_exact_range():
    img = random_image(9, (7,), seed=6, act_dim=4)
    huge = [w.astype(np.int64) for w in img.weights]
    huge[0][:] = 1 << 40  # outside int16: float64 sums are no longer provably exact
    assert mlp.fast_actor(dataclasses.replace(img, weights=huge)) is None


def _ssm(n_spheres=3, n_obstacles=2, **kw):
    cfg = InterlockConfig(mode="ssm", n_spheres=n_spheres, n_obstacles=n_obstacles,
                          sphere_radii_m=(0.1, 0.09, 0.08)[:n_spheres], **kw)
    return random_image(4, (4,), 0, act_dim=2, interlock=cfg)


@pytest.mark.parametrize("img", [random_image(9, (7,), seed=1, n_spheres=3, n_obstacles=9,
                                              act_dim=4), _ssm(), _ssm(retreat=False),
                                 _ssm(min_closing_speed_mps=1.6)],
                         ids=["radii", "ssm", "ssm-no-retreat", "ssm-floor"])
def test_reply_of_a_quantised_request_is_the_decoded_answer(img):
    """reply_of on quantize_request's integers equals it on the words alone, every status."""
    rng = np.random.default_rng(7)
    S, M = img.n_spheres, img.n_obstacles
    seen = set()
    for k in range(300):
        sph = rng.uniform(-0.5, 0.5, (S, 3))
        ob = np.stack([sph[rng.integers(S, size=M)] + rng.normal(0, 0.15, (M, 3))] * 2)
        ob[1] += rng.normal(0, 0.05, (M, 3))
        if k % 9 == 0:
            ob *= 30  # saturating words
        v = rng.random((2, M)) < 0.8
        obs = np.clip(rng.normal(0, 1.5, img.obs_dim), -4, 4)
        vel = (rng.normal(0, 0.5, (S, 3)), rng.normal(0, 1.0, (M, 3)))
        req = codec.quantize_request(img, obs, sph, ob, v, *vel)
        assert not req.geo.flags.writeable and not req.obs.flags.writeable
        np.testing.assert_array_equal(req.geo, codec.quantize_geometry(img, sph, ob, v, *vel))
        plain = codec.Request(np.array(req.obs), np.array(req.geo))  # no integers: decoded
        (got, a1), (want, a0) = codec.reply_of(img, req), codec.reply_of(img, plain)
        np.testing.assert_array_equal(got.action, want.action)
        np.testing.assert_array_equal(a1, a0)
        assert (got.status, got.min_d2, got.cycles) == (want.status, want.min_d2, want.cycles)
        assert codec.reply_of(img, req, a0)[0].action.tolist() == want.action.tolist()
        seen.add(want.status)
    assert seen == set(Status)
    other = dataclasses.replace(img)  # another image: the words, not the integers
    np.testing.assert_array_equal(codec.reply_of(other, req)[0].action,
                                  codec.reply_of(other, plain)[0].action)


def test_quantize_geometry_words_are_the_encoders():
    img = random_image(9, (7,), seed=1, n_spheres=3, n_obstacles=9, act_dim=4)
    rng = np.random.default_rng(8)
    sph, ob = rng.uniform(-2, 2, (4, 3, 3)), rng.uniform(-2, 2, (4, 2, 9, 3))
    v = rng.random((4, 2, 9)) < 0.5
    want = codec.encode_geometry(img, il.quantize_positions(img, sph),
                                 il.quantize_positions(img, ob), v)
    np.testing.assert_array_equal(codec.quantize_geometry(img, sph, ob, v), want)
    with pytest.raises(ValueError, match="geometry needs"):
        codec.quantize_geometry(img, sph[:, :2], ob, v)
    with pytest.raises(ValueError, match="geometry needs"):
        codec.quantize_geometry(img, sph, ob[..., :2], v)


def test_arm_frames_are_the_dh_and_link_frames_bit_for_bit():
    rng = np.random.default_rng(9)
    for q in [*rng.uniform(-7, 7, (200, 6)), np.zeros(6), np.full(6, np.pi)]:
        T = [np.eye(4)]  # the chain written out with the per-joint matrix
        for i in range(6):
            T.append(T[-1] @ kin._dh(q[i], kin.DH_D[i], kin.DH_A[i], kin.DH_ALPHA[i]))
        want_links = np.stack(T[:6]) @ np.stack([kin._rz(t) for t in q])
        frames, links = kin.arm_frames(q)
        assert frames.tobytes() == np.stack(T).tobytes() == kin.dh_frames(q).tobytes()
        assert links.tobytes() == want_links.tobytes() == kin.link_frames(q).tobytes()
        assert links.flags.c_contiguous


def _loop_clearance(a, b, pos, radii, moving, ee, closest, out, kinds):
    """The loop ``_moving_clearance`` replaced, noting which case each sphere took."""
    dist, arm, obs = out
    dmin, _, cp, sp = geometry.nearest_capsule_points(a, b, geometry.CAPSULE_RADII_M,
                                                      pos[moving], radii[moving])
    base_lb = geometry.base_lower_bound(pos[moving], radii[moving])
    for j, k in enumerate(moving):
        if base_lb[j] <= dmin[j]:
            dist[k], arm[k], obs[k] = closest(int(k))
            kinds.add("pybullet")
        elif dmin[j] > CLEARANCE_QUERY_M:
            arm[k], obs[k] = ee, pos[k]
            kinds.add("far")
        else:
            dist[k], arm[k], obs[k] = dmin[j], cp[j], sp[j]
            kinds.add("analytic")


@pytest.mark.parametrize("moving,cases", [([1, 2, 3, 4], {"pybullet", "far", "analytic"}),
                                          ([2, 4], {"analytic"})])
def test_moving_clearance_fills_each_case_as_the_loop_did(moving, cases):
    """Analytic, beyond the query distance, and PyBullet's (the base might be nearer)."""
    a, b = geometry.capsule_segments(kin.link_frames(kin.HOME_Q))
    pos = np.array([[9.0, 9.0, 9.0], [0.15, 0.0, 0.03], a[2] + [0.0, 0.0, 0.15],
                    [3.0, 0.0, 1.0], b[4] + [0.1, 0.0, 0.0]])
    radii = np.full(5, 0.05)
    moving = np.array(moving)
    ee = np.array([0.1, 0.2, 0.3])

    def closest(k):
        return -1.0 - k, np.full(3, k + 0.5), np.full(3, -k - 0.5)

    def fresh():
        return np.full(5, CLEARANCE_QUERY_M), np.zeros((5, 3)), np.zeros((5, 3))

    got, want, kinds = fresh(), fresh(), set()
    snapshot._moving_clearance(a, b, pos, radii, moving, ee, closest, got)
    _loop_clearance(a, b, pos, radii, moving, ee, closest, want, kinds)
    assert kinds == cases
    for g, w in zip(got, want, strict=True):
        assert g.tobytes() == w.tobytes()
