"""A training run's files: its checkpoint folder and the models manifest.

A run that writes ``<out>.zip`` keeps its checkpoint in ``<out>.ckpt/``::

    model.zip           the SB3 model (no replay buffer)
    replay_buffer.npz   the replay buffer, compressed (:func:`save_replay_buffer`)
    state.json          steps (warm start and learning apart), wall time, sessions
    curve.csv           the learning curve
    model_<N>.zip       milestone copies at N learning steps
    sb3/session_<k>/    SB3's own log (progress.csv) of each session

Every file goes through :func:`armreflex.common.files.write_atomic` (mode
0644), and :func:`write_checkpoint` writes the set all or nothing: model and
buffer go to temporary names first, and only their renames and the state
(written last: it marks the set) run with SIGINT and SIGTERM held, so a
signal at any point leaves either the previous checkpoint or the new one,
never the new model beside the old buffer and state.

**Replay buffer.** SB3's ``save_replay_buffer`` pickles the whole
preallocated buffer: 176 MB for 300k transitions of 69 floats, filled or not.
:func:`save_replay_buffer` stores only the filled rows, drops every
``next_observation`` that equals the observation stored after it (the same
env's next step; only episode ends and the newest row are kept), and
compresses the rest with ``np.savez_compressed``. It is lossless — every
dropped row is checked byte for byte — so :func:`load_replay_buffer` restores
the arrays, the write position and, for a
:class:`~armreflex.training.per.PrioritizedReplayBuffer`, its priorities
exactly, on any machine (no pickle: ``allow_pickle=False``).

**Manifest.** :func:`update_manifest` does a read-modify-write of
``manifest.json`` under an exclusive ``flock``. Two trainings that finish
together (scripts/train_all.sh runs two queues) must not lose each other's
entry, and an optimistic re-read-and-retry still leaves a window between
the check and the rename; a lock is exact. The lock file lives in the user
cache (``cache_dir("locks")``, named by a hash of the manifest's path), so
the models folder gets no stray ``manifest.json.lock``.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import logging
import os
import shutil
import signal
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
from armreflex.common.files import cache_dir, write_atomic, write_json

log = logging.getLogger(__name__)

REPLAY_FORMAT = "armreflex-replay-1"
MANIFEST_VERSION = 1
MODEL_FILE = "model.zip"
REPLAY_FILE = "replay_buffer.npz"
LEGACY_REPLAY_FILE = "replay_buffer.pkl"  # SB3's pickle, written before the npz format
STATE_FILE = "state.json"
CURVE_FILE = "curve.csv"
SB3_LOG_DIR = "sb3"


class CheckpointError(ValueError):
    """A checkpoint file is unreadable or does not fit the model (one-line message)."""


# ---------------------------------------------------------------------------
# replay buffer
# ---------------------------------------------------------------------------


def _rows(buffer: Any) -> int:
    return int(buffer.buffer_size if buffer.full else buffer.pos)


def _newest_row(buffer: Any) -> int:
    return int((buffer.pos - 1) % buffer.buffer_size)


def _successors(buffer: Any, rows: int) -> np.ndarray:
    """A copy of the observation stored after each filled row (circular: row i + 1)."""
    obs = buffer.observations
    if rows < buffer.buffer_size:
        return obs[1 : rows + 1].copy()
    return np.concatenate([obs[1:], obs[:1]])


def _same_as_successor(buffer: Any, rows: int) -> np.ndarray:
    """(rows, n_envs) mask: next_observations[i] == observations[i + 1], byte for byte."""
    same = np.zeros((rows, buffer.n_envs), dtype=bool)
    if rows == 0:
        return same
    shape = (rows, buffer.n_envs, -1)
    a = np.ascontiguousarray(buffer.next_observations[:rows]).reshape(shape).view(np.uint8)
    b = np.ascontiguousarray(_successors(buffer, rows)).reshape(shape).view(np.uint8)
    same[:] = np.all(a == b, axis=-1)
    same[_newest_row(buffer)] = False  # its successor slot is empty or the oldest row
    return same


def _check_buffer(buffer: Any, where: str) -> None:
    if getattr(buffer, "optimize_memory_usage", False):
        raise CheckpointError(f"{where}: optimize_memory_usage buffers are not supported")
    if not isinstance(getattr(buffer, "observations", None), np.ndarray):
        raise CheckpointError(f"{where}: only Box-observation replay buffers are supported")


def _buffer_meta(buffer: Any) -> dict[str, Any]:
    return {"buffer_size": int(buffer.buffer_size), "n_envs": int(buffer.n_envs),
            "obs_shape": [int(x) for x in buffer.obs_shape],
            "action_dim": int(buffer.action_dim),
            "obs_dtype": str(buffer.observations.dtype),
            "action_dtype": str(buffer.actions.dtype)}


def save_replay_buffer(buffer: Any, path: str | Path) -> Path:
    """Store the filled part of an SB3 replay buffer as a compressed npz (module docstring).

    Parameters
    ----------
    buffer : stable_baselines3 ReplayBuffer
        A plain or prioritised replay buffer with Box observations.
    path : str or Path
        Target ``.npz``.

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    _check_buffer(buffer, str(path))
    rows = _rows(buffer)
    same = _same_as_successor(buffer, rows)
    meta = {"format": REPLAY_FORMAT, "class": type(buffer).__name__, **_buffer_meta(buffer),
            "pos": int(buffer.pos), "full": bool(buffer.full)}
    arrays = {
        "observations": buffer.observations[:rows],
        "next_same": same,
        "next_observations_kept": buffer.next_observations[:rows][~same],
        "actions": buffer.actions[:rows],
        "rewards": buffer.rewards[:rows],
        "dones": buffer.dones[:rows],
        "timeouts": buffer.timeouts[:rows],
    }
    tree = getattr(buffer, "tree", None)
    if tree is not None:  # a PrioritizedReplayBuffer
        n = buffer.n_filled()
        arrays["priorities"] = tree.get(np.arange(n))
        meta.update(per_mode=buffer.mode, max_priority=float(buffer.max_priority),
                    r_min=float(buffer._r_min), min_dirty=bool(buffer._min_dirty),
                    beta=float(buffer.beta))
    arrays["meta"] = np.array(json.dumps(meta))
    return write_atomic(path, lambda tmp: np.savez_compressed(tmp, **arrays))


