"""Metrics: Wilson intervals and the two collision classes."""

from __future__ import annotations

import numpy as np
import pytest
from armreflex.sim.metrics import EpisodeRecorder, aggregate, wilson_interval


def test_wilson_interval_matches_known_values_and_stays_in_range():
    lo, hi = wilson_interval(96, 100)
    assert abs(lo - 0.9016) < 5e-4 and abs(hi - 0.9843) < 5e-4  # textbook 95 % interval
    assert wilson_interval(0, 200)[0] == 0.0 and 0.0 < wilson_interval(0, 200)[1] < 0.02
    assert wilson_interval(200, 200)[1] == 1.0
    with pytest.raises(ValueError, match="k <= n"):
        wilson_interval(3, 2)


def _episode(collision: str = "", qd: float = 0.0):
    r = EpisodeRecorder()
    r.reset(np.zeros(3), np.zeros(6), 1.0)
    r.on_decision(np.ones(3) * 0.1, np.zeros(6), np.zeros(6), 0.5, 0.001)
    if collision:
        r.on_collision(collision, np.full(6, qd))
    return r.finish(reached_goal=not collision, time_s=0.04, goal_distance_m=0.0)


def test_collisions_are_classed_arm_moving_or_arm_stopped():
    moving = _episode("obstacle", qd=0.5)
    struck = _episode("obstacle", qd=0.01)
    assert moving.collision_arm_moving and not struck.collision_arm_moving
    agg = aggregate([moving, struck, _episode(), _episode()])
    assert agg["collision_rate"] == 0.5
    assert agg["collision_moving_rate"] == 0.25 and agg["collision_stopped_rate"] == 0.25
    assert agg["success_rate"] == 0.5
    lo, hi = agg["success_rate_ci95"]
    assert lo < 0.5 < hi
