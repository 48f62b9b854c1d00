"""The failure classifier (armreflex.app.headroom) and the bench's headroom section."""

from __future__ import annotations

import numpy as np
import pytest
from armreflex.app import headroom as hr
from armreflex.app.bench_headroom import PAIRS, ROWS, _checks, headroom_markdown
from armreflex.sim.scene import load
from armreflex.sw.mpc_geometry import StaticShapes


def test_motions_hold_the_stop_every_joint_alone_and_stay_at_the_speed_limit():
    d = hr.motions(40)
    assert d.shape == (40, 6)
    assert np.all(d[0] == 0.0)  # stopping is a candidate escape
    assert np.allclose(np.abs(d[1:]).max(axis=1), 1.0)
    assert np.array_equal(d, hr.motions(40))  # seeded


@pytest.fixture(scope="module")
def floor_failures():
    """The floor's failures on dynamic-fast seeds 1011 (a moving collision) and 1013."""
    scene = load("dynamic-fast")
    return {s: hr.classify("apf", scene, s, 25) for s in (1011, 1013)}, scene


def test_a_moving_collision_is_tested_for_an_escape(floor_failures):
    cases, _ = floor_failures
    c = cases[1011]
    assert c.outcome == "collision, arm moving"
    assert c.kind in ("no escape", "planner failure")
    assert c.contact_s is not None and c.best_clearance_m is not None
    if c.kind == "no escape":
        assert c.escape_before_s is None and c.best_clearance_m <= 0.0
    else:
        assert 0.0 < c.escape_before_s <= hr.ESCAPE_WINDOW_S


def test_a_time_out_is_the_planners_failure(floor_failures):
    cases, _ = floor_failures
    c = cases[1013]
    assert (c.outcome, c.kind) == ("timed out", "planner failure")
    assert "from the goal" in c.detail


def test_the_escape_test_sees_the_recorded_hand(floor_failures):
    """From the decision before the contact, the arm held still is struck: clearance ≤ 0."""
    _, scene = floor_failures
    rec = hr.replay("apf", scene, 1011, 25)
    contact = rec.collided.index(True)
    stop = hr.clearance_along(rec, contact - 1, 1, np.zeros((1, 6)), StaticShapes(scene.static))
    far = hr.clearance_along(rec, 0, 1, np.zeros((1, 6)), StaticShapes(scene.static))
    assert stop[0] < far[0]


def test_a_success_has_no_case():
    assert hr.classify("apf", load("static"), 1000, 25) is None


def _agg(success: float, moving: float, n: int = 200) -> dict:
    return {"success_rate": success, "collision_moving_rate": moving, "n_episodes": n,
            "success_rate_ci95": [success - 0.05, min(1.0, success + 0.05)]}


def _scene(floor: float, mpc: float, oracle: float, only_mpc: int, only_floor: int,
           lstm: tuple[int, int]) -> dict:
    rows = {"apf": _agg(floor, 0.1), "hrl": _agg(floor, 0.1), "mpc-cv": _agg(mpc, 0.04),
            "mpc": _agg(mpc, 0.04), "mpc-oracle": _agg(oracle, 0.0)}
    split = {f"{a} vs {b}": {"n": 200, "only_a": 0, "only_b": 0, "p": 1.0} for a, b in PAIRS}
    split["mpc vs apf"] = {"n": 200, "only_a": only_mpc, "only_b": only_floor,
                           "p": 0.001 if only_mpc > 2 * only_floor + 5 else 0.5}
    split["mpc vs mpc-cv"] = {"n": 200, "only_a": lstm[0], "only_b": lstm[1],
                              "p": 0.01 if lstm[0] > lstm[1] + 8 else 0.6}
    return {"rows": rows, "paired": split,
            "oracle_failures": {"struck while stopped": 1, "no escape": 0, "planner failure": 2},
            "oracle_cases": [{"seed": 1, "outcome": "timed out", "kind": "planner failure",
                              "detail": "x"}]}


def test_targets_are_met_or_missed_by_their_figures():
    data = {"dynamic-fast": _scene(0.85, 0.95, 0.99, 25, 5, (12, 2)),
            "goal-blocked": _scene(0.85, 0.87, 0.90, 6, 4, (3, 3))}
    checks = {c["check"]: c["met"] for c in _checks(data, ("dynamic-fast", "goal-blocked"))}
    assert checks["dynamic-fast: mpc ≥ floor + 5 points, p < 0.05"]
    assert not checks["goal-blocked: mpc ≥ floor + 5 points, p < 0.05"]
    assert checks["dynamic-fast: oracle ≥ 98 %, or every failure unavoidable"]
    assert not checks["goal-blocked: oracle ≥ 95 %, or every failure unavoidable"]
    lstm = next(v for k, v in checks.items() if k.startswith("the LSTM pays"))
    assert lstm  # dynamic-fast: 12 against 2, p = 0.01


def test_the_section_lists_every_row_and_target():
    data = {"dynamic-fast": _scene(0.85, 0.95, 0.99, 25, 5, (12, 2))}
    out = {"scenes": data, "checks": _checks(data, ("dynamic-fast",))}
    text = "\n".join(headroom_markdown(out, "armreflex bench --only headroom"))
    assert "armreflex bench --only headroom" in text
    assert text.count("| dynamic-fast |") == 3  # rows, pairs, the oracle's case
    assert "**missed**" not in text or "met" in text
    assert len(ROWS) == 5


def test_off_the_hard_scenes_the_mpc_matches_the_floor_and_the_oracle_reaches_99():
    from armreflex.app.bench_headroom import _easy_checks

    def agg(success, moving):
        return {"success_rate": success, "collision_moving_rate": moving, "n_episodes": 200}

    easy = {"narrow": {"apf": agg(0.985, 0.015), "mpc": agg(0.99, 0.01),
                       "mpc-oracle": agg(0.985, 0.0)}}
    mpc, oracle = _easy_checks(easy)
    assert mpc["met"] and "99.0 / 1.0 % against 98.5 / 1.5 %" in mpc["figure"]
    assert not oracle["met"] and oracle["figure"] == "98.5 % (n 200)"
    easy["narrow"]["mpc"] = agg(0.99, 0.02)
    assert not _easy_checks(easy)[0]["met"]
