"""SB3 learners of the stack, built from one TOML config each.

Every hyperparameter lives in the config (``training/configs/*.toml``)::

    [run]     algo ("sac" | "ddpg" | "ppo"), env ("local" | "end_to_end" | "global"),
              total_steps (learning steps, after the warm start: the horizon of
              the schedules, PER's β and SB3's progress), stop_at (learning
              steps at which the run ends early with its schedules still
              spanning total_steps; 0 = at total_steps), seed, n_envs,
              checkpoint_every (learning steps), checkpoint_every_s (wall
              seconds, 0 = off), torch_threads, log_every, save_replay_buffer,
              name, milestones (learning-step counts at which a copy of the
              model is kept, e.g. for equal-budget ablation comparisons),
              note (free text for the manifest)
    [env]     the env's settings (LocalEnvConfig / GlobalEnvConfig)
    [algo]    keyword arguments of the SB3 algorithm (learning_rate, gamma, …)
    [policy]  network sizes: pi, qf (SAC/DDPG) or pi, vf (PPO), activation
    [per]     SAC only: enabled, mode ("reward" | "td"), alpha, beta_start,
              reward_eps, importance_weights (armreflex.training.per)
    [noise]   DDPG only: sigma of the Gaussian action noise (unit action box)
    [eval]    episodes (per scene), seed, scenes, time_limit_s; validate_every
              (learning steps, 0 = off), validate_episodes (per scene),
              validate_scenes: a validation of the deterministic policy on
              seeds from ``seed`` on, at the start (the warm-started policy:
              for a residual policy, the prior's level) and every
              ``validate_every`` steps, written to ``validation.csv``; with
              ``[run] keep = "best"`` the shipped policy is the best one
              (validation success minus collision rate), not the last
    [warmstart]  SAC/DDPG on the local envs only: prefill_steps, noise_sigma,
              bc_steps, bc_lr, bc_batch, init_std, critic_steps (see :func:`warm_start`)

:func:`train` runs one training with a tqdm progress bar and counts two
kinds of env steps apart: the warm start's (:func:`warm_start`, SAC/DDPG on
the local envs) and the learning (RL) steps after it. ``total_steps`` and
``--steps N`` are learning steps: the run does N RL steps after the warm
start, whatever its length. The model's SB3 ``num_timesteps`` (the
manifest's ``steps``) is their sum.

Checkpoints (:mod:`armreflex.training.checkpoint`: model, compressed replay
buffer, JSON state) go to ``<out>.ckpt/``: right after the warm start, then
whenever the learning steps cross a multiple of ``checkpoint_every`` or
``checkpoint_every_s`` wall seconds have passed since the last one, and at
the end. ``resume=True`` continues from them, and raises
:class:`TrainConfigError` when there is nothing to resume (``armreflex
train`` exits 2; it never starts over silently). A run without ``resume``
clears an earlier checkpoint in that folder (logged). Ctrl-C raises
:class:`TrainingInterrupted`, which says whether a checkpoint is kept. SB3's
own log (``progress.csv``) goes to ``<out>.ckpt/sb3/session_<k>/``. The
final model (without replay buffer) goes to ``out``; it is evaluated over
seeded episodes and recorded in ``models/manifest.json``

The run is put together from one module per concern:
:mod:`~armreflex.training.train_config` (the config, :func:`load_config`),
:mod:`~armreflex.training.building` (envs and SB3 models),
:mod:`~armreflex.training.warm_start`, :mod:`~armreflex.training.callbacks`
(:class:`~armreflex.training.callbacks.TrainCallback`),
:mod:`~armreflex.training.evaluation`, :mod:`~armreflex.training.export` and
:mod:`~armreflex.training.manifest`. This module runs them in order and
re-exports their public names, so ``armreflex.training.learners`` stays the one
import for a training run.
"""

from __future__ import annotations

import contextlib
import logging
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from armreflex.common.files import models_dir, write_atomic
from armreflex.training.building import (
    RESUME_FIXED_KEYS,
    algo_class,
    algo_kwargs,
    build_model,
    load_for_resume,
    load_model,
    make_env,
    make_vec_env,
    policy_kwargs,
)
from armreflex.training.checkpoint import (
    SB3_LOG_DIR,
    CheckpointError,
    clear_checkpoint,
    has_checkpoint,
    read_state,
    update_manifest,
    write_checkpoint,
)
from armreflex.training.evaluation import (
    evaluate_global,
    evaluate_local,
    evaluate_model,
    validate_policy,
)
from armreflex.training.export import (
    export_model,
    export_policy,
    export_with_config,
    linear_layers,
)
from armreflex.training.manifest import evaluate_reference, manifest_entry, utc_now
from armreflex.training.train_config import (
    ALGOS,
    BEST_POLICY_FILE,
    ENV_KINDS,
    VALIDATION_FILE,
    TrainConfigError,
    env_config,
    hint_slice,
    load_config,
    residual_gain,
    stop_steps,
)
from armreflex.training.warm_start import HintPolicy, warm_start

