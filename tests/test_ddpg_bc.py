"""BCDDPG: DDPG's update bit for bit without the regulariser, pulled to the prior with it."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import stable_baselines3
import torch as th
from armreflex.training.ddpg_bc import BCDDPG, SB3_TD3_TRAIN_FINGERPRINT
from armreflex.training.per import SB3_FOLLOWED_VERSION, source_fingerprint
from stable_baselines3 import DDPG, TD3


def test_installed_td3_train_is_the_one_bcddpg_follows() -> None:
    installed = source_fingerprint(TD3.train)
    assert installed == SB3_TD3_TRAIN_FINGERPRINT, (
        f"stable-baselines3 {stable_baselines3.__version__}: TD3.train changed (fingerprint "
        f"{installed}). Re-read armreflex.training.ddpg_bc.BCDDPG.train against it, port the "
        "change, then set SB3_TD3_TRAIN_FINGERPRINT in training/ddpg_bc.py")
    assert ".".join(stable_baselines3.__version__.split(".")[:2]) == SB3_FOLLOWED_VERSION


def _learn(cls: type, **kwargs) -> DDPG:
    model = cls("MlpPolicy", gym.make("Pendulum-v1"), seed=3, learning_starts=50, batch_size=32,
                policy_kwargs={"net_arch": [16, 16]}, verbose=0, **kwargs)
    model.learn(300)
    return model


def _actions(model: DDPG) -> np.ndarray:
    obs = np.random.default_rng(0).uniform(-1, 1, (64, 3)).astype(np.float32)
    return model.predict(obs, deterministic=True)[0]


def test_without_the_regulariser_it_is_ddpg_bit_for_bit() -> None:
    th.manual_seed(0)
    a = _learn(DDPG)
    th.manual_seed(0)
    b = _learn(BCDDPG)
    for pa, pb in zip(a.actor.parameters(), b.actor.parameters(), strict=True):
        assert th.equal(pa, pb)
    np.testing.assert_array_equal(_actions(a), _actions(b))


def test_the_regulariser_pulls_a_residual_toward_zero() -> None:
    plain = np.abs(_actions(_learn(BCDDPG))).mean()
    pulled = np.abs(_actions(_learn(BCDDPG, prior_alpha=0.01, prior_zero=True))).mean()
    assert pulled < 0.5 * plain, (pulled, plain)


def test_a_regulariser_without_a_prior_or_with_a_wrong_width_is_refused() -> None:
    with pytest.raises(ValueError, match="needs a prior_slice"):
        BCDDPG("MlpPolicy", gym.make("Pendulum-v1"), prior_alpha=1.0)
    # Pendulum: 3 observation entries, 1 action: a 2-wide prior cannot be its action
    with pytest.raises(ValueError, match=r"selects 2 of 3 observation entries; the action has 1"):
        BCDDPG("MlpPolicy", gym.make("Pendulum-v1"), prior_alpha=1.0, prior_slice=slice(0, 2))
    BCDDPG("MlpPolicy", gym.make("Pendulum-v1"), prior_alpha=1.0, prior_slice=slice(2, 3))