def load_replay_buffer(buffer: Any, path: str | Path) -> None:
    """Restore a buffer written by :func:`save_replay_buffer` into ``buffer``, in place.

    Parameters
    ----------
    buffer : stable_baselines3 ReplayBuffer
        The model's buffer, of the same size, env count and spaces as the saved one.
    path : str or Path
        The ``.npz``.

    Raises
    ------
    CheckpointError
        Unreadable file, another format, or a buffer that does not fit.
    """
    path = Path(path)
    _check_buffer(buffer, str(path))
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
        meta = json.loads(str(data.pop("meta")))
    except (OSError, ValueError, KeyError, EOFError) as exc:
        raise CheckpointError(f"{path}: unreadable replay buffer ({exc})") from None
    if meta.get("format") != REPLAY_FORMAT:
        raise CheckpointError(f"{path}: format={meta.get('format')!r}, expected "
                              f"{REPLAY_FORMAT!r}")
    for key, value in _buffer_meta(buffer).items():
        if meta.get(key) != value:
            raise CheckpointError(f"{path}: {key}={meta.get(key)!r}, the model's buffer has "
                                  f"{value!r}")
    tree = getattr(buffer, "tree", None)
    if (tree is not None) != ("priorities" in data):
        raise CheckpointError(f"{path}: class={meta.get('class')!r} does not fit the model's "
                              f"{type(buffer).__name__}")
    if tree is not None and meta.get("per_mode") != buffer.mode:
        raise CheckpointError(f"{path}: per_mode={meta.get('per_mode')!r}, the model's buffer "
                              f"has {buffer.mode!r}")
    buffer.pos, buffer.full = int(meta["pos"]), bool(meta["full"])
    rows = _rows(buffer)
    try:
        for name in ("observations", "actions", "rewards", "dones", "timeouts"):
            target = getattr(buffer, name)
            target[:rows] = data[name]
            target[rows:] = 0
        same = data["next_same"].astype(bool)
        nxt = _successors(buffer, rows)
        nxt[~same] = data["next_observations_kept"]
        buffer.next_observations[:rows] = nxt
        buffer.next_observations[rows:] = 0
        if tree is not None:
            priorities = data["priorities"]
            if priorities.shape != (buffer.n_filled(),):
                raise ValueError(f"priorities shape {priorities.shape}")
            tree.rebuild(priorities)
            buffer.max_priority = float(meta["max_priority"])
            buffer._r_min = float(meta["r_min"])
            buffer._min_dirty = bool(meta["min_dirty"])
            buffer.beta = float(meta["beta"])
    except (KeyError, ValueError, IndexError) as exc:
        raise CheckpointError(f"{path}: inconsistent replay buffer ({exc})") from None


