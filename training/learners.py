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
(:func:`~armreflex.training.checkpoint.update_manifest`).
"""

from __future__ import annotations

import contextlib
import logging
import math
import time
import tomllib
import warnings
import zipfile
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
from armreflex.common.files import models_dir, write_atomic
from armreflex.training.checkpoint import (
    CURVE_FILE,
    SB3_LOG_DIR,
    CheckpointError,
    clear_checkpoint,
    has_checkpoint,
    read_state,
    restore_replay_buffer,
    update_manifest,
    write_checkpoint,
)

log = logging.getLogger(__name__)

ALGOS = ("sac", "ddpg", "ppo")
ENV_KINDS = ("local", "end_to_end", "global")
_RUN_KEYS = {
    "algo", "env", "total_steps", "seed", "n_envs", "checkpoint_every", "checkpoint_every_s",
    "torch_threads", "log_every", "save_replay_buffer", "name", "vec_env", "milestones", "note",
    "keep", "stop_at",
}
VALIDATION_FILE = "validation.csv"
BEST_POLICY_FILE = "best_policy.pt"
_SECTIONS = {"run", "env", "algo", "policy", "per", "noise", "eval", "warmstart"}


class TrainConfigError(ValueError):
    """A training config is unreadable or has a bad field (one-line message)."""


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


# ---------------------------------------------------------------------------
# config
# ---------------------------------------------------------------------------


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
    unknown = sorted(set(raw) - _SECTIONS)
    if unknown:
        raise TrainConfigError(f"{p}: unknown section(s) {unknown}; known: {sorted(_SECTIONS)}")
    cfg = {s: dict(raw.get(s, {})) for s in _SECTIONS}
    run = cfg["run"]
    bad = sorted(set(run) - _RUN_KEYS)
    if bad:
        raise TrainConfigError(f"{p}: [run] unknown key(s) {bad}; known: {sorted(_RUN_KEYS)}")
    if run.get("algo") not in ALGOS:
        raise TrainConfigError(f"{p}: [run] algo={run.get('algo')!r}: expected one of {ALGOS}")
    if run.get("env") not in ENV_KINDS:
        raise TrainConfigError(f"{p}: [run] env={run.get('env')!r}: expected one of {ENV_KINDS}")
    if (run["algo"] == "ppo") != (run["env"] == "global"):
        raise TrainConfigError(f"{p}: [run] algo={run['algo']} cannot train env={run['env']}")
    for key, default, low in (("total_steps", 10000, 1), ("seed", 0, 0), ("n_envs", 1, 1),
                              ("checkpoint_every", 10000, 1), ("torch_threads", 1, 1),
                              ("log_every", 2000, 1), ("stop_at", 0, 0)):
        value = run.setdefault(key, default)
        if not isinstance(value, int) or isinstance(value, bool) or value < low:
            raise TrainConfigError(f"{p}: [run] {key}={value!r}: must be an integer >= {low}")
    every_s = run.setdefault("checkpoint_every_s", 600.0)
    if not isinstance(every_s, int | float) or isinstance(every_s, bool) or not every_s >= 0:
        raise TrainConfigError(f"{p}: [run] checkpoint_every_s={every_s!r}: must be a number "
                               ">= 0 (0 = steps only)")
    milestones = run.setdefault("milestones", [])
    if not isinstance(milestones, list) or not all(
            isinstance(m, int) and not isinstance(m, bool) and m >= 1 for m in milestones):
        raise TrainConfigError(f"{p}: [run] milestones={milestones!r}: must be a list of "
                               "integers >= 1 (learning steps)")
    run.setdefault("keep", "last")
    if run["keep"] not in ("last", "best"):
        raise TrainConfigError(f"{p}: [run] keep={run['keep']!r}: 'last' or 'best' (the "
                               "policy of the best validation, see [eval] validate_every)")
    ev = cfg["eval"]
    for key in ("validate_every", "validate_episodes"):
        value = ev.setdefault(key, 0)
        if not isinstance(value, int) or isinstance(value, bool) or value < 0:
            raise TrainConfigError(f"{p}: [eval] {key}={value!r}: must be an integer >= 0")
    if run["keep"] == "best" and not (ev["validate_every"] and ev["validate_episodes"]):
        raise TrainConfigError(f"{p}: [run] keep='best' needs [eval] validate_every and "
                               "validate_episodes > 0")
    run.setdefault("save_replay_buffer", True)
    run.setdefault("name", p.stem)
    run.setdefault("vec_env", "dummy")
    if run["vec_env"] not in ("dummy", "subproc"):
        raise TrainConfigError(f"{p}: [run] vec_env={run['vec_env']!r}: dummy or subproc")
    try:
        env_config(cfg)
        if run["env"] != "global":
            env_config(cfg, evaluation=True)
    except ValueError as exc:
        raise TrainConfigError(f"{p}: [env] {exc}") from None
    cfg["path"] = _relative(p)
    return cfg


def _relative(p: Path) -> str:
    """``p`` relative to the working directory where it lies below it (manifest paths)."""
    try:
        return str(p.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(p)


def env_config(cfg: dict[str, Any], evaluation: bool = False) -> Any:
    """The env config object of a training config (evaluation: with [eval] overrides)."""
    from armreflex.training.envs import GlobalEnvConfig, LocalEnvConfig

    if cfg["run"]["env"] == "global":
        return GlobalEnvConfig.from_mapping(cfg["env"])
    values = dict(cfg["env"])
    if evaluation:
        values["time_limit_s"] = float(cfg["eval"].get("time_limit_s", 0.0))
        if "scenes" in cfg["eval"]:
            values["scenes"] = list(cfg["eval"]["scenes"])
    return LocalEnvConfig.from_mapping(values)


# ---------------------------------------------------------------------------
# envs and models
# ---------------------------------------------------------------------------


def make_env(cfg: dict[str, Any], evaluation: bool = False) -> Any:
    """One (unwrapped-by-Monitor) env of the config's kind."""
    from armreflex.training.envs import EndToEndEnv, GlobalPlanEnv, LocalAvoidEnv

    kind = cfg["run"]["env"]
    ecfg = env_config(cfg, evaluation)
    if kind == "global":
        return GlobalPlanEnv(ecfg)
    return (LocalAvoidEnv if kind == "local" else EndToEndEnv)(ecfg)


