"""The accelerator's one wire codec: decision requests and replies, as words.

A **request** is what the host sends for one decision: the ``D_0`` quantised
observation words and the geometry words of the interlock, all int16 values.
Geometry order (int16 words, ``pos_frac`` fraction bits, m):

1. S sphere centres, x y z each;
2. M current obstacle positions, x y z each;
3. M predicted obstacle positions, x y z each;
4. ``ceil(2M/16)`` valid words: bit ``b`` of word ``w`` is point ``16w + b``
   (points ``0..M-1`` current, ``M..2M-1`` predicted).

An SSM image (:mod:`armreflex.hw_model.interlock`, ``mode = "ssm"``) takes
instead:

1. S sphere centres, x y z each;
2. S sphere reach words ``W_i`` (the step's sphere velocity times
   ``T_r + T_s/2``, :func:`~armreflex.hw_model.interlock.quantize_reach`);
3. M current obstacle centres;
4. M obstacle reach words ``U_j`` (the sensed velocity times ``T_r + T_s``);
5. ``ceil(M/16)`` valid words (bit ``b`` of word ``w``: obstacle ``16w + b``).

A **reply** is the gated action words, the :class:`~armreflex.hw_model.interlock.Status`,
the smallest squared distance and, from hardware, the cycle count.

On a byte stream (the rtl backend's pipe to the simulator) both are
little-endian int64 vectors: a request is ``[n_obs, n_geo, obs…, geo…]``
(``n_obs = -1`` ends the session) and a reply ``[status, min_d2, cycles,
action…]`` (``cycles = -1``: none). :func:`evaluate` is the normative answer
to a request (hw_model), which the fixed backend returns and the RTL must
match bit for bit. A request made by :func:`quantize_request` also carries the
integers its geometry words encode, so that :func:`reply_of` answers it without
decoding them (the answer is :func:`evaluate`'s, bit for bit; its words are
read-only, so the two cannot disagree).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from armreflex.hw_model import formats as fmt
from armreflex.hw_model import interlock as il
from armreflex.hw_model import mlp

if TYPE_CHECKING:
    from armreflex.hw_model.image import AcceleratorImage

WIRE_DTYPE = "<i8"
REQUEST_HEADER_WORDS = 2
REPLY_HEADER_WORDS = 3
NO_CYCLES = -1

__all__ = ["END_OF_SESSION", "Reply", "Request", "decode_geometry", "decode_ssm_geometry",
           "encode_geometry", "encode_ssm_geometry", "evaluate", "geometry_length",
           "image_geometry_length", "interlock_of", "quantize_geometry", "quantize_request",
           "read_request", "reply_of", "valid_words"]


def geometry_length(n_spheres: int, n_obstacles: int, mode: str = "radii") -> int:
    """Geometry words per decision for S spheres and M obstacles under ``mode``.

    Both modes carry ``3S + 6M`` coordinate words (radii: the predicted
    positions, SSM: the sphere and obstacle reaches instead, ``6S + 6M``).
    """
    if mode == "ssm":
        return 6 * n_spheres + 6 * n_obstacles + valid_words(n_obstacles, mode)
    return 3 * n_spheres + 6 * n_obstacles + valid_words(n_obstacles)


def image_geometry_length(image: AcceleratorImage) -> int:
    """Geometry words per decision of ``image`` (its S, M and interlock mode)."""
    return geometry_length(image.n_spheres, image.n_obstacles, image.interlock_mode)


def valid_words(n_obstacles: int, mode: str = "radii") -> int:
    """Words that carry the valid bits: ``2M`` of them (radii), ``M`` (SSM)."""
    bits = n_obstacles if mode == "ssm" else 2 * n_obstacles
    return -(-bits // 16)


def encode_geometry(image: AcceleratorImage, spheres_int: np.ndarray, obstacles_int: np.ndarray,
                    valid: np.ndarray) -> np.ndarray:
    """Geometry words of one decision or a batch.

    Parameters
    ----------
    image : AcceleratorImage
        Supplies S and M.
    spheres_int : ndarray (..., S, 3)
        Arm-sphere centres, int16 values.
    obstacles_int : ndarray (..., 2, M, 3)
        Current and predicted obstacle positions, int16 values.
    valid : ndarray of bool (..., 2, M)
        Valid bit of every obstacle point.

    Returns
    -------
    ndarray of int64 (..., geometry_length(S, M))
    """
    if image.ssm is not None:
        raise ValueError("encode_geometry: an SSM image takes encode_ssm_geometry "
                         "(reach words instead of predicted positions)")
    S, M = image.n_spheres, image.n_obstacles
    s = np.asarray(spheres_int, dtype=np.int64)
    o = np.asarray(obstacles_int, dtype=np.int64)
    v = np.asarray(valid, dtype=bool)
    batch = s.shape[:-2]
    if s.shape[-2:] != (S, 3) or o.shape != (*batch, 2, M, 3) or v.shape != (*batch, 2, M):
        raise ValueError(f"geometry needs spheres (...,{S},3), obstacles (...,2,{M},3) and "
                         f"valid (...,2,{M}); got {s.shape}, {o.shape}, {v.shape}")
    for a, what in ((s, "sphere centres"), (o, "obstacle positions")):
        if a.size and (a.min() < fmt.INT16_MIN or a.max() > fmt.INT16_MAX):
            raise ValueError(f"geometry: {what} outside int16")
    vw = _valid_words(v.reshape(*batch, 2 * M))
    return np.concatenate([s.reshape(*batch, 3 * S), o.reshape(*batch, 6 * M), vw], axis=-1)


_BIT_WEIGHTS = np.int64(1) << np.arange(16, dtype=np.int64)


def _valid_words(bits_in: np.ndarray) -> np.ndarray:
    """Pack (..., n) valid bits into ceil(n/16) int16 words, bit b of word w = point 16w + b."""
    batch, n = bits_in.shape[:-1], bits_in.shape[-1]
    nvw = -(-n // 16)
    bits = np.zeros((*batch, 16 * nvw), dtype=np.int64)
    bits[..., :n] = bits_in
    # an exact integer sum of distinct powers of two (< 2**16), then read as int16
    words = bits.reshape(*batch, nvw, 16) @ _BIT_WEIGHTS
    words -= (words >> 15) << 16
    return words


def _valid_bits(vw: np.ndarray, n: int) -> np.ndarray:
    """Inverse of :func:`_valid_words`: the first ``n`` bits, (..., n) bool."""
    vw = np.asarray(vw, dtype=np.int64) & 0xFFFF
    bits = (vw[..., :, None] >> np.arange(16, dtype=np.int64)) & 1
    return bits.reshape(*vw.shape[:-1], -1)[..., :n].astype(bool)


def encode_ssm_geometry(image: AcceleratorImage, spheres_int: np.ndarray,
                        sphere_reach_int: np.ndarray, obstacles_int: np.ndarray,
                        obstacle_reach_int: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Geometry words of one decision or a batch for an SSM image.

    Parameters
    ----------
    image : AcceleratorImage
        An SSM image (S, M).
    spheres_int, sphere_reach_int : ndarray (..., S, 3)
        Arm-sphere centres and reach words, int16 values.
    obstacles_int, obstacle_reach_int : ndarray (..., M, 3)
        Current obstacle centres and reach words, int16 values.
    valid : ndarray of bool (..., M)
        Valid bit of every obstacle.

    Returns
    -------
    ndarray of int64 (..., image_geometry_length(image))
    """
    if image.ssm is None:
        raise ValueError("encode_ssm_geometry: the image's interlock is not in SSM mode")
    S, M = image.n_spheres, image.n_obstacles
    s, w = np.asarray(spheres_int, dtype=np.int64), np.asarray(sphere_reach_int, dtype=np.int64)
    o = np.asarray(obstacles_int, dtype=np.int64)
    u = np.asarray(obstacle_reach_int, dtype=np.int64)
    v = np.asarray(valid, dtype=bool)
    batch = s.shape[:-2]
    if s.shape[-2:] != (S, 3) or w.shape != s.shape or o.shape != (*batch, M, 3) \
            or u.shape != o.shape or v.shape != (*batch, M):
        raise ValueError(f"SSM geometry needs spheres and reaches (...,{S},3), obstacles and "
                         f"reaches (...,{M},3) and valid (...,{M}); got {s.shape}, {w.shape}, "
                         f"{o.shape}, {u.shape}, {v.shape}")
    for a, what in ((s, "sphere centres"), (w, "sphere reaches"), (o, "obstacle positions"),
                    (u, "obstacle reaches")):
        if a.size and (a.min() < fmt.INT16_MIN or a.max() > fmt.INT16_MAX):
            raise ValueError(f"geometry: {what} outside int16")
    return np.concatenate([s.reshape(*batch, 3 * S), w.reshape(*batch, 3 * S),
                           o.reshape(*batch, 3 * M), u.reshape(*batch, 3 * M),
                           _valid_words(v)], axis=-1)


