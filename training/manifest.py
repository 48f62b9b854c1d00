"""What ``models/manifest.json`` records of a trained model, and of the reference controller.

:func:`manifest_entry` is the entry of a run's model (at its end or at a
milestone, :mod:`armreflex.training.ship`): config, steps (warm start and
learning apart), seed, wall time, evaluation, validation and the run's files.
:func:`evaluate_reference` records :class:`~armreflex.training.warm_start.HintPolicy`
under the manifest's ``references``. The file itself is written by
:func:`armreflex.training.checkpoint.update_manifest`.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from armreflex.training.checkpoint import CURVE_FILE, SB3_LOG_DIR, update_manifest
from armreflex.training.evaluation import evaluate_model
from armreflex.training.export import obs_layout_version
from armreflex.training.train_config import (
    VALIDATION_FILE,
    load_config,
    relative_path,
    residual_gain,
)
from armreflex.training.warm_start import HintPolicy

REFERENCE_NAME = "hint_follower"
"""The manifest's ``references`` entry of :class:`HintPolicy`."""


def utc_now() -> str:
    """The time now, UTC, as the manifest writes it (``2025-01-31T12:00:00Z``)."""
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def manifest_entry(cfg: dict[str, Any], out: Path, policy_file: Path, steps: int, seed: int,
                   state: dict[str, Any], ckpt_dir: Path, wall_s: float,
                   evaluated: dict[str, Any]) -> dict[str, Any]:
    """The ``models/manifest.json`` entry of a trained model (a run's end or a milestone).

    Parameters
    ----------
    cfg : dict
        The run's config (:func:`~armreflex.training.train_config.load_config`).
    out, policy_file : Path
        The model's SB3 ``.zip`` and its exported policy ``.npz``.
    steps : int
        All env steps of the model, warm start included (SB3's ``num_timesteps``).
    seed : int
        The run's seed.
    state : dict
        The checkpoint state (warm start, sessions, best validation).
    ckpt_dir : Path
        The run's checkpoint folder (learning curve, validation, SB3 log).
    wall_s : float
        Training wall time up to this model, warm start included (s).
    evaluated : dict
        The model's evaluation (:func:`~armreflex.training.evaluation.evaluate_model`).

    Returns
    -------
    dict
        The entry, for :func:`~armreflex.training.checkpoint.update_manifest`.
    """
    run = cfg["run"]
    warm = int(state.get("warm_start_steps", 0))
    return {
        "file": out.name,
        "policy_file": policy_file.name,
        "algo": run["algo"],
        "env": run["env"],
        "config_file": cfg["path"],
        "config": {k: v for k, v in cfg.items() if k != "path"},
        "steps": int(steps),
        "warm_start_steps": warm,
        "learning_steps": int(steps) - warm,
        "seed": seed,
        "train_wall_s": round(wall_s, 1),
        **evaluated,
        "warm_start": state.get("warm_start", {}),
        "validation": {"file": relative_path(ckpt_dir / VALIDATION_FILE),
                       "best": state.get("best"),
                       "kept": run["keep"]} if cfg["eval"].get("validate_every") else None,
        "note": run.get("note", ""),
        "sessions": state.get("sessions", []),
        "learning_curve": relative_path(ckpt_dir / CURVE_FILE),
        "sb3_log": relative_path(ckpt_dir / SB3_LOG_DIR),
        "trained_at_utc": utc_now(),
        "obs_layout_version": obs_layout_version(run["env"]),
    }


def evaluate_reference(config_path: str | Path, manifest_path: str | Path,
                       name: str = REFERENCE_NAME, episodes: int | None = None) -> dict:
    """Evaluate :class:`HintPolicy` with a config's evaluation protocol; record it as a reference.

    The entry goes to the manifest's ``references`` section: it is what the
    learned local policies start from (the warm start clones it), so their
    evaluation is read against it.
    """
    cfg = load_config(config_path)
    entry = {"policy": "dq_hint (damped least squares toward the waypoint), no learning",
             "config_file": cfg["path"], "env": cfg["run"]["env"],
             "waypoints": cfg["env"].get("waypoints", "line"),
             **evaluate_model(HintPolicy(residual_gain(cfg) is not None), cfg, episodes)}
    update_manifest(manifest_path, name, entry, section="references")
    return entry