def make_vec_env(cfg: dict[str, Any], seed: int) -> Any:
    """The training VecEnv: ``n_envs`` Monitor-wrapped envs seeded ``seed + i``."""
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    def factory() -> Any:
        return Monitor(make_env(cfg), info_keywords=("is_success",))

    n = cfg["run"]["n_envs"]
    cls = SubprocVecEnv if cfg["run"]["vec_env"] == "subproc" and n > 1 else DummyVecEnv
    venv = cls([factory] * n)
    venv.seed(seed)
    return venv


def _activation(name: str) -> Any:
    import torch.nn as nn

    table = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU}
    if name not in table:
        raise TrainConfigError(f"[policy] activation={name!r}: expected one of {sorted(table)}")
    return table[name]


def _algo_class(algo: str, per_enabled: bool) -> type:
    from stable_baselines3 import PPO, SAC

    if algo == "sac":
        if per_enabled:
            from armreflex.training.per import PERSAC

            return PERSAC
        return SAC
    if algo == "ddpg":
        from armreflex.training.ddpg_bc import BCDDPG

        return BCDDPG
    return PPO


def _policy_kwargs(cfg: dict[str, Any]) -> dict[str, Any]:
    """SB3's ``policy_kwargs`` of a config's ``[policy]`` table."""
    pol = dict(cfg["policy"])
    kwargs: dict[str, Any] = {"activation_fn": _activation(pol.get("activation", "relu"))}
    if cfg["run"]["algo"] == "ppo":
        kwargs["net_arch"] = {"pi": list(pol.get("pi", [64, 64])),
                              "vf": list(pol.get("vf", [64, 64]))}
    else:
        kwargs["net_arch"] = {"pi": list(pol.get("pi", [96, 96])),
                              "qf": list(pol.get("qf", [256, 256]))}
    return kwargs


def _algo_kwargs(cfg: dict[str, Any]) -> tuple[type, dict[str, Any]]:
    """A config's SB3 class and the keyword arguments of its ``[algo]``, ``[per]``, ``[noise]``."""
    algo = cfg["run"]["algo"]
    kwargs = dict(cfg["algo"])
    per = dict(cfg["per"])
    per_enabled = algo == "sac" and bool(per.pop("enabled", False))
    if per_enabled:
        kwargs["replay_buffer_kwargs"] = per
    if algo == "ddpg":
        from stable_baselines3.common.noise import NormalActionNoise

        sigma = float(cfg["noise"].get("sigma", 0.1))
        kwargs["action_noise"] = NormalActionNoise(np.zeros(6), np.full(6, sigma))
    cls = _algo_class(algo, per_enabled)
    kwargs.update(_prior_kwargs(cfg, cls))
    return cls, kwargs


def build_model(cfg: dict[str, Any], env: Any, seed: int) -> Any:
    """Build the SB3 model of a config on ``env``.

    Parameters
    ----------
    cfg : dict
        From :func:`load_config`.
    env : VecEnv
    seed : int

    Returns
    -------
    stable_baselines3 BaseAlgorithm
    """
    cls, kwargs = _algo_kwargs(cfg)
    try:
        return cls("MlpPolicy", env, seed=seed, policy_kwargs=_policy_kwargs(cfg), verbose=0,
                   **kwargs)
    except TypeError as exc:
        raise TrainConfigError(f"{cfg['path']}: [algo] {exc}") from None


# ---------------------------------------------------------------------------
# callbacks
# ---------------------------------------------------------------------------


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


