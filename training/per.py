"""Prioritised experience replay for SAC: the paper's eq. 10 and TD-error PER.

Two priority modes share one SB3 replay buffer, :class:`PrioritizedReplayBuffer`:

``mode="reward"`` — the paper's eq. 10, reward-based priorities::

    P(i) = (R_i − min R + ε)^α / Σ_k (R_k − min R + ε)^α,   α = 0.6

  ``min R`` is taken over the transitions currently in the buffer. As printed
  (ε = 0) the lowest-reward transition would never be replayed, and with all
  rewards equal the ratio is 0/0. The small ε (``reward_eps``, default 1e-3
  in reward units) keeps every stored transition sampleable: with rewards of
  order 1 the minimum-reward transition is drawn (1e-3)^0.6 ≈ 1.6 % as often
  as one a unit above it, and equal rewards give uniform sampling.

``mode="td"`` — proportional TD-error PER (Schaul et al. 2016)::

    P(i) = p_i^α / Σ_k p_k^α,   p_i = |δ_i| + ε_td,   α = 0.6

  New transitions get the largest priority seen so far, so each is replayed
  at least once soon; :meth:`PrioritizedReplayBuffer.update_priorities` sets
  ``|δ|`` after each gradient step. δ is the mean over SAC's twin critics of
  ``Q_j(s, a) − y``.

Importance-sampling (IS) weights, both modes::

    w_i = (N · P(i))^−β / max_k (N · P(k))^−β = (P(i) / min_k P(k))^−β

  normalised by the largest weight over the *whole buffer* (the transition
  with the smallest P), so w ∈ (0, 1] and a batch's weights are comparable
  across batches. β is annealed linearly from ``beta_start`` = 0.4 to 1 over
  the training run (:meth:`PrioritizedReplayBuffer.set_progress`, called by
  :class:`PERSAC`). The paper does not say whether eq. 10 is corrected; we
  apply the IS weights in reward mode too, by default, because eq. 10 biases
  the data distribution exactly as TD-PER does, and without the correction
  the critic would learn the Q of a reward-skewed state distribution, not
  the policy's. ``importance_weights=False`` gives the uncorrected variant.

Implementation: a sum tree (plus a min tree for the IS normaliser) over
``buffer_size × n_envs`` leaves in numpy arrays; adding, updating and
stratified batch sampling are vectorised, O(B log N) per batch. In reward
mode ``min R`` changes rarely (a new record low, or the overwriting of the
current minimum); only then are all leaves recomputed, in one vectorised
O(N) pass.

:class:`PERSAC` is SB3's ``SAC`` with a ``train()`` copied from SB3 2.9
``SAC.train`` (its entropy, critic and actor steps in one method each) and
three changes, each marked ``# PER:`` — the critic loss is
the IS-weighted mean squared TD error, TD priorities are written back, and
β is annealed. The actor and entropy losses are unchanged (unweighted), as
in Schaul et al., where only the value update is corrected; one change marked
``# PRIOR:`` adds the optional behaviour-cloning term (``prior_alpha``) toward
a prior action the caller locates in the observation (``prior_slice``; this
module knows nothing of the observation layout). pyproject pins SB3 to the
followed minor version (:data:`SB3_FOLLOWED_VERSION`), and
tests/test_sb3_train_loop.py fails when the installed ``SAC.train`` is no
longer the one copied, and checks that with uniform priorities, unit IS
weights and ``prior_alpha = 0`` a PERSAC step equals SAC's bit for bit.
"""

from __future__ import annotations

import ast
import hashlib
import inspect
import logging
import textwrap
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.utils import polyak_update
from stable_baselines3.common.vec_env import VecNormalize
from torch.nn import functional as fn

log = logging.getLogger(__name__)

