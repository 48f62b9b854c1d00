"""Prioritised replay: eq. 10 sampling frequencies, TD priorities, IS weights, PERSAC."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from armreflex.training.per import (
    PERSAC,
    PERConfigError,
    PrioritizedReplayBuffer,
    SumTree,
    eq10_probabilities,
)
from gymnasium import spaces

OBS = spaces.Box(-1.0, 1.0, (2,), np.float32)
ACT = spaces.Box(-1.0, 1.0, (1,), np.float32)


def _buffer(
    rewards: np.ndarray, size: int | None = None, n_envs: int = 1, **kw
) -> PrioritizedReplayBuffer:
    rewards = np.asarray(rewards, dtype=np.float32).reshape(-1, n_envs)
    buf = PrioritizedReplayBuffer(size or len(rewards) * n_envs, OBS, ACT, device="cpu",
                                  n_envs=n_envs, **kw)
    for t, r in enumerate(rewards):
        obs = np.full((n_envs, 2), t, np.float32)
        buf.add(obs, obs, np.zeros((n_envs, 1), np.float32), r, np.zeros(n_envs),
                [{} for _ in range(n_envs)])
    return buf


def _frequencies(buf: PrioritizedReplayBuffer, n_draws: int, n: int) -> np.ndarray:
    counts = np.zeros(n)
    for _ in range(n_draws // 256):
        s = buf.sample(256)
        np.add.at(counts, s.indices, 1)
    return counts / counts.sum()


def test_eq10_formula_by_hand() -> None:
    # R = (−1, 0, 3), min R = −1, ε = 0: (0, 1, 4)^0.6 = (0, 1, 2.29740)
    p = eq10_probabilities(np.array([-1.0, 0.0, 3.0]), alpha=0.6, eps=0.0)
    np.testing.assert_allclose(p, np.array([0.0, 1.0, 4.0**0.6]) / (1.0 + 4.0**0.6), atol=1e-12)
    # equal rewards: uniform, thanks to ε
    np.testing.assert_allclose(eq10_probabilities(np.full(4, 2.0)), 0.25)
    # ε keeps the minimum sampleable
    assert eq10_probabilities(np.array([-1.0, 0.0, 3.0]))[0] > 0.0


def test_reward_mode_frequencies_match_eq10() -> None:
    np.random.seed(0)
    rewards = np.array([-2.0, -1.0, -0.5, 0.0, 0.5, 1.0, 3.0, 5.0], dtype=np.float32)
    buf = _buffer(rewards)
    expected = eq10_probabilities(rewards, alpha=0.6, eps=1e-3)
    np.testing.assert_allclose(buf.probabilities(), expected, rtol=1e-6)
    n_draws = 256 * 400
    freq = _frequencies(buf, n_draws, len(rewards))
    sigma = np.sqrt(expected * (1 - expected) / n_draws)
    assert np.all(np.abs(freq - expected) < 5 * sigma + 1e-4)
    # the test can fail: α = 1 or uniform sampling would be far outside the band
    for wrong in (eq10_probabilities(rewards, alpha=1.0), np.full(8, 1 / 8)):
        assert np.any(np.abs(freq - wrong) > 10 * sigma)


def test_reward_mode_tracks_min_over_wraparound_and_envs() -> None:
    # a FIFO of 6 slots × 2 envs; the early −10 rewards get overwritten
    rng = np.random.default_rng(1)
    rewards = rng.normal(size=(10, 2)).astype(np.float32)
    rewards[0] = -10.0
    buf = _buffer(rewards, size=12, n_envs=2)
    buf.sample(4)  # triggers the lazy min refresh
    stored = buf.rewards.reshape(-1)
    np.testing.assert_allclose(buf.probabilities(), eq10_probabilities(stored), rtol=1e-5)
    assert buf._r_min == stored.min() > -10.0


def test_is_weights_reward_mode() -> None:
    np.random.seed(3)
    rewards = np.array([0.0, 1.0, 2.0, 4.0], dtype=np.float32)
    buf = _buffer(rewards)
    p = eq10_probabilities(rewards)
    for beta in (0.4, 1.0):
        buf.beta = beta
        s = buf.sample(64)
        w = s.weights.numpy().reshape(-1)
        np.testing.assert_allclose(w, (p[s.indices] / p.min()) ** -beta, rtol=1e-5)
        assert w.max() <= 1.0 + 1e-6
    buf.set_progress(0.0)
    assert buf.beta == pytest.approx(0.4)
    buf.set_progress(0.5)
    assert buf.beta == pytest.approx(0.7)
    buf.set_progress(1.0)
    assert buf.beta == 1.0


def test_td_mode_priorities_and_weights() -> None:
    np.random.seed(4)
    buf = _buffer(np.zeros(4), mode="td")
    np.testing.assert_allclose(buf.probabilities(), 0.25)  # new ones get max priority (1)
    buf.update_priorities(np.arange(4), np.array([0.0, 1.0, -3.0, 7.0]))
    p = (np.abs([0.0, 1.0, -3.0, 7.0]) + 1e-6) ** 0.6
    np.testing.assert_allclose(buf.probabilities(), p / p.sum(), rtol=1e-9)
    assert buf.max_priority == pytest.approx(7.0 + 1e-6)
    freq = _frequencies(buf, 256 * 200, 4)
    np.testing.assert_allclose(freq, p / p.sum(), atol=0.01)
    buf.beta = 1.0
    s = buf.sample(32)
    w = s.weights.numpy().reshape(-1)
    np.testing.assert_allclose(w, (p[s.indices] / p.min()) ** -1.0, rtol=1e-5)
    # a new transition gets the max priority seen
    obs = np.zeros((1, 2), np.float32)
    buf2 = _buffer(np.zeros(4), size=8, mode="td")
    buf2.update_priorities(np.arange(4), np.array([0.0, 1.0, -3.0, 7.0]))
    buf2.add(obs, obs, np.zeros((1, 1), np.float32), np.zeros(1), np.zeros(1), [{}])
    assert buf2.tree.get(np.array([4]))[0] == pytest.approx((7.0 + 1e-6) ** 0.6)
    with pytest.raises(PERConfigError, match="only for mode='td'"):
        _buffer(np.zeros(2)).update_priorities(np.arange(2), np.zeros(2))


def test_sum_tree_matches_numpy() -> None:
    rng = np.random.default_rng(5)
    tree = SumTree(1000)
    vals = rng.random(1000)
    tree.rebuild(vals[:700])
    assert tree.total == pytest.approx(vals[:700].sum())
    tree.update(np.array([3, 999, 3]), np.array([5.0, 2.0, 0.5]))
    ref = np.concatenate([vals[:700], np.zeros(300)])
    ref[3], ref[999] = 0.5, 2.0
    assert tree.total == pytest.approx(ref.sum())
    assert tree.min == pytest.approx(ref[ref > 0].min())
    masses = rng.random(500) * tree.total
    np.testing.assert_array_equal(tree.find(masses), np.searchsorted(np.cumsum(ref), masses,
                                                                      side="right"))


def test_bad_config() -> None:
    with pytest.raises(PERConfigError, match="mode"):
        PrioritizedReplayBuffer(10, OBS, ACT, mode="rank")
    with pytest.raises(PERConfigError, match="empty"):
        PrioritizedReplayBuffer(10, OBS, ACT, device="cpu").sample(4)


@pytest.mark.parametrize("mode", ["reward", "td"])
def test_persac_smoke_pendulum(mode: str) -> None:
    env = gym.make("Pendulum-v1")
    model = PERSAC("MlpPolicy", env, learning_starts=50, batch_size=32, buffer_size=1000,
                   policy_kwargs={"net_arch": [32, 32]}, replay_buffer_kwargs={"mode": mode},
                   seed=0, device="cpu")
    model.learn(total_timesteps=200)
    buf = model.replay_buffer
    assert isinstance(buf, PrioritizedReplayBuffer)
    assert buf.n_filled() == 200
    assert model._n_updates == 150
    assert buf.beta > 0.9  # annealed towards 1 by the end of the run
    if mode == "td":
        assert not np.allclose(buf.probabilities(), 1 / 200)  # TD priorities were written back
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert np.all(np.isfinite(action))