def _callbacks(cfg: dict[str, Any], ckpt_dir: Path, end: int, state: dict[str, Any],
               progress: bool) -> Any:
    from stable_baselines3.common.callbacks import BaseCallback

    run = cfg["run"]
    warm = int(state["warm_start_steps"])

    class TrainCallback(BaseCallback):
        """Progress bar (learning steps), learning curve (CSV), milestones and checkpoints."""

        def __init__(self) -> None:
            super().__init__()
            self.outcomes: deque[tuple[bool, bool]] = deque(maxlen=100)
            self.returns: deque[float] = deque(maxlen=100)
            self.bar = None
            self.t0 = time.monotonic()
            self.last_ckpt_t = self.t0
            self.last_ckpt = 0
            self.last_log = 0
            self.curve = ckpt_dir / CURVE_FILE
            self.milestones = sorted(int(m) for m in run["milestones"])
            self.validate_every = int(cfg["eval"].get("validate_every", 0))
            self.last_val = 0
            self.started = False  # set once model.learn has bound the model

        def learning_steps(self) -> int:
            """Env steps since the warm start (what ``--steps`` counts)."""
            return int(self.num_timesteps) - warm

        def _on_training_start(self) -> None:
            self.started = True
            self.last_ckpt = self.last_log = self.learning_steps()
            if progress:
                from tqdm import tqdm

                self.bar = tqdm(total=end, initial=self.learning_steps(), unit="step",
                                desc=f"{run['name']} learning", dynamic_ncols=True)
            if not self.curve.exists():
                write_atomic(self.curve, "steps,wall_s,episodes,success_rate,collision_rate,"
                                         "mean_return,learning_steps\n")
            self.last_val = self.learning_steps()
            if self.validate_every and not (ckpt_dir / VALIDATION_FILE).exists():
                self.validate()

        def wall(self) -> float:
            """Training wall time over all sessions, warm start included (s)."""
            return state["wall_s"] + time.monotonic() - self.t0

        def _on_step(self) -> bool:
            for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
                if done:
                    self.outcomes.append((bool(info.get("is_success", False)),
                                          bool(info.get("collision", False))))
                    if "episode" in info:
                        self.returns.append(float(info["episode"]["r"]))
                    state["episodes"] = state.get("episodes", 0) + 1
            learned = self.learning_steps()
            if self.bar is not None:
                self.bar.update(self.model.n_envs)
            if learned - self.last_log >= run["log_every"]:
                self.last_log = learned
                self._log_row()
            for m in self.milestones:
                if learned >= m and not (ckpt_dir / f"model_{m}.zip").exists():
                    write_atomic(ckpt_dir / f"model_{m}.zip", self.model.save)
            if self.validate_every and learned // self.validate_every > \
                    self.last_val // self.validate_every:
                self.validate()
            every, every_s = run["checkpoint_every"], float(run["checkpoint_every_s"])
            if (learned // every > self.last_ckpt // every
                    or (every_s > 0 and time.monotonic() - self.last_ckpt_t >= every_s)):
                self.checkpoint()
            return learned < end  # False: the run's end (stop_at) reached; SB3 stops

        def _rates(self) -> tuple[float, float, float]:
            if not self.outcomes:
                return math.nan, math.nan, math.nan
            arr = np.array(self.outcomes, dtype=float)
            ret = float(np.mean(self.returns)) if self.returns else math.nan
            return float(arr[:, 0].mean()), float(arr[:, 1].mean()), ret

        def _log_row(self) -> None:
            sr, cr, ret = self._rates()
            with self.curve.open("a") as fh:
                fh.write(f"{self.num_timesteps},{self.wall():.1f},{state.get('episodes', 0)},"
                         f"{sr:.3f},{cr:.3f},{ret:.3f},{self.learning_steps()}\n")
            if self.bar is not None:
                self.bar.set_postfix(success=f"{sr:.2f}", collision=f"{cr:.2f}")
            log.info("%s: %d learning steps (+%d warm start), success %.2f, collision %.2f, "
                     "return %.2f", run["name"], self.learning_steps(), warm, sr, cr, ret)

        def validate(self) -> None:
            """Validation episodes of the deterministic policy; keep the best policy."""
            import torch

            self.last_val = learned = self.learning_steps()
            row = validate_policy(self.model, cfg)
            path = ckpt_dir / VALIDATION_FILE
            old = path.read_text() if path.exists() else \
                "learning_steps,wall_s,success_rate,collision_rate,score\n"
            write_atomic(path, old + f"{learned},{self.wall():.1f},{row['success_rate']:.4f},"
                         f"{row['collision_rate']:.4f},{row['score']:.4f}\n")
            best = state.get("best")
            if best is None or row["score"] > best["score"]:
                state["best"] = {"learning_steps": learned, **row}
                write_atomic(ckpt_dir / BEST_POLICY_FILE,
                             lambda tmp: torch.save(self.model.policy.state_dict(), tmp))
            log.info("%s: validation at %d learning steps: success %.3f, collision %.3f "
                     "(best %.3f at %d)", run["name"], learned, row["success_rate"],
                     row["collision_rate"], state["best"]["score"],
                     state["best"]["learning_steps"])

        def checkpoint(self) -> None:
            """Write model, replay buffer and state to the checkpoint folder (all or nothing)."""
            learned = self.learning_steps()
            snap = {**state, "steps": int(self.num_timesteps),
                    "learning_steps": learned, "wall_s": round(self.wall(), 1)}

            def written() -> None:  # only a complete set counts as this step's checkpoint
                self.last_ckpt, self.last_ckpt_t = learned, time.monotonic()

            write_checkpoint(self.model, ckpt_dir, snap, bool(run["save_replay_buffer"]),
                             on_written=written)
            log.info("%s: checkpoint at %d learning steps in %s", run["name"], learned,
                     ckpt_dir)

        def _on_training_end(self) -> None:
            if self.learning_steps() > self.last_log:  # the run's end gets its curve row,
                self.last_log = self.learning_steps()  # on a log_every multiple or not
                self._log_row()
            if self.bar is not None:
                self.bar.close()

    return TrainCallback()


# ---------------------------------------------------------------------------
# evaluation
# ---------------------------------------------------------------------------


def validate_policy(model: Any, cfg: dict[str, Any]) -> dict[str, float]:
    """Success and collision rate over the ``[eval]`` validation episodes, and their score."""
    ev = cfg["eval"]
    vcfg = {**cfg, "eval": {**ev, "scenes": list(ev.get("validate_scenes", ev.get(
        "scenes", cfg["env"].get("scenes", ["static"]))))}}
    res = evaluate_local(model, vcfg, int(ev["validate_episodes"]), int(ev.get("seed", 100000)))
    sr = float(np.mean([r["success_rate"] for r in res.values()]))
    cr = float(np.mean([r["collision_rate"] for r in res.values()]))
    return {"success_rate": sr, "collision_rate": cr, "score": sr - cr}