# ---------------------------------------------------------------------------
# checkpoint folder
# ---------------------------------------------------------------------------


def has_checkpoint(ckpt_dir: str | Path) -> bool:
    """Whether ``ckpt_dir`` holds a resumable checkpoint (a model)."""
    return (Path(ckpt_dir) / MODEL_FILE).is_file()


def write_checkpoint(model: Any, ckpt_dir: str | Path, state: dict[str, Any],
                     save_replay: bool = True,
                     on_written: Callable[[], None] | None = None) -> None:
    """Write the model, optionally its replay buffer, then the state: all or nothing.

    Model and buffer are written to ``*.next.*`` names (the slow part, which a
    signal may interrupt: the previous set stays), then renamed into place and
    the state written with SIGINT and SIGTERM held (:func:`_signals_held`); a
    signal that came meanwhile is delivered once the set is whole.

    Parameters
    ----------
    model : stable_baselines3 BaseAlgorithm
    ckpt_dir : str or Path
    state : dict
        JSON-serialisable run state (steps, wall time, sessions).
    save_replay : bool
        Also store the replay buffer (off-policy models only).
    on_written : callable, optional
        Called when the set is complete, before a held signal is delivered.
    """
    ckpt_dir = Path(ckpt_dir)
    staged = [(ckpt_dir / "model.next.zip", ckpt_dir / MODEL_FILE)]
    replay = save_replay and getattr(model, "replay_buffer", None) is not None
    if replay:
        staged.append((ckpt_dir / "replay_buffer.next.npz", ckpt_dir / REPLAY_FILE))
    try:
        write_atomic(staged[0][0], model.save)
        if replay:
            save_replay_buffer(model.replay_buffer, staged[1][0])
        with _signals_held():
            for src, dst in staged:
                os.replace(src, dst)
            if replay:
                (ckpt_dir / LEGACY_REPLAY_FILE).unlink(missing_ok=True)
            write_json(ckpt_dir / STATE_FILE, state)
            if on_written is not None:
                on_written()
    finally:
        for src, _ in staged:  # what an interrupted write left
            src.unlink(missing_ok=True)


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """Hold SIGINT and SIGTERM for the block, then deliver what came to the restored handlers.

    A held signal is raised again once the block is done, so it does what it
    would have done (``KeyboardInterrupt`` under Python's SIGINT handler or a
    training's SIGTERM one, nothing where it is ignored). Only the main thread
    can set handlers; elsewhere the block runs as is.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received: list[int] = []
    held = (signal.SIGINT, signal.SIGTERM)
    previous = {sig: signal.signal(sig, lambda signum, frame: received.append(signum))
                for sig in held}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        for sig in dict.fromkeys(received):
            signal.raise_signal(sig)


def read_state(ckpt_dir: str | Path) -> dict[str, Any]:
    """The checkpoint's ``state.json`` ({} when absent).

    Raises
    ------
    CheckpointError
        When the file exists but is not a JSON object.
    """
    path = Path(ckpt_dir) / STATE_FILE
    if not path.is_file():
        return {}
    try:
        state = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{path}: unreadable state ({exc})") from None
    if not isinstance(state, dict):
        raise CheckpointError(f"{path}: not a JSON object")
    return state


def restore_replay_buffer(model: Any, ckpt_dir: str | Path) -> str | None:
    """Load the checkpoint's replay buffer into ``model`` (npz, or SB3's legacy pickle).

    Returns
    -------
    str or None
        The file name loaded, None when the checkpoint has no buffer.
    """
    ckpt_dir = Path(ckpt_dir)
    if getattr(model, "replay_buffer", None) is None:
        return None
    if (ckpt_dir / REPLAY_FILE).is_file():
        load_replay_buffer(model.replay_buffer, ckpt_dir / REPLAY_FILE)
        return REPLAY_FILE
    if (ckpt_dir / LEGACY_REPLAY_FILE).is_file():
        model.load_replay_buffer(ckpt_dir / LEGACY_REPLAY_FILE)
        return LEGACY_REPLAY_FILE
    return None


def clear_checkpoint(ckpt_dir: str | Path) -> list[str]:
    """Remove a previous run's checkpoint files from ``ckpt_dir`` (a fresh start).

    Returns
    -------
    list of str
        The names removed.
    """
    ckpt_dir = Path(ckpt_dir)
    if not ckpt_dir.is_dir():
        return []
    names = [MODEL_FILE, REPLAY_FILE, LEGACY_REPLAY_FILE, STATE_FILE, CURVE_FILE,
             "validation.csv", "best_policy.pt"]  # the learner's validation and best policy
    removed = []
    for p in [*(ckpt_dir / n for n in names), *sorted(ckpt_dir.glob("model_*.zip"))]:
        if p.is_file():
            p.unlink()
            removed.append(p.name)
    if (ckpt_dir / SB3_LOG_DIR).is_dir():
        shutil.rmtree(ckpt_dir / SB3_LOG_DIR)
        removed.append(SB3_LOG_DIR + "/")
    return removed


# ---------------------------------------------------------------------------
# manifest
# ---------------------------------------------------------------------------


@contextlib.contextmanager
def _manifest_lock(path: Path) -> Iterator[None]:
    key = hashlib.sha256(str(path.resolve()).encode()).hexdigest()[:16]
    with open(cache_dir("locks") / f"manifest-{key}.lock", "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def update_manifest(manifest_path: str | Path, name: str, entry: dict[str, Any],
                    section: str = "models") -> None:
    """Set ``<section>[name] = entry`` in the manifest: atomic, under a lock in the user cache.

    Parameters
    ----------
    manifest_path : str or Path
        ``manifest.json`` (created when missing).
    name : str
        Entry name (the model's file stem).
    entry : dict
        JSON-serialisable entry.
    section : str
        Top-level section (``models``, ``references``, …).

    Raises
    ------
    CheckpointError
        When the existing manifest is not readable JSON (it is never silently replaced).
    """
    path = Path(manifest_path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with _manifest_lock(path):
        data: dict[str, Any] = {"manifest_version": MANIFEST_VERSION, "models": {}}
        if path.is_file():
            try:
                data = json.loads(path.read_text())
            except json.JSONDecodeError as exc:
                raise CheckpointError(f"{path}: unreadable manifest ({exc}); not "
                                      "overwritten") from None
        data.setdefault("models", {})
        data.setdefault(section, {})[name] = entry
        data["manifest_version"] = MANIFEST_VERSION
        write_atomic(path, json.dumps(data, indent=2, sort_keys=True) + "\n")
