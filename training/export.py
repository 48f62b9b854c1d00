"""Export of a trained SB3 actor to the float policy file of :mod:`armreflex.sw.policy_io`.

:func:`export_policy` writes the deterministic actor's layers (ReLU hidden
layers, a tanh, residual or argmax head) as ``MLPPolicy``'s ``.npz``;
:func:`export_model` does it for a saved model with its run's config, as the
run itself exported it. The quantiser (:mod:`armreflex.training.quantize`)
reads that file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from armreflex.sw.observation import OBS_LAYOUT_VERSION
from armreflex.sw.policy_io import MLPPolicy
from armreflex.training.building import load_model
from armreflex.training.train_config import (
    TrainConfigError,
    decision_hz,
    hint_slice,
    load_config,
    residual_gain,
)


def linear_layers(module: Any) -> list[Any]:
    """The ``nn.Linear`` layers of a torch module, in order."""
    import torch.nn as nn

    return [m for m in module.modules() if isinstance(m, nn.Linear)]


def obs_layout_version(env_kind: str) -> int | None:
    """The observation layout version a policy of ``env_kind`` reads (None: the global layer)."""
    return None if env_kind == "global" else OBS_LAYOUT_VERSION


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
    pol = model.policy
    if algo == "sac":
        layers = [*linear_layers(pol.actor.latent_pi), pol.actor.mu]
        head = "tanh"
    elif algo == "ddpg":
        layers = linear_layers(pol.actor.mu)
        head = "tanh"
    else:
        layers = [*linear_layers(pol.mlp_extractor.policy_net), pol.action_net]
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


def export_with_config(model: Any, cfg: dict[str, Any], path: Path,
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
                          "obs_layout_version": obs_layout_version(run["env"]),
                          "crop": cfg["env"].get("crop", 5) if run["env"] == "global" else None,
                          # the rate the actor was trained at: a planner refuses another
                          **({} if run["env"] == "global" else {"decision_hz": decision_hz(cfg)})},
                         residual=residual_gain(cfg) if gain is None else gain)


def export_model(model_path: str | Path, config_path: str | Path, out: str | Path,
                 gain: float | None = None) -> Path:
    """Export a saved SB3 model (a run's output, checkpoint or milestone zip) to a policy ``.npz``.

    Parameters
    ----------
    model_path : path-like
        An SB3 ``.zip`` written by :func:`~armreflex.training.learners.train`
        (``<name>.zip``, a checkpoint's ``model.zip`` or a milestone ``model_<steps>.zip``).
    config_path : path-like
        The run's training config: it gives the algorithm, the action scale
        and the residual head, as the run itself exported them.
    out : path-like
        The ``.npz`` to write (atomically). Its ``meta.source`` is the config's
        ``[run] name`` + ``.zip``, so ``armreflex quantize`` and the planners
        treat it as that run's actor.
    gain : float, optional
        Residual gain to deploy instead of the config's, in (0,
        ``hw_model.formats.RESIDUAL_GAIN_MAX``] (a residual run's config only): the same
        weights with a scaled correction.

    Returns
    -------
    Path
        ``out``.
    """
    cfg = load_config(config_path)
    if gain is not None and residual_gain(cfg) is None:  # its range: MLPPolicy checks it
        raise TrainConfigError(f"residual gain {gain}: {config_path} trains no residual head")
    model = load_model(model_path, cfg)
    return export_with_config(model, cfg, Path(out), gain)