def evaluate_local(model: Any, cfg: dict[str, Any], episodes: int, seed: int) -> dict[str, Any]:
    """Seeded evaluation of a local / end-to-end policy, per scene (deterministic actor).

    Episode ``i`` of scene ``s`` uses world seed ``seed + i`` on every scene,
    so every method sees the same episodes. Metrics come from
    ``armreflex.sim.metrics`` (the world's episode recorder) where available.
    """
    env = make_env(cfg, evaluation=True)
    results: dict[str, Any] = {}
    try:
        for scene in env.config.scenes:
            records = []
            for i in range(episodes):
                obs, _ = env.reset(seed=seed + i, options={"scene": scene,
                                                           "episode_seed": seed + i})
                done, info, steps, path_m, min_clear = False, {}, 0, 0.0, math.inf
                ee_prev = np.asarray(env.world.ee_pos, dtype=np.float64)
                while not done:
                    action, _ = model.predict(obs, deterministic=True)
                    obs, _, term, trunc, info = env.step(action)
                    done = term or trunc
                    steps += 1
                    ee = np.asarray(env.world.ee_pos, dtype=np.float64)
                    path_m += float(np.linalg.norm(ee - ee_prev))
                    ee_prev = ee
                    min_clear = min(min_clear, float(info["clearance_m"]))
                records.append(_episode_record(env, info, steps, path_m, min_clear))
            results[scene] = _aggregate(records)
    finally:
        env.close()
    return results


def _episode_record(env: Any, info: dict[str, Any], steps: int, path_m: float,
                    min_clear: float) -> Any:
    """The episode's ``armreflex.sim.metrics.EpisodeMetrics`` (or a plain dict fallback)."""
    metrics = getattr(env.world, "episode_metrics", None)
    if callable(metrics):
        return metrics()
    return {"success": bool(info["is_success"]), "collision": bool(info["collision"]),
            "steps": steps, "path_length_m": path_m,
            "min_clearance_m": min_clear if math.isfinite(min_clear) else None}


def _aggregate(records: list[Any]) -> dict[str, Any]:
    if records and not isinstance(records[0], dict):
        from armreflex.sim.metrics import aggregate

        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in aggregate(records).items()}
    n = len(records)
    succ = [r for r in records if r["success"]]
    out = {
        "n_episodes": n,
        "success_rate": sum(r["success"] for r in records) / n,
        "collision_rate": sum(r["collision"] for r in records) / n,
        "mean_steps": float(np.mean([r["steps"] for r in records])),
        "mean_path_length_m_success": (float(np.mean([r["path_length_m"] for r in succ]))
                                       if succ else None),
    }
    clear = [r["min_clearance_m"] for r in records if r["min_clearance_m"] is not None]
    out["mean_min_clearance_m"] = float(np.mean(clear)) if clear else None
    return out


def evaluate_global(model: Any, cfg: dict[str, Any], episodes: int, seed: int) -> dict[str, Any]:
    """Seeded evaluation of the global policy on the env's episodes.

    ``greedy``: the env rolled out with the argmax action (refused moves
    count). ``no_revisit``: the same start/goal/map planned with
    :func:`armreflex.training.envs.plan_with_policy` (no-revisit decoding),
    with the same move limit. Both report the success rate (goal cell
    reached) and the moves over the BFS optimum for successes.
    """
    from armreflex.sw.global_plan import plan_with_policy

    env = make_env(cfg, evaluation=True)
    crop = env.config.crop
    res = {"greedy": [0, [], 0], "no_revisit": [0, [], 0]}
    for i in range(episodes):
        obs, info = env.reset(seed=seed + i)
        optimum = max(info["geodesic_cells"], 1.0)
        grid, start, goal, limit = env.grid, env._cell.copy(), env._goal.copy(), env._max_steps
        done, moves, term = False, 0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, term, trunc, step_info = env.step(int(action))
            done = term or trunc
            moves += 1
            res["greedy"][2] += bool(step_info["blocked"])
        if term:
            res["greedy"][0] += 1
            res["greedy"][1].append(moves / optimum)
        path = plan_with_policy(model, grid, grid.centre_of(start), grid.centre_of(goal),
                                crop=crop, max_steps=limit)
        if path and np.array_equal(grid.cell_of(path[-1]), goal):
            res["no_revisit"][0] += 1
            res["no_revisit"][1].append(len(path) / optimum)
    out = {}
    for name, (succ, ratio, blocked) in res.items():
        out[name] = {"n_episodes": episodes, "success_rate": succ / episodes,
                     "mean_moves_over_optimum": float(np.mean(ratio)) if ratio else None}
        if name == "greedy":
            out[name]["blocked_moves_per_episode"] = blocked / episodes
    return out


# ---------------------------------------------------------------------------
# training
# ---------------------------------------------------------------------------


def hint_slice() -> slice:
    """Where the observation layout keeps ``dq_hint`` (the APF step, in the unit action box).

    The learner hands it to :class:`~armreflex.training.per.PERSAC` as its
    ``prior_slice``; the warm start and :class:`HintPolicy` read the hint there.
    """
    from armreflex.sw.observation import FIELDS

    return FIELDS["dq_hint"].slice


def residual_gain(cfg: dict[str, Any]) -> float | None:
    """The residual gain of a local-layer config with ``action_mode = "residual"``, else None."""
    if cfg["run"]["env"] == "global" or cfg["env"].get("action_mode", "direct") != "residual":
        return None
    return float(cfg["env"].get("residual_gain", 0.5))


def _prior_actions(obs: np.ndarray, residual: bool) -> np.ndarray:
    """The prior's action in the policy's action space: the hint, or 0 for a residual policy."""
    obs = np.asarray(obs, dtype=np.float64)
    if residual:
        return np.zeros((obs.shape[0], 6))
    return obs[:, hint_slice()]


def _zero_output_layer(model: Any, algo: str) -> None:
    """Zero the actor's mean-output layer: a residual policy then *is* the prior."""
    import torch as th

    layer = model.actor.mu if algo == "sac" else _linear_layers(model.actor.mu)[-1]
    with th.no_grad():
        layer.weight.zero_()
        layer.bias.zero_()


