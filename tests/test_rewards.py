"""The reward terms (paper eqs 2–5, 8, 9) against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest
from armreflex.training import rewards as rw


def test_paper_constants() -> None:
    p = rw.PAPER
    assert (p.lambda_path, p.lambda_safe, p.lambda_energy) == (0.8, 1.5, 0.3)
    assert (p.d_th_m, p.d0_m, p.eta) == (0.2, 0.5, 10.0)
    assert p.collision_penalty == 0.0 and p.reach_bonus == 0.0


def test_r_path_hand() -> None:
    # ‖(0.3, 0.4, 0) − 0‖ = 0.5 m; −0.8 × 0.5 = −0.4
    assert rw.r_path([0.3, 0.4, 0.0], [0.0, 0.0, 0.0]) == pytest.approx(-0.4, abs=1e-12)
    # ‖(1,2,2) − (0,0,0)‖ = 3 → −2.4
    assert rw.r_path([1.0, 2.0, 2.0], [0.0, 0.0, 0.0]) == pytest.approx(-2.4, abs=1e-12)
    assert rw.r_path([0.1, 0.2, 0.3], [0.1, 0.2, 0.3]) == 0.0


def test_r_safe_hand_and_edges() -> None:
    # inside the threshold: −λ2 = −1.5
    assert rw.r_safe(0.0) == -1.5
    assert rw.r_safe(0.1999) == -1.5
    # exactly at d_th the exponential branch gives −1.5·e⁰ = −1.5 (continuous)
    assert rw.r_safe(0.2) == pytest.approx(-1.5, abs=1e-12)
    # 0.1 m beyond d_th with k = 10/m: −1.5·e^(−1) = −0.551819...
    assert rw.r_safe(0.3) == pytest.approx(-1.5 * math.exp(-1.0), abs=1e-12)
    assert rw.r_safe(0.3) == pytest.approx(-0.5518191617571635, abs=1e-12)
    # at d0 = 0.5: −1.5·e^(−3) = −0.074680...
    assert rw.r_safe(0.5) == pytest.approx(-0.07468060255179591, abs=1e-12)
    assert rw.r_safe(math.inf) == 0.0
    # vectorised
    out = rw.r_safe(np.array([0.1, 0.2, 0.3]))
    np.testing.assert_allclose(out, [-1.5, -1.5, -1.5 * math.exp(-1.0)], atol=1e-12)


def test_r_energy_hand() -> None:
    # ‖(0.1,0,0,0,0,0)‖ = 0.1; −0.3 × 0.1 = −0.03
    assert rw.r_energy([0.1, 0, 0, 0, 0, 0]) == pytest.approx(-0.03, abs=1e-12)
    # ‖(0.1,…,0.1)‖ = 0.1·√6 = 0.244949; × −0.3 = −0.0734847
    assert rw.r_energy(np.full(6, 0.1)) == pytest.approx(-0.07348469228349534, abs=1e-12)


def test_r_repel_hand_and_edges() -> None:
    # d = 0.25: (1/0.25 − 1/0.5)² = (4 − 2)² = 4; × −10 = −40
    assert rw.r_repel([0.25]) == pytest.approx(-40.0, abs=1e-9)
    # d = d0 exactly is outside (d_i < d0 required) → 0; so is anything beyond
    assert rw.r_repel([0.5]) == 0.0
    assert rw.r_repel([0.7, 2.0]) == 0.0
    # just inside d0 the term is tiny and negative (continuous at d0)
    assert -1e-5 < rw.r_repel([0.4999]) < 0.0
    # d = d_th = 0.2: (5 − 2)² = 9 → −90
    assert rw.r_repel([0.2]) == pytest.approx(-90.0, abs=1e-9)
    # floor: d = 0.01 and d = −0.02 (penetration) both clamp to 0.05:
    # (20 − 2)² = 324 → −3240 each
    assert rw.r_repel([0.01]) == pytest.approx(-3240.0, abs=1e-9)
    assert rw.r_repel([-0.02]) == pytest.approx(-3240.0, abs=1e-9)
    # sum over obstacles: 0.25 → −40, 0.4 → (2.5 − 2)² = 0.25 → −2.5, 0.9 → 0
    assert rw.r_repel([0.25, 0.4, 0.9]) == pytest.approx(-42.5, abs=1e-9)
    assert rw.r_repel([]) == 0.0


def test_r_total_and_r_sac_hand() -> None:
    w = [0.5, 0.3, 0.2]
    ee, wp = [0.3, 0.4, 0.0], [0.0, 0.0, 0.0]
    dq = [0.1, 0, 0, 0, 0, 0]
    # path −0.4, safe(0.3) = −1.5/e, energy −0.03
    expected_total = 0.5 * -0.4 + 0.3 * (-1.5 * math.exp(-1.0)) + 0.2 * -0.03
    assert rw.r_total(w, ee, wp, 0.3, dq) == pytest.approx(expected_total, abs=1e-12)
    # = −0.2 − 0.165546 − 0.006 = −0.371546
    assert rw.r_total(w, ee, wp, 0.3, dq) == pytest.approx(-0.37154574852714906, abs=1e-12)
    # eq 9 adds the repulsion of the dynamic obstacles: 0.25 → −40
    assert rw.r_sac(w, ee, wp, 0.3, dq, [0.25, 0.8]) == pytest.approx(
        expected_total - 40.0, abs=1e-9
    )


def test_reward_terms_breakdown_and_extras() -> None:
    w = [0.2, 0.6, 0.2]
    t = rw.reward_terms(w, [0, 0, 1.0], [0, 0, 0], 0.1, np.zeros(6), [0.25])
    assert t.path == pytest.approx(-0.8)
    assert t.safe == -1.5
    assert t.energy == 0.0
    assert t.repel == pytest.approx(-40.0)
    assert t.total == pytest.approx(0.2 * -0.8 + 0.6 * -1.5)
    assert t.sac == pytest.approx(t.total + t.repel)
    assert t.terminal == 0.0 and t.reward == t.sac
    assert set(t.as_dict()) >= {"path", "safe", "energy", "repel", "total", "sac"}

    params = rw.RewardParams(collision_penalty=50.0, reach_bonus=10.0)
    t2 = rw.reward_terms(w, [0, 0, 1.0], [0, 0, 0], 0.1, np.zeros(6), [0.25],
                        collided=True, params=params)
    assert t2.sac == pytest.approx(t.sac)  # extras never touch the paper's terms
    assert t2.terminal == -50.0
    assert t2.reward == pytest.approx(t.sac - 50.0)
    assert rw.r_terminal(False, True, params) == 10.0


def test_bad_input_fails_cleanly() -> None:
    with pytest.raises(rw.RewardConfigError, match="sum to 1"):
        rw.r_total([0.5, 0.5, 0.5], [0, 0, 0], [0, 0, 0], 1.0, np.zeros(6))
    with pytest.raises(rw.RewardConfigError, match="NaN"):
        rw.r_repel([float("nan")])
    with pytest.raises(rw.RewardConfigError, match="d_floor_m"):
        rw.RewardParams(d_floor_m=0.6)
    with pytest.raises(rw.RewardConfigError, match="unknown key"):
        rw.RewardParams.from_mapping({"lambda_pth": 1.0})
    assert rw.RewardParams.from_mapping({"eta": 5}).eta == 5.0
