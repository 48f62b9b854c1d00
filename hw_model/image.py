"""The accelerator image: one versioned, checksummed file holding a quantised actor.

File format (``format_version`` 1, or 2 for an actor with the residual add):
an ``.npz`` archive, read with ``allow_pickle=False``, holding

* ``header``: the UTF-8 bytes of a JSON object (``uint8`` array) with the
  scalar fields (versions, layer sizes, number formats, interlock thresholds)
  and ``sha256``;
* ``w{l}`` (``int16``, shape ``(D_out, D_in)``) and ``b{l}`` (``int32``,
  shape ``(D_out,)``) for every layer ``l``;
* ``lut`` (``int16``, ``2**lut_bits``): the output activation table, holding
  the scaled action ``action_max_rad · g · tanh(z)`` in the action format
  (``g`` = ``residual_gain``, 1 without the residual add);
* ``input_scale`` and ``input_offset`` (``float64``, ``(D,)``): the observation
  scaling, ``x_int = sat16(floor(x · scale + offset + 0.5))``.

``sha256`` covers the JSON header without that key (sorted keys) and every
array (name, dtype, shape, bytes), so any flipped byte is refused.

**Residual actors** (format version 2). The header also carries
``residual_index`` i, ``residual_gain`` g, ``residual_mul`` and
``residual_shift``: the accelerator adds the prior step that the observation
carries at inputs ``i .. i+D_L-1`` (``dq_hint``) to the table output before
the clip, ``y = clip(lut[idx(z)] + round_shift(x[i+j]·mul, shift),
±action_limit)`` (:mod:`armreflex.hw_model.mlp`). Those inputs have
``input_offset`` 0 and one common ``input_scale``, and ``mul / 2**shift``
converts that scale into the action format. An image without the residual add
is written exactly as before, as version 1, with none of those keys; a
version-2 file is refused by loaders that predate it, which would otherwise
drop the add without a word.

**Speed-and-separation images** (format version 3). The header also carries
``ssm``, an object of the integer SSM parameters
(:class:`~armreflex.hw_model.interlock.SsmFields`: per-sphere radii, the
obstacle radius, the margins in position units, ``T_r`` and ``T_s`` in µs,
the closing-speed floor in mm/s, the retreat rule as 0/1); the residual keys
are then present exactly when the add is on. A radii image is written as
before (version 1 or 2, no ``ssm`` key), so a loader from before SSM refuses
an SSM image instead of running it under the fixed radii.

**Safety on load.** :func:`load_image` refuses an image whose interlock
checks less than the shipped one (:func:`armreflex.hw_model.interlock.weakness`:
a radius or an SSM margin below the defaults, a check off, a larger slow
factor) unless ``allow_weak_interlock=True`` (an ablation asks for it
explicitly). :func:`check_planner_image` (:func:`load_planner_image`) checks
what only the running code knows: the observation layout version and the
arm's sphere and obstacle counts (and SSM sphere radii), passed in by the
planner, as hw_model imports nothing above it.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import zipfile
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from armreflex.common.files import write_atomic
from armreflex.hw_model import formats as fmt
from armreflex.hw_model.interlock import (  # noqa: F401 - STATUS_* re-exported for old callers
    D2_BITS,
    SLOW_FRAC,
    SSM_MAX_DISTANCE_M,
    SSM_MAX_SPEED_MPS,
    SSM_MAX_TIME_S,
    STATUS_OK,
    STATUS_SLOW,
    STATUS_STOP,
    InterlockConfig,
    SsmFields,
    Status,
    weakness,
)

FORMAT_VERSION = 1  # images without the residual add (every image before it)
RESIDUAL_FORMAT_VERSION = 2  # images with the residual add: version-1 readers refuse them
SSM_FORMAT_VERSION = 3  # images with the SSM interlock: earlier readers refuse them
FORMAT_VERSIONS = (FORMAT_VERSION, RESIDUAL_FORMAT_VERSION, SSM_FORMAT_VERSION)
SSM_KEYS = tuple(f for f in SsmFields.__dataclass_fields__)
RESIDUAL_KEYS = ("residual_index", "residual_gain", "residual_mul", "residual_shift")
RESIDUAL_SHIFT_MAX = 30
MAX_HEADER_BYTES = 1 << 16  # the shipped headers are ~1 kB
MAX_JSON_DEPTH = 8  # header object, its lists and the ``extra`` dict
MAX_NUMBER_CHARS = 40  # digits of one JSON number (bounds int() and float() before use)
POS_FRAC_RANGE = (10, 14)  # int16 positions: ±2 m or more of range, 1 mm or finer
MAX_THRESHOLD_M = 1.5  # past the UR5's reach plus the largest obstacle: a unit error


class ImageError(ValueError):
    """An accelerator image is unreadable or inconsistent (one-line reason)."""


@dataclass
class AcceleratorImage:
    """A quantised actor plus interlock parameters (DESIGN.md contract 2).

    Parameters
    ----------
    obs_layout_version : int
        Observation layout version the actor was trained on.
    weights : list of ndarray (int16, (D_out, D_in))
        Layer weights, ``w_frac[l]`` fraction bits.
    biases : list of ndarray (int32, (D_out,))
        Layer biases in the accumulator scale ``act_frac[l] + w_frac[l]``.
    act_frac : list of int
        Fraction bits of each layer's input activations; the last entry is the
        output pre-activation ``z`` that indexes the LUT (length ``L + 1``).
    w_frac : list of int
        Fraction bits of each layer's weights (length ``L``).
    lut : ndarray (int16, (2**lut_bits,))
        Output table, indexed by the top ``lut_bits`` of the saturated ``z``.
    action_frac : int
        Fraction bits of the action (rad).
    action_max_rad : float
        Action bound, rad; the action is ``action_max_rad · tanh(z)``.
    action_limit : int
        Output clip, ``round(action_max_rad · 2**action_frac)``.
    input_scale, input_offset : ndarray (float64, (D,))
        Observation scaling into the integer input format.
    n_spheres, n_obstacles : int
        Interlock sizes: S arm spheres, M obstacles (each current and predicted).
    pos_frac : int
        Fraction bits of positions (m), ``int16``.
    stop_sq, slow_sq : tuple of int
        Squared centre-to-centre thresholds in ``2**(-2·pos_frac)`` m², for
        current and predicted obstacle points; a pair strictly closer than
        the threshold triggers. They already include sphere and obstacle radii.
    slow_factor : int
        Action scale on "slow", Q0.15 (``32768`` = 1.0).
    description : str
        Free text (origin of the weights).
    acc_bits : int
        Accumulator width (40).
    extra : dict
        Free-form JSON metadata.
    residual_index : int
        Residual add: first observation input of the prior step (``dq_hint``),
        whose ``D_L`` words are added to the action; -1 turns the add off.
    residual_gain : float
        ``g`` in (0, ``formats.RESIDUAL_GAIN_MAX``]: the table holds
        ``action_max_rad · g · tanh`` (0 when off).
    residual_mul, residual_shift : int
        The hint words in the action format, ``round_shift(x·mul, shift)``;
        ``1 <= mul <= 2**shift`` and ``shift <= 30`` (both 0 when off).
    ssm : SsmFields or None
        The speed-and-separation interlock's integers (SSM mode), or None
        (fixed radii: ``stop_sq``/``slow_sq``). In SSM mode the radii fields
        are stored but not used.
    """

    obs_layout_version: int
    weights: list[np.ndarray]
    biases: list[np.ndarray]
    act_frac: list[int]
    w_frac: list[int]
    lut: np.ndarray
    action_frac: int
    action_max_rad: float
    action_limit: int
    input_scale: np.ndarray
    input_offset: np.ndarray
    n_spheres: int
    n_obstacles: int
    pos_frac: int
    stop_sq: tuple[int, int]
    slow_sq: tuple[int, int]
    slow_factor: int
    description: str = ""
    acc_bits: int = fmt.ACC_BITS
    extra: dict = field(default_factory=dict)
    residual_index: int = -1
    residual_gain: float = 0.0
    residual_mul: int = 0
    residual_shift: int = 0
    ssm: SsmFields | None = None

    # -- derived shapes -------------------------------------------------
    @property
    def layer_sizes(self) -> tuple[int, ...]:
        """(D_0, D_1, ..., D_L): input size, hidden sizes, output size."""
        return (int(self.weights[0].shape[1]), *(int(w.shape[0]) for w in self.weights))

    @property
    def n_layers(self) -> int:
        """Number of Linear layers L."""
        return len(self.weights)

    @property
    def obs_dim(self) -> int:
        """Input size D_0."""
        return self.layer_sizes[0]

    @property
    def act_dim(self) -> int:
        """Output size D_L."""
        return self.layer_sizes[-1]

    @property
    def residual(self) -> bool:
        """Whether the accelerator adds the observation's prior step to the action."""
        return self.residual_index >= 0

    @property
    def residual_slice(self) -> slice:
        """The observation inputs added to the action (empty without the residual add)."""
        if not self.residual:
            return slice(0, 0)
        return slice(self.residual_index, self.residual_index + self.act_dim)

    @property
    def format_version(self) -> int:
        """File format version: 3 with SSM, else 2 with the residual add, else 1."""
        if self.ssm is not None:
            return SSM_FORMAT_VERSION
        return RESIDUAL_FORMAT_VERSION if self.residual else FORMAT_VERSION

    @property
    def interlock_mode(self) -> str:
        """``"ssm"`` or ``"radii"``."""
        return "radii" if self.ssm is None else "ssm"

    @property
    def lut_amplitude_rad(self) -> float:
        """What the table holds at ``tanh = 1``: ``action_max_rad · g`` (g = 1 without the add)."""
        amax = float(self.action_max_rad)
        return amax * float(self.residual_gain) if self.residual else amax

    @property
    def lut_bits(self) -> int:
        """Index width of the output LUT."""
        return int(self.lut.shape[0]).bit_length() - 1

    @property
    def shifts(self) -> list[int]:
        """Requantisation right shift of every layer."""
        return [
            self.act_frac[i] + self.w_frac[i] - self.act_frac[i + 1] for i in range(self.n_layers)
        ]

    @property
    def interlock(self) -> InterlockConfig:
        """The interlock configuration this image's integer fields stand for.

        Equal to ``cfg.on_grid(self.pos_frac)`` for an image built with ``cfg``.
        """
        return InterlockConfig.from_integers(
            tuple(self.stop_sq), tuple(self.slow_sq), int(self.slow_factor), int(self.pos_frac),
            int(self.n_spheres), int(self.n_obstacles), ssm=self.ssm)

    def with_interlock(self, interlock: InterlockConfig) -> AcceleratorImage:
        """This actor with another interlock (its integer fields recomputed, then validated).

        The actor's weights and formats are unchanged; the RTL is rebuilt
        from the new image (the interlock's constants are elaboration
        constants). Use it to run a radii image under SSM, or to set a
        scene's closing-speed floor.

        Raises
        ------
        ImageError
            When the configuration does not fit the image (one line).
        """
        img = replace(self, n_spheres=interlock.n_spheres, n_obstacles=interlock.n_obstacles,
                      stop_sq=interlock.stop_sq(self.pos_frac),
                      slow_sq=interlock.slow_sq(self.pos_frac),
                      slow_factor=interlock.slow_factor_q15,
                      ssm=interlock.ssm_fields(self.pos_frac))
        validate(img, "with_interlock")
        return img

    @property
    def total_macs(self) -> int:
        """Multiply-accumulates per decision."""
        s = self.layer_sizes
        return sum(s[i] * s[i + 1] for i in range(self.n_layers))

    # -- serialisation --------------------------------------------------
    def _arrays(self) -> dict[str, np.ndarray]:
        arrays: dict[str, np.ndarray] = {}
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            arrays[f"w{i}"] = np.ascontiguousarray(w, dtype="<i2")
            arrays[f"b{i}"] = np.ascontiguousarray(b, dtype="<i4")
        arrays["lut"] = np.ascontiguousarray(self.lut, dtype="<i2")
        arrays["input_scale"] = np.ascontiguousarray(self.input_scale, dtype="<f8")
        arrays["input_offset"] = np.ascontiguousarray(self.input_offset, dtype="<f8")
        return arrays

    def _header_core(self) -> dict:
        return {
            "format_version": int(self.format_version),
            "obs_layout_version": int(self.obs_layout_version),
            "layer_sizes": [int(v) for v in self.layer_sizes],
            "act_bits": fmt.ACT_BITS,
            "weight_bits": fmt.WEIGHT_BITS,
            "bias_bits": fmt.BIAS_BITS,
            "acc_bits": int(self.acc_bits),
            "act_frac": [int(v) for v in self.act_frac],
            "w_frac": [int(v) for v in self.w_frac],
            "rounding": "half_up",
            "lut_bits": int(self.lut_bits),
            "action_frac": int(self.action_frac),
            "action_max_rad": float(self.action_max_rad),
            "action_limit": int(self.action_limit),
            "n_spheres": int(self.n_spheres),
            "n_obstacles": int(self.n_obstacles),
            "pos_frac": int(self.pos_frac),
            "stop_sq": [int(v) for v in self.stop_sq],
            "slow_sq": [int(v) for v in self.slow_sq],
            "slow_factor": int(self.slow_factor),
            "description": str(self.description),
            "extra": self.extra,
        } | self._residual_header() | self._ssm_header()

    def _ssm_header(self) -> dict:
        # absent in radii mode: such an image's file (and checksum) is the one before SSM
        return {} if self.ssm is None else {"ssm": self.ssm.to_json()}

    def _residual_header(self) -> dict:
        # absent without the add, so such an image's file (and checksum) is the one
        # written before the residual add existed
        if not self.residual:
            return {}
        return {"residual_index": int(self.residual_index),
                "residual_gain": float(self.residual_gain),
                "residual_mul": int(self.residual_mul),
                "residual_shift": int(self.residual_shift)}

    def sha256(self) -> str:
        """SHA-256 of the payload (header without the checksum, and all arrays)."""
        return _digest(self._header_core(), self._arrays())

    def save(self, path: str | os.PathLike) -> Path:
        """Validate and write the image atomically (temp file + ``os.replace``).

        Parameters
        ----------
        path : path-like
            Destination ``.npz``.

        Returns
        -------
        Path
            The written path.
        """
        path = Path(path)
        validate(self, str(path))
        header = self._header_core()
        arrays = self._arrays()
        header["sha256"] = _digest(header, arrays)
        blob = np.frombuffer(json.dumps(header, sort_keys=True).encode(), dtype=np.uint8)
        def write(tmp: Path) -> None:
            with open(tmp, "wb") as fh:
                np.savez(fh, header=blob, **arrays)

        return write_atomic(path, write)

    @staticmethod
    def load(path: str | os.PathLike, *, allow_weak_interlock: bool = False) -> AcceleratorImage:
        """Alias of :func:`load_image`."""
        return load_image(path, allow_weak_interlock=allow_weak_interlock)