def warm_start(model: Any, env: Any, cfg: dict[str, Any], seed: int,
               progress: bool = False) -> dict[str, Any]:
    """Seed the replay buffer with hint-following episodes and clone the hint into the actor.

    Off-policy RL from scratch spends its first tens of thousands of steps
    flailing: a random Δq almost never brings the flange within 2 cm of a
    goal, so there is no success to learn from. The observation already
    carries ``dq_hint`` (the damped-least-squares step toward the waypoint,
    ``armreflex.sw.observation``), a competent but obstacle-blind
    controller. The warm start, applied identically to every local-layer
    model (SAC, its ablations, DDPG):

    1. runs ``prefill_steps`` env steps with ``clip(hint + N(0, noise_sigma²))``
       and stores them in the replay buffer (counted in the model's
       ``num_timesteps``, and reported apart from the learning steps);
    2. fits the actor's mean action to the hint on those observations
       (``bc_steps`` Adam steps, MSE; for SAC its log-std to ``init_std``);
    3. fits the critics for ``critic_steps`` updates with the actor reset
       to the cloned one afterwards.

    SAC then learns where to deviate from the hint (near obstacles). The
    policy is free to ignore the hint at any time; it is a starting point,
    not an action prior.

    With ``action_mode = "residual"`` the prior's action is 0 (the env adds
    the hint): the prefill explores around 0, the clone fits the log-std,
    and the mean-output layer is zeroed afterwards, so the deterministic
    policy the learning starts from is exactly the prior-only floor.

    Parameters
    ----------
    model : SAC or DDPG
    env : VecEnv
    cfg : dict
        From :func:`load_config`; ``[warmstart]`` is read.
    seed : int
    progress : bool
        Show a tqdm bar over the prefill steps.

    Returns
    -------
    dict
        What was done (for the manifest); ``prefill_steps`` is the number of
        env steps taken (a multiple of ``n_envs``).
    """
    import torch as th

    ws = dict(cfg["warmstart"])
    n_steps = int(ws.get("prefill_steps", 0))
    if n_steps <= 0:
        return {}
    residual = residual_gain(cfg) is not None
    sigma = float(ws.get("noise_sigma", 0.3))
    rng = np.random.default_rng(seed + 7919)
    obs = env.reset()
    buffer = model.replay_buffer
    done_steps, outcomes = 0, []
    log.info("%s: warm start, %d prefill steps", cfg["run"]["name"], n_steps)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_steps, unit="step", desc=f"{cfg['run']['name']} warm start",
                   dynamic_ncols=True)
    while done_steps < n_steps:
        act = np.clip(_prior_actions(obs, residual) + rng.normal(0.0, sigma, (env.num_envs, 6)),
                      -1, 1)
        act = act.astype(np.float32)
        new_obs, rew, dones, infos = env.step(act)
        next_obs = new_obs.copy()
        for i, d in enumerate(dones):
            if d:
                next_obs[i] = infos[i]["terminal_observation"]
                outcomes.append(bool(infos[i].get("is_success", False)))
        buffer.add(obs, next_obs, act, rew, dones, infos)
        obs = new_obs
        done_steps += env.num_envs
        if bar is not None:
            bar.update(env.num_envs)
    if bar is not None:
        bar.close()
    model.num_timesteps += done_steps
    model._last_obs = None  # learn() resets the env

    # behaviour cloning of the hint
    n = buffer.buffer_size if buffer.full else buffer.pos
    all_obs = th.as_tensor(buffer.observations[:n].reshape(-1, buffer.obs_shape[0]),
                           dtype=th.float32)
    target = th.as_tensor(np.clip(_prior_actions(all_obs.numpy(), residual), -0.98, 0.98),
                          dtype=th.float32)
    actor = model.actor
    opt = th.optim.Adam(actor.parameters(), lr=float(ws.get("bc_lr", 1e-3)))
    log_std0 = math.log(float(ws.get("init_std", 0.15)))
    gen = th.Generator().manual_seed(seed)
    bc_loss = math.nan
    for _ in range(int(ws.get("bc_steps", 2000))):
        idx = th.randint(0, len(all_obs), (int(ws.get("bc_batch", 256)),), generator=gen)
        o = all_obs[idx]
        if cfg["run"]["algo"] == "sac":
            mean, log_std, _ = actor.get_action_dist_params(o)
            loss = th.mean((th.tanh(mean) - target[idx]) ** 2)
            loss = loss + 0.1 * th.mean((log_std - log_std0) ** 2)
        else:
            loss = th.mean((actor(o) - target[idx]) ** 2)
        opt.zero_grad()
        loss.backward()
        opt.step()
        bc_loss = float(loss.detach())
    if residual:
        _zero_output_layer(model, cfg["run"]["algo"])
    if hasattr(model, "actor_target"):
        model.actor_target.load_state_dict(actor.state_dict())

    critic_steps = int(ws.get("critic_steps", 0))
    if critic_steps > 0:
        import copy

        saved = copy.deepcopy(actor.state_dict())
        saved_opt = copy.deepcopy(actor.optimizer.state_dict())
        model._setup_learn(1, callback=None, reset_num_timesteps=False)
        model.train(gradient_steps=critic_steps, batch_size=model.batch_size)
        actor.load_state_dict(saved)
        actor.optimizer.load_state_dict(saved_opt)
        if hasattr(model, "actor_target"):
            model.actor_target.load_state_dict(saved)
    info = {"prefill_steps": done_steps, "noise_sigma": sigma,
            "prefill_success_rate": float(np.mean(outcomes)) if outcomes else None,
            "bc_final_loss": bc_loss, "critic_steps": critic_steps}
    log.info("warm start: %s", info)
    return info