#: The SB3 minor version whose ``SAC.train`` :meth:`PERSAC.train` follows
#: (pyproject pins ``stable-baselines3`` to it), and the fingerprint
#: (:func:`source_fingerprint`) of that ``SAC.train``. A test fails when the
#: installed SB3's loop differs: re-read PERSAC.train against the new code,
#: port the change, then record the new fingerprint and version here.
SB3_FOLLOWED_VERSION = "2.9"
SB3_SAC_TRAIN_FINGERPRINT = "950ffefd5b1d209e5013d8d2e9ddec743877b28848265c5b1b3c4a41c2eca27e"

ALPHA = 0.6
BETA_START = 0.4
REWARD_EPS = 1e-3
TD_EPS = 1e-6
PER_MODES = ("reward", "td")


class PERConfigError(ValueError):
    """A prioritised-replay setting is invalid."""


def source_fingerprint(func: Callable[..., Any]) -> str:
    """SHA-256 of a function's syntax tree, blind to comments, layout and docstring.

    Parameters
    ----------
    func : callable
        A function defined in Python source (e.g. ``stable_baselines3.SAC.train``).

    Returns
    -------
    str
        Hex digest of ``ast.dump`` of the function without its name, its
        docstring and line numbers, so only a change of the code changes it.
    """
    tree = ast.parse(textwrap.dedent(inspect.getsource(func)))
    node = tree.body[0]
    body = getattr(node, "body", [])
    if (body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant)
            and isinstance(body[0].value.value, str)):
        node.body = body[1:]  # type: ignore[attr-defined]
    if hasattr(node, "name"):
        node.name = "_"  # type: ignore[attr-defined]
    return hashlib.sha256(ast.dump(node, include_attributes=False).encode()).hexdigest()


def eq10_probabilities(
    rewards: np.ndarray, alpha: float = ALPHA, eps: float = REWARD_EPS
) -> np.ndarray:
    """The paper's eq. 10 sampling probabilities (with the ε of the module doc).

    Parameters
    ----------
    rewards : ndarray, shape (N,)
        Rewards of the stored transitions.
    alpha : float
        Priority exponent α.
    eps : float
        ε added to ``R_i − min R``.

    Returns
    -------
    ndarray, shape (N,), summing to 1.
    """
    r = np.asarray(rewards, dtype=np.float64).reshape(-1)
    p = (r - r.min() + eps) ** alpha
    return p / p.sum()


