"""The reach task: eq. 1, the stall advance and the one success test."""

import numpy as np
import pytest
from armreflex.sim.task import EPSILON_M, ReachTask, TaskError, eq1_advance, goal_reached


def _path():
    return np.array([[0.1, 0.0, 0.0], [0.2, 0.0, 0.0], [0.3, 0.0, 0.0]])


def test_eq1_passes_every_waypoint_within_eps_but_never_the_goal():
    wps = _path()
    assert eq1_advance(wps, 0, np.array([0.1, 0.0, 0.0])) == 1
    assert eq1_advance(wps, 0, np.array([0.3, 0.0, 0.0])) == 0  # not within ε of waypoint 0
    assert eq1_advance(wps, 1, np.array([0.22, 0.0, 0.0])) == 2
    assert eq1_advance(wps, 2, np.array([0.3, 0.0, 0.0])) == 2  # the goal stays
    # strictly inside ε
    assert eq1_advance(wps, 0, np.array([0.1 + EPSILON_M, 0.0, 0.0])) == 0


def test_success_is_within_tolerance_inclusive():
    goal = np.zeros(3)
    assert goal_reached(goal + np.array([0.02, 0, 0]), goal, 0.02)
    assert not goal_reached(goal + np.array([0.0201, 0, 0]), goal, 0.02)
    goal = np.array([0.3, 0.0, 0.0])
    task = ReachTask(goal_tolerance_m=0.02)
    task.set_waypoints(_path(), 0.0)
    assert task.is_success(goal + np.array([0.0, 0.019, 0]))
    assert not task.is_success(goal + np.array([0.03, 0, 0]))


def test_stall_advance_skips_an_intermediate_waypoint_after_stall_s():
    task = ReachTask(stall_s=0.8)
    task.set_waypoints(_path(), 0.0)
    hover = np.array([0.1, 0.07, 0.0])  # 7 cm from waypoint 0: beyond ε, within 2ε
    t = 0.0
    while t < 0.8:
        assert task.advance(hover, t) == 0
        t += 0.04
    assert task.advance(hover, t + 0.04) == 1 and task.stall_skips == 1
    # the goal is never skipped
    task.index = 2
    for k in range(100):
        task.advance(np.array([0.3, 0.07, 0.0]), 2.0 + 0.04 * k)
    assert task.index == 2


def test_no_stall_advance_without_stall_s():
    task = ReachTask()
    task.set_waypoints(_path(), 0.0)
    for k in range(200):
        task.advance(np.array([0.1, 0.07, 0.0]), 0.04 * k)
    assert task.index == 0 and task.stall_skips == 0


def test_remaining_path_runs_along_the_waypoints():
    task = ReachTask()
    task.set_waypoints(_path(), 0.0)
    assert task.remaining_path_m(np.zeros(3)) == pytest.approx(0.3)


@pytest.mark.parametrize("bad", [np.zeros((0, 3)), np.zeros((2, 2)), [[np.nan, 0, 0]]])
def test_bad_waypoints_raise(bad):
    with pytest.raises(TaskError, match="waypoints"):
        ReachTask().set_waypoints(bad, 0.0)


def test_bad_settings_raise():
    with pytest.raises(TaskError, match="eps_m"):
        ReachTask(eps_m=0.0)
    with pytest.raises(TaskError, match="stall_s"):
        ReachTask(stall_s=-1.0)