class HintPolicy:
    """The obstacle-blind reference controller: the observation's ``dq_hint`` as the action.

    Parameters
    ----------
    residual : bool
        For an env with ``action_mode = "residual"``: the action 0 (the env adds the hint).
    """

    def __init__(self, residual: bool = False) -> None:
        self.residual = residual

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> tuple[np.ndarray, None]:
        """SB3-style ``predict``: the hint (already in the unit action box), or 0."""
        hint = np.asarray(obs, dtype=np.float32)[..., hint_slice()]
        return (np.zeros_like(hint) if self.residual else hint), None


def evaluate_reference(config_path: str | Path, manifest_path: str | Path,
                       name: str = "hint_follower", episodes: int | None = None) -> dict:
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


def _prior_kwargs(cfg: dict[str, Any], cls: type) -> dict[str, Any]:
    from armreflex.training.ddpg_bc import BCDDPG
    from armreflex.training.per import PERSAC

    if issubclass(cls, PERSAC | BCDDPG) and cfg["run"]["env"] != "global":
        if residual_gain(cfg) is not None:
            return {"prior_zero": True}
        return {"prior_slice": hint_slice()}
    return {}


RESUME_FIXED_KEYS = ("buffer_size", "ent_coef")
"""``[algo]`` keys a resumed run keeps from its checkpoint: the replay buffer's size and the
temperature's kind (the learned temperature is restored with the model). A config that
changes one is refused; every other ``[algo]`` and ``[per]`` key is applied on resume."""


def _load_for_resume(cfg: dict[str, Any], ckpt_dir: Path, env: Any) -> Any:
    from stable_baselines3.common.save_util import load_from_zip_file

    cls, kwargs = _algo_kwargs(cfg)
    path = ckpt_dir / "model.zip"
    try:
        data, _, _ = load_from_zip_file(path, device="cpu", load_data=True)
    except (zipfile.BadZipFile, KeyError, ValueError, EOFError) as exc:
        raise CheckpointError(f"{path}: unreadable checkpoint model ({exc})") from None
    stored: dict[str, Any] = data or {}
    stored_arch = stored.get("policy_kwargs", {}).get("net_arch")
    arch = _policy_kwargs(cfg)["net_arch"]
    if stored_arch is not None and stored_arch != arch:
        raise CheckpointError(f"{cfg['path']}: [policy] {arch} is not the checkpoint's "
                              f"{stored_arch} ({path}): a run resumes with its networks")
    for key in RESUME_FIXED_KEYS:
        if key in kwargs and key in stored and kwargs[key] != stored[key]:
            raise CheckpointError(f"{cfg['path']}: [algo] {key}={kwargs[key]!r} is not the "
                                  f"checkpoint's {stored[key]!r} ({path}): it cannot change "
                                  "on resume")
        kwargs.pop(key, None)
    changed = {k: v for k, v in cfg["algo"].items()
               if k in kwargs and k in stored and _differs(stored[k], v)}
    if changed:
        log.info("resuming %s with the config's %s (the checkpoint had %s)", path,
                 ", ".join(f"{k}={v!r}" for k, v in changed.items()),
                 ", ".join(f"{k}={stored[k]!r}" for k in changed))
    try:
        model = cls.load(path, env=env, **kwargs)
    except (zipfile.BadZipFile, KeyError, ValueError, EOFError) as exc:
        raise CheckpointError(f"{path}: unreadable checkpoint model ({exc})") from None
    loaded = restore_replay_buffer(model, ckpt_dir)
    log.info("resumed %s: model at %d env steps, replay buffer %s", ckpt_dir,
             model.num_timesteps, loaded or "none")
    return model


def _differs(stored: Any, new: Any) -> bool:
    """Whether a config value differs from the checkpoint's (SB3 stores ``train_freq`` as a
    ``TrainFreq``, a plain value otherwise)."""
    freq = getattr(stored, "frequency", None)
    if freq is not None and isinstance(new, int):
        return freq != new
    try:
        return bool(stored != new)
    except (TypeError, ValueError):
        return True


def _sb3_logger(ckpt_dir: Path, session: int) -> Any:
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
    if resume and not has_checkpoint(ckpt_dir):
        raise TrainConfigError(f"--resume: no checkpoint in {ckpt_dir}; run without --resume "
                               "to start fresh")
    if not resume:
        removed = clear_checkpoint(ckpt_dir)
        if removed:
            log.warning("%s: starting fresh, removed the previous run's %s", ckpt_dir,
                        ", ".join(removed))
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(run["torch_threads"])

    with _sigterm_as_interrupt():
        return _train(cfg, seed, target, out, ckpt_dir, resume, progress, manifest_path,
                      eval_episodes)


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Any:
    """SIGTERM (``kill``, a batch scheduler's stop) stops a run like Ctrl-C: checkpointed.

    A run started in the background by a non-interactive shell ignores SIGINT, so
    ``kill -TERM`` is the way to stop it with its checkpoint kept.
    """
    import signal
    import threading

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