__all__ = [
    "ALGOS", "BEST_POLICY_FILE", "ENV_KINDS", "RESUME_FIXED_KEYS", "VALIDATION_FILE",
    "HintPolicy", "TrainConfigError", "TrainingInterrupted", "build_model", "env_config",
    "evaluate_global", "evaluate_local", "evaluate_model", "evaluate_reference", "export_model",
    "export_policy", "hint_slice", "load_config", "load_model", "make_env", "make_vec_env",
    "manifest_entry", "residual_gain", "stop_steps", "train", "validate_policy", "warm_start",
]

# The names tests and ship.py knew from before the split (private there, kept as aliases).
_algo_class = algo_class
_algo_kwargs = algo_kwargs
_policy_kwargs = policy_kwargs
_load_for_resume = load_for_resume
_export_with_config = export_with_config
_linear_layers = linear_layers

log = logging.getLogger(__name__)


class TrainingInterrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`train`, with what is left to resume from.

    Parameters
    ----------
    checkpoint : Path or None
        The checkpoint folder when it holds a checkpoint, else None (the run
        was interrupted before its first one, e.g. during the warm start).
    learning_steps : int
        Learning steps in that checkpoint (0 without one).
    phase : str
        ``"warm start"`` or ``"learning"``.
    """

    def __init__(self, checkpoint: Path | None, learning_steps: int, phase: str) -> None:
        super().__init__(phase)
        self.checkpoint = checkpoint
        self.learning_steps = learning_steps
        self.phase = phase


def _sb3_logger(ckpt_dir: Path, session: int) -> Any:
    """SB3's CSV logger of one session of the run (``<ckpt>/sb3/session_<k>/``)."""
    from stable_baselines3.common.logger import configure

    return configure(str(ckpt_dir / SB3_LOG_DIR / f"session_{session}"), ["csv"])


def _interrupted(ckpt_dir: Path, phase: str) -> TrainingInterrupted:
    if not has_checkpoint(ckpt_dir):
        return TrainingInterrupted(None, 0, phase)
    try:
        state = read_state(ckpt_dir)
    except CheckpointError:
        state = {}
    learned = int(state.get("learning_steps", 0))
    return TrainingInterrupted(ckpt_dir, learned, phase)


