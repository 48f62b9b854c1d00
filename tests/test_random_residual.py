"""scripts/random_residual.py: the learned correction with random signs, a control."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import numpy as np
import pytest
from armreflex.sw.policy_io import MLPPolicy

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


def _actor(head: str = "residual") -> MLPPolicy:
    rng = np.random.default_rng(3)
    return MLPPolicy([rng.normal(size=(8, 10)), rng.normal(size=(6, 8))],
                     [rng.normal(size=8), rng.normal(size=6)], head=head, action_scale=0.1,
                     residual_gain=0.5 if head == "residual" else 0.0,
                     residual_index=2 if head == "residual" else -1)


def test_the_correction_keeps_its_size_and_gets_random_signs(monkeypatch):
    monkeypatch.syspath_prepend(str(SCRIPTS))
    rr = importlib.import_module("random_residual")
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


def test_bad_episode_count_fails_in_one_line(monkeypatch, capsys):
    monkeypatch.syspath_prepend(str(SCRIPTS))
    rr = importlib.import_module("random_residual")
    monkeypatch.setattr(sys, "argv", ["random_residual.py", "--episodes", "0"])
    assert rr.main() == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: --episodes 0")


def test_the_float_patch_wraps_the_actor_in_its_block_only(monkeypatch):
    monkeypatch.syspath_prepend(str(SCRIPTS))
    fp = importlib.import_module("float_patch")
    from armreflex.common.files import models_dir
    from armreflex.hw_model.image import load_image
    from armreflex.sw import backends

    image = load_image(models_dir() / "local_sac_image.npz")
    actor = MLPPolicy.load(models_dir() / "local_sac.npz")
    real = backends.FloatBackend
    with fp.wrapped_float_actor(lambda a: ("wrapped", a)) as patched:
        assert backends.FloatBackend is patched and issubclass(patched, real)
        assert backends.make_backend("float", image, actor).actor == ("wrapped", actor)
    assert backends.FloatBackend is real
    assert backends.make_backend("float", image, actor).actor is actor
    with pytest.raises(RuntimeError), fp.wrapped_float_actor(lambda a: a):
        raise RuntimeError("the patch is undone on an error too")
    assert backends.FloatBackend is real