def _train(cfg: dict[str, Any], seed: int, target: int, out: Path, ckpt_dir: Path,
           resume: bool, progress: bool, manifest_path: str | Path | None,
           eval_episodes: int | None) -> dict[str, Any]:
    import torch

    run = cfg["run"]
    env = make_vec_env(cfg, seed)
    phase = "learning" if resume else "warm start"
    callback = None
    try:
        state: dict[str, Any] = {"steps": 0, "learning_steps": 0, "warm_start_steps": 0,
                                 "wall_s": 0.0, "episodes": 0, "seed": seed}
        if resume:
            model = _load_for_resume(cfg, ckpt_dir, env)
            saved = read_state(ckpt_dir)
            state.update(saved)
            if "warm_start_steps" not in saved:  # a checkpoint from before the split count
                state["warm_start_steps"] = int(state.get("warm_start", {})
                                                .get("prefill_steps", 0))
        else:
            model = build_model(cfg, env, seed)
        model.set_logger(_sb3_logger(ckpt_dir, len(state.get("sessions", []))))
        if not resume and run["algo"] in ("sac", "ddpg") and cfg["warmstart"]:
            t_ws = time.monotonic()
            state["warm_start"] = warm_start(model, env, cfg, seed, progress=progress)
            # the warm start is part of the training's wall time
            state["warm_start"]["wall_s"] = round(time.monotonic() - t_ws, 1)
            state["wall_s"] += state["warm_start"]["wall_s"]
            state["warm_start_steps"] = int(state["warm_start"].get("prefill_steps", 0))
            if state["warm_start_steps"]:  # resumable from here on, not only after 1 interval
                state["steps"] = int(model.num_timesteps)
                write_checkpoint(model, ckpt_dir, state, bool(run["save_replay_buffer"]))
                log.info("%s: checkpoint after the warm start (%d steps) in %s", run["name"],
                         state["warm_start_steps"], ckpt_dir)
        phase = "learning"
        warm = int(state["warm_start_steps"])
        learned = int(model.num_timesteps) - warm
        state.setdefault("sessions", []).append(
            {"config_file": cfg["path"], "start_steps": int(model.num_timesteps),
             "start_learning_steps": learned,
             "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})
        end = stop_steps(run, target)
        callback = _callbacks(cfg, ckpt_dir, end, state, progress)
        remaining = end - learned
        log.info("%s: %d warm-start steps, %d of %d learning steps done, %d to go%s", run["name"],
                 warm, learned, end, max(remaining, 0),
                 f" (schedules over {target})" if end < target else "")
        t0 = time.monotonic()
        if remaining > 0:
            # learn() gets the whole schedule; the callback stops the run at `end`
            model.learn(target - learned, callback=callback, reset_num_timesteps=False)
            if callback.last_ckpt != callback.learning_steps():  # not written at the last step
                callback.checkpoint()
        wall_s = callback.wall() if remaining > 0 else float(state["wall_s"])
    except KeyboardInterrupt:
        if callback is not None and callback.started \
                and callback.last_ckpt != callback.learning_steps():
            _checkpoint_on_interrupt(callback)
        _forget_pending_steps(env)
        raise _interrupted(ckpt_dir, phase) from None
    finally:
        env.close()
    if run["keep"] == "best" and (ckpt_dir / BEST_POLICY_FILE).is_file():
        model.policy.load_state_dict(torch.load(ckpt_dir / BEST_POLICY_FILE))
        log.info("%s: shipping the best validated policy (%s)", run["name"], state.get("best"))
    write_atomic(out, model.save)
    policy_file = _export_with_config(model, cfg, out.with_suffix(".npz"))
    train_wall = time.monotonic() - t0

    entry = manifest_entry(cfg, out, policy_file, int(model.num_timesteps), seed, state,
                           ckpt_dir, wall_s, evaluate_model(model, cfg, eval_episodes))
    entry["this_session_wall_s"] = round(train_wall, 1)
    if manifest_path != "":
        mpath = Path(manifest_path) if manifest_path else out.parent / "manifest.json"
        update_manifest(mpath, out.stem, entry)
    return entry


def evaluate_model(model: Any, cfg: dict[str, Any],
                   episodes: int | None = None) -> dict[str, Any]:
    """A trained model's seeded evaluation, as its manifest entry records it.

    Parameters
    ----------
    model : stable_baselines3 BaseAlgorithm
    cfg : dict
        The run's config: ``[eval] episodes`` (per scene) and ``seed``;
        :func:`evaluate_global` for a global run, else :func:`evaluate_local`.
    episodes : int, optional
        Episodes per scene instead of the config's (0: no evaluation).

    Returns
    -------
    dict
        ``eval_wall_s``, ``eval_episodes_per_scene``, ``eval_seed`` and
        ``evaluation`` (per scene).
    """
    ev = cfg["eval"]
    n = int(ev.get("episodes", 50) if episodes is None else episodes)
    seed = int(ev.get("seed", 100000))
    t0 = time.monotonic()
    fn = evaluate_global if cfg["run"]["env"] == "global" else evaluate_local
    evaluation = fn(model, cfg, n, seed) if n > 0 else {}
    return {"eval_wall_s": round(time.monotonic() - t0, 1), "eval_episodes_per_scene": n,
            "eval_seed": seed, "evaluation": evaluation}


def manifest_entry(cfg: dict[str, Any], out: Path, policy_file: Path, steps: int, seed: int,
                   state: dict[str, Any], ckpt_dir: Path, wall_s: float,
                   evaluated: dict[str, Any]) -> dict[str, Any]:
    """The ``models/manifest.json`` entry of a trained model (a run's end or a milestone).

    Parameters
    ----------
    cfg : dict
        The run's config (:func:`load_config`).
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
        The model's evaluation (:func:`evaluate_model`).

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
        "validation": {"file": _relative(ckpt_dir / VALIDATION_FILE), "best": state.get("best"),
                       "kept": run["keep"]} if cfg["eval"].get("validate_every") else None,
        "note": run.get("note", ""),
        "sessions": state.get("sessions", []),
        "learning_curve": _relative(ckpt_dir / CURVE_FILE),
        "sb3_log": _relative(ckpt_dir / SB3_LOG_DIR),
        "trained_at_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "obs_layout_version": _obs_layout_version(run["env"]),
    }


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


def _linear_layers(module: Any) -> list[Any]:
    import torch.nn as nn

    return [m for m in module.modules() if isinstance(m, nn.Linear)]


def export_policy(model: Any, algo: str, path: str | Path, action_scale: float = 1.0,
                  meta: dict[str, Any] | None = None, residual: float | None = None) -> Path:
    """Export the deterministic policy network to ``armreflex.sw.policy_io``'s ``.npz``.

    SAC: ``latent_pi`` + ``mu`` with a tanh head (the mean action; SB3's
    deterministic SAC action is ``tanh(mu)``); DDPG: the actor's ``mu`` with
    its tanh; PPO: ``mlp_extractor.policy_net`` + ``action_net`` with an
    argmax head. ``action_scale`` turns the unit action into rad (the env's
    ``max_dq_rad``). Hidden layers must be ReLU (what policy_io runs). With
    ``residual`` (the env's ``residual_gain``) the head is ``"residual"``: the
    action corrects the observation's ``dq_hint``, as the env applied it.
    """
    from armreflex.sw.policy_io import MLPPolicy

    pol = model.policy
    if algo == "sac":
        layers = [*_linear_layers(pol.actor.latent_pi), pol.actor.mu]
        head = "tanh"
    elif algo == "ddpg":
        layers = _linear_layers(pol.actor.mu)
        head = "tanh"
    else:
        layers = [*_linear_layers(pol.mlp_extractor.policy_net), pol.action_net]
        head = "argmax"
        action_scale = 1.0
    act = pol.activation_fn if hasattr(pol, "activation_fn") else None
    if act is not None and getattr(act, "__name__", "") != "ReLU":
        raise TrainConfigError(f"export: hidden activation {act.__name__} is not ReLU")
    weights = [m.weight.detach().cpu().numpy().astype(np.float32) for m in layers]
    biases = [m.bias.detach().cpu().numpy().astype(np.float32) for m in layers]
    extra: dict[str, Any] = {}
    if residual is not None and head == "tanh":
        extra = {"head": "residual", "residual_gain": float(residual),
                 "residual_index": int(hint_slice().start)}
    policy = MLPPolicy(weights, biases, **{"head": head, **extra},
                       action_scale=float(action_scale), meta=dict(meta or {}))
    return policy.save(path)


def _export_with_config(model: Any, cfg: dict[str, Any], path: Path,
                        gain: float | None = None) -> Path:
    """:func:`export_policy` with the action scale, residual head and meta of ``cfg``'s run
    (``gain`` replaces the config's residual gain).

    ``meta.source`` is the config's ``[run] name`` + ``.zip`` wherever the model is
    written (a training seed's ``models/seeds/<name>_seed<K>.zip`` included), so
    :func:`armreflex.sw.controller.spec_for_actor` gives it that run's planner options.
    """
    run = cfg["run"]
    action_scale = 1.0 if run["env"] == "global" else float(cfg["env"].get("max_dq_rad", 0.1))
    return export_policy(model, run["algo"], path, action_scale,
                         {"source": f"{run['name']}.zip", "algo": run["algo"], "env": run["env"],
                          "obs_layout_version": _obs_layout_version(run["env"]),
                          "crop": cfg["env"].get("crop", 5) if run["env"] == "global" else None},
                         residual=residual_gain(cfg) if gain is None else gain)


def export_model(model_path: str | Path, config_path: str | Path, out: str | Path,
                 gain: float | None = None) -> Path:
    """Export a saved SB3 model (a run's output, checkpoint or milestone zip) to a policy ``.npz``.

    Parameters
    ----------
    model_path : path-like
        An SB3 ``.zip`` written by :func:`train` (``<name>.zip``, a checkpoint's
        ``model.zip`` or a milestone ``model_<steps>.zip``).
    config_path : path-like
        The run's training config: it gives the algorithm, the action scale
        and the residual head, as the run itself exported them.
    out : path-like
        The ``.npz`` to write (atomically). Its ``meta.source`` is the config's
        ``[run] name`` + ``.zip``, so ``armreflex quantize`` and the planners
        treat it as that run's actor.
    gain : float, optional
        Residual gain to deploy instead of the config's, in (0, 1] (a residual
        run's config only): the same weights with a scaled correction.

    Returns
    -------
    Path
        ``out``.
    """
    cfg = load_config(config_path)
    if gain is not None and residual_gain(cfg) is None:  # its range: MLPPolicy checks it
        raise TrainConfigError(f"residual gain {gain}: {config_path} trains no residual head")
    model = load_model(model_path, cfg)
    return _export_with_config(model, cfg, Path(out), gain)


def load_model(model_path: str | Path, cfg: dict[str, Any]) -> Any:
    """Load a saved SB3 model of ``cfg``'s run on the CPU (no env, no replay buffer).

    Raises
    ------
    TrainConfigError
        No such file, or not a model of this config's algorithm (one line).
    """
    model_path = Path(model_path)
    if not model_path.is_file():
        raise TrainConfigError(f"{model_path}: no such model file")
    run = cfg["run"]
    cls = _algo_class(run["algo"], bool(cfg.get("per", {}).get("enabled", False)))
    try:
        with warnings.catch_warnings():  # PER's buffer class: SB3 notes that n_steps is unused
            warnings.filterwarnings("ignore", message=".*n_steps", category=UserWarning)
            return cls.load(str(model_path), device="cpu")
    except (OSError, ValueError, KeyError, RuntimeError, AttributeError, TypeError,
            zipfile.BadZipFile) as exc:
        raise TrainConfigError(f"{model_path}: not a {run['algo']} model of this "
                               f"config ({type(exc).__name__}: {exc})") from None


def _obs_layout_version(env_kind: str) -> int | None:
    if env_kind == "global":
        return None
    from armreflex.sw.observation import OBS_LAYOUT_VERSION

    return OBS_LAYOUT_VERSION
