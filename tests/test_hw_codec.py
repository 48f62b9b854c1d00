"""The wire codec: geometry words, request and reply framing, the normative answer."""

from __future__ import annotations

import numpy as np
import pytest
from armreflex.hw_model import codec, mlp
from armreflex.hw_model import interlock as il
from armreflex.hw_model.image import random_image
from armreflex.hw_model.interlock import Status


@pytest.fixture(scope="module")
def image():
    return random_image(9, (7,), seed=1, n_spheres=3, n_obstacles=9, act_dim=4)


def _geometry(image, rng, batch=()):
    S, M = image.n_spheres, image.n_obstacles
    s = rng.integers(-32768, 32768, size=(*batch, S, 3))
    o = rng.integers(-32768, 32768, size=(*batch, 2, M, 3))
    v = rng.random((*batch, 2, M)) < 0.5
    return s, o, v


def test_geometry_layout_is_the_documented_one(image):
    S, M = image.n_spheres, image.n_obstacles
    s = np.arange(3 * S).reshape(S, 3)
    o = 100 + np.arange(6 * M).reshape(2, M, 3)
    v = np.zeros((2, M), dtype=bool)
    v[0, 0] = v[1, M - 1] = True  # points 0 and 2M-1 = 17: bit 0 of word 0, bit 1 of word 1
    words = codec.encode_geometry(image, s, o, v)
    assert len(words) == codec.geometry_length(S, M) == 3 * S + 6 * M + 2
    assert words[: 3 * S].tolist() == list(range(3 * S))
    assert words[3 * S: 3 * S + 6 * M].tolist() == list(range(100, 100 + 6 * M))
    assert words[-2:].tolist() == [1, 2]
    v[0, :] = True
    v[1, :7] = True  # points 0..15 set: word 0 is 0xFFFF, read back as int16 -1
    assert codec.encode_geometry(image, s, o, v)[-2] == -1


def test_geometry_round_trip_batched(image):
    rng = np.random.default_rng(0)
    s, o, v = _geometry(image, rng, (5, 4))
    words = codec.encode_geometry(image, s, o, v)
    assert words.shape == (5, 4, codec.geometry_length(image.n_spheres, image.n_obstacles))
    assert words.min() >= -32768 and words.max() <= 32767
    s2, o2, v2 = codec.decode_geometry(image, words)
    np.testing.assert_array_equal(s2, s)
    np.testing.assert_array_equal(o2, o)
    np.testing.assert_array_equal(v2, v)
    # one decision at a time gives the same words as the batch
    np.testing.assert_array_equal(codec.encode_geometry(image, s[2, 1], o[2, 1], v[2, 1]),
                                  words[2, 1])


def test_geometry_refuses_bad_shapes_and_ranges(image):
    rng = np.random.default_rng(1)
    s, o, v = _geometry(image, rng)
    with pytest.raises(ValueError, match="geometry needs"):
        codec.encode_geometry(image, s[:2], o, v)
    o[0, 0, 0] = 40000
    with pytest.raises(ValueError, match="outside int16"):
        codec.encode_geometry(image, s, o, v)
    with pytest.raises(ValueError, match="words"):
        codec.decode_geometry(image, np.zeros(5, dtype=np.int64))


def test_request_bytes_round_trip(image):
    rng = np.random.default_rng(2)
    s, o, v = _geometry(image, rng)
    req = codec.Request(rng.integers(-32768, 32768, size=image.obs_dim),
                        codec.encode_geometry(image, s, o, v))
    raw = req.to_bytes()
    pos = 0

    def read_exact(n):
        nonlocal pos
        pos += n
        return raw[pos - n: pos]

    back = codec.read_request(read_exact)
    np.testing.assert_array_equal(back.obs, req.obs)
    np.testing.assert_array_equal(back.geo, req.geo)
    assert pos == len(raw) == 8 * (2 + image.obs_dim + len(req.geo))
    raw, pos = codec.END_OF_SESSION, 0
    assert codec.read_request(read_exact) is None


def test_reply_bytes_round_trip():
    for cycles in (None, 714):
        r = codec.Reply(np.array([-32768, 0, 5, 32767]), Status.SLOW, (1 << 34) - 1, cycles)
        back = codec.Reply.from_bytes(r.to_bytes(), 4)
        np.testing.assert_array_equal(back.action, r.action)
        assert (back.status, back.min_d2, back.cycles) == (Status.SLOW, (1 << 34) - 1, cycles)
        assert isinstance(back.status, Status)
    with pytest.raises(ValueError, match="bytes"):
        codec.Reply.from_bytes(r.to_bytes()[:-1], 4)
    bad = np.array([7, 0, 0, 0, 0, 0, 0], dtype="<i8").tobytes()
    with pytest.raises(ValueError, match="not a Status"):
        codec.Reply.from_bytes(bad, 4)


def test_evaluate_is_hw_model(image):
    rng = np.random.default_rng(3)
    x = rng.integers(-32768, 32768, size=(50, image.obs_dim))
    s, o, v = _geometry(image, rng, (50,))
    s //= 16  # bring some pairs inside the thresholds
    o //= 16
    out = codec.evaluate(image, x, codec.encode_geometry(image, s, o, v))
    y = mlp.forward_int(image, x)
    st, d2 = il.interlock(image, s, o, v)
    np.testing.assert_array_equal(out["actor"], y)
    np.testing.assert_array_equal(out["status"], st)
    np.testing.assert_array_equal(out["min_d2"], d2)
    np.testing.assert_array_equal(out["action"], il.gate(image, y, st))
    reply, actor = codec.reply_of(image, codec.Request(x[7], codec.encode_geometry(
        image, s[7], o[7], v[7])))
    np.testing.assert_array_equal(reply.action, out["action"][7])
    np.testing.assert_array_equal(actor, y[7])
    assert reply.status == st[7] and reply.min_d2 == d2[7] and reply.cycles is None


def test_quantize_request_matches_the_formats(image):
    rng = np.random.default_rng(4)
    obs = rng.uniform(-3, 3, image.obs_dim)
    sph = rng.uniform(-1, 1, (image.n_spheres, 3))
    ob = rng.uniform(-1, 1, (2, image.n_obstacles, 3))
    v = rng.random((2, image.n_obstacles)) < 0.5
    req = codec.quantize_request(image, obs, sph, ob, v)
    np.testing.assert_array_equal(req.obs, mlp.quantize_input(image, obs[None])[0])
    s, o, vv = codec.decode_geometry(image, req.geo)
    np.testing.assert_array_equal(s, il.quantize_positions(image, sph))
    np.testing.assert_array_equal(o, il.quantize_positions(image, ob))
    np.testing.assert_array_equal(vv, v)
