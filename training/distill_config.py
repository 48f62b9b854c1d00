"""The distillation config (``training/configs/distill.toml``), validated key by key.

``armreflex train distill --config F`` reads one TOML file of six tables; a key left
out takes the default below (the shipped file's value):

* ``[run]``: ``name`` (the student's file stem, ``models/<name>.npz``), ``rounds`` (DAgger
  rounds, round 0 included), ``episodes_per_round``, ``holdout_every`` (every n-th
  episode of a round is held out to validate the student; 0: none);
* ``[dagger]``: ``beta``, the teacher's share of the acting decisions in rounds 1 …
  R − 1 (round 0 is the teacher alone), one number in [0, 1] per round;
* ``[scenes]``: a weight ≥ 0 per scene name (a scene of ``sim/scenes``; absent: 0);
* ``[sensor]``: ``noise_m`` and ``dropout`` as ``[lo, hi]``, each episode's sensor drawn
  uniformly between them (:class:`armreflex.sim.sensor.SensorConfig`);
* ``[student]``: ``hidden`` (the hidden layer widths; 64-64 is the shipped actor's and
  fits the accelerator's 5 µs), ``residual_gain`` (the residual head's g: the student's
  bound is ``g · max_dq_rad``), ``target`` (``"plan"``: the teacher's step before its
  interlock gate, decisions the gate stopped left out of the loss; ``"gated"``: the step
  the world got);
* ``[train]``: ``learning_rate``, ``epochs`` (per round, over all labels so far),
  ``batch_size``, ``weight_decay``, ``calibration`` (observations the quantiser
  calibrates the student's image on);
* ``[world]``: ``decision_hz`` and ``kinematic`` (the world's stepping mode).

A bad value, an unknown table or key, or a file that is not TOML is refused with
:class:`DistillConfigError`: one line naming the file, the key and the value.
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from armreflex.hw_model.formats import RESIDUAL_GAIN_MAX
from armreflex.sim.rates import DEFAULT_DECISION_HZ, RateError, check_decision_hz
from armreflex.sim.scene import SCENES_DIR
from armreflex.sim.sensor import MAX_NOISE_M

CONFIG_FILE = Path(__file__).resolve().parent / "configs" / "distill.toml"
"""The shipped distillation config."""
TARGETS = ("plan", "gated")
MAX_HIDDEN = 512
MAX_ROUNDS = 100


class DistillConfigError(ValueError):
    """A bad distillation config; ``str()`` is one line naming the file, key and value."""


@dataclass(frozen=True)
class DistillConfig:
    """Every setting of a distillation run (module docstring; defaults: the shipped file)."""

    name: str = "reflex"
    rounds: int = 6
    episodes_per_round: int = 1000
    holdout_every: int = 10
    beta: tuple[float, ...] = (0.5, 0.25, 0.1, 0.0, 0.0)
    scene_weights: tuple[tuple[str, float], ...] = ()
    noise_m: tuple[float, float] = (0.0, 0.01)
    dropout: tuple[float, float] = (0.0, 0.1)
    hidden: tuple[int, ...] = (64, 64)
    residual_gain: float = 1.0
    target: str = "plan"
    learning_rate: float = 1e-3
    epochs: int = 10
    batch_size: int = 256
    weight_decay: float = 0.0
    calibration: int = 4096
    decision_hz: int = DEFAULT_DECISION_HZ
    kinematic: bool = False
    path: str = ""

    def digest(self) -> str:
        """SHA-256 of the settings (not the path): labels and students carry it."""
        values = {k: v for k, v in asdict(self).items() if k != "path"}
        return hashlib.sha256(json.dumps(values, sort_keys=True).encode()).hexdigest()

    def beta_of(self, round_index: int) -> float:
        """The teacher's share of the acting decisions in round ``round_index``."""
        return 1.0 if round_index == 0 else float(self.beta[round_index - 1])

    @property
    def scenes(self) -> tuple[str, ...]:
        """The scenes with a weight > 0."""
        return tuple(name for name, w in self.scene_weights if w > 0)


_KEYS: dict[str, tuple[str, ...]] = {
    "run": ("name", "rounds", "episodes_per_round", "holdout_every"),
    "dagger": ("beta",),
    "sensor": ("noise_m", "dropout"),
    "student": ("hidden", "residual_gain", "target"),
    "train": ("learning_rate", "epochs", "batch_size", "weight_decay", "calibration"),
    "world": ("decision_hz", "kinematic"),
}
_INTS = {"rounds": (2, MAX_ROUNDS), "episodes_per_round": (1, 1_000_000),
         "holdout_every": (0, 1_000_000), "epochs": (1, 100_000),
         "batch_size": (1, 1_000_000), "calibration": (16, 1_000_000)}


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _range_pair(v: Any, hi: float, closed: bool) -> bool:
    """``[lo, hi]`` with 0 <= lo <= hi <= the bound (``< hi`` unless ``closed``)."""
    if not (isinstance(v, list) and len(v) == 2 and all(_is_number(x) for x in v)):
        return False
    return 0.0 <= v[0] <= v[1] and (v[1] <= hi if closed else v[1] < hi)


