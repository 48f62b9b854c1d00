"""Training configs: one TOML file per run, read and checked by :func:`load_config`.

Every hyperparameter lives in the config (``training/configs/*.toml``); the
sections are described in :mod:`armreflex.training.learners`. A config may name
another as ``base = "local.toml"``: its tables are read first and the file's
own keys override them, key by key. Bad input raises :class:`TrainConfigError`
with one line naming the file, the section, the key and the value.

``[world] decision_hz`` sets the decision rate of the run (:mod:`armreflex.sim.rates`;
default 25 Hz): the local env's world, sensor and APF step run at it, ``[env]
max_dq_rad`` must be its joint-step bound, and the exported policy records it
(``meta.decision_hz``), so a planner refuses to run it at another rate.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from armreflex.sim.rates import DEFAULT_DECISION_HZ, RateError, check_decision_hz
from armreflex.sw.observation import FIELDS
from armreflex.training.envs import GlobalEnvConfig, LocalEnvConfig

ALGOS = ("sac", "ddpg", "ppo")
ENV_KINDS = ("local", "end_to_end", "global")
RUN_KEYS = frozenset({
    "algo", "env", "total_steps", "seed", "n_envs", "checkpoint_every", "checkpoint_every_s",
    "torch_threads", "log_every", "save_replay_buffer", "name", "vec_env", "milestones", "note",
    "keep", "stop_at",
})
"""The keys a ``[run]`` table may hold."""
SECTIONS = frozenset({"run", "env", "algo", "policy", "per", "noise", "eval", "warmstart",
                      "world"})
"""The tables a config may hold."""
WORLD_KEYS = frozenset({"decision_hz"})
"""The keys a ``[world]`` table may hold."""
VALIDATION_FILE = "validation.csv"
"""The rows of ``[eval] validate_every``'s validations, in the run's checkpoint folder."""
BEST_POLICY_FILE = "best_policy.pt"
"""The best validated policy's weights there: what ``[run] keep = "best"`` ships."""
_RUN_INTEGERS = (("total_steps", 10000, 1), ("seed", 0, 0), ("n_envs", 1, 1),
                 ("checkpoint_every", 10000, 1), ("torch_threads", 1, 1),
                 ("log_every", 2000, 1), ("stop_at", 0, 0))
"""``[run]`` integer keys: name, default, lowest value."""


class TrainConfigError(ValueError):
    """A training config is unreadable or has a bad field (one-line message)."""


def _read_toml(p: Path, chain: tuple[Path, ...]) -> dict[str, Any]:
    """A config file with its ``base`` (another config, relative to it) merged underneath."""
    try:
        with p.open("rb") as fh:
            raw = tomllib.load(fh)
    except FileNotFoundError:
        where = f" (base of {chain[-1]})" if chain else ""
        raise TrainConfigError(f"{p}: no such config file{where}") from None
    except tomllib.TOMLDecodeError as exc:
        raise TrainConfigError(f"{p}: invalid TOML: {exc}") from None
    base = raw.pop("base", None)
    if base is None:
        return raw
    if not isinstance(base, str):
        raise TrainConfigError(f"{p}: base={base!r}: must be a path (relative to {p.parent})")
    bpath = (p.parent / base).resolve()
    if bpath in (*chain, p.resolve()):
        raise TrainConfigError(f"{p}: base={base!r}: configs include each other")
    merged = _read_toml(bpath, (*chain, p.resolve()))
    for section, table in raw.items():
        if isinstance(table, dict) and isinstance(merged.get(section), dict):
            merged[section] = {**merged[section], **table}
        else:
            merged[section] = table
    return merged


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _check_run(p: Path, run: dict[str, Any]) -> None:
    """Check ``[run]`` and fill in its defaults (in place)."""
    bad = sorted(set(run) - RUN_KEYS)
    if bad:
        raise TrainConfigError(f"{p}: [run] unknown key(s) {bad}; known: {sorted(RUN_KEYS)}")
    if run.get("algo") not in ALGOS:
        raise TrainConfigError(f"{p}: [run] algo={run.get('algo')!r}: expected one of {ALGOS}")
    if run.get("env") not in ENV_KINDS:
        raise TrainConfigError(f"{p}: [run] env={run.get('env')!r}: expected one of {ENV_KINDS}")
    if (run["algo"] == "ppo") != (run["env"] == "global"):
        raise TrainConfigError(f"{p}: [run] algo={run['algo']} cannot train env={run['env']}")
    for key, default, low in _RUN_INTEGERS:
        value = run.setdefault(key, default)
        if not _is_int(value) or value < low:
            raise TrainConfigError(f"{p}: [run] {key}={value!r}: must be an integer >= {low}")
    every_s = run.setdefault("checkpoint_every_s", 600.0)
    if not isinstance(every_s, int | float) or isinstance(every_s, bool) or not every_s >= 0:
        raise TrainConfigError(f"{p}: [run] checkpoint_every_s={every_s!r}: must be a number "
                               ">= 0 (0 = steps only)")
    milestones = run.setdefault("milestones", [])
    if not isinstance(milestones, list) or not all(_is_int(m) and m >= 1 for m in milestones):
        raise TrainConfigError(f"{p}: [run] milestones={milestones!r}: must be a list of "
                               "integers >= 1 (learning steps)")
    run.setdefault("keep", "last")
    if run["keep"] not in ("last", "best"):
        raise TrainConfigError(f"{p}: [run] keep={run['keep']!r}: 'last' or 'best' (the "
                               "policy of the best validation, see [eval] validate_every)")
    run.setdefault("save_replay_buffer", True)
    run.setdefault("name", p.stem)
    run.setdefault("vec_env", "dummy")
    if run["vec_env"] not in ("dummy", "subproc"):
        raise TrainConfigError(f"{p}: [run] vec_env={run['vec_env']!r}: dummy or subproc")