class SumTree:
    """Sum and min segment trees over ``capacity`` non-negative leaves.

    Empty leaves hold 0 in the sum tree and +inf in the min tree, so
    :attr:`min` is the smallest priority among the filled leaves.

    Parameters
    ----------
    capacity : int
        Number of leaves.
    """

    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise PERConfigError(f"SumTree capacity={capacity}: must be >= 1")
        self.capacity = capacity
        self._size = 1 << max(0, int(np.ceil(np.log2(capacity))))
        self._sum = np.zeros(2 * self._size, dtype=np.float64)
        self._min = np.full(2 * self._size, np.inf, dtype=np.float64)

    @property
    def total(self) -> float:
        """Sum of all leaves."""
        return float(self._sum[1])

    @property
    def min(self) -> float:
        """Smallest filled leaf (+inf when empty)."""
        return float(self._min[1])

    def get(self, idx: np.ndarray) -> np.ndarray:
        """Leaf values at ``idx``."""
        return self._sum[np.asarray(idx) + self._size]

    def update(self, idx: np.ndarray, values: np.ndarray) -> None:
        """Set leaves ``idx`` to ``values`` (duplicates: the last one wins)."""
        pos = np.asarray(idx, dtype=np.int64).reshape(-1) + self._size
        vals = np.asarray(values, dtype=np.float64).reshape(-1)
        if pos.size == 1:  # scalar path: one add per env step, ~5x faster than fancy indexing
            self._update_one(int(pos[0]), float(vals[0]))
            return
        self._sum[pos] = vals
        self._min[pos] = vals
        # All leaves share one depth, so every level is one vectorised step;
        # duplicate parents are recomputed to the same value, so no np.unique.
        pos //= 2
        while pos.size and pos[0] >= 1:
            left = 2 * pos
            self._sum[pos] = self._sum[left] + self._sum[left + 1]
            self._min[pos] = np.minimum(self._min[left], self._min[left + 1])
            pos //= 2

    def _update_one(self, pos: int, value: float) -> None:
        s, m = self._sum, self._min
        s[pos] = value
        m[pos] = value
        pos //= 2
        while pos >= 1:
            left = 2 * pos
            s[pos] = s[left] + s[left + 1]
            m[pos] = min(m[left], m[left + 1])
            pos //= 2

    def rebuild(self, values: np.ndarray) -> None:
        """Set leaves ``0..len(values)-1`` to ``values``, clear the rest, rebuild."""
        n = len(values)
        self._sum[self._size :] = 0.0
        self._min[self._size :] = np.inf
        self._sum[self._size : self._size + n] = values
        self._min[self._size : self._size + n] = values
        lo = self._size // 2
        hi = self._size
        while lo >= 1:
            self._sum[lo:hi] = self._sum[2 * lo : 2 * hi : 2] + self._sum[2 * lo + 1 : 2 * hi : 2]
            self._min[lo:hi] = np.minimum(
                self._min[2 * lo : 2 * hi : 2], self._min[2 * lo + 1 : 2 * hi : 2]
            )
            hi, lo = lo, lo // 2

    def find(self, mass: np.ndarray) -> np.ndarray:
        """Leaf index whose prefix-sum interval contains each ``mass`` value."""
        u = np.asarray(mass, dtype=np.float64).copy()
        node = np.ones(u.shape, dtype=np.int64)
        while node[0] < self._size:
            left = 2 * node
            left_sum = self._sum[left]
            right = u >= left_sum
            u = np.where(right, u - left_sum, u)
            node = left + right
        return node - self._size

    def sample(self, batch_size: int) -> np.ndarray:
        """Stratified proportional sample of ``batch_size`` leaf indices (uses ``np.random``)."""
        total = self.total
        if not total > 0.0:
            raise PERConfigError("SumTree.sample: all priorities are zero")
        seg = total / batch_size
        mass = (np.arange(batch_size) + np.random.random_sample(batch_size)) * seg
        idx = self.find(np.minimum(mass, np.nextafter(total, 0.0)))
        for _ in range(16):  # float round-off can land on an empty leaf at a boundary
            bad = self.get(idx) <= 0.0
            if not bad.any():
                break
            idx[bad] = self.find(np.random.random_sample(int(bad.sum())) * total)
        return idx


class PrioritizedReplayBufferSamples(NamedTuple):
    """SB3's ``ReplayBufferSamples`` fields plus IS ``weights`` (B, 1) and flat ``indices``."""

    observations: th.Tensor
    actions: th.Tensor
    next_observations: th.Tensor
    dones: th.Tensor
    rewards: th.Tensor
    discounts: th.Tensor | None
    weights: th.Tensor
    indices: np.ndarray


