"""The OMPL baseline: collision-free joint paths, determinism whatever ran before, closed loop."""

from __future__ import annotations

import numpy as np
import pytest
from armreflex.sim.scene import arm_clearance_estimate, load_scene
from armreflex.sim.world import World, WorldConfig
from armreflex.sw.episode import run_episode
from armreflex.sw.ompl_planner import (
    OMPLConfig,
    OMPLPlanner,
    OMPLPlanningError,
    densify,
    plan_joint_path,
)

pytest.importorskip("ompl")
NONE3, NONE = np.zeros((0, 3)), np.zeros(0)


@pytest.fixture(scope="module")
def episode():
    scene = load_scene("static")
    world = World(WorldConfig())
    world.reset(scene, 1003)
    yield scene, world.q.copy(), world.goal_q.copy()
    world.close()


def test_the_path_keeps_its_margin_from_static_obstacles_and_the_table(episode):
    scene, start, goal = episode
    cfg = OMPLConfig()
    path = plan_joint_path(scene, start, goal, seed=5, config=cfg)
    assert path is not None
    np.testing.assert_array_equal(path[0], start)
    np.testing.assert_array_equal(path[-1], goal)
    for q in densify(path, 0.01):
        obstacle_m, table_m = arm_clearance_estimate(scene, q, NONE3, NONE)
        assert obstacle_m > cfg.margin_m - 2e-3 and table_m > cfg.margin_m - 2e-3


def test_a_plan_depends_on_its_seed_only(episode):
    scene, start, goal = episode
    first = plan_joint_path(scene, start, goal, seed=11)
    plan_joint_path(scene, start, goal, seed=12)  # OMPL's generator advances in between
    again = plan_joint_path(scene, start, goal, seed=11)
    np.testing.assert_array_equal(first, again)


def test_a_start_in_collision_is_refused(episode):
    scene, start, goal = episode
    into_table = start.copy()
    into_table[1] = 0.8  # shoulder lift down: the upper arm goes through the table
    assert arm_clearance_estimate(scene, into_table, NONE3, NONE)[1] < 0
    with pytest.raises(OMPLPlanningError, match="start configuration is in collision"):
        plan_joint_path(scene, into_table, goal, seed=1)


def test_bad_options_are_refused():
    with pytest.raises(OMPLPlanningError, match="planner='prm'"):
        OMPLConfig(planner="prm")
    with pytest.raises(OMPLPlanningError, match="range_rad"):
        OMPLConfig(range_rad=0.0)


def test_closed_loop_static_episode_reaches_the_goal():
    world = World(WorldConfig())
    try:
        planner = OMPLPlanner()
        m = run_episode(world, planner, load_scene("static"), 1001).metrics
    finally:
        world.close()
    assert m.success and not m.collision
    assert len(planner.plan_times_s) == 1 and planner.failed_plans == 0
