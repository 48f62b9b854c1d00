"""Envs and SB3 models of a training config: build, load, and load to resume.

:func:`make_env` and :func:`make_vec_env` build the config's env kind
(:mod:`armreflex.training.envs`); :func:`build_model` the SB3 algorithm of
``[run] algo`` with ``[algo]``, ``[policy]``, ``[per]`` and ``[noise]``;
:func:`load_model` a saved model for export or evaluation; and
:func:`load_for_resume` a checkpoint's model with the config's settings, its
networks and replay buffer size unchanged. SB3 and torch are imported only
inside the functions that need them.
"""

from __future__ import annotations

import logging
import warnings
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
from armreflex.training.checkpoint import CheckpointError, restore_replay_buffer
from armreflex.training.envs import EndToEndEnv, GlobalPlanEnv, LocalAvoidEnv
from armreflex.training.train_config import (
    TrainConfigError,
    env_config,
    hint_slice,
    residual_gain,
)

log = logging.getLogger(__name__)

RESUME_FIXED_KEYS = ("buffer_size", "ent_coef")
"""``[algo]`` keys a resumed run keeps from its checkpoint: the replay buffer's size and the
temperature's kind (the learned temperature is restored with the model). A config that
changes one is refused; every other ``[algo]`` and ``[per]`` key is applied on resume."""


def make_env(cfg: dict[str, Any], evaluation: bool = False) -> Any:
    """One (unwrapped-by-Monitor) env of the config's kind."""
    kind = cfg["run"]["env"]
    ecfg = env_config(cfg, evaluation)
    if kind == "global":
        return GlobalPlanEnv(ecfg)
    return (LocalAvoidEnv if kind == "local" else EndToEndEnv)(ecfg)


def _monitored_factory(cfg: dict[str, Any]) -> Any:
    """A factory of one Monitor-wrapped env of the config (each VecEnv worker calls it)."""
    from stable_baselines3.common.monitor import Monitor

    def factory() -> Any:
        return Monitor(make_env(cfg), info_keywords=("is_success",))

    return factory


def make_vec_env(cfg: dict[str, Any], seed: int) -> Any:
    """The training VecEnv: ``n_envs`` Monitor-wrapped envs seeded ``seed + i``."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    n = cfg["run"]["n_envs"]
    cls = SubprocVecEnv if cfg["run"]["vec_env"] == "subproc" and n > 1 else DummyVecEnv
    venv = cls([_monitored_factory(cfg)] * n)
    venv.seed(seed)
    return venv


def _activation(name: str) -> Any:
    import torch.nn as nn

    table = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU}
    if name not in table:
        raise TrainConfigError(f"[policy] activation={name!r}: expected one of {sorted(table)}")
    return table[name]


def algo_class(algo: str, per_enabled: bool) -> type:
    """The SB3 class of ``[run] algo``: SAC (PERSAC with ``[per] enabled``), BCDDPG or PPO."""
    from stable_baselines3 import PPO, SAC

    if algo == "sac":
        if per_enabled:
            from armreflex.training.per import PERSAC  # deferred: SB3 and torch

            return PERSAC
        return SAC
    if algo == "ddpg":
        from armreflex.training.ddpg_bc import BCDDPG  # deferred: SB3 and torch

        return BCDDPG
    return PPO


def policy_kwargs(cfg: dict[str, Any]) -> dict[str, Any]:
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


def _prior_kwargs(cfg: dict[str, Any], cls: type) -> dict[str, Any]:
    """The prior's slice (or ``prior_zero`` for a residual policy) of PERSAC and BCDDPG."""
    from armreflex.training.ddpg_bc import BCDDPG  # deferred: SB3 and torch
    from armreflex.training.per import PERSAC  # deferred: SB3 and torch

    if issubclass(cls, PERSAC | BCDDPG) and cfg["run"]["env"] != "global":
        if residual_gain(cfg) is not None:
            return {"prior_zero": True}
        return {"prior_slice": hint_slice()}
    return {}