def _digest(header_core: dict, arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    h.update(json.dumps(header_core, sort_keys=True).encode())
    for name in sorted(arrays):
        a = arrays[name]
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def _int(header: dict, key: str, src: str, lo: int, hi: int) -> int:
    if key not in header:
        raise ImageError(f"{src}: header field '{key}' is missing")
    v = header[key]
    if not isinstance(v, int) or isinstance(v, bool) or not lo <= v <= hi:
        raise ImageError(f"{src}: header field '{key}' = {v!r} is not an integer in [{lo}, {hi}]")
    return v


def _int_list(header: dict, key: str, src: str, n: int, lo: int, hi: int) -> list[int]:
    v = header.get(key)
    if not isinstance(v, list) or len(v) != n:
        raise ImageError(f"{src}: header field '{key}' must be a list of {n} integers, got {v!r}")
    tmp = {f"{key}[{i}]": x for i, x in enumerate(v)}
    return [_int(tmp, f"{key}[{i}]", src, lo, hi) for i in range(n)]


def load_image(path: str | os.PathLike, *, allow_weak_interlock: bool = False
               ) -> AcceleratorImage:
    """Load and check an accelerator image.

    Parameters
    ----------
    path : path-like
        ``.npz`` file written by :meth:`AcceleratorImage.save`.
    allow_weak_interlock : bool
        Load an image whose interlock checks less than the shipped one (an
        ablation's explicit request); refused otherwise.

    Returns
    -------
    AcceleratorImage

    Raises
    ------
    ImageError
        With a one-line reason: unreadable file, wrong version, bad checksum,
        inconsistent shapes, out-of-range values, or a weakened interlock.
    """
    src = str(path)
    arrays = _read_arrays(path, src)
    header, version = _verified_header(arrays, src)
    net = _network_arrays(header, arrays, src)
    L = len(net["weights"])
    residual = _residual_fields(header, src, version)
    ssm = _ssm_field(header, src, version)
    extra = header.get("extra", {})
    desc = header.get("description", "")
    if not isinstance(extra, dict) or not isinstance(desc, str):
        raise ImageError(f"{src}: header fields 'extra'/'description' have the wrong type")
    img = AcceleratorImage(
        obs_layout_version=_int(header, "obs_layout_version", src, 0, 1 << 30),
        weights=net["weights"],
        biases=net["biases"],
        act_frac=_int_list(header, "act_frac", src, L + 1, 0, 15),
        w_frac=_int_list(header, "w_frac", src, L, 0, 15),
        lut=net["lut"],
        action_frac=_int(header, "action_frac", src, 0, 15),
        action_max_rad=_float(header, "action_max_rad", src),
        action_limit=_int(header, "action_limit", src, 0, fmt.INT16_MAX),
        input_scale=net["input_scale"],
        input_offset=net["input_offset"],
        n_spheres=_int(header, "n_spheres", src, 1, 64),
        n_obstacles=_int(header, "n_obstacles", src, 1, 64),
        pos_frac=_int(header, "pos_frac", src, 0, 15),
        stop_sq=tuple(_int_list(header, "stop_sq", src, 2, 0, (1 << D2_BITS) - 1)),
        slow_sq=tuple(_int_list(header, "slow_sq", src, 2, 0, (1 << D2_BITS) - 1)),
        slow_factor=_int(header, "slow_factor", src, 0, 1 << SLOW_FRAC),
        description=desc,
        acc_bits=_int(header, "acc_bits", src, 1, 64),
        extra=extra,
        ssm=ssm,
        **residual,
    )
    validate(img, src)
    if not allow_weak_interlock:
        check_interlock_strength(img, src)
    return img


def _read_arrays(path: str | os.PathLike, src: str) -> dict[str, np.ndarray]:
    """Every array of the ``.npz`` file at ``path``, read without pickles.

    Raises
    ------
    ImageError
        The file is unreadable or not an intact npz archive.
    """
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise ImageError(f"{src}: cannot read file ({exc.strerror or exc})") from None
    arrays: dict[str, np.ndarray] = {}
    try:
        with np.load(io.BytesIO(raw), allow_pickle=False) as npz:
            for name in npz.files:
                arrays[name] = np.asarray(npz[name])
    except (ValueError, OSError, EOFError, KeyError, zipfile.BadZipFile, RuntimeError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ImageError(f"{src}: not a readable npz archive ({reason})") from None
    except Exception as exc:  # zlib/struct errors from corrupted members
        raise ImageError(f"{src}: corrupted npz archive ({type(exc).__name__})") from None
    return arrays


def _verified_header(arrays: dict[str, np.ndarray], src: str) -> tuple[dict, int]:
    """The JSON header popped from ``arrays``, its version checked and its SHA-256 verified.

    Returns
    -------
    (dict, int)
        The header without its ``sha256`` field, and its format version.

    Raises
    ------
    ImageError
        No or malformed header, an unsupported version, or a checksum mismatch.
    """
    if "header" not in arrays:
        raise ImageError(f"{src}: no 'header' array")
    blob = arrays.pop("header")
    if blob.dtype != np.uint8 or blob.ndim != 1:
        raise ImageError(f"{src}: 'header' must be a 1-D uint8 array")
    header = _parse_header(blob.tobytes(), src)
    version = header.get("format_version")
    if type(version) is not int or version not in FORMAT_VERSIONS:
        raise ImageError(f"{src}: format_version {version!r} is not supported "
                         f"(need one of {list(FORMAT_VERSIONS)})")
    stored_sha = header.pop("sha256", None)
    if not isinstance(stored_sha, str):
        raise ImageError(f"{src}: header field 'sha256' is missing")
    if _digest(header, arrays) != stored_sha:
        raise ImageError(f"{src}: SHA-256 mismatch (file corrupted or edited)")
    return header, version


def _network_arrays(header: dict, arrays: dict[str, np.ndarray], src: str) -> dict:
    """The network's arrays, checked against the header's layer sizes and number formats.

    Returns
    -------
    dict
        ``weights`` and ``biases`` (lists, one per layer), ``lut``, ``input_scale``
        and ``input_offset``, in the dtypes :class:`AcceleratorImage` holds.

    Raises
    ------
    ImageError
        Bad layer sizes, other number formats or rounding, an array of the wrong
        dtype or shape, or an unexpected array.
    """
    sizes = header.get("layer_sizes")
    if (
        not isinstance(sizes, list)
        or len(sizes) < 2
        or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 1 for s in sizes)
    ):
        raise ImageError(f"{src}: header field 'layer_sizes' must list >= 2 positive integers")
    L = len(sizes) - 1
    for key, bits in (("act_bits", fmt.ACT_BITS), ("weight_bits", fmt.WEIGHT_BITS),
                      ("bias_bits", fmt.BIAS_BITS)):
        if header.get(key) != bits:
            raise ImageError(f"{src}: header field '{key}' = {header.get(key)!r}, need {bits}")
    if header.get("rounding") != "half_up":
        raise ImageError(f"{src}: rounding {header.get('rounding')!r} is not supported")
    weights, biases = [], []
    for i in range(L):
        w = _array(arrays, f"w{i}", src, np.dtype("<i2"), (sizes[i + 1], sizes[i]))
        b = _array(arrays, f"b{i}", src, np.dtype("<i4"), (sizes[i + 1],))
        weights.append(w.astype(np.int16))
        biases.append(b.astype(np.int32))
    lut_bits = _int(header, "lut_bits", src, 2, 16)
    lut = _array(arrays, "lut", src, np.dtype("<i2"), (1 << lut_bits,)).astype(np.int16)
    scale = _array(arrays, "input_scale", src, np.dtype("<f8"), (sizes[0],))
    offset = _array(arrays, "input_offset", src, np.dtype("<f8"), (sizes[0],))
    expected = {f"w{i}" for i in range(L)} | {f"b{i}" for i in range(L)}
    expected |= {"lut", "input_scale", "input_offset"}
    if set(arrays) != expected:
        raise ImageError(f"{src}: unexpected arrays {sorted(set(arrays) - expected)}")
    return {"weights": weights, "biases": biases, "lut": lut,
            "input_scale": scale.astype(np.float64), "input_offset": offset.astype(np.float64)}


def check_interlock_strength(img: AcceleratorImage, src: str = "image") -> None:
    """Refuse an image whose interlock checks less than the shipped one.

    Raises
    ------
    ImageError
        ``"<src>: interlock weakened: <why> ..."`` (one line).
    """
    why = weakness(img.interlock, int(img.pos_frac))
    if why is not None:
        raise ImageError(f"{src}: interlock weakened: {why}; only an ablation may load it "
                         "(allow_weak_interlock=True)")


def check_planner_image(img: AcceleratorImage, src: str, *, obs_layout_version: int,
                        n_spheres: int, n_obstacles: int,
                        sphere_radii_m: tuple[float, ...] | None = None) -> None:
    """Check an image against the running planner: layout version, counts, SSM radii.

    hw_model imports nothing above it, so the planner passes what its code
    uses: ``sw.observation.OBS_LAYOUT_VERSION`` and ``K_OBSTACLES``,
    ``sim.kinematics.N_SPHERES`` and ``SPHERE_RADII_M``.

    Parameters
    ----------
    img : AcceleratorImage
        The loaded image.
    src : str
        Its path, for the message.
    obs_layout_version : int
        The observation layout this code encodes.
    n_spheres, n_obstacles : int
        The arm model's collision spheres and the observation's obstacle slots.
    sphere_radii_m : tuple of float, optional
        The arm's sphere radii; an SSM image's radii must not be smaller.

    Raises
    ------
    ImageError
        With a one-line reason.
    """
    if img.obs_layout_version != obs_layout_version:
        raise ImageError(f"{src}: built for observation layout v{img.obs_layout_version}, this "
                         f"code encodes v{obs_layout_version}: re-quantise the actor")
    for name, want in (("n_spheres", n_spheres), ("n_obstacles", n_obstacles)):
        if getattr(img, name) != want:
            what = "arm model" if name == "n_spheres" else "observation"
            raise ImageError(f"{src}: {name} = {getattr(img, name)}, the {what} has {want}")
    if img.ssm is not None and sphere_radii_m is not None:
        unit = 1 << img.pos_frac
        for i, (have, r) in enumerate(zip(img.ssm.sphere_radius, sphere_radii_m, strict=True)):
            if have < round(float(r) * unit):
                raise ImageError(f"{src}: ssm sphere_radius[{i}] = {have / unit:.4f} m is below "
                                 f"the arm's {float(r):.4f} m")


def load_planner_image(path: str | os.PathLike, *, obs_layout_version: int, n_spheres: int,
                       n_obstacles: int, sphere_radii_m: tuple[float, ...] | None = None,
                       allow_weak_interlock: bool = False) -> AcceleratorImage:
    """:func:`load_image` then :func:`check_planner_image`: how a planner loads its image."""
    img = load_image(path, allow_weak_interlock=allow_weak_interlock)
    check_planner_image(img, str(path), obs_layout_version=obs_layout_version,
                        n_spheres=n_spheres, n_obstacles=n_obstacles,
                        sphere_radii_m=sphere_radii_m)
    return img


def _ssm_field(header: dict, src: str, version: int) -> SsmFields | None:
    """The ``ssm`` header object: present exactly in version-3 files."""
    if version != SSM_FORMAT_VERSION:
        if "ssm" in header:
            raise ImageError(f"{src}: header field 'ssm' needs format_version "
                             f"{SSM_FORMAT_VERSION}, the file says {version}")
        return None
    d = header.get("ssm")
    if not isinstance(d, dict):
        raise ImageError(f"{src}: format_version {version} needs header object 'ssm'")
    if set(d) != set(SSM_KEYS):
        odd = sorted(set(d) ^ set(SSM_KEYS))
        raise ImageError(f"{src}: header object 'ssm' has keys {sorted(d)}, field '{odd[0]}' "
                         "is missing or unknown")
    radii = d["sphere_radius"]
    if not isinstance(radii, list) or not 1 <= len(radii) <= 64:
        raise ImageError(f"{src}: header field 'ssm.sphere_radius' must list 1..64 integers")
    big = 1 << 24  # the ranges are _validate_ssm's
    vals = {k: _int(d, k, f"{src}: ssm", 0, big) for k in SSM_KEYS
            if k not in ("sphere_radius", "retreat")}
    return SsmFields(
        sphere_radius=tuple(_int_list(d, "sphere_radius", f"{src}: ssm", len(radii), 0, big)),
        retreat=bool(_int(d, "retreat", f"{src}: ssm", 0, 1)), **vals)


def _residual_fields(header: dict, src: str, version: int) -> dict:
    """The residual fields of a header: present exactly in version-2 files."""
    present = [k for k in RESIDUAL_KEYS if k in header]
    if version == SSM_FORMAT_VERSION and not present:
        return {}  # an SSM image without the add
    if version == FORMAT_VERSION:
        if present:
            raise ImageError(f"{src}: header field '{present[0]}' needs format_version "
                             f"{RESIDUAL_FORMAT_VERSION}, the file says {version}")
        return {}
    missing = [k for k in RESIDUAL_KEYS if k not in header]
    if missing:
        raise ImageError(f"{src}: format_version {version} needs header field '{missing[0]}'")
    return {
        "residual_index": _int(header, "residual_index", src, 0, fmt.MAX_FAN_IN),
        "residual_gain": _float(header, "residual_gain", src),
        "residual_mul": _int(header, "residual_mul", src, 1, fmt.INT16_MAX),
        "residual_shift": _int(header, "residual_shift", src, 0, RESIDUAL_SHIFT_MAX),
    }


def _json_depth(text: str) -> int:
    """Deepest bracket nesting of a JSON text, strings skipped (no parsing, no recursion)."""
    depth = deepest = 0
    in_str = escaped = False
    for ch in text:
        if in_str:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_str = False
        elif ch == '"':
            in_str = True
        elif ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth -= 1
    return deepest


def _bounded_number(kind):
    def parse(text: str):
        if len(text) > MAX_NUMBER_CHARS:
            raise ValueError(f"a JSON number of {len(text)} characters")
        return kind(text)

    return parse


def _refuse_constant(name: str):
    raise ValueError(f"the JSON constant {name}")


def _parse_header(raw: bytes, src: str) -> dict:
    """The JSON header, with its size, nesting depth and number sizes bounded first."""
    if len(raw) > MAX_HEADER_BYTES:
        raise ImageError(f"{src}: header of {len(raw)} bytes exceeds {MAX_HEADER_BYTES}")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ImageError(f"{src}: header is not UTF-8 text") from None
    depth = _json_depth(text)
    if depth > MAX_JSON_DEPTH:
        raise ImageError(f"{src}: header nests {depth} levels deep (at most {MAX_JSON_DEPTH})")
    try:
        header = json.loads(text, parse_int=_bounded_number(int),
                            parse_float=_bounded_number(float), parse_constant=_refuse_constant)
    except (json.JSONDecodeError, ValueError, RecursionError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ImageError(f"{src}: header is not valid JSON ({reason})") from None
    if not isinstance(header, dict):
        raise ImageError(f"{src}: header is not a JSON object")
    return header


def _float(header: dict, key: str, src: str) -> float:
    v = header.get(key)
    if not isinstance(v, (int, float)) or isinstance(v, bool) or not np.isfinite(v) or v <= 0:
        raise ImageError(f"{src}: header field '{key}' = {v!r} is not a positive number")
    return float(v)


def _array(arrays: dict, name: str, src: str, dtype: np.dtype, shape: tuple) -> np.ndarray:
    if name not in arrays:
        raise ImageError(f"{src}: array '{name}' is missing")
    a = arrays[name]
    if a.dtype != dtype:
        raise ImageError(f"{src}: array '{name}' has dtype {a.dtype}, need {dtype}")
    if a.shape != tuple(shape):
        raise ImageError(f"{src}: array '{name}' has shape {a.shape}, need {tuple(shape)}")
    return a


def validate(img: AcceleratorImage, src: str = "image") -> None:
    """Check an image's internal consistency and value ranges.

    Parameters
    ----------
    img : AcceleratorImage
        The image.
    src : str
        Name used in messages (file path).

    Raises
    ------
    ImageError
        With a one-line reason.
    """
    L = len(img.weights)
    if L < 1 or len(img.biases) != L:
        raise ImageError(f"{src}: need >= 1 layer with one bias vector each")
    for i in range(L):
        w, b = np.asarray(img.weights[i]), np.asarray(img.biases[i])
        if w.ndim != 2 or b.shape != (w.shape[0],):
            raise ImageError(f"{src}: layer {i} weight {w.shape} / bias {b.shape} mismatch")
        if i > 0 and w.shape[1] != img.weights[i - 1].shape[0]:
            raise ImageError(
                f"{src}: layer {i} takes {w.shape[1]} inputs but layer {i - 1} "
                f"gives {img.weights[i - 1].shape[0]}"
            )
        if w.shape[1] > fmt.MAX_FAN_IN:
            raise ImageError(f"{src}: layer {i} fan-in {w.shape[1]} > {fmt.MAX_FAN_IN}")
        _check_range(w, fmt.WEIGHT_BITS, f"{src}: w{i}")
        _check_range(b, fmt.BIAS_BITS, f"{src}: b{i}")
    if len(img.act_frac) != L + 1 or len(img.w_frac) != L:
        raise ImageError(f"{src}: act_frac needs {L + 1} and w_frac {L} entries")
    for i, s in enumerate(img.shifts):
        if not 0 <= s <= 30:
            raise ImageError(f"{src}: layer {i} requantisation shift {s} is outside [0, 30]")
    if img.acc_bits != fmt.ACC_BITS:
        raise ImageError(f"{src}: acc_bits {img.acc_bits} is not supported (need {fmt.ACC_BITS})")
    n = int(np.asarray(img.lut).shape[0]) if np.asarray(img.lut).ndim == 1 else 0
    if n < 4 or n & (n - 1) or n > 1 << 16:
        raise ImageError(f"{src}: lut length {n} is not a power of two in [4, 65536]")
    _check_range(img.lut, fmt.ACT_BITS, f"{src}: lut")
    D = img.layer_sizes[0]
    for name in ("input_scale", "input_offset"):
        a = np.asarray(getattr(img, name), dtype=np.float64)
        if a.shape != (D,) or not np.all(np.isfinite(a)):
            raise ImageError(f"{src}: {name} must be {D} finite values")
    if not np.all(np.asarray(img.input_scale) > 0):
        raise ImageError(f"{src}: input_scale must be positive")
    if not 0 <= img.action_limit <= fmt.INT16_MAX:
        raise ImageError(f"{src}: action_limit {img.action_limit} outside int16")
    for k in range(2):
        if img.stop_sq[k] > img.slow_sq[k]:
            raise ImageError(
                f"{src}: stop_sq[{k}] {img.stop_sq[k]} > slow_sq[{k}] {img.slow_sq[k]}"
            )
    if not 0 <= img.slow_factor <= 1 << SLOW_FRAC:
        raise ImageError(f"{src}: slow_factor {img.slow_factor} outside [0, 32768]")
    _validate_meaning(img, src)
    _validate_residual(img, src)
    _validate_ssm(img, src)


def _validate_ssm(img: AcceleratorImage, src: str) -> None:
    """The SSM integers: one radius per sphere, every value within its range."""
    s = img.ssm
    if s is None:
        return
    if not isinstance(s, SsmFields):
        raise ImageError(f"{src}: ssm {s!r} is not an SsmFields")
    unit = 1 << img.pos_frac
    dmax = round(SSM_MAX_DISTANCE_M * unit)
    if len(s.sphere_radius) != img.n_spheres:
        raise ImageError(f"{src}: ssm sphere_radius has {len(s.sphere_radius)} radii for "
                         f"{img.n_spheres} spheres")
    checks = [(f"sphere_radius[{i}]", r, 1, dmax) for i, r in enumerate(s.sphere_radius)]
    checks += [(k, getattr(s, k), 0, dmax) for k in ("obstacle_radius", "margin", "slow_margin")]
    checks += [(k, getattr(s, k), 0, round(SSM_MAX_TIME_S * 1e6))
               for k in ("reaction_us", "stop_us")]
    checks += [("min_speed_mmps", s.min_speed_mmps, 0, round(SSM_MAX_SPEED_MPS * 1e3))]
    for name, v, lo, hi in checks:
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or not lo <= v <= hi:
            raise ImageError(f"{src}: ssm {name} = {v!r} is outside [{lo}, {hi}]")
    if not isinstance(s.retreat, bool):
        raise ImageError(f"{src}: ssm retreat {s.retreat!r} is not a bool")


def _validate_meaning(img: AcceleratorImage, src: str) -> None:
    """The fields agree with each other: action bound, LUT, position format, thresholds."""
    amax = float(img.action_max_rad)
    if not np.isfinite(amax) or not 0 < amax <= 1.0:
        raise ImageError(f"{src}: action_max_rad {amax!r} is not in (0, 1] rad")
    want_limit = round(amax * (1 << img.action_frac))
    if img.action_limit != want_limit:
        raise ImageError(f"{src}: action_limit {img.action_limit} does not match action_max_rad "
                         f"{amax} at action_frac {img.action_frac} (need {want_limit})")
    if img.residual and not (isinstance(img.residual_gain, (int, float))
                             and 0.0 < float(img.residual_gain) <= fmt.RESIDUAL_GAIN_MAX):
        raise ImageError(f"{src}: residual_gain {img.residual_gain!r} is not in "
                         f"(0, {fmt.RESIDUAL_GAIN_MAX}]")
    if img.lut_amplitude_rad * (1 << img.action_frac) > fmt.INT16_MAX:
        raise ImageError(f"{src}: the table's amplitude {img.lut_amplitude_rad} rad does not fit "
                         f"the action format at action_frac {img.action_frac}")
    want_lut = tanh_lut(img.lut_bits, img.act_frac[-1], img.action_frac, img.lut_amplitude_rad)
    if not np.array_equal(np.asarray(img.lut), want_lut):
        gain = f", residual_gain {img.residual_gain}" if img.residual else ""
        raise ImageError(f"{src}: lut is not the tanh table of act_frac[-1] = {img.act_frac[-1]}, "
                         f"action_frac {img.action_frac}, action_max_rad {amax}{gain}")
    lo, hi = POS_FRAC_RANGE
    if not lo <= img.pos_frac <= hi:
        raise ImageError(f"{src}: pos_frac {img.pos_frac} is outside [{lo}, {hi}] "
                         "(positions need ±2 m of range and 1 mm resolution)")
    for name in ("stop_sq", "slow_sq"):
        for k, v in enumerate(getattr(img, name)):
            dist = float(np.sqrt(v)) / (1 << img.pos_frac)
            if dist > MAX_THRESHOLD_M:
                raise ImageError(f"{src}: {name}[{k}] = {v} is {dist:.2f} m at pos_frac "
                                 f"{img.pos_frac}, beyond {MAX_THRESHOLD_M} m")


def _validate_residual(img: AcceleratorImage, src: str) -> None:
    """The residual add: off entirely, or an index, a hint scaling and a mul/shift that agree."""
    fields = {k: getattr(img, k) for k in RESIDUAL_KEYS}
    for k in ("residual_index", "residual_mul", "residual_shift"):
        if not isinstance(fields[k], (int, np.integer)) or isinstance(fields[k], bool):
            raise ImageError(f"{src}: {k} {fields[k]!r} is not an integer")
    if not img.residual:
        if img.residual_index != -1 or img.residual_gain != 0 or img.residual_mul != 0 \
                or img.residual_shift != 0:
            raise ImageError(f"{src}: residual fields {fields} must be -1/0/0/0 with the add off")
        return
    D, A = img.obs_dim, img.act_dim
    if img.residual_index > D - A:
        raise ImageError(f"{src}: residual_index {img.residual_index} puts the {A} hint inputs "
                         f"past the {D} observation inputs")
    mul, shift = int(img.residual_mul), int(img.residual_shift)
    if not 0 <= shift <= RESIDUAL_SHIFT_MAX:
        raise ImageError(f"{src}: residual_shift {shift} is outside [0, {RESIDUAL_SHIFT_MAX}]")
    if not 1 <= mul <= min(fmt.INT16_MAX, 1 << shift):
        raise ImageError(f"{src}: residual_mul {mul} is outside [1, min(32767, 2**shift = "
                         f"{1 << shift})] (the hint term must stay within int16)")
    sl = img.residual_slice
    offset = np.asarray(img.input_offset, dtype=np.float64)[sl]
    scale = np.asarray(img.input_scale, dtype=np.float64)[sl]
    if np.any(offset != 0.0):
        raise ImageError(f"{src}: input_offset of the residual hint inputs "
                         f"{sl.start}..{sl.stop - 1} is {offset.tolist()}, need 0 "
                         "(x_int proportional to the hint)")
    if np.any(scale != scale[0]):
        raise ImageError(f"{src}: input_scale of the residual hint inputs differ "
                         f"({scale.tolist()}); one residual_mul needs one scale")
    unit = float(img.action_max_rad) * (1 << img.action_frac)  # the action format at hint 1
    if not unit <= scale[0] <= fmt.INT16_MAX:
        raise ImageError(f"{src}: input_scale {scale[0]} of the residual hint is outside "
                         f"[{unit}, {fmt.INT16_MAX}] (finer than the action LSB, ±1 in int16)")
    # one encoding per scale, as the table is one table per format: residual_factor's
    want = residual_factor(float(img.action_max_rad), int(img.action_frac), float(scale[0]))
    if (mul, shift) != want:
        raise ImageError(f"{src}: residual_mul/2**residual_shift = {mul}/2**{shift} does not "
                         f"convert input_scale {scale[0]} into the action format "
                         f"(need {want[0]}/2**{want[1]})")


def _check_range(a: np.ndarray, bits: int, what: str) -> None:
    a = np.asarray(a)
    if not np.issubdtype(a.dtype, np.integer):
        raise ImageError(f"{what}: dtype {a.dtype} is not an integer type")
    lo, hi = fmt.int_range(bits)
    if a.size and (int(a.min()) < lo or int(a.max()) > hi):
        raise ImageError(f"{what}: values outside the {bits}-bit range")


# -- constructors ----------------------------------------------------------
def tanh_lut(lut_bits: int, z_frac: int, action_frac: int, action_max_rad: float) -> np.ndarray:
    """Build the output table: scaled ``tanh`` at the centre of each index bin.

    Index ``k`` covers the int16 pre-activations ``z`` whose top ``lut_bits``
    bits (sign bit inverted) equal ``k``, i.e. ``z >> (16 - lut_bits) == k - 2**(lut_bits-1)``.

    Parameters
    ----------
    lut_bits : int
        Index width.
    z_frac : int
        Fraction bits of ``z``.
    action_frac : int
        Fraction bits of the table values (rad).
    action_max_rad : float
        Action bound, rad.

    Returns
    -------
    ndarray (int16, (2**lut_bits,))
    """
    step = 1 << (fmt.ACT_BITS - lut_bits)
    s = np.arange(1 << lut_bits, dtype=np.float64) - (1 << (lut_bits - 1))
    z_mid = (s * step + (step - 1) / 2.0) / float(1 << z_frac)
    vals = fmt.quantize_float(action_max_rad * np.tanh(z_mid), action_frac, fmt.ACT_BITS)
    return vals.astype(np.int16)


def residual_input_scale(action_max_rad: float, action_frac: int = 15) -> float:
    """The hint inputs' ``input_scale`` that makes the hint word the action word.

    With this scale (``action_max_rad · 2**action_frac``, 3276.8 for 0.1 rad in
    Q0.15) a normalised hint ``x`` becomes ``x_int = round(x·scale)``, already
    in the action format: ``residual_mul = 1``, ``residual_shift = 0``, and the
    residual add needs no multiplier. ±1 (the hint's range) then spans ±3277,
    and int16 holds ±10.

    Parameters
    ----------
    action_max_rad : float
        Action bound, rad (the hint's normalisation).
    action_frac : int
        Fraction bits of the action.

    Returns
    -------
    float
    """
    return float(action_max_rad) * float(1 << action_frac)


def residual_factor(action_max_rad: float, action_frac: int, hint_scale: float) -> tuple[int, int]:
    """``(residual_mul, residual_shift)`` that turn hint words of ``hint_scale`` into actions.

    ``mul / 2**shift ≈ action_max_rad · 2**action_frac / hint_scale`` with the
    largest ``shift ≤ 30`` that keeps ``mul`` within int16 (relative error
    about 2⁻¹⁵ at most), then reduced to an odd ``mul`` (or 1): a power of two
    needs no multiplier. This is the one encoding of a scale: the loader
    refuses any other pair.

    Parameters
    ----------
    action_max_rad : float
        Action bound, rad.
    action_frac : int
        Fraction bits of the action.
    hint_scale : float
        ``input_scale`` of the hint inputs (at least ``action_max_rad · 2**action_frac``).

    Returns
    -------
    (int, int)

    Raises
    ------
    ImageError
        When the scale is coarser than the action LSB (the hint term would leave int16).
    """
    unit = residual_input_scale(action_max_rad, action_frac)
    if not (np.isfinite(hint_scale) and unit <= hint_scale <= fmt.INT16_MAX):
        raise ImageError(f"image_from_float: residual hint input_scale {hint_scale!r} is outside "
                         f"[{unit}, {fmt.INT16_MAX}]")
    ratio = unit / float(hint_scale)
    shift = RESIDUAL_SHIFT_MAX
    while shift > 0 and round(ratio * (1 << shift)) > fmt.INT16_MAX:
        shift -= 1
    mul = round(ratio * (1 << shift))
    while mul % 2 == 0 and shift > 0:
        mul, shift = mul // 2, shift - 1
    return int(mul), int(shift)


def _pick_frac(max_abs: float, bits: int, cap: int) -> int:
    """Largest fraction-bit count (≤ cap) so that ``max_abs`` fits a signed ``bits`` word."""
    hi = (1 << (bits - 1)) - 1
    for frac in range(cap, -1, -1):
        if max_abs * (1 << frac) <= hi:
            return frac
    raise ImageError(f"value magnitude {max_abs:g} does not fit {bits} bits")


def image_from_float(
    weights: list[np.ndarray], biases: list[np.ndarray], obs_layout_version: int,
    input_scale: np.ndarray | float = 4096.0, input_offset: np.ndarray | float = 0.0, *,
    interlock: InterlockConfig = InterlockConfig(),  # noqa: B008 - frozen, immutable
    n_spheres: int | None = None, n_obstacles: int | None = None, pos_frac: int = 12,
    hidden_frac: int | list[int] = 10, z_frac: int = 12, lut_bits: int = 12,
    action_max_rad: float = 0.1, action_frac: int = 15,
    calibration_x: np.ndarray | None = None, w_frac: list[int] | None = None,
    description: str = "", residual_gain: float = 0.0, residual_index: int = -1,
) -> AcceleratorImage:
    """Quantise a float MLP (ReLU hidden layers, ``action_max·tanh`` output) into an image.

    With ``residual_index >= 0`` the actor is residual: its action is
    ``action_max · clip(x[i:i+A] + g·tanh(z), −1, 1)`` (``sw.policy_io``'s
    ``"residual"`` head), and the image holds the table of ``action_max · g ·
    tanh`` and the ``residual_mul``/``residual_shift`` that put the hint
    inputs into the action format (:func:`residual_factor`).

    Parameters
    ----------
    weights, biases : list of ndarray
        Float ``Linear`` parameters, ``weights[l]`` of shape ``(D_out, D_in)``
        (PyTorch layout). For an SB3 SAC actor: ``latent_pi`` Linear layers
        then ``mu``.
    obs_layout_version : int
        Observation layout version (recorded, not interpreted).
    input_scale, input_offset : float or ndarray (D,)
        Observation scaling ``x_int = sat16(floor(x·scale + offset + 0.5))``.
        The first layer is folded so that ``x_int / 2**act_frac[0]`` stands for
        ``(x·scale + offset) / 2**act_frac[0]``; the input format has
        ``act_frac[0] = 12`` fraction bits.
    interlock : InterlockConfig
        Thresholds, slow factor and sizes of the interlock (by default the
        shipped configuration).
    n_spheres, n_obstacles : int, optional
        Shorthand that overrides ``interlock``'s S and M.
    pos_frac : int
        Fraction bits of the int16 position format (12: ±8 m, 0.24 mm).
    hidden_frac : int or list of int
        Fraction bits of hidden activations; with ``calibration_x`` the
        largest value that keeps the calibrated maxima in range is used.
    z_frac : int
        Fraction bits of the output pre-activation (12: ±8, past tanh saturation).
    lut_bits : int
        Output table index width (12: 4096 entries, 4 EBR).
    action_max_rad, action_frac : float, int
        Action bound and format.
    calibration_x : ndarray (B, D), optional
        Representative float observations for choosing ``hidden_frac``.
    w_frac : list of int, optional
        Weight fraction bits per layer; by default the largest that fits.
    description : str
        Stored in the image.
    residual_gain : float
        ``g`` in (0, ``formats.RESIDUAL_GAIN_MAX``] of a residual actor (ignored without
        ``residual_index``).
    residual_index : int
        First observation input of the prior step the action adds (``dq_hint``);
        -1: not residual. Those inputs need ``input_offset`` 0 and one common
        ``input_scale`` (:func:`residual_input_scale` avoids a multiplier).

    Returns
    -------
    AcceleratorImage
    """
    Ws, bs, scale, offset = _float_layers(weights, biases, input_scale, input_offset)
    residual = _residual_params(residual_gain, residual_index, scale.size, Ws[-1].shape[0],
                                scale, offset, action_max_rad, action_frac)
    amp = action_max_rad * residual["residual_gain"] if residual else action_max_rad
    net = _quantize_layers(Ws, bs, scale, offset, hidden_frac, z_frac, calibration_x, w_frac)
    cfg = _interlock_config(interlock, n_spheres, n_obstacles)
    img = AcceleratorImage(
        obs_layout_version=int(obs_layout_version), **net,
        lut=tanh_lut(lut_bits, z_frac, action_frac, amp), action_frac=action_frac,
        action_max_rad=float(action_max_rad),
        action_limit=round(action_max_rad * (1 << action_frac)), input_scale=scale,
        input_offset=offset, pos_frac=int(pos_frac), **_interlock_fields(cfg, pos_frac),
        description=description, **residual)
    validate(img, "image_from_float")
    return img


INPUT_FRAC = 12
"""Fraction bits of the int16 input format (``act_frac[0]`` of every image made here)."""


def _float_layers(weights: list[np.ndarray], biases: list[np.ndarray],
                  input_scale: np.ndarray | float, input_offset: np.ndarray | float
                  ) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray, np.ndarray]:
    """Float64 copies of the layers, checked, and the input scaling over the input width.

    Returns
    -------
    (list of ndarray, list of ndarray, ndarray, ndarray)
        The weights, the flattened biases, ``input_scale`` and ``input_offset``
        broadcast to ``(D,)``.

    Raises
    ------
    ImageError
        Mismatched or empty lists, a bad shape or a non-finite value.
    """
    if len(weights) != len(biases) or not weights:
        raise ImageError("image_from_float: need matching, non-empty weight and bias lists")
    Ws = [np.asarray(w, dtype=np.float64) for w in weights]
    bs = [np.asarray(b, dtype=np.float64).reshape(-1) for b in biases]
    for i, (w, b) in enumerate(zip(Ws, bs, strict=True)):
        if w.ndim != 2 or b.shape != (w.shape[0],) or not (np.all(np.isfinite(w))
                                                           and np.all(np.isfinite(b))):
            raise ImageError(f"image_from_float: layer {i} has bad shape or non-finite values")
    D = Ws[0].shape[1]
    scale = np.broadcast_to(np.asarray(input_scale, dtype=np.float64), (D,)).copy()
    offset = np.broadcast_to(np.asarray(input_offset, dtype=np.float64), (D,)).copy()
    return Ws, bs, scale, offset


def _quantize_layers(Ws: list[np.ndarray], bs: list[np.ndarray], scale: np.ndarray,
                     offset: np.ndarray, hidden_frac: int | list[int], z_frac: int,
                     calibration_x: np.ndarray | None, w_frac: list[int] | None) -> dict:
    """The integer layers of :func:`image_from_float`, the input scaling folded into the first.

    Returns
    -------
    dict
        ``weights``, ``biases``, ``act_frac`` and ``w_frac``, as
        :class:`AcceleratorImage` takes them.
    """
    f_in = INPUT_FRAC
    # fold the input scaling: x_eff = (x*scale + offset)/2^f_in
    w0 = Ws[0] * (float(1 << f_in) / scale)[None, :]
    b0 = bs[0] - w0 @ (offset / float(1 << f_in))
    Ws, bs = [w0, *Ws[1:]], [b0, *bs[1:]]
    hfrac = _hidden_fracs(Ws, bs, scale, offset, hidden_frac, calibration_x)
    act_frac = [f_in, *hfrac, z_frac]
    w_int, b_int, wfracs = [], [], []
    for i in range(len(Ws)):
        if w_frac is not None:
            wf = int(w_frac[i])
        else:
            wf = _auto_weight_frac(Ws[i], bs[i], act_frac[i], act_frac[i + 1])
        w_int.append(fmt.quantize_float(Ws[i], wf, fmt.WEIGHT_BITS).astype(np.int16))
        b_q = fmt.quantize_float(bs[i], act_frac[i] + wf, fmt.BIAS_BITS)
        b_int.append(b_q.astype(np.int32))
        wfracs.append(wf)
    return {"weights": w_int, "biases": b_int, "act_frac": act_frac, "w_frac": wfracs}


def _hidden_fracs(Ws: list[np.ndarray], bs: list[np.ndarray], scale: np.ndarray,
                  offset: np.ndarray, hidden_frac: int | list[int],
                  calibration_x: np.ndarray | None) -> list[int]:
    """Fraction bits of the hidden activations: ``hidden_frac``, or from the calibration.

    With ``calibration_x`` each hidden layer gets the most fraction bits that
    keep 1.25 times its largest calibrated activation in range; ``Ws`` and
    ``bs`` are the layers with the input scaling folded in.
    """
    L = len(Ws)
    if isinstance(hidden_frac, int):
        hfrac = [hidden_frac] * (L - 1)
    else:
        hfrac = [int(v) for v in hidden_frac]
    if calibration_x is not None and L > 1:
        h = (np.asarray(calibration_x, dtype=np.float64) * scale + offset) / float(1 << INPUT_FRAC)
        hfrac = []
        for i in range(L - 1):
            h = np.maximum(h @ Ws[i].T + bs[i], 0.0)
            hfrac.append(_pick_frac(max(float(np.max(np.abs(h))), 1e-9) * 1.25, fmt.ACT_BITS, 13))
    return hfrac


def _auto_weight_frac(w: np.ndarray, b: np.ndarray, frac_in: int, frac_out: int) -> int:
    """The weight fraction bits of one layer when none are given.

    The most that fit the weights, raised while the accumulator would need a
    negative shift to the output format (tiny weights), then lowered while the
    bias does not fit the 32-bit accumulator.
    """
    wf = _pick_frac(max(float(np.max(np.abs(w))), 1e-12), fmt.WEIGHT_BITS, 15)
    acc_frac = frac_in + wf
    while acc_frac - frac_out < 0 and wf < 15:
        wf += 1  # keep the shift non-negative (weights tiny)
        acc_frac = frac_in + wf
    bmax = float(np.max(np.abs(b))) if b.size else 0.0
    while bmax * (1 << acc_frac) > (1 << 31) - 1 and wf > 0:
        wf -= 1
        acc_frac = frac_in + wf
    return wf


def _interlock_config(interlock: InterlockConfig, n_spheres: int | None,
                      n_obstacles: int | None) -> InterlockConfig:
    """``interlock`` with the sphere and obstacle counts overridden where given."""
    cfg = interlock
    try:
        if n_spheres is not None:
            cfg = replace(cfg, n_spheres=int(n_spheres))
        if n_obstacles is not None:
            cfg = replace(cfg, n_obstacles=int(n_obstacles))
    except ValueError as exc:
        raise ImageError(f"image_from_float: {exc}") from None
    return cfg


def _interlock_fields(cfg: InterlockConfig, pos_frac: int) -> dict:
    """The interlock's fields of :class:`AcceleratorImage` at ``pos_frac`` position bits."""
    return {"n_spheres": cfg.n_spheres, "n_obstacles": cfg.n_obstacles,
            "stop_sq": cfg.stop_sq(pos_frac), "slow_sq": cfg.slow_sq(pos_frac),
            "slow_factor": cfg.slow_factor_q15, "ssm": cfg.ssm_fields(int(pos_frac))}


def _residual_params(gain: float, index: int, obs_dim: int, act_dim: int, scale: np.ndarray,
                     offset: np.ndarray, action_max_rad: float, action_frac: int) -> dict:
    """The residual fields of :func:`image_from_float` (empty when not residual)."""
    if index is None or int(index) < 0:
        return {}
    index = int(index)
    if not 0 <= index <= obs_dim - act_dim:
        raise ImageError(f"image_from_float: residual_index {index} puts the {act_dim} hint "
                         f"inputs past the {obs_dim} observation inputs")
    if not 0.0 < float(gain) <= fmt.RESIDUAL_GAIN_MAX:
        raise ImageError(f"image_from_float: residual_gain {gain!r} is not in "
                         f"(0, {fmt.RESIDUAL_GAIN_MAX}]")
    sl = slice(index, index + act_dim)
    if np.any(offset[sl] != 0.0):
        raise ImageError("image_from_float: the residual hint inputs need input_offset 0")
    if np.any(scale[sl] != scale[index]):
        raise ImageError("image_from_float: the residual hint inputs need one input_scale")
    mul, shift = residual_factor(action_max_rad, action_frac, float(scale[index]))
    return {"residual_index": index, "residual_gain": float(gain), "residual_mul": mul,
            "residual_shift": shift}


def random_float_actor(
    sizes: tuple[int, ...], seed: int
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Seeded float weights of an MLP with the given layer sizes (PyTorch-like init).

    Parameters
    ----------
    sizes : tuple of int
        (D_0, ..., D_L).
    seed : int
        RNG seed.

    Returns
    -------
    (weights, biases)
    """
    rng = np.random.default_rng(seed)
    Ws, bs = [], []
    for i in range(len(sizes) - 1):
        bound = 1.0 / np.sqrt(sizes[i])
        Ws.append(rng.uniform(-bound, bound, size=(sizes[i + 1], sizes[i])) * 2.0)
        bs.append(rng.uniform(-bound, bound, size=(sizes[i + 1],)))
    return Ws, bs


def random_image(
    obs_dim: int,
    hidden: tuple[int, ...] | list[int],
    seed: int,
    n_spheres: int | None = None,
    n_obstacles: int | None = None,
    act_dim: int = 6,
    obs_layout_version: int = 1,
    **kwargs,
) -> AcceleratorImage:
    """A seeded random actor image, for tests and before training.

    Parameters
    ----------
    obs_dim : int
        Input size.
    hidden : sequence of int
        Hidden layer sizes.
    seed : int
        RNG seed (weights only; formats do not depend on it, so images of one
        shape share formats and can be reloaded into one RTL build).
    n_spheres, n_obstacles : int, optional
        Interlock sizes (by default those of ``interlock=``, passed on in kwargs).
    act_dim : int
        Output size.
    obs_layout_version : int
        Recorded layout version.
    **kwargs
        Passed to :func:`image_from_float`.

    Returns
    -------
    AcceleratorImage
    """
    sizes = (int(obs_dim), *(int(h) for h in hidden), int(act_dim))
    Ws, bs = random_float_actor(sizes, seed)
    kwargs.setdefault("w_frac", [14] * (len(sizes) - 1))
    return image_from_float(
        Ws, bs, obs_layout_version, n_spheres=n_spheres, n_obstacles=n_obstacles,
        description=f"seeded random actor (seed {seed})", **kwargs,
    )
