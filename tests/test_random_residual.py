"""experiments/random_residual.py: the learned correction with random signs, a control;
and the backend hook that wraps the float actor (sw.backends.WrapFloatActor)."""

from __future__ import annotations

import numpy as np
import pytest
from armreflex.sw.policy_io import MLPPolicy
from test_experiments import load_experiment


def _actor(head: str = "residual") -> MLPPolicy:
    rng = np.random.default_rng(3)
    return MLPPolicy([rng.normal(size=(8, 10)), rng.normal(size=(6, 8))],
                     [rng.normal(size=8), rng.normal(size=6)], head=head, action_scale=0.1,
                     residual_gain=0.5 if head == "residual" else 0.0,
                     residual_index=2 if head == "residual" else -1)


def test_the_correction_keeps_its_size_and_gets_random_signs():
    rr = load_experiment("random_residual")
    actor = _actor()
    flipped = rr.SignFlipped(actor)
    obs = np.random.default_rng(0).uniform(-0.3, 0.3, (200, 10)).astype(np.float32)
    prior = 0.1 * obs[:, 2:8].astype(np.float64)  # |hint| + |0.5 tanh| < 1: no clip
    learned, control = actor(obs) - prior, flipped(obs) - prior
    np.testing.assert_allclose(np.abs(control), np.abs(learned), atol=1e-12)
    same = np.isclose(control, learned, atol=1e-12)
    assert 0.35 < same.mean() < 0.65  # about half the signs kept, half flipped
    np.testing.assert_array_equal(flipped(obs), flipped(obs))  # seeded by the observation
    with pytest.raises(ValueError, match="not 'residual'"):
        rr.SignFlipped(_actor("tanh"))


def test_bad_episode_count_fails_in_one_line(capsys):
    rr = load_experiment("random_residual")
    assert rr.main(["--episodes", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: --episodes 0")


def test_the_backend_hook_wraps_the_actor_of_that_planner_only():
    from armreflex.sw import backends
    from armreflex.sw.backends import WrapFloatActor
    from armreflex.sw.planners import PlannerOptions, make_planner

    real = backends.FloatBackend
    hooked = make_planner("hrl", "float", options=PlannerOptions(
        wrap_backend=WrapFloatActor(lambda a: ("wrapped", a))))
    plain = make_planner("hrl", "float")
    try:
        engine, actor = hooked.watchdog.backend, plain.watchdog.backend.actor
        assert isinstance(engine, real) and engine.actor[0] == "wrapped"
        assert isinstance(engine.actor[1], MLPPolicy) and engine.actor[1] is not actor
        assert isinstance(actor, MLPPolicy)  # the other planner keeps its actor
    finally:
        hooked.close()
        plain.close()
    assert backends.FloatBackend is real  # no class was swapped
    with pytest.raises(ValueError, match="fixed backend has no float actor"):
        make_planner("hrl", "fixed", options=PlannerOptions(
            wrap_backend=WrapFloatActor(lambda a: a)))