def decode_ssm_geometry(image: AcceleratorImage, geo: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of :func:`encode_ssm_geometry`.

    Returns
    -------
    spheres, sphere_reach : ndarray of int64 (..., S, 3)
    obstacles, obstacle_reach : ndarray of int64 (..., M, 3)
    valid : ndarray of bool (..., M)
    """
    S, M = image.n_spheres, image.n_obstacles
    g = np.asarray(geo, dtype=np.int64)
    n = image_geometry_length(image)
    if image.ssm is None or g.shape[-1] != n:
        raise ValueError(f"SSM geometry has {g.shape[-1]} words, S={S}, M={M} need {n}")
    batch = g.shape[:-1]
    cut = np.cumsum([3 * S, 3 * S, 3 * M, 3 * M])
    parts = np.split(g, cut, axis=-1)
    s, w = (x.reshape(*batch, S, 3) for x in parts[:2])
    o, u = (x.reshape(*batch, M, 3) for x in parts[2:4])
    return s, w, o, u, _valid_bits(parts[4], M)


def decode_geometry(image: AcceleratorImage, geo: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of :func:`encode_geometry`: ``(spheres, obstacles, valid)``.

    Parameters
    ----------
    image : AcceleratorImage
        Supplies S and M.
    geo : ndarray (..., geometry_length(S, M))
        Geometry words.

    Returns
    -------
    spheres : ndarray of int64 (..., S, 3)
    obstacles : ndarray of int64 (..., 2, M, 3)
    valid : ndarray of bool (..., 2, M)
    """
    S, M = image.n_spheres, image.n_obstacles
    if image.ssm is not None:
        raise ValueError("decode_geometry: an SSM image takes decode_ssm_geometry")
    g = np.asarray(geo, dtype=np.int64)
    n = geometry_length(S, M)
    if g.shape[-1] != n:
        raise ValueError(f"geometry has {g.shape[-1]} words, S={S}, M={M} need {n}")
    batch = g.shape[:-1]
    spheres = g[..., : 3 * S].reshape(*batch, S, 3)
    obstacles = g[..., 3 * S: 3 * S + 6 * M].reshape(*batch, 2, M, 3)
    valid = _valid_bits(g[..., 3 * S + 6 * M:], 2 * M).reshape(*batch, 2, M)
    return spheres, obstacles, valid


@dataclass(frozen=True)
class _Parts:
    """One request's interlock inputs: the integers its geometry words encode.

    Attributes
    ----------
    image : AcceleratorImage
        The image they were quantised for (:func:`reply_of` uses them for it only).
    arrays : tuple of ndarray
        :func:`~armreflex.hw_model.interlock.interlock`'s ``(spheres, obstacles, valid)``
        (radii) or :func:`~armreflex.hw_model.interlock.ssm_interlock`'s ``(spheres,
        sphere_reach, obstacles, obstacle_reach, valid)`` (SSM), each with a batch
        axis of one; read-only, as the request's words.
    """

    image: AcceleratorImage
    arrays: tuple[np.ndarray, ...]


@dataclass(frozen=True)
class Request:
    """One decision's input words.

    Attributes
    ----------
    obs : ndarray of int64 (D_0,)
        Quantised observation words.
    geo : ndarray of int64 (G,)
        Geometry words (:func:`encode_geometry`).
    """

    obs: np.ndarray
    geo: np.ndarray
    # quantize_request's integer interlock inputs (_Parts), so that reply_of does not decode
    # the words just encoded; not an init field: dataclasses.replace drops it
    _parts: _Parts | None = field(default=None, init=False, repr=False, compare=False)

    def to_bytes(self) -> bytes:
        """The request on a byte stream: ``[n_obs, n_geo, obs…, geo…]``, int64 LE."""
        head = np.array([len(self.obs), len(self.geo)], dtype=np.int64)
        return np.concatenate([head, self.obs, self.geo]).astype(WIRE_DTYPE).tobytes()


END_OF_SESSION = np.array([-1, 0], dtype=WIRE_DTYPE).tobytes()


def read_request(read_exact) -> Request | None:
    """Read one request from a byte stream.

    Parameters
    ----------
    read_exact : callable
        ``read_exact(n_bytes) -> bytes``, blocking until exactly ``n_bytes``.

    Returns
    -------
    Request or None
        None at the end of the session.
    """
    n_obs, n_geo = (int(v) for v in np.frombuffer(read_exact(8 * REQUEST_HEADER_WORDS),
                                                  dtype=WIRE_DTYPE))
    if n_obs < 0:
        return None
    if n_geo < 0:
        raise ValueError(f"request header: n_geo = {n_geo} is negative")
    words = np.frombuffer(read_exact(8 * (n_obs + n_geo)), dtype=WIRE_DTYPE).astype(np.int64)
    return Request(words[:n_obs], words[n_obs:])


@dataclass(frozen=True)
class Reply:
    """One decision's output.

    Attributes
    ----------
    action : ndarray of int64 (D_L,)
        Gated action words (``action_frac`` fraction bits, rad).
    status : Status
        Interlock status.
    min_d2 : int
        Smallest squared sphere–obstacle distance (``D2_NONE`` when none valid).
    cycles : int or None
        Accelerator cycles of the decision (hardware only).
    """

    action: np.ndarray
    status: il.Status
    min_d2: int
    cycles: int | None = None

    def to_bytes(self) -> bytes:
        """The reply on a byte stream: ``[status, min_d2, cycles, action…]``, int64 LE."""
        head = [int(self.status), int(self.min_d2),
                NO_CYCLES if self.cycles is None else int(self.cycles)]
        return np.asarray([*head, *(int(a) for a in self.action)], dtype=WIRE_DTYPE).tobytes()

    @staticmethod
    def n_bytes(act_dim: int) -> int:
        """Bytes of a reply with ``act_dim`` action words."""
        return 8 * (REPLY_HEADER_WORDS + act_dim)

    @classmethod
    def from_bytes(cls, raw: bytes, act_dim: int) -> Reply:
        """Parse :meth:`to_bytes` output.

        Raises
        ------
        ValueError
            When ``raw`` is not a whole reply or its status is unknown.
        """
        if len(raw) != cls.n_bytes(act_dim):
            raise ValueError(f"reply has {len(raw)} bytes, need {cls.n_bytes(act_dim)}")
        w = np.frombuffer(raw, dtype=WIRE_DTYPE).astype(np.int64)
        try:
            status = il.Status(int(w[0]))
        except ValueError:
            raise ValueError(f"reply status {int(w[0])} is not a Status") from None
        cycles = None if int(w[2]) == NO_CYCLES else int(w[2])
        return cls(w[REPLY_HEADER_WORDS:], status, int(w[1]), cycles)


def _geometry_ints(image: AcceleratorImage, spheres_m: np.ndarray, obstacles_m: np.ndarray,
                   valid: np.ndarray, sphere_vel_mps: np.ndarray | None,
                   obstacle_vel_mps: np.ndarray | None) -> tuple[np.ndarray, ...]:
    """The integer interlock inputs of :func:`quantize_geometry`, in the encoder's order.

    Radii: ``(spheres, obstacles, valid)``, the arguments of :func:`encode_geometry`;
    SSM: those of :func:`encode_ssm_geometry`.
    """
    if image.ssm is None:
        sph = np.asarray(spheres_m, dtype=np.float64)
        ob = np.asarray(obstacles_m, dtype=np.float64)
        batch = sph.shape[:-2]
        if sph.ndim < 2 or ob.ndim != len(batch) + 3 or ob.shape[:len(batch)] != batch \
                or sph.shape[-1] != 3 or ob.shape[-1] != 3:
            # the shapes do not stack: each quantised on its own (encode_geometry says why)
            return (il.quantize_positions(image, sph), il.quantize_positions(image, ob), valid)
        # both in one quantisation (the same elementwise values), then apart
        n_s = sph.shape[-2]
        q = il.quantize_positions(image, np.concatenate(
            [sph, ob.reshape(*batch, -1, ob.shape[-1])], axis=-2))
        return q[..., :n_s, :], q[..., n_s:, :].reshape(ob.shape), valid
    if sphere_vel_mps is None or obstacle_vel_mps is None:
        raise ValueError("quantize_geometry: an SSM image needs sphere_vel_mps and "
                         "obstacle_vel_mps")
    ob = np.asarray(obstacles_m, dtype=np.float64)
    return (il.quantize_positions(image, spheres_m),
            il.quantize_reach(image, sphere_vel_mps, "sphere"),
            il.quantize_positions(image, ob[..., 0, :, :]),
            il.quantize_reach(image, obstacle_vel_mps, "obstacle"),
            np.asarray(valid, dtype=bool)[..., 0, :])


def _encode_ints(image: AcceleratorImage, ints: tuple[np.ndarray, ...]) -> np.ndarray:
    """The geometry words of :func:`_geometry_ints`' arrays.

    :func:`encode_geometry`'s (:func:`encode_ssm_geometry`'s) words without its
    int16 range checks: quantised values are saturated to int16. Arrays of
    other shapes go to the encoder, which refuses them naming the shapes.
    """
    S, M = image.n_spheres, image.n_obstacles
    if image.ssm is None:
        s, o, v = ints
        v = np.asarray(v, dtype=bool)
        batch = s.shape[:-2]
        if s.shape[-2:] != (S, 3) or o.shape != (*batch, 2, M, 3) or v.shape != (*batch, 2, M):
            return encode_geometry(image, s, o, v)
        cols = (s.reshape(*batch, 3 * S), o.reshape(*batch, 6 * M),
                _valid_words(v.reshape(*batch, 2 * M)))
    else:
        s, w, o, u, v = ints
        batch = s.shape[:-2]
        if s.shape[-2:] != (S, 3) or w.shape != s.shape or o.shape != (*batch, M, 3) \
                or u.shape != o.shape or v.shape != (*batch, M):
            return encode_ssm_geometry(image, s, w, o, u, v)
        cols = (s.reshape(*batch, 3 * S), w.reshape(*batch, 3 * S), o.reshape(*batch, 3 * M),
                u.reshape(*batch, 3 * M), _valid_words(v))
    return np.concatenate(cols, axis=-1)


def quantize_geometry(image: AcceleratorImage, spheres_m: np.ndarray, obstacles_m: np.ndarray,
                      valid: np.ndarray, sphere_vel_mps: np.ndarray | None = None,
                      obstacle_vel_mps: np.ndarray | None = None) -> np.ndarray:
    """Quantise one decision's (or a batch's) interlock inputs into geometry words.

    Parameters
    ----------
    image : AcceleratorImage
        Position format and interlock mode.
    spheres_m : ndarray (..., S, 3)
        Arm-sphere centres, m.
    obstacles_m : ndarray (..., 2, M, 3)
        Current and predicted obstacle centres, m (SSM uses the current row).
    valid : ndarray of bool (..., 2, M)
        Valid rows (SSM uses the current row).
    sphere_vel_mps : ndarray (..., S, 3), optional
        SSM: each arm sphere's velocity under the step being judged, m/s
        (ignored by a radii image).
    obstacle_vel_mps : ndarray (..., M, 3), optional
        SSM: each obstacle's sensed velocity, m/s (ignored by a radii image).

    Returns
    -------
    ndarray of int64 (..., image_geometry_length(image))
    """
    return _encode_ints(image, _geometry_ints(image, spheres_m, obstacles_m, valid,
                                              sphere_vel_mps, obstacle_vel_mps))


def quantize_request(image: AcceleratorImage, obs: np.ndarray, spheres_m: np.ndarray,
                     obstacles_m: np.ndarray, valid: np.ndarray,
                     sphere_vel_mps: np.ndarray | None = None,
                     obstacle_vel_mps: np.ndarray | None = None) -> Request:
    """Quantise one decision's float inputs into a request.

    Parameters
    ----------
    image : AcceleratorImage
        Input scaling, position format and interlock mode.
    obs : ndarray (D_0,)
        Encoded observation (``armreflex.sw.observation``).
    spheres_m : ndarray (S, 3)
        Arm-sphere centres, m.
    obstacles_m : ndarray (2, M, 3)
        Current and predicted obstacle centres, m.
    valid : ndarray of bool (2, M)
        Valid rows.
    sphere_vel_mps, obstacle_vel_mps : ndarray, optional
        SSM only: see :func:`quantize_geometry`.

    Returns
    -------
    Request
        Its words are read-only. It also carries the integer interlock inputs,
        so that :func:`reply_of` answers it without decoding its geometry.
    """
    x = mlp.quantize_input(image, np.asarray(obs, dtype=np.float64)[None])[0]
    ints = _geometry_ints(image, spheres_m, obstacles_m, valid, sphere_vel_mps,
                          obstacle_vel_mps)
    geo = _encode_ints(image, ints)
    req = Request(x, geo)
    x.setflags(write=False)
    geo.setflags(write=False)
    if geo.ndim == 1:  # one decision (the interlock's batch of one)
        arrays = (*(a[None] for a in ints[:-1]), np.asarray(ints[-1], dtype=bool)[None])
        for a in arrays:
            a.setflags(write=False)
        object.__setattr__(req, "_parts", _Parts(image, arrays))
    return req


def interlock_of(image: AcceleratorImage, geo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """hw_model's interlock answer to a batch of geometries, either mode.

    Parameters
    ----------
    image : AcceleratorImage
        The interlock.
    geo : ndarray (B, G)
        Geometry words.

    Returns
    -------
    status, min_d2 : ndarray of int64 (B,)
    """
    if image.ssm is not None:
        return il.ssm_interlock(image, *decode_ssm_geometry(image, geo))
    return il.interlock(image, *decode_geometry(image, geo))


def evaluate(image: AcceleratorImage, obs_int: np.ndarray, geo: np.ndarray,
             actor_int: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """hw_model's answer to a batch of requests (the normative outputs).

    Parameters
    ----------
    image : AcceleratorImage
        The actor and interlock.
    obs_int : ndarray (B, D_0)
        Observation words.
    geo : ndarray (B, G)
        Geometry words.
    actor_int : ndarray (B, D_L), optional
        :func:`armreflex.hw_model.mlp.forward_int` of ``obs_int`` when the
        caller already has it (an SSM host computes the step before its sphere
        velocities); not recomputed then.

    Returns
    -------
    dict of ndarray
        ``action`` (gated, (B, D_L)), ``actor`` (ungated, (B, D_L)),
        ``status`` (B,) and ``min_d2`` (B,).
    """
    y = mlp.forward_int(image, obs_int) if actor_int is None else np.asarray(actor_int,
                                                                              dtype=np.int64)
    status, min_d2 = interlock_of(image, geo)
    return {"action": il.gate(image, y, status), "actor": y, "status": status, "min_d2": min_d2}


def reply_of(image: AcceleratorImage, request: Request, actor_int: np.ndarray | None = None
             ) -> tuple[Reply, np.ndarray]:
    """hw_model's reply to one request, and the ungated actor output.

    Parameters
    ----------
    image : AcceleratorImage
        The actor and interlock.
    request : Request
        The words.
    actor_int : ndarray (D_L,), optional
        The actor output of ``request.obs`` if already computed.

    Returns
    -------
    (Reply, ndarray of int64 (D_L,))
    """
    parts = request._parts
    if parts is None or parts.image is not image:
        y = None if actor_int is None else np.asarray(actor_int, dtype=np.int64)[None]
        out = evaluate(image, request.obs[None], request.geo[None], y)
        return (Reply(out["action"][0], il.Status(int(out["status"][0])),
                      int(out["min_d2"][0])), out["actor"][0])
    # quantize_request's request: evaluate's answer from the integers it encoded
    # (interlock_of would decode them back) and the actor's one-vector form
    y = mlp.forward_one(image, request.obs) if actor_int is None else np.asarray(
        actor_int, dtype=np.int64)
    rule = il.interlock if image.ssm is None else il.ssm_interlock
    status, min_d2 = rule(image, *parts.arrays)
    action = il.gate(image, y[None], status)[0]
    return Reply(action, il.Status(int(status[0])), int(min_d2[0])), y
