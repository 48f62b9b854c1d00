"""The fuzzy weight controller's rules, normalisation and monotonicity."""

from __future__ import annotations

import numpy as np
import pytest
from armreflex.sw.fuzzy import (
    FIXED_WEIGHTS,
    FuzzyInputError,
    FuzzyWeights,
    complexity,
    trapezoid,
)

FW = FuzzyWeights()


def test_complexity_formula() -> None:
    assert complexity(3, 0.5) == pytest.approx(2.0)
    assert complexity(0, 0.0) == 0.0
    with pytest.raises(FuzzyInputError, match="n_dynamic"):
        complexity(-1, 0.1)
    with pytest.raises(FuzzyInputError, match="mean_speed"):
        complexity(1, float("nan"))


def test_memberships_partition_of_unity() -> None:
    for c in np.linspace(0.0, 6.0, 121):
        assert sum(FW.c_memberships(float(c))) == pytest.approx(1.0)
    for d in np.linspace(0.0, 2.0, 81):
        assert sum(FW.dist_memberships(float(d))) == pytest.approx(1.0)
    assert trapezoid(1.0, 0.0, 2.0, 3.0, 4.0) == 0.5
    assert trapezoid(3.5, 0.0, 2.0, 3.0, 4.0) == 0.5
    assert FW.c_memberships(1.75) == (0.0, 1.0, 0.0)


def test_rule_high_c_gives_largest_w2() -> None:
    w = FW.weights(6, 0.2, 0.8)  # C = 5 → High only (R1)
    assert np.argmax(w) == 1
    # R1 singletons (0.15, 0.6, 0.15) normalised by 0.9
    np.testing.assert_allclose(w, np.array([0.15, 0.6, 0.15]) / 0.9, atol=1e-12)


def test_rule_low_c_far_gives_largest_w1() -> None:
    w = FW.weights(0, 0.0, 1.0)  # C = 0, far → R2 only
    assert np.argmax(w) == 0
    np.testing.assert_allclose(w, np.array([0.6, 0.15, 0.15]) / 0.9, atol=1e-12)


def test_rule_medium_c_gives_largest_w3() -> None:
    w = FW.weights_from_complexity(1.75, 1.0)  # Medium only (R3)
    assert np.argmax(w) == 2
    np.testing.assert_allclose(w, np.array([0.35, 0.35, 0.6]) / 1.3, atol=1e-12)


def test_rule_low_c_near_goal() -> None:
    w = FW.weights_from_complexity(0.0, 0.05)  # R4
    np.testing.assert_allclose(w, np.array([0.35, 0.15, 0.6]) / 1.1, atol=1e-12)


def test_sum_to_one_and_positive_everywhere() -> None:
    for c in np.linspace(0.0, 8.0, 41):
        for d in np.linspace(0.0, 1.5, 16):
            w = FW.weights_from_complexity(float(c), float(d))
            assert w.shape == (3,)
            assert w.sum() == pytest.approx(1.0, abs=1e-12)
            assert np.all(w > 0.09)


def test_monotonicity() -> None:
    cs = np.linspace(0.0, 5.0, 201)
    for d in (0.05, 0.3, 1.0):
        w = np.array([FW.weights_from_complexity(float(c), d) for c in cs])
        assert np.all(np.diff(w[:, 1]) >= -1e-12), "w2 must not fall as C grows"
        assert w[-1, 1] > w[0, 1]
    w_far = np.array([FW.weights_from_complexity(float(c), 1.0) for c in cs])
    assert np.all(np.diff(w_far[:, 0]) <= 1e-12), "w1 must not grow with C when far"
    ds = np.linspace(0.0, 1.5, 151)
    w_low = np.array([FW.weights_from_complexity(0.2, float(d)) for d in ds])
    assert np.all(np.diff(w_low[:, 0]) >= -1e-12), "w1 must grow with goal distance at low C"
    assert w_low[-1, 0] > w_low[0, 0]


def test_fixed_weights() -> None:
    np.testing.assert_allclose(FIXED_WEIGHTS, [1 / 3, 1 / 3, 1 / 3])
    assert FIXED_WEIGHTS.sum() == pytest.approx(1.0)
    with pytest.raises(ValueError):
        FIXED_WEIGHTS[0] = 1.0


def test_bad_inputs() -> None:
    with pytest.raises(FuzzyInputError, match="dist_to_goal_m"):
        FW.weights(1, 0.1, -0.5)
    with pytest.raises(FuzzyInputError, match="breakpoints"):
        FuzzyWeights(c_low_end=2.0, c_mid=1.0)
