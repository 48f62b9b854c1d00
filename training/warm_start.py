"""The local layer's warm start: hint-following episodes in the replay buffer, the hint cloned.

Off-policy RL from scratch spends its first tens of thousands of steps
flailing: a random Δq almost never brings the flange within 2 cm of a goal, so
there is no success to learn from. The observation already carries ``dq_hint``
(the damped-least-squares step toward the waypoint, :mod:`armreflex.sw.observation`),
a competent but obstacle-blind controller. :func:`warm_start` starts every
local-layer model (SAC, its ablations, DDPG) from it the same way;
:class:`HintPolicy` is that controller as an SB3-style policy (the reference
the manifest records beside the learned ones). torch is imported inside the
functions that train.
"""

from __future__ import annotations

import copy
import logging
import math
from typing import Any

import numpy as np
from armreflex.training.export import linear_layers
from armreflex.training.train_config import hint_slice, residual_gain
from tqdm import tqdm

log = logging.getLogger(__name__)


def _prior_actions(obs: np.ndarray, residual: bool) -> np.ndarray:
    """The prior's action in the policy's action space: the hint, or 0 for a residual policy."""
    obs = np.asarray(obs, dtype=np.float64)
    if residual:
        return np.zeros((obs.shape[0], 6))
    return obs[:, hint_slice()]


def _zero_output_layer(model: Any, algo: str) -> None:
    """Zero the actor's mean-output layer: a residual policy then *is* the prior."""
    import torch as th

    layer = model.actor.mu if algo == "sac" else linear_layers(model.actor.mu)[-1]
    with th.no_grad():
        layer.weight.zero_()
        layer.bias.zero_()


def _prefill(model: Any, env: Any, cfg: dict[str, Any], seed: int, n_steps: int,
             progress: bool) -> tuple[int, list[bool]]:
    """Run ``clip(prior + N(0, noise_sigma²))`` for ``n_steps`` env steps into the buffer.

    Returns the env steps taken (a multiple of ``n_envs``) and the episodes' successes.
    """
    residual = residual_gain(cfg) is not None
    sigma = float(cfg["warmstart"].get("noise_sigma", 0.3))
    rng = np.random.default_rng(seed + 7919)
    obs = env.reset()
    buffer = model.replay_buffer
    done_steps, outcomes = 0, []
    bar = tqdm(total=n_steps, unit="step", desc=f"{cfg['run']['name']} warm start",
               dynamic_ncols=True) if progress else None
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
    return done_steps, outcomes


def _clone_hint(model: Any, cfg: dict[str, Any], seed: int) -> float:
    """Fit the actor's mean action to the prior on the buffer's observations; the last loss."""
    import torch as th

    ws = cfg["warmstart"]
    residual = residual_gain(cfg) is not None
    buffer = model.replay_buffer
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
    return bc_loss


def _fit_critics(model: Any, critic_steps: int) -> None:
    """``critic_steps`` SB3 updates, then the actor (and its optimiser) put back as cloned."""
    actor = model.actor
    saved = copy.deepcopy(actor.state_dict())
    saved_opt = copy.deepcopy(actor.optimizer.state_dict())
    model._setup_learn(1, callback=None, reset_num_timesteps=False)
    model.train(gradient_steps=critic_steps, batch_size=model.batch_size)
    actor.load_state_dict(saved)
    actor.optimizer.load_state_dict(saved_opt)
    if hasattr(model, "actor_target"):
        model.actor_target.load_state_dict(saved)


def warm_start(model: Any, env: Any, cfg: dict[str, Any], seed: int,
               progress: bool = False) -> dict[str, Any]:
    """Seed the replay buffer with hint-following episodes and clone the hint into the actor.

    The warm start (see the module docstring):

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
        From :func:`~armreflex.training.train_config.load_config`; ``[warmstart]`` is read.
    seed : int
    progress : bool
        Show a tqdm bar over the prefill steps.

    Returns
    -------
    dict
        What was done (for the manifest); ``prefill_steps`` is the number of
        env steps taken (a multiple of ``n_envs``).
    """
    ws = dict(cfg["warmstart"])
    n_steps = int(ws.get("prefill_steps", 0))
    if n_steps <= 0:
        return {}
    log.info("%s: warm start, %d prefill steps", cfg["run"]["name"], n_steps)
    done_steps, outcomes = _prefill(model, env, cfg, seed, n_steps, progress)
    bc_loss = _clone_hint(model, cfg, seed)
    critic_steps = int(ws.get("critic_steps", 0))
    if critic_steps > 0:
        _fit_critics(model, critic_steps)
    info = {"prefill_steps": done_steps, "noise_sigma": float(ws.get("noise_sigma", 0.3)),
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
