"""DDPG with the SAC layer's behaviour-cloning regulariser (TD3+BC), for a fair baseline.

SB3's DDPG has no regulariser; the SAC local layer has one (``prior_alpha``,
:class:`armreflex.training.per.PERSAC`). :class:`BCDDPG` gives DDPG the same
option, so the end-to-end baseline differs from the learned layer only in the
algorithm and the missing hierarchy: the actor loss becomes
``−λ·Q(s, π(s)) + ‖π(s) − a_prior‖²`` with ``λ = prior_alpha / mean|Q|``, the
TD3+BC loss of Fujimoto & Gu (2021). ``train()`` is SB3 2.9's ``TD3.train``
(DDPG is TD3 with one critic, no target-policy noise and no policy delay) with
the one change marked ``# PRIOR:``; with ``prior_alpha = 0`` it is DDPG's update.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from armreflex.training.per import bc_regularised, check_prior_args, check_prior_slice
from stable_baselines3 import DDPG
from stable_baselines3.common.utils import polyak_update
from torch.nn import functional as fn

#: The fingerprint (:func:`armreflex.training.per.source_fingerprint`) of the
#: ``TD3.train`` of SB3 2.9 that :meth:`BCDDPG.train` follows; a test fails when
#: the installed loop differs: port the change, then record the new fingerprint.
SB3_TD3_TRAIN_FINGERPRINT = "660106c000279f6ed0240cd2b690333281c8ee73abc95d68ca89f9e3767e123d"


class BCDDPG(DDPG):
    """DDPG whose actor loss can be regularised toward a prior action.

    Parameters
    ----------
    prior_alpha : float
        0 (default): DDPG's actor loss. > 0: TD3+BC's, see the module docstring.
    prior_slice : slice, optional
        Where the prior action sits in the observation, in the unit action box
        (the APF step ``dq_hint``); needed when ``prior_alpha > 0`` unless
        ``prior_zero``.
    prior_zero : bool
        The prior action is 0: a residual policy, whose env adds the prior step
        itself; the regulariser then pulls the residual toward none.
    """

    def __init__(self, *args: Any, prior_alpha: float = 0.0, prior_slice: slice | None = None,
                 prior_zero: bool = False, **kwargs: Any) -> None:
        check_prior_args("BCDDPG", prior_alpha, prior_slice, prior_zero)
        self.prior_alpha = float(prior_alpha)
        self.prior_slice = prior_slice
        self.prior_zero = bool(prior_zero)
        super().__init__(*args, **kwargs)
        if kwargs.get("_init_setup_model", True):
            check_prior_slice("BCDDPG", self)

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        """TD3's update with the optional behaviour-cloning term in the actor loss."""
        check_prior_slice("BCDDPG", self)  # a loaded model gets prior_slice from load(...)
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])

        actor_losses, critic_losses = [], []
        for _ in range(gradient_steps):
            self._n_updates += 1
            replay_data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            discounts = replay_data.discounts if replay_data.discounts is not None else self.gamma

            with th.no_grad():
                noise = replay_data.actions.clone().data.normal_(0, self.target_policy_noise)
                noise = noise.clamp(-self.target_noise_clip, self.target_noise_clip)
                next_actions = (self.actor_target(replay_data.next_observations)
                                + noise).clamp(-1, 1)
                next_q_values = th.cat(self.critic_target(replay_data.next_observations,
                                                          next_actions), dim=1)
                next_q_values, _ = th.min(next_q_values, dim=1, keepdim=True)
                target_q_values = (replay_data.rewards
                                   + (1 - replay_data.dones) * discounts * next_q_values)

            current_q_values = self.critic(replay_data.observations, replay_data.actions)
            critic_loss = sum(fn.mse_loss(current_q, target_q_values)
                              for current_q in current_q_values)
            assert isinstance(critic_loss, th.Tensor)
            critic_losses.append(critic_loss.item())
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()

            if self._n_updates % self.policy_delay == 0:
                actions_pi = self.actor(replay_data.observations)
                q_pi = self.critic.q1_forward(replay_data.observations, actions_pi)
                actor_loss = -q_pi.mean()
                # PRIOR: TD3+BC regulariser toward the prior action.
                if self.prior_alpha > 0:
                    actor_loss = bc_regularised(actor_loss, q_pi, actions_pi,
                                                replay_data.observations, self.prior_alpha,
                                                self.prior_slice, self.prior_zero)
                actor_losses.append(actor_loss.item())
                self.actor.optimizer.zero_grad()
                actor_loss.backward()
                self.actor.optimizer.step()

                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
                polyak_update(self.actor.parameters(), self.actor_target.parameters(), self.tau)
                polyak_update(self.critic_batch_norm_stats,
                              self.critic_batch_norm_stats_target, 1.0)
                polyak_update(self.actor_batch_norm_stats,
                              self.actor_batch_norm_stats_target, 1.0)

        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        if actor_losses:
            self.logger.record("train/actor_loss", np.mean(actor_losses))
        self.logger.record("train/critic_loss", np.mean(critic_losses))
