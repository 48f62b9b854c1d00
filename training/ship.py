"""Ship a run's milestone: the model a run wrote at N learning steps, into the models folder.

A run of ``armreflex train local`` with ``[run] milestones = [N]`` keeps a copy of its
model at N learning steps (``<out>.ckpt/model_<N>.zip``) on the way to its target. The
shipped local layer and the equal-budget ablations are such milestones of 400k-step runs
(PER's β horizon and the other schedules are the 400k run's, so every model stopped at N
trained under the same conditions). :func:`ship_milestone` puts one into ``models/``
as a finished run would: ``<name>.zip``, its policy ``<name>.npz``, a manifest entry
evaluated as the run evaluates (:func:`~armreflex.training.learners.evaluate_model`), and
the run's logs in ``<name>.ckpt/`` (learning curve, validation, SB3 log, state), with the
resumable model and replay buffer when asked. The evaluation runs before anything is
written, and every file goes through ``write_atomic``.
"""

from __future__ import annotations

import csv
import json
import logging
import shutil
from pathlib import Path
from typing import Any

from armreflex.common.files import write_atomic
from armreflex.training.checkpoint import (
    CURVE_FILE,
    MODEL_FILE,
    REPLAY_FILE,
    SB3_LOG_DIR,
    STATE_FILE,
    read_state,
    update_manifest,
)
from armreflex.training.learners import (
    VALIDATION_FILE,
    TrainConfigError,
    _export_with_config,
    evaluate_model,
    load_config,
    load_model,
    manifest_entry,
)

log = logging.getLogger(__name__)


def _wall_at(curve: Path, learning_steps: int, state: dict[str, Any]) -> float:
    """Training wall time (s) at the milestone ``learning_steps``.

    The learning curve's first row at or past it; for the run's end, which a resumed run's
    log rows need not reach, the checkpoint's own wall time (``state``).
    """
    try:
        with curve.open(newline="") as fh:
            for row in csv.DictReader(fh):
                if int(row["learning_steps"]) >= learning_steps:
                    return float(row["wall_s"])
    except (OSError, KeyError, ValueError) as exc:
        raise TrainConfigError(f"{curve}: unreadable learning curve ({exc})") from None
    if int(state.get("learning_steps", -1)) == learning_steps and "wall_s" in state:
        return float(state["wall_s"])
    raise TrainConfigError(f"{curve}: no row at {learning_steps} learning steps or later")


def ship_milestone(ckpt_dir: str | Path, learning_steps: int, config_path: str | Path,
                   out: str | Path, eval_episodes: int | None = None,
                   resumable: bool = False) -> dict[str, Any]:
    """Install the milestone ``<ckpt_dir>/model_<learning_steps>.zip`` as the model ``out``.

    Parameters
    ----------
    ckpt_dir : path-like
        The run's checkpoint folder (``<out>.ckpt``).
    learning_steps : int
        The milestone, in learning steps after the warm start.
    config_path : path-like
        The run's training config; its ``[run] name`` names the shipped files.
    out : path-like
        The model to write (``<models>/<name>.zip``); its policy is ``out`` with
        ``.npz``, the logs go to ``<out stem>.ckpt/`` and the entry to the
        ``manifest.json`` beside it, under ``out``'s stem. When that folder is
        ``ckpt_dir`` itself (a run trained into the models folder), only the model,
        the policy and the entry are written.
    eval_episodes : int, optional
        Evaluation episodes per scene (default: the config's ``[eval] episodes``).
    resumable : bool
        Also copy the run's last checkpoint (model and replay buffer), so that
        ``armreflex train local --resume`` continues it from the models folder.

    Returns
    -------
    dict
        The manifest entry written.

    Raises
    ------
    TrainConfigError
        No such milestone or checkpoint, or a model of another config (one line).
    """
    cfg = load_config(config_path)
    run = cfg["run"]
    ckpt_dir, out = Path(ckpt_dir), Path(out)
    src = ckpt_dir / f"model_{learning_steps}.zip"
    if not src.is_file():
        raise TrainConfigError(f"{src}: no milestone at {learning_steps} learning steps "
                               "(a run writes those listed in its [run] milestones)")
    state = read_state(ckpt_dir)
    if not state:
        raise TrainConfigError(f"{ckpt_dir / STATE_FILE}: missing (not a run's checkpoint)")
    model = load_model(src, cfg)
    wall = _wall_at(ckpt_dir / CURVE_FILE, learning_steps, state)

    dest = out.with_name(out.stem + ".ckpt")
    in_place = dest.resolve() == ckpt_dir.resolve()
    files = [CURVE_FILE, STATE_FILE] + ([MODEL_FILE, REPLAY_FILE] if resumable else [])
    missing = [f for f in files if not (ckpt_dir / f).is_file()]
    if missing:
        raise TrainConfigError(f"{ckpt_dir}: no {', '.join(missing)} to ship")
    if (ckpt_dir / VALIDATION_FILE).is_file():
        files.append(VALIDATION_FILE)
    evaluated = evaluate_model(model, cfg, eval_episodes)  # first: a failure writes nothing
    write_atomic(out, lambda tmp: shutil.copyfile(src, tmp))
    policy_file = _export_with_config(model, cfg, out.with_suffix(".npz"))
    if not in_place:
        if dest.exists():
            shutil.rmtree(dest)
        dest.mkdir(parents=True)
        for f in files:
            write_atomic(dest / f, lambda tmp, f=f: shutil.copyfile(ckpt_dir / f, tmp))
        if (ckpt_dir / SB3_LOG_DIR).is_dir():
            shutil.copytree(ckpt_dir / SB3_LOG_DIR, dest / SB3_LOG_DIR)
    entry = manifest_entry(cfg, out, policy_file, int(model.num_timesteps),
                           int(state.get("seed", run["seed"])), state, dest, wall, evaluated)
    entry["note"] = (f"The {learning_steps}-learning-step milestone (model_{learning_steps}"
                     f".zip) of a run of this config whose last checkpoint holds "
                     f"{state.get('learning_steps')} learning steps; "
                     + (f"{dest.name} holds that run's last checkpoint (resumable)."
                        if resumable or in_place else f"its logs are in "
                        f"{dest.name} (not resumable: no replay buffer shipped).")
                     + (" " + run["note"] if run.get("note") else ""))
    update_manifest(out.parent / "manifest.json", out.stem, entry)
    log.info("%s: shipped %s as %s (%d learning steps)", run["name"], src, out, learning_steps)
    return entry


