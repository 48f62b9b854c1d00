"""The MPC's settings: one TOML file (``sw/configs/mpc.toml``), validated field by field.

The file has three tables, each key a field of :class:`MPCSettings`:

* ``[sampler]``: K, the horizon, the MPPI temperature, the candidate families' shares,
  their noise and dodges;
* ``[policy]``: the candidates' feedback law (the APF step's attraction and its mapping);
* ``[cost]``: the weights and margins the roll-outs are scored with.

A key may be left out (its default here is the shipped file's value). A bad value, a key
that is not a setting (a typo such as ``sampels``), or a file that is not TOML is refused
with :class:`MPCConfigError`, one line that names the file and the key. Settings are swept
on validation seeds (100000 and up), never on the bench seeds.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from armreflex.sim.rates import REFERENCE_PERIOD_S

CONFIG_FILE = Path(__file__).resolve().parent / "configs" / "mpc.toml"
"""The shipped settings (package data of ``armreflex.sw``)."""


class MPCConfigError(ValueError):
    """A bad MPC settings file or value; ``str()`` is one line naming the file and the key."""


@dataclass(frozen=True)
class MPCSettings:
    """Every setting of the MPC (see ``sw/configs/mpc.toml`` for what each does and why).

    The defaults are the shipped file's values; :data:`SECTIONS` says which TOML
    table holds each field, :data:`RULES` what values it takes.
    """

    # [sampler]
    samples: int = 64
    horizon_steps: int = 13
    temperature: float = 0.05
    noise_rad: float = 0.02
    noise_correlation: float = 0.8
    warm_fraction: float = 0.25
    dodge_fraction: float = 0.35
    hold_fraction: float = 0.1
    dodge_max_m: float = 0.04
    joint_bias_rad: float = 0.03
    refine_mean: bool = True
    model_interlock: bool = True
    # [policy]
    k_att: float = 0.5
    max_step_m: float = 0.04
    damping_m: float = 0.05
    apf_steps: int = 4
    feedback_every: int = 1
    # [cost]
    progress: float = 1.0
    terminal: float = 5.0
    goal_tolerance_m: float = 0.015
    hit: float = 1000.0
    obstacle_margin_m: float = 0.06
    obstacle_clearance: float = 200.0
    margin_growth_mps: float = 0.05
    static_margin_m: float = 0.02
    static_clearance: float = 200.0
    table_margin_m: float = 0.01
    table_clearance: float = 200.0
    self_margin_m: float = 0.005
    joint_limit_margin_rad: float = 0.1
    joint_limit: float = 100.0
    smoothness: float = 0.5
    energy: float = 0.05

    def digest(self) -> str:
        """SHA-256 of the settings (a student's labels carry their teacher's, contract 14)."""
        blob = json.dumps(dataclasses.asdict(self), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()

    @property
    def horizon_s(self) -> float:
        """The horizon, s: ``horizon_steps`` plan steps of 40 ms (at every loop rate)."""
        return REFERENCE_PERIOD_S * self.horizon_steps


_SAMPLER = ("samples", "horizon_steps", "temperature", "noise_rad", "noise_correlation",
            "warm_fraction", "dodge_fraction", "hold_fraction", "dodge_max_m",
            "joint_bias_rad", "refine_mean", "model_interlock")
_POLICY = ("k_att", "max_step_m", "damping_m", "apf_steps", "feedback_every")
SECTIONS: dict[str, tuple[str, ...]] = {
    "sampler": _SAMPLER,
    "policy": _POLICY,
    "cost": tuple(f.name for f in fields(MPCSettings) if f.name not in _SAMPLER + _POLICY),
}
"""The TOML tables and the fields each holds."""

_INT_RANGES = {"samples": (4, 4096), "horizon_steps": (1, 200), "apf_steps": (0, 200),
               "feedback_every": (1, 200)}
_UNIT = ("noise_correlation", "warm_fraction", "dodge_fraction", "hold_fraction")
_POSITIVE = ("temperature", "k_att", "max_step_m", "damping_m", "goal_tolerance_m")
RULES: dict[str, str] = {
    **{k: f"an integer in [{lo}, {hi}]" for k, (lo, hi) in _INT_RANGES.items()},
    **{k: "a number in [0, 1]" for k in _UNIT},
    **{k: "a number > 0" for k in _POSITIVE},
    "refine_mean": "true or false",
    "model_interlock": "true or false",
}
"""What each field accepts (every other field: a finite number >= 0)."""


def _check(key: str, value: Any) -> str | None:
    """Why ``value`` is not a valid ``key``, or None."""
    rule = RULES.get(key, "a finite number >= 0")
    if key in ("refine_mean", "model_interlock"):
        return None if isinstance(value, bool) else rule
    if key in _INT_RANGES:
        lo, hi = _INT_RANGES[key]
        ok = isinstance(value, int) and not isinstance(value, bool) and lo <= value <= hi
        return None if ok else rule
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return rule
    if key in _UNIT:
        return None if 0.0 <= value <= 1.0 else rule
    if key in _POSITIVE:
        return None if value > 0 else rule
    return None if value >= 0 else rule


def settings_from_dict(data: dict[str, Any], source: str = "<dict>") -> MPCSettings:
    """Validated settings from a parsed file (``{table: {key: value}}``).

    Raises
    ------
    MPCConfigError
        Unknown table or key, or a bad value (one line naming ``source`` and the key).
    """
    values: dict[str, Any] = {}
    for table, entries in data.items():
        if table not in SECTIONS:
            raise MPCConfigError(f"{source}: unknown table [{table}] (known: "
                                 f"{', '.join(SECTIONS)})")
        if not isinstance(entries, dict):
            raise MPCConfigError(f"{source}: {table}: expected a table of settings")
        for key, value in entries.items():
            if key not in SECTIONS[table]:
                raise MPCConfigError(f"{source}: unknown key {table}.{key} (known: "
                                     f"{', '.join(SECTIONS[table])})")
            why = _check(key, value)
            if why is not None:
                raise MPCConfigError(f"{source}: {table}.{key} = {value!r}: must be {why}")
            values[key] = float(value) if isinstance(MPCSettings.__dataclass_fields__[key]
                                                     .default, float) else value
    settings = MPCSettings(**values)
    shares = settings.warm_fraction + settings.dodge_fraction + settings.hold_fraction
    if shares > 1.0 + 1e-9:
        raise MPCConfigError(f"{source}: sampler.warm_fraction + dodge_fraction + hold_fraction"
                             f" = {shares:g}: must be at most 1")
    return settings


def load_settings(path: str | Path | None = None) -> MPCSettings:
    """Read and validate a settings file (default: the shipped :data:`CONFIG_FILE`).

    Raises
    ------
    MPCConfigError
        A missing or unreadable file, bad TOML, or a bad setting (one line).
    """
    p = Path(path) if path is not None else CONFIG_FILE
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise MPCConfigError(f"{p}: cannot read ({exc.strerror or exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise MPCConfigError(f"{p}: not valid TOML ({exc})") from None
    except UnicodeDecodeError:
        raise MPCConfigError(f"{p}: not a UTF-8 text file") from None
    return settings_from_dict(data, str(p))