class PrioritizedReplayBuffer(ReplayBuffer):
    """SB3 replay buffer with eq.-10 (``mode="reward"``) or TD-error priorities.

    Parameters
    ----------
    buffer_size, observation_space, action_space, device, n_envs,
    optimize_memory_usage, handle_timeout_termination
        As SB3's ``ReplayBuffer`` (``optimize_memory_usage`` is not supported).
    mode : {"reward", "td"}
        Priority definition (module docstring).
    alpha : float
        Priority exponent α (paper: 0.6).
    beta_start : float
        Initial IS exponent β, annealed to 1 by :meth:`set_progress`.
    reward_eps : float
        ε of eq. 10 (reward mode).
    td_eps : float
        ε added to ``|δ|`` (TD mode).
    importance_weights : bool
        Return IS weights (else all ones).
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        mode: str = "reward",
        alpha: float = ALPHA,
        beta_start: float = BETA_START,
        reward_eps: float = REWARD_EPS,
        td_eps: float = TD_EPS,
        importance_weights: bool = True,
    ) -> None:
        if mode not in PER_MODES:
            raise PERConfigError(f"per mode={mode!r}: expected one of {list(PER_MODES)}")
        if optimize_memory_usage:
            raise PERConfigError("per: optimize_memory_usage=True is not supported")
        if not alpha >= 0.0 or not 0.0 <= beta_start <= 1.0:
            raise PERConfigError(f"per alpha={alpha}, beta_start={beta_start}: need α≥0, 0≤β≤1")
        if not reward_eps > 0.0 or not td_eps > 0.0:
            raise PERConfigError(f"per reward_eps={reward_eps}, td_eps={td_eps}: must be > 0")
        super().__init__(
            buffer_size, observation_space, action_space, device=device, n_envs=n_envs,
            optimize_memory_usage=False, handle_timeout_termination=handle_timeout_termination,
        )
        self.mode = mode
        self.alpha = float(alpha)
        self.beta_start = float(beta_start)
        self.beta = float(beta_start)
        self.reward_eps = float(reward_eps)
        self.td_eps = float(td_eps)
        self.importance_weights = bool(importance_weights)
        self.tree = SumTree(self.buffer_size * self.n_envs)
        self.max_priority = 1.0
        self._r_min = np.inf
        self._min_dirty = False

    # -- bookkeeping --------------------------------------------------------
    def n_filled(self) -> int:
        """Number of stored transitions (over all envs)."""
        return (self.buffer_size if self.full else self.pos) * self.n_envs

    def set_progress(self, fraction_done: float) -> None:
        """Anneal β linearly: ``beta_start`` at 0, 1.0 at ``fraction_done`` = 1."""
        f = float(np.clip(fraction_done, 0.0, 1.0))
        self.beta = self.beta_start + (1.0 - self.beta_start) * f

    def _reward_leaves(self, rewards: np.ndarray) -> np.ndarray:
        return (rewards.astype(np.float64) - self._r_min + self.reward_eps) ** self.alpha

    def _rebuild_reward_tree(self) -> None:
        r = self.rewards.reshape(-1)[: self.n_filled()]
        self._r_min = float(r.min())
        self.tree.rebuild(self._reward_leaves(r))

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """Store one step of every env and give it its priority."""
        pos = self.pos
        if self.mode == "reward" and self.full:
            if np.any(self.rewards[pos] <= self._r_min):
                self._min_dirty = True  # the minimum may be overwritten
        super().add(obs, next_obs, action, reward, done, infos)
        flat = pos * self.n_envs + np.arange(self.n_envs)
        if self.mode == "td":
            self.tree.update(flat, np.full(self.n_envs, self.max_priority**self.alpha))
            return
        new_r = self.rewards[pos]
        if float(new_r.min()) < self._r_min:
            self._rebuild_reward_tree()
            self._min_dirty = False
        else:
            self.tree.update(flat, self._reward_leaves(new_r))

    def update_priorities(self, indices: np.ndarray, td_errors: np.ndarray) -> None:
        """TD mode: set ``p = |δ| + ε_td`` for the sampled flat ``indices``.

        Raises
        ------
        PERConfigError
            In reward mode (its priorities come from the rewards).
        """
        if self.mode != "td":
            raise PERConfigError("per: update_priorities is only for mode='td'")
        p = np.abs(np.asarray(td_errors, dtype=np.float64).reshape(-1)) + self.td_eps
        if not np.all(np.isfinite(p)):
            raise PERConfigError("per: non-finite TD error")
        self.max_priority = max(self.max_priority, float(p.max()))
        self.tree.update(np.asarray(indices).reshape(-1), p**self.alpha)

    def probabilities(self) -> np.ndarray:
        """Sampling probability of every stored transition, flat order (pos, env)."""
        n = self.n_filled()
        return self.tree.get(np.arange(n)) / self.tree.total

    # -- sampling -----------------------------------------------------------
    def sample(  # type: ignore[override]
        self, batch_size: int, env: VecNormalize | None = None
    ) -> PrioritizedReplayBufferSamples:
        """Draw a prioritised batch with IS weights (see the module docstring)."""
        n = self.n_filled()
        if n == 0:
            raise PERConfigError("per: sample from an empty buffer")
        if self.mode == "reward" and self._min_dirty:
            r_min = float(self.rewards.reshape(-1)[:n].min())
            if r_min != self._r_min:
                self._rebuild_reward_tree()
            self._min_dirty = False
        flat = self.tree.sample(batch_size)
        if self.importance_weights:
            p = self.tree.get(flat)
            weights = (p / self.tree.min) ** (-self.beta)
        else:
            weights = np.ones(batch_size)
        return self._get_prioritized(flat, weights.astype(np.float32), env)

    def _get_prioritized(
        self, flat: np.ndarray, weights: np.ndarray, env: VecNormalize | None
    ) -> PrioritizedReplayBufferSamples:
        batch_inds, env_inds = np.divmod(flat, self.n_envs)
        dones = self.dones[batch_inds, env_inds] * (1 - self.timeouts[batch_inds, env_inds])
        data = (
            self._normalize_obs(self.observations[batch_inds, env_inds, :], env),
            self.actions[batch_inds, env_inds, :],
            self._normalize_obs(self.next_observations[batch_inds, env_inds, :], env),
            dones.reshape(-1, 1),
            self._normalize_reward(self.rewards[batch_inds, env_inds].reshape(-1, 1), env),
        )
        obs, act, next_obs, dn, rew = (self.to_torch(x) for x in data)
        return PrioritizedReplayBufferSamples(
            obs, act, next_obs, dn, rew, None, self.to_torch(weights.reshape(-1, 1)), flat
        )


def check_prior_args(owner: str, prior_alpha: Any, prior_slice: Any, prior_zero: bool) -> None:
    """Refuse a bad behaviour-cloning setting with one line naming it.

    Parameters
    ----------
    owner : str
        The learner's name, for the message.
    prior_alpha, prior_slice, prior_zero
        As :class:`PERSAC` (and :class:`armreflex.training.ddpg_bc.BCDDPG`) take them.

    Raises
    ------
    PERConfigError
    """
    if not (isinstance(prior_alpha, int | float) and prior_alpha >= 0):
        raise PERConfigError(f"{owner}: prior_alpha={prior_alpha!r} must be a number >= 0")
    if prior_slice is not None and not isinstance(prior_slice, slice):
        raise PERConfigError(f"{owner}: prior_slice={prior_slice!r} must be a slice")
    if prior_alpha > 0 and prior_slice is None and not prior_zero:
        raise PERConfigError(f"{owner}: prior_alpha={prior_alpha} needs a prior_slice")


def check_prior_slice(owner: str, model: Any) -> None:
    """Refuse a ``prior_slice`` whose width is not the action's, once the spaces are known.

    Parameters
    ----------
    owner : str
        The learner's name, for the message.
    model
        The learner (``prior_alpha``, ``prior_slice``, ``prior_zero`` and its spaces).

    Raises
    ------
    PERConfigError
    """
    if model.prior_alpha <= 0 or model.prior_zero:
        return
    if model.prior_slice is None:
        raise PERConfigError(f"{owner}: prior_alpha={model.prior_alpha} needs a prior_slice")
    obs_dim = int(np.prod(model.observation_space.shape))
    width = len(range(obs_dim)[model.prior_slice])
    act_dim = int(np.prod(model.action_space.shape))
    if width != act_dim:
        raise PERConfigError(f"{owner}: prior_slice={model.prior_slice} selects {width} of "
                             f"{obs_dim} observation entries; the action has {act_dim}")


def bc_regularised(actor_loss: th.Tensor, q_pi: th.Tensor, actions_pi: th.Tensor,
                   observations: th.Tensor, prior_alpha: float, prior_slice: slice | None,
                   prior_zero: bool) -> th.Tensor:
    """The TD3+BC actor loss ``λ·actor_loss + ‖a_π − a_prior‖²``, ``λ = α / mean|Q|``.

    The behaviour-cloning regulariser of Fujimoto & Gu (2021), shared by
    :class:`PERSAC` and :class:`armreflex.training.ddpg_bc.BCDDPG`.

    Parameters
    ----------
    actor_loss : Tensor
        The learner's own actor loss.
    q_pi : Tensor
        Q of the policy's actions (its mean magnitude sets λ).
    actions_pi : Tensor
        The policy's actions, in the unit action box.
    observations : Tensor
        The batch's observations (the prior action sits at ``prior_slice``).
    prior_alpha : float
        α (> 0).
    prior_slice : slice or None
        Where the prior action sits in the observation.
    prior_zero : bool
        The prior action is 0 (a residual policy).

    Returns
    -------
    Tensor
    """
    if prior_zero:
        prior = th.zeros_like(actions_pi)
    else:
        prior = observations[:, prior_slice].clamp(-1.0, 1.0)
    lam = prior_alpha / q_pi.abs().mean().detach().clamp_min(1e-6)
    return lam * actor_loss + fn.mse_loss(actions_pi, prior)


@dataclass
class _TrainStats:
    """What one :meth:`PERSAC.train` call logs: per-gradient-step values."""

    ent_coef_losses: list[float] = field(default_factory=list)
    ent_coefs: list[float] = field(default_factory=list)
    actor_losses: list[float] = field(default_factory=list)
    critic_losses: list[float] = field(default_factory=list)
    mean_weights: list[float] = field(default_factory=list)


class PERSAC(SAC):
    """SAC with prioritised replay (SB3 has none).

    Takes SAC's arguments. Without ``replay_buffer_class`` it uses
    :class:`PrioritizedReplayBuffer` (eq. 10 by default; pass
    ``replay_buffer_kwargs={"mode": "td"}`` for TD-PER). ``train()`` is SB3
    2.9's ``SAC.train`` with the changes marked ``# PER:`` and one marked
    ``# PRIOR:``.

    Parameters
    ----------
    prior_alpha : float
        0 (default): plain SAC actor loss. > 0: the actor loss becomes
        ``λ·L_SAC + ‖a_π − a_prior‖²`` with ``λ = prior_alpha / mean|Q|``,
        the behaviour-cloning regulariser of TD3+BC (Fujimoto & Gu 2021,
        α = 2.5 there) applied to SAC, where ``a_prior`` is
        ``observation[prior_slice]``. It keeps the fine-tuned actor near the
        prior it was warm-started on, except where the critic clearly prefers
        a deviation; without it, short SAC runs on this CPU drifted from the
        prior into self and table collisions.
    prior_slice : slice, optional
        Where the prior action sits in the observation, already in the unit
        action box (the learner passes the observation layout's ``dq_hint``
        slice, the APF step). Required when ``prior_alpha > 0`` unless
        ``prior_zero``; its width must be the action dimension.
    prior_zero : bool
        The prior action is 0: a residual policy, whose env adds the prior
        step itself (``action_mode = "residual"``); the regulariser then
        pulls the residual toward none.
    """

    def __init__(self, *args: Any, prior_alpha: float = 0.0, prior_slice: slice | None = None,
                 prior_zero: bool = False, **kwargs: Any) -> None:
        check_prior_args("PERSAC", prior_alpha, prior_slice, prior_zero)
        self.prior_alpha = float(prior_alpha)
        self.prior_slice = prior_slice
        self.prior_zero = bool(prior_zero)
        if kwargs.get("replay_buffer_class") is None:
            kwargs["replay_buffer_class"] = PrioritizedReplayBuffer
        if not issubclass(kwargs["replay_buffer_class"], PrioritizedReplayBuffer):
            raise PERConfigError("PERSAC: replay_buffer_class must be a PrioritizedReplayBuffer")
        super().__init__(*args, **kwargs)
        if kwargs.get("_init_setup_model", True):
            self._check_prior_slice()

    def _check_prior_slice(self) -> None:
        check_prior_slice("PERSAC", self)

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        """SAC's update with IS-weighted critic loss and TD-priority write-back.

        SB3 2.9's ``SAC.train`` loop, its steps in :meth:`_entropy_step`,
        :meth:`_critic_step` and :meth:`_actor_step` (in SB3's order), its
        logging in :meth:`_record_train`.
        """
        buffer = self.replay_buffer
        assert isinstance(buffer, PrioritizedReplayBuffer)
        self._check_prior_slice()  # a loaded model gets prior_slice from load(..., prior_slice=)
        # PER: anneal β from beta_start to 1 over the run.
        buffer.set_progress(1.0 - self._current_progress_remaining)
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers += [self.ent_coef_optimizer]
        self._update_learning_rate(optimizers)

        stats = _TrainStats()
        for gradient_step in range(gradient_steps):
            replay_data = buffer.sample(batch_size, env=self._vec_normalize_env)
            discounts = replay_data.discounts if replay_data.discounts is not None else self.gamma

            if self.use_sde:
                self.actor.reset_noise()

            actions_pi, log_prob = self.actor.action_log_prob(replay_data.observations)
            log_prob = log_prob.reshape(-1, 1)

            ent_coef = self._entropy_step(log_prob, stats)
            self._critic_step(buffer, replay_data, ent_coef, discounts, stats)
            self._actor_step(replay_data, actions_pi, log_prob, ent_coef, stats)

            if gradient_step % self.target_update_interval == 0:
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
                polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)

        self._n_updates += gradient_steps
        self._record_train(buffer, stats)

    def _entropy_step(self, log_prob: th.Tensor, stats: _TrainStats) -> th.Tensor:
        """The entropy coefficient of this step, after its own update when it is learnt.

        Parameters
        ----------
        log_prob : Tensor (B, 1)
            Log-probabilities of the policy's actions on the batch.
        stats : _TrainStats
            Gets the entropy loss (when learnt) and the coefficient.

        Returns
        -------
        Tensor
            The coefficient used by the critic and actor losses of this step.
        """
        ent_coef_loss = None
        if self.ent_coef_optimizer is not None and self.log_ent_coef is not None:
            ent_coef = th.exp(self.log_ent_coef.detach())
            assert isinstance(self.target_entropy, float)
            ent_target = (log_prob + self.target_entropy).detach()
            ent_coef_loss = -(self.log_ent_coef * ent_target).mean()
            stats.ent_coef_losses.append(ent_coef_loss.item())
        else:
            ent_coef = self.ent_coef_tensor
        stats.ent_coefs.append(ent_coef.item())

        if ent_coef_loss is not None and self.ent_coef_optimizer is not None:
            self.ent_coef_optimizer.zero_grad()
            ent_coef_loss.backward()
            self.ent_coef_optimizer.step()
        return ent_coef

    def _critic_step(self, buffer: PrioritizedReplayBuffer,
                     replay_data: PrioritizedReplayBufferSamples, ent_coef: th.Tensor,
                     discounts: th.Tensor | float, stats: _TrainStats) -> None:
        """One critic update on the IS-weighted TD error; TD priorities written back.

        Parameters
        ----------
        buffer : PrioritizedReplayBuffer
            The replay buffer (its mode says whether priorities are TD errors).
        replay_data : PrioritizedReplayBufferSamples
            The batch, with its IS weights and flat indices.
        ent_coef : Tensor
            The entropy coefficient of this step.
        discounts : Tensor or float
            The batch's discounts (SB3's n-step buffers) or γ.
        stats : _TrainStats
            Gets the critic loss and the batch's mean IS weight.
        """
        with th.no_grad():
            next_obs = replay_data.next_observations
            next_actions, next_log_prob = self.actor.action_log_prob(next_obs)
            next_q_values = th.cat(self.critic_target(next_obs, next_actions), dim=1)
            next_q_values, _ = th.min(next_q_values, dim=1, keepdim=True)
            next_q_values = next_q_values - ent_coef * next_log_prob.reshape(-1, 1)
            not_done = 1 - replay_data.dones
            target_q_values = replay_data.rewards + not_done * discounts * next_q_values

        current_q_values = self.critic(replay_data.observations, replay_data.actions)

        # PER: IS-weighted mean squared TD error, mean(w·(q − y)²), written as the MSE
        # of √w·q against √w·y: with all weights 1 it is SB3's loss bit for bit.
        weights = replay_data.weights
        root_w = weights.sqrt()
        critic_loss = 0.5 * sum(
            fn.mse_loss(root_w * current_q, root_w * target_q_values)
            for current_q in current_q_values
        )
        assert isinstance(critic_loss, th.Tensor)
        stats.critic_losses.append(critic_loss.item())
        stats.mean_weights.append(weights.mean().item())

        self.critic.optimizer.zero_grad()
        critic_loss.backward()
        self.critic.optimizer.step()

        # PER: write |δ| (mean over the twin critics) back as priorities.
        if buffer.mode == "td":
            with th.no_grad():
                td = th.stack([(q - target_q_values).abs() for q in current_q_values]).mean(0)
            buffer.update_priorities(replay_data.indices, td.cpu().numpy().reshape(-1))

    def _actor_step(self, replay_data: PrioritizedReplayBufferSamples, actions_pi: th.Tensor,
                    log_prob: th.Tensor, ent_coef: th.Tensor, stats: _TrainStats) -> None:
        """One actor update (SAC's loss, plus the behaviour-cloning term when ``prior_alpha``).

        Parameters
        ----------
        replay_data : PrioritizedReplayBufferSamples
            The batch.
        actions_pi, log_prob : Tensor
            The policy's actions on the batch and their log-probabilities (B, 1).
        ent_coef : Tensor
            The entropy coefficient of this step.
        stats : _TrainStats
            Gets the actor loss.
        """
        q_values_pi = th.cat(self.critic(replay_data.observations, actions_pi), dim=1)
        min_qf_pi, _ = th.min(q_values_pi, dim=1, keepdim=True)
        actor_loss = (ent_coef * log_prob - min_qf_pi).mean()
        # PRIOR: SAC+BC regulariser toward the prior action in the observation.
        if self.prior_alpha > 0:
            actor_loss = bc_regularised(actor_loss, min_qf_pi, actions_pi,
                                        replay_data.observations, self.prior_alpha,
                                        self.prior_slice, self.prior_zero)
        stats.actor_losses.append(actor_loss.item())

        self.actor.optimizer.zero_grad()
        actor_loss.backward()
        self.actor.optimizer.step()

    def _record_train(self, buffer: PrioritizedReplayBuffer, stats: _TrainStats) -> None:
        """Log a :meth:`train` call's means, as SB3 does, plus β and the mean IS weight."""
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/ent_coef", np.mean(stats.ent_coefs))
        self.logger.record("train/actor_loss", np.mean(stats.actor_losses))
        self.logger.record("train/critic_loss", np.mean(stats.critic_losses))
        self.logger.record("train/per_beta", buffer.beta)
        self.logger.record("train/per_is_weight_mean", np.mean(stats.mean_weights))
        if len(stats.ent_coef_losses) > 0:
            self.logger.record("train/ent_coef_loss", np.mean(stats.ent_coef_losses))