PROMOTED_SUFFIXES = (".zip", ".npz", "_image.npz", "_image.json")
"""The files of a model ``<name>`` that :func:`promote` copies (with ``<name>.ckpt/``)."""


def _repoint(value: Any, src: Path, dst: Path) -> Any:
    """``value`` with every path string under ``src`` rewritten to the same path under ``dst``."""
    if isinstance(value, dict):
        return {k: _repoint(v, src, dst) for k, v in value.items()}
    if isinstance(value, list):
        return [_repoint(v, src, dst) for v in value]
    if isinstance(value, str) and "/" in value:
        p = Path(value).resolve()
        if p.is_relative_to(src.resolve()):
            moved = dst.resolve() / p.relative_to(src.resolve())
            return str(moved.relative_to(Path.cwd()) if moved.is_relative_to(Path.cwd())
                       else moved)  # relative to the working folder, as a run writes them
    return value


def promote(staging: str | Path, models: str | Path) -> list[str]:
    """Install every model of a staging folder over the models folder, with its entry.

    A staging folder has a models folder's layout (``<name>.zip``, ``<name>.npz``,
    ``<name>_image.*``, the logs in ``<name>.ckpt/``, ``manifest.json``, and the same
    again in ``seeds/``): models trained, or milestones shipped, into it while the
    models folder still holds the set every table describes. For each entry of the
    staging manifests the files are copied over the models folder's (``<name>.ckpt/``
    replaced whole) and the entry is set in the models folder's manifest with its
    paths under the staging folder rewritten to the models folder. Entries the
    staging folder does not hold are kept. Every model file is checked before
    anything is written.

    Parameters
    ----------
    staging : path-like
        The staging folder, e.g. ``models/candidates/300k``.
    models : path-like
        The models folder to install into.

    Returns
    -------
    list of str
        The names installed, ``seeds/<name>`` for the seeds folder's.

    Raises
    ------
    TrainConfigError
        No staging manifest, an unreadable one, or an entry whose model or policy
        file is missing (one line; nothing is written).
    """
    staging, models = Path(staging), Path(models)
    plan: list[tuple[str, str, dict[str, Any]]] = []
    for sub in ("", "seeds"):
        src, dst = staging / sub, models / sub
        manifest = src / "manifest.json"
        if not manifest.is_file():
            if sub:
                continue
            raise TrainConfigError(f"{manifest}: missing (not a staging folder)")
        try:
            entries = json.loads(manifest.read_text())["models"]
        except (json.JSONDecodeError, KeyError, TypeError) as exc:
            raise TrainConfigError(f"{manifest}: unreadable manifest ({exc})") from None
        if not isinstance(entries, dict):
            raise TrainConfigError(f"{manifest}: 'models' is not a table of entries")
        for name, entry in entries.items():
            for suffix in (".zip", ".npz"):
                if not (src / f"{name}{suffix}").is_file():
                    raise TrainConfigError(f"{src / (name + suffix)}: missing (manifest entry "
                                           f"{name!r})")
            plan.append((sub, name, entry))
    done = []
    for sub, name, entry in plan:
        src, dst = staging / sub, models / sub
        dst.mkdir(parents=True, exist_ok=True)
        for suffix in PROMOTED_SUFFIXES:
            if (src / f"{name}{suffix}").is_file():
                write_atomic(dst / f"{name}{suffix}",
                             lambda tmp, f=src / f"{name}{suffix}": shutil.copyfile(f, tmp))
        if (src / f"{name}.ckpt").is_dir():
            tmp = dst / f".{name}.ckpt.tmp"
            shutil.rmtree(tmp, ignore_errors=True)
            shutil.copytree(src / f"{name}.ckpt", tmp)
            shutil.rmtree(dst / f"{name}.ckpt", ignore_errors=True)
            tmp.rename(dst / f"{name}.ckpt")
        update_manifest(dst / "manifest.json", name, _repoint(entry, src, dst))
        done.append(f"{sub}/{name}" if sub else name)
        log.info("promoted %s to %s", src / name, dst / name)
    return done