def _check_world(p: Path, world: dict[str, Any]) -> None:
    """Check ``[world]`` and fill in its default rate (in place)."""
    bad = sorted(set(world) - WORLD_KEYS)
    if bad:
        raise TrainConfigError(f"{p}: [world] unknown key(s) {bad}; known: {sorted(WORLD_KEYS)}")
    value = world.setdefault("decision_hz", DEFAULT_DECISION_HZ)
    try:
        world["decision_hz"] = check_decision_hz(value, "decision_hz")
    except RateError as exc:
        raise TrainConfigError(f"{p}: [world] decision_hz={value!r}: "
                               f"{str(exc).partition(': ')[2]}") from None


def decision_hz(cfg: dict[str, Any]) -> int:
    """The decision rate a config's run trains at, Hz (``[world] decision_hz``, else 25)."""
    return int(cfg.get("world", {}).get("decision_hz", DEFAULT_DECISION_HZ))


def _check_eval(p: Path, ev: dict[str, Any], keep: str) -> None:
    """Check ``[eval]``'s validation keys and fill in their defaults (in place)."""
    for key in ("validate_every", "validate_episodes"):
        value = ev.setdefault(key, 0)
        if not _is_int(value) or value < 0:
            raise TrainConfigError(f"{p}: [eval] {key}={value!r}: must be an integer >= 0")
    if keep == "best" and not (ev["validate_every"] and ev["validate_episodes"]):
        raise TrainConfigError(f"{p}: [run] keep='best' needs [eval] validate_every and "
                               "validate_episodes > 0")


def load_config(path: str | Path) -> dict[str, Any]:
    """Read and check a training config.

    A config may name another as ``base = "local.toml"`` (top level, relative
    to the file): its tables are read first and this file's keys override
    them, key by key (the ablations are ``local.toml`` plus their one change).

    Parameters
    ----------
    path : str or Path
        TOML file.

    Returns
    -------
    dict
        The config with every section present (empty where absent) and
        ``config["path"]`` set.

    Raises
    ------
    TrainConfigError
        Missing file, TOML syntax error, unknown section or key, bad value.
    """
    p = Path(path)
    raw = _read_toml(p, ())
    unknown = sorted(set(raw) - SECTIONS)
    if unknown:
        raise TrainConfigError(f"{p}: unknown section(s) {unknown}; known: {sorted(SECTIONS)}")
    cfg = {s: dict(raw.get(s, {})) for s in SECTIONS}
    run = cfg["run"]
    _check_run(p, run)
    _check_world(p, cfg["world"])
    _check_eval(p, cfg["eval"], run["keep"])
    try:
        env_config(cfg)
        if run["env"] != "global":
            env_config(cfg, evaluation=True)
    except ValueError as exc:
        raise TrainConfigError(f"{p}: [env] {exc}") from None
    cfg["path"] = relative_path(p)
    return cfg


def relative_path(p: Path) -> str:
    """``p`` relative to the working directory where it lies below it (manifest paths)."""
    try:
        return str(p.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(p)


def env_config(cfg: dict[str, Any], evaluation: bool = False) -> GlobalEnvConfig | LocalEnvConfig:
    """The env config object of a training config (evaluation: with [eval] overrides)."""
    if cfg["run"]["env"] == "global":
        return GlobalEnvConfig.from_mapping(cfg["env"])
    values = dict(cfg["env"])
    if "decision_hz" in values:
        raise ValueError("decision_hz: the rate is a setting of the world: [world] decision_hz")
    values["decision_hz"] = decision_hz(cfg)
    if evaluation:
        values["time_limit_s"] = float(cfg["eval"].get("time_limit_s", 0.0))
        if "scenes" in cfg["eval"]:
            values["scenes"] = list(cfg["eval"]["scenes"])
    return LocalEnvConfig.from_mapping(values)


def stop_steps(run: dict[str, Any], target: int) -> int:
    """The learning steps a run ends at: ``[run] stop_at`` when set and below ``target``.

    Parameters
    ----------
    run : dict
        The config's ``[run]`` table.
    target : int
        The run's schedule horizon (``total_steps`` or ``--steps``), learning steps.

    Returns
    -------
    int
    """
    stop = int(run.get("stop_at", 0))
    return min(stop, target) if stop > 0 else target


def hint_slice() -> slice:
    """Where the observation layout keeps ``dq_hint`` (the APF step, in the unit action box).

    The learner hands it to :class:`~armreflex.training.per.PERSAC` as its
    ``prior_slice``; the warm start and :class:`~armreflex.training.warm_start.HintPolicy`
    read the hint there.
    """
    return FIELDS["dq_hint"].slice


def residual_gain(cfg: dict[str, Any]) -> float | None:
    """The residual gain of a local-layer config with ``action_mode = "residual"``, else None."""
    if cfg["run"]["env"] == "global" or cfg["env"].get("action_mode", "direct") != "residual":
        return None
    return float(cfg["env"].get("residual_gain", 0.5))
