"""PERSAC.train follows SB3's SAC.train: the copied loop is the installed one, and with
uniform priorities, unit IS weights and no prior term one gradient step is SAC's, bit for bit."""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest
import stable_baselines3
import torch as th
from armreflex.training.per import (
    PERSAC,
    SB3_FOLLOWED_VERSION,
    SB3_SAC_TRAIN_FINGERPRINT,
    PERConfigError,
    PrioritizedReplayBuffer,
    source_fingerprint,
)
from stable_baselines3 import SAC
from stable_baselines3.common.logger import Logger


def test_installed_sac_train_is_the_one_persac_follows() -> None:
    installed = source_fingerprint(SAC.train)
    assert installed == SB3_SAC_TRAIN_FINGERPRINT, (
        f"stable-baselines3 {stable_baselines3.__version__}: SAC.train changed (fingerprint "
        f"{installed}). Re-read armreflex.training.per.PERSAC.train against the new "
        "SAC.train, port the change, then set SB3_SAC_TRAIN_FINGERPRINT and "
        "SB3_FOLLOWED_VERSION in training/per.py and the pin in pyproject.toml")
    major_minor = ".".join(stable_baselines3.__version__.split(".")[:2])
    assert major_minor == SB3_FOLLOWED_VERSION


def test_fingerprint_sees_code_not_layout() -> None:
    def f(x: int) -> int:
        """Doc."""
        return x + 1  # a comment

    def g(x: int) -> int:
        return (x
                + 1)

    def h(x: int) -> int:
        return x + 2

    assert source_fingerprint(f) == source_fingerprint(g) != source_fingerprint(h)


def _pair(mode: str, rewards: np.ndarray) -> tuple[PERSAC, SAC]:
    """A PERSAC and a plain SAC in the same state, over the same prioritised buffer."""
    env = gym.make("Pendulum-v1")
    kw = {"batch_size": 16, "buffer_size": 64, "policy_kwargs": {"net_arch": [16, 16]},
          "replay_buffer_class": PrioritizedReplayBuffer,
          "replay_buffer_kwargs": {"mode": mode}, "seed": 0, "device": "cpu"}
    per = PERSAC("MlpPolicy", env, prior_alpha=0.0, **kw)
    rng = np.random.default_rng(0)
    for r in rewards:
        obs = rng.uniform(-1, 1, (1, 3)).astype(np.float32)
        nxt = rng.uniform(-1, 1, (1, 3)).astype(np.float32)
        act = rng.uniform(-1, 1, (1, 1)).astype(np.float32)
        per.replay_buffer.add(obs, nxt, act, np.array([r]), np.array([rng.random() < 0.2]),
                              [{}])
    sac = SAC("MlpPolicy", env, **kw)
    sac.policy.load_state_dict(per.policy.state_dict())
    sac.log_ent_coef.data.copy_(per.log_ent_coef.data)
    sac.replay_buffer = copy.deepcopy(per.replay_buffer)
    for model in (per, sac):
        model.set_logger(Logger(folder=None, output_formats=[]))
    return per, sac


def _step(model: SAC, gradient_steps: int) -> dict[str, th.Tensor]:
    np.random.seed(1)  # the buffer's sampling
    th.manual_seed(1)  # the actor's reparametrised samples
    model.train(gradient_steps=gradient_steps, batch_size=model.batch_size)
    state = {k: v.clone() for k, v in model.policy.state_dict().items()}
    state["log_ent_coef"] = model.log_ent_coef.detach().clone()
    return state


@pytest.mark.parametrize(("mode", "constant_reward", "gradient_steps"),
                         [("td", False, 1), ("reward", True, 3)])
def test_persac_step_equals_sac_step(mode: str, constant_reward: bool,
                                     gradient_steps: int) -> None:
    # TD mode: fresh transitions all hold the max priority (uniform) for the first step;
    # reward mode with equal rewards: uniform priorities for every step. IS weights are 1.
    rewards = np.full(40, 0.5) if constant_reward else np.random.default_rng(2).normal(size=40)
    per, sac = _pair(mode, rewards)
    before = {k: v.clone() for k, v in per.policy.state_dict().items()}
    assert all(th.equal(before[k], v) for k, v in sac.policy.state_dict().items())
    a, b = _step(per, gradient_steps), _step(sac, gradient_steps)
    assert any(not th.equal(before[k], a[k]) for k in before)  # the step did something
    unequal = [k for k in a if not th.equal(a[k], b[k])]
    assert not unequal, f"PERSAC and SAC differ after {gradient_steps} step(s) in {unequal}"


def test_persac_with_nonuniform_weights_differs_from_sac() -> None:
    # the comparison above can fail: IS weights ≠ 1 change the critic update
    per, sac = _pair("reward", np.random.default_rng(3).normal(size=40))
    per.replay_buffer.beta = 1.0
    a, b = _step(per, 1), _step(sac, 1)
    assert any(not th.equal(a[k], b[k]) for k in a if k.startswith("critic."))


def test_prior_slice_is_checked() -> None:
    env = gym.make("Pendulum-v1")
    with pytest.raises(PERConfigError, match="needs a prior_slice"):
        PERSAC("MlpPolicy", env, prior_alpha=1.0, device="cpu")
    with pytest.raises(PERConfigError, match="selects 2 of 3"):
        PERSAC("MlpPolicy", env, prior_alpha=1.0, prior_slice=slice(0, 2), device="cpu")
    model = PERSAC("MlpPolicy", env, prior_alpha=1.0, prior_slice=slice(2, 3), device="cpu",
                   learning_starts=10, batch_size=8, policy_kwargs={"net_arch": [8]}, seed=0)
    model.learn(30)
    assert model.prior_slice == slice(2, 3)


def test_per_does_not_import_the_observation_layout() -> None:
    import subprocess
    import sys

    code = ("import sys, armreflex.training.per; "
            "print(sorted(m for m in sys.modules if m.startswith('armreflex.sw')))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.strip() == "[]"