def _why(key: str, v: Any) -> str | None:
    """What ``key`` takes when ``v`` is not valid, else None."""
    if key in _INTS:
        lo, hi = _INTS[key]
        return None if _is_int(v) and lo <= v <= hi else f"an integer in [{lo}, {hi}]"
    checks: dict[str, tuple[bool, str]] = {
        "name": (isinstance(v, str) and v.isidentifier(), "a file stem (letters, digits, _)"),
        "noise_m": (_range_pair(v, MAX_NOISE_M, True), f"[lo, hi] in [0, {MAX_NOISE_M:g}] m"),
        "dropout": (_range_pair(v, 1.0, False), "[lo, hi] in [0, 1)"),
        "hidden": (isinstance(v, list) and 1 <= len(v) <= 4
                   and all(_is_int(h) and 1 <= h <= MAX_HIDDEN for h in v),
                   f"1 to 4 layer widths in [1, {MAX_HIDDEN}]"),
        "residual_gain": (_is_number(v) and 0.0 < v <= RESIDUAL_GAIN_MAX,
                          f"a number in (0, {RESIDUAL_GAIN_MAX}]"),
        "target": (v in TARGETS, f"one of {', '.join(TARGETS)}"),
        "learning_rate": (_is_number(v) and 0.0 < v <= 1.0, "a number in (0, 1]"),
        "weight_decay": (_is_number(v) and v >= 0.0, "a number >= 0"),
        "kinematic": (isinstance(v, bool), "true or false"),
        "beta": (isinstance(v, list) and all(_is_number(b) and 0.0 <= b <= 1.0 for b in v),
                 "a list of numbers in [0, 1], one per round after round 0"),
    }
    ok, rule = checks.get(key, (True, ""))
    return None if ok else rule


def _scene_weights(src: str, table: Any) -> tuple[tuple[str, float], ...]:
    """The ``[scenes]`` table: a weight >= 0 per known scene, at least one > 0."""
    known = sorted(p.stem for p in Path(SCENES_DIR).glob("*.toml"))
    if not isinstance(table, dict):
        raise DistillConfigError(f"{src}: scenes: expected a table of scene = weight")
    for scene, w in table.items():
        if scene not in known:
            raise DistillConfigError(f"{src}: scenes.{scene}: unknown scene (known: "
                                     f"{', '.join(known)})")
        if not _is_number(w) or w < 0:
            raise DistillConfigError(f"{src}: scenes.{scene} = {w!r}: must be a number >= 0")
    if not any(w > 0 for w in table.values()):
        raise DistillConfigError(f"{src}: scenes: no scene has a weight > 0")
    return tuple((s, float(table[s])) for s in known if s in table)


def config_from_dict(data: dict[str, Any], source: str = "<dict>") -> DistillConfig:
    """Validated settings from a parsed file (``{table: {key: value}}``).

    Raises
    ------
    DistillConfigError
        An unknown table or key, or a bad value (one line naming ``source``, key, value).
    """
    values: dict[str, Any] = {"path": source}
    for table, entries in data.items():
        if table == "scenes":
            values["scene_weights"] = _scene_weights(source, entries)
            continue
        if table not in _KEYS:
            raise DistillConfigError(f"{source}: unknown table [{table}] (known: "
                                     f"{', '.join([*_KEYS, 'scenes'])})")
        if not isinstance(entries, dict):
            raise DistillConfigError(f"{source}: {table}: expected a table of settings")
        for key, v in entries.items():
            if key not in _KEYS[table]:
                raise DistillConfigError(f"{source}: unknown key {table}.{key} (known: "
                                         f"{', '.join(_KEYS[table])})")
            why = _why(key, v)
            if why is not None:
                raise DistillConfigError(f"{source}: {table}.{key} = {v!r}: must be {why}")
            values[key] = tuple(v) if isinstance(v, list) else v
    if "scene_weights" not in values:
        raise DistillConfigError(f"{source}: no [scenes] table (scene = weight)")
    if "decision_hz" in values:
        try:
            values["decision_hz"] = check_decision_hz(values["decision_hz"],
                                                      f"{source}: world.decision_hz")
        except RateError as exc:
            raise DistillConfigError(str(exc)) from None
    for key in ("residual_gain", "learning_rate", "weight_decay"):
        if key in values:
            values[key] = float(values[key])
    cfg = DistillConfig(**values)
    if len(cfg.beta) != cfg.rounds - 1:
        raise DistillConfigError(f"{source}: dagger.beta = {list(cfg.beta)!r}: needs "
                                 f"{cfg.rounds - 1} values, one per round after round 0 "
                                 f"(run.rounds = {cfg.rounds})")
    return cfg


def load_distill_config(path: str | Path | None = None) -> DistillConfig:
    """Read and validate a distillation config (default: the shipped :data:`CONFIG_FILE`).

    Raises
    ------
    DistillConfigError
        A missing or unreadable file, bad TOML, or a bad setting (one line).
    """
    p = Path(path) if path is not None else CONFIG_FILE
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise DistillConfigError(f"{p}: cannot read ({exc.strerror or exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise DistillConfigError(f"{p}: not valid TOML ({exc})") from None
    except UnicodeDecodeError:
        raise DistillConfigError(f"{p}: not a UTF-8 text file") from None
    return config_from_dict(data, str(p))