def algo_kwargs(cfg: dict[str, Any]) -> tuple[type, dict[str, Any]]:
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
    cls = algo_class(algo, per_enabled)
    kwargs.update(_prior_kwargs(cfg, cls))
    return cls, kwargs


def build_model(cfg: dict[str, Any], env: Any, seed: int) -> Any:
    """Build the SB3 model of a config on ``env``.

    Parameters
    ----------
    cfg : dict
        From :func:`~armreflex.training.train_config.load_config`.
    env : VecEnv
    seed : int

    Returns
    -------
    stable_baselines3 BaseAlgorithm
    """
    cls, kwargs = algo_kwargs(cfg)
    try:
        return cls("MlpPolicy", env, seed=seed, policy_kwargs=policy_kwargs(cfg), verbose=0,
                   **kwargs)
    except TypeError as exc:
        raise TrainConfigError(f"{cfg['path']}: [algo] {exc}") from None


def load_model(model_path: str | Path, cfg: dict[str, Any]) -> Any:
    """Load a saved SB3 model of ``cfg``'s run on the CPU (no env, no replay buffer).

    Raises
    ------
    TrainConfigError
        No such file, or not a model of this config's algorithm (one line).
    """
    model_path = Path(model_path)
    if not model_path.is_file():
        if model_path.with_suffix(".npz").is_file():  # a shipped model: its policy, no SB3 zip
            raise TrainConfigError(
                f"{model_path}: no such model file (the repository keeps only its policy "
                f"{model_path.stem}.npz, not the SB3 model; retrain it with "
                "scripts/train_all.sh, see docs/training.md)")
        raise TrainConfigError(f"{model_path}: no such model file")
    run = cfg["run"]
    cls = algo_class(run["algo"], bool(cfg.get("per", {}).get("enabled", False)))
    try:
        with warnings.catch_warnings():  # PER's buffer class: SB3 notes that n_steps is unused
            warnings.filterwarnings("ignore", message=".*n_steps", category=UserWarning)
            return cls.load(str(model_path), device="cpu")
    except (OSError, ValueError, KeyError, RuntimeError, AttributeError, TypeError,
            zipfile.BadZipFile) as exc:
        raise TrainConfigError(f"{model_path}: not a {run['algo']} model of this "
                               f"config ({type(exc).__name__}: {exc})") from None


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


def _resume_kwargs(cfg: dict[str, Any], kwargs: dict[str, Any], stored: dict[str, Any],
                   path: Path) -> None:
    """Refuse a change of networks or of a :data:`RESUME_FIXED_KEYS` key; log the others."""
    stored_arch = stored.get("policy_kwargs", {}).get("net_arch")
    arch = policy_kwargs(cfg)["net_arch"]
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


def load_for_resume(cfg: dict[str, Any], ckpt_dir: Path, env: Any) -> Any:
    """The checkpoint's model on ``env`` with the config's settings and its replay buffer.

    Raises
    ------
    CheckpointError
        An unreadable checkpoint, or a config that changes the networks or a
        :data:`RESUME_FIXED_KEYS` key.
    """
    from stable_baselines3.common.save_util import load_from_zip_file

    cls, kwargs = algo_kwargs(cfg)
    path = ckpt_dir / "model.zip"
    try:
        data, _, _ = load_from_zip_file(path, device="cpu", load_data=True)
    except (zipfile.BadZipFile, KeyError, ValueError, EOFError) as exc:
        raise CheckpointError(f"{path}: unreadable checkpoint model ({exc})") from None
    _resume_kwargs(cfg, kwargs, data or {}, path)
    try:
        model = cls.load(path, env=env, **kwargs)
    except (zipfile.BadZipFile, KeyError, ValueError, EOFError) as exc:
        raise CheckpointError(f"{path}: unreadable checkpoint model ({exc})") from None
    loaded = restore_replay_buffer(model, ckpt_dir)
    log.info("resumed %s: model at %d env steps, replay buffer %s", ckpt_dir,
             model.num_timesteps, loaded or "none")
    return model