def _forget_pending_steps(venv: Any) -> None:
    """Let an interrupted ``SubprocVecEnv`` close without waiting for its step's replies.

    An interrupt (Ctrl-C, ``kill -TERM``) can land inside ``step_wait`` after
    some workers' replies were read: ``close()`` would then wait for replies
    that never come, and the process would hang after its checkpoint. The
    workers still get ``close`` and are joined; a reply left in a pipe is dropped.
    """
    while hasattr(venv, "venv"):  # VecEnv wrappers
        venv = venv.venv
    if getattr(venv, "waiting", False):
        venv.waiting = False


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM (``kill``, a batch scheduler's stop) stops a run like Ctrl-C: checkpointed.

    A run started in the background by a non-interactive shell ignores SIGINT, so
    ``kill -TERM`` is the way to stop it with its checkpoint kept.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _checkpoint_on_interrupt(callback: Any) -> None:
    """Checkpoint the steps learned since the last interval; a second signal keeps the last."""
    try:
        callback.checkpoint()
    except KeyboardInterrupt:
        log.warning("interrupted again while checkpointing: the checkpoint folder keeps its "
                    "last complete set")


class _TrainingRun:
    """One session of a run: its env, model, checkpoint state and callback (see :func:`train`).

    The steps are :meth:`start` (a new model or the checkpoint's), :meth:`warm`
    (the warm start of a new SAC/DDPG model), :meth:`learn` and :meth:`ship`.
    """

    def __init__(self, cfg: dict[str, Any], seed: int, target: int, ckpt_dir: Path,
                 resume: bool, progress: bool) -> None:
        self.cfg, self.run, self.seed, self.target = cfg, cfg["run"], seed, target
        self.ckpt_dir, self.resume, self.progress = ckpt_dir, resume, progress
        self.phase = "learning" if resume else "warm start"
        self.callback: Any = None
        self.model: Any = None
        self.env: Any = None
        self.t0 = time.monotonic()
        self.state: dict[str, Any] = {"steps": 0, "learning_steps": 0, "warm_start_steps": 0,
                                      "wall_s": 0.0, "episodes": 0, "seed": seed}

    def start(self) -> None:
        """The vectorised env, and a new model or the checkpoint's with its state."""
        self.env = make_vec_env(self.cfg, self.seed)
        if self.resume:
            self.model = load_for_resume(self.cfg, self.ckpt_dir, self.env)
            saved = read_state(self.ckpt_dir)
            self.state.update(saved)
            if "warm_start_steps" not in saved:  # a checkpoint from before the split count
                self.state["warm_start_steps"] = int(self.state.get("warm_start", {})
                                                     .get("prefill_steps", 0))
        else:
            self.model = build_model(self.cfg, self.env, self.seed)
        self.model.set_logger(_sb3_logger(self.ckpt_dir, len(self.state.get("sessions", []))))

    def warm(self) -> None:
        """The warm start of a new SAC/DDPG model, and a checkpoint right after it."""
        state, run = self.state, self.run
        if self.resume or run["algo"] not in ("sac", "ddpg") or not self.cfg["warmstart"]:
            return
        t_ws = time.monotonic()
        state["warm_start"] = warm_start(self.model, self.env, self.cfg, self.seed,
                                         progress=self.progress)
        # the warm start is part of the training's wall time
        state["warm_start"]["wall_s"] = round(time.monotonic() - t_ws, 1)
        state["wall_s"] += state["warm_start"]["wall_s"]
        state["warm_start_steps"] = int(state["warm_start"].get("prefill_steps", 0))
        if state["warm_start_steps"]:  # resumable from here on, not only after 1 interval
            state["steps"] = int(self.model.num_timesteps)
            write_checkpoint(self.model, self.ckpt_dir, state, bool(run["save_replay_buffer"]))
            log.info("%s: checkpoint after the warm start (%d steps) in %s", run["name"],
                     state["warm_start_steps"], self.ckpt_dir)

    def learn(self) -> float:
        """The learning steps up to the run's end; the training wall time so far (s)."""
        from armreflex.training.callbacks import TrainCallback  # deferred: SB3 and torch

        self.phase = "learning"
        run, state, model = self.run, self.state, self.model
        warm = int(state["warm_start_steps"])
        learned = int(model.num_timesteps) - warm
        state.setdefault("sessions", []).append(
            {"config_file": self.cfg["path"], "start_steps": int(model.num_timesteps),
             "start_learning_steps": learned, "started_utc": utc_now()})
        end = stop_steps(run, self.target)
        self.callback = TrainCallback(self.cfg, self.ckpt_dir, end, state, self.progress)
        remaining = end - learned
        log.info("%s: %d warm-start steps, %d of %d learning steps done, %d to go%s",
                 run["name"], warm, learned, end, max(remaining, 0),
                 f" (schedules over {self.target})" if end < self.target else "")
        self.t0 = time.monotonic()
        if remaining <= 0:
            return float(state["wall_s"])
        # learn() gets the whole schedule; the callback stops the run at `end`
        model.learn(self.target - learned, callback=self.callback, reset_num_timesteps=False)
        if self.callback.last_ckpt != self.callback.learning_steps():  # not at the last step
            self.callback.checkpoint()
        return self.callback.wall()

    def interrupted(self) -> TrainingInterrupted:
        """Checkpoint what was learned since the last one; the exception to raise."""
        cb = self.callback
        if cb is not None and cb.started and cb.last_ckpt != cb.learning_steps():
            _checkpoint_on_interrupt(cb)
        if self.env is not None:
            _forget_pending_steps(self.env)
        return _interrupted(self.ckpt_dir, self.phase)

    def ship(self, out: Path, wall_s: float, manifest_path: str | Path | None,
             eval_episodes: int | None) -> dict[str, Any]:
        """Save the model (the best validated one with ``keep = "best"``), export, evaluate,
        record; the manifest entry."""
        import torch

        run, model, best = self.run, self.model, self.ckpt_dir / BEST_POLICY_FILE
        if run["keep"] == "best" and best.is_file():
            model.policy.load_state_dict(torch.load(best))
            log.info("%s: shipping the best validated policy (%s)", run["name"],
                     self.state.get("best"))
        write_atomic(out, model.save)
        policy_file = export_with_config(model, self.cfg, out.with_suffix(".npz"))
        train_wall = time.monotonic() - self.t0
        entry = manifest_entry(self.cfg, out, policy_file, int(model.num_timesteps), self.seed,
                               self.state, self.ckpt_dir, wall_s,
                               evaluate_model(model, self.cfg, eval_episodes))
        entry["this_session_wall_s"] = round(train_wall, 1)
        if manifest_path != "":
            mpath = Path(manifest_path) if manifest_path else out.parent / "manifest.json"
            update_manifest(mpath, out.stem, entry)
        return entry


def _train(cfg: dict[str, Any], seed: int, target: int, out: Path, ckpt_dir: Path,
           resume: bool, progress: bool, manifest_path: str | Path | None,
           eval_episodes: int | None) -> dict[str, Any]:
    """One session of a run, its env closed whatever happens (see :func:`train`)."""
    session = _TrainingRun(cfg, seed, target, ckpt_dir, resume, progress)
    try:
        session.start()
        session.warm()
        wall_s = session.learn()
    except KeyboardInterrupt:
        raise session.interrupted() from None
    finally:
        if session.env is not None:
            session.env.close()
    return session.ship(out, wall_s, manifest_path, eval_episodes)


def _prepare_checkpoint(ckpt_dir: Path, resume: bool) -> None:
    """Refuse a resume without a checkpoint; clear an earlier run's for a fresh start."""
    if resume and not has_checkpoint(ckpt_dir):
        raise TrainConfigError(f"--resume: no checkpoint in {ckpt_dir}; run without --resume "
                               "to start fresh")
    if not resume:
        removed = clear_checkpoint(ckpt_dir)
        if removed:
            log.warning("%s: starting fresh, removed the previous run's %s", ckpt_dir,
                        ", ".join(removed))
    ckpt_dir.mkdir(parents=True, exist_ok=True)


def train(
    config_path: str | Path,
    seed: int | None = None,
    steps: int | None = None,
    out_path: str | Path | None = None,
    resume: bool = False,
    progress: bool = True,
    manifest_path: str | Path | None = None,
    eval_episodes: int | None = None,
) -> dict[str, Any]:
    """Warm-start, train, checkpoint, evaluate and record one model (module docstring).

    Parameters
    ----------
    config_path : str or Path
        Training config (TOML).
    seed : int, optional
        Overrides ``[run] seed``.
    steps : int, optional
        Overrides ``[run] total_steps``: learning (RL) steps after the warm
        start, counting the resumed ones; the run ends there or at ``[run]
        stop_at`` when that is smaller (:func:`stop_steps`).
    out_path : str or Path, optional
        Final model (default ``<models_dir()>/<name>.zip``).
    resume : bool
        Continue from ``<out>.ckpt/``; :class:`TrainConfigError` when it holds
        no checkpoint. Without it, an earlier checkpoint there is cleared.
    progress : bool
        Show tqdm progress bars (warm start, learning).
    manifest_path : str or Path, optional
        Manifest to update (default ``<out dir>/manifest.json``; ``""`` = none).
    eval_episodes : int, optional
        Overrides ``[eval] episodes``.

    Returns
    -------
    dict
        The manifest entry written: ``steps`` (all env steps, SB3's
        ``num_timesteps``) = ``warm_start_steps`` + ``learning_steps``.

    Raises
    ------
    TrainConfigError
        Bad config or arguments, or ``resume`` with nothing to resume.
    CheckpointError
        An unreadable checkpoint.
    TrainingInterrupted
        On Ctrl-C; its ``checkpoint`` is None when none was written yet.
    """
    import torch

    cfg = load_config(config_path)
    run = cfg["run"]
    seed = run["seed"] if seed is None else int(seed)
    target = run["total_steps"] if steps is None else int(steps)
    if target < 1:
        raise TrainConfigError(f"--steps {target}: must be >= 1 (learning steps)")
    out = Path(out_path) if out_path else models_dir() / f"{run['name']}.zip"
    ckpt_dir = out.with_name(out.stem + ".ckpt")
    _prepare_checkpoint(ckpt_dir, resume)
    torch.set_num_threads(run["torch_threads"])
    with _sigterm_as_interrupt():
        return _train(cfg, seed, target, out, ckpt_dir, resume, progress, manifest_path,
                      eval_episodes)
