"""The deployed global layer: the PPO roll-out, its shortening on a clearance grid, replans; the
where-needed variant (an experiment) that hands over the goal alone where the map is open."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
from armreflex.common.files import models_dir
from armreflex.sim.occupancy import OccupancyGrid
from armreflex.sim.scene import load_scene
from armreflex.sim.task import ReachTask
from armreflex.sim.world import World, WorldConfig
from armreflex.sw.astar_apf import inflate
from armreflex.sw.global_plan import (
    GlobalLayer,
    plan_with_policy,
    segments_free,
    shorten_path,
)
from armreflex.sw.policy_io import MLPPolicy
from armreflex.training.envs import LocalAvoidEnv


def _grid(shape=(10, 10, 1)) -> OccupancyGrid:
    return OccupancyGrid(np.zeros(shape, bool), np.zeros(3), 0.1)


def _length(points: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


def _is_subsequence(sub: np.ndarray, seq: np.ndarray) -> bool:
    it = iter(map(tuple, seq))
    return all(any(np.allclose(p, q) for q in it) for p in map(tuple, sub))


def _all_hops_free(path, grid, free) -> bool:
    return all(segments_free(free, grid, a, b[None])[0] for a, b in itertools.pairwise(path))


@pytest.fixture(scope="module")
def policy():
    return MLPPolicy.load(models_dir() / "global_ppo.npz")


@pytest.fixture()
def world():
    w = World(WorldConfig(kinematic=True))
    yield w
    w.close()


# -- shortening, on hand-made grids ------------------------------------------------------


def test_staircase_round_a_wall_keeps_the_corner_and_cuts_the_steps():
    g = _grid()
    g.occupied[2:8, 5, 0] = True  # a wall across x = 0.2 … 0.8 at y = 0.5
    free = ~g.occupied
    # a 4-connected staircase from (0.45, 0.15) round the wall's +x end to (0.45, 0.85)
    cells = [(4, 1), (5, 1), (6, 1), (7, 1), (8, 1), (8, 2), (8, 3), (8, 4), (8, 5), (8, 6),
             (8, 7), (8, 8), (7, 8), (6, 8), (5, 8), (4, 8)]
    pts = g.centre_of(np.array([(x, y, 0) for x, y in cells]))
    out = shorten_path(pts, g, free)
    np.testing.assert_array_equal(out[0], pts[0])
    np.testing.assert_array_equal(out[-1], pts[-1])
    assert _is_subsequence(out, pts)
    assert 3 <= len(out) < len(pts)  # a corner stays: the wall blocks the straight line
    assert not segments_free(free, g, pts[0], pts[-1:])[0]
    assert _all_hops_free(out, g, free)
    assert _length(out) < _length(pts) - 0.2
    assert np.any(out[:, 0] > 0.8)  # still round the +x end, beyond the wall's end at 0.8


def test_the_route_keeps_the_policy_side_of_an_obstacle():
    """Shortening is not replanning: a route round the long side stays on the long side."""
    g = _grid((12, 12, 1))
    g.occupied[3:9, 4:8, 0] = True  # a block; the -x side is the long way round
    free = ~g.occupied
    cells = [(6, 1), (5, 1), (4, 1), (3, 1), (2, 1), (1, 1), (1, 2), (1, 3), (1, 4), (1, 5),
             (1, 6), (1, 7), (1, 8), (1, 9), (1, 10), (2, 10), (3, 10), (4, 10), (5, 10),
             (6, 10)]
    pts = g.centre_of(np.array([(x, y, 0) for x, y in cells]))
    out = shorten_path(pts, g, free)
    assert _all_hops_free(out, g, free)
    assert np.all(out[:, 0] <= g.centre_of((6, 0, 0))[0] + 1e-9)
    assert np.any(out[:, 0] < 0.3)  # round the -x side, as the input


def test_a_detour_loop_in_free_space_is_cut_out():
    g = _grid()
    free = ~g.occupied
    # out, a loop back past the start, then on to the goal: the no-revisit decoding's detours
    cells = [(2, 2), (3, 2), (4, 2), (4, 3), (3, 3), (2, 3), (1, 3), (1, 4), (2, 4), (3, 4),
             (4, 4), (5, 4), (6, 4), (7, 4)]
    pts = g.centre_of(np.array([(x, y, 0) for x, y in cells]))
    out = shorten_path(pts, g, free)
    assert len(out) == 2
    np.testing.assert_allclose(out, pts[[0, -1]])


def _walk(rng, free, n):
    """A random self-avoiding 4-connected walk of ``n`` free cells (or None)."""
    cells = np.argwhere(free[:, :, 0])
    path = [tuple(cells[rng.integers(len(cells))])]
    while len(path) < n:
        x, y = path[-1]
        nxt = [(x + dx, y + dy) for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1))
               if 0 <= x + dx < free.shape[0] and 0 <= y + dy < free.shape[1]
               and free[x + dx, y + dy, 0] and (x + dx, y + dy) not in path]
        if not nxt:
            return None
        path.append(nxt[rng.integers(len(nxt))])
    return path


def _brute_force_shortest(pts, g, free):
    """Shortest subsequence (ends kept) whose hops are free segments or input steps."""
    best = np.inf
    inner = range(1, len(pts) - 1)
    for r in range(len(pts) - 1):
        for keep in itertools.combinations(inner, r):
            idx = [0, *keep, len(pts) - 1]
            if all(j == i + 1 or segments_free(free, g, pts[i], pts[j][None])[0]
                   for i, j in itertools.pairwise(idx)):
                best = min(best, _length(pts[idx]))
    return best


def test_shortening_is_the_shortest_subsequence_not_a_greedy_jump():
    """Greedy string-pulling (jump to the farthest visible point) can jump into a loop of the
    roll-out and then has to follow it; the result must be the shortest subsequence."""
    rng = np.random.default_rng(7)
    checked = 0
    while checked < 25:
        g = _grid((8, 8, 1))
        g.occupied[rng.random((8, 8, 1)) < 0.25] = True
        free = ~g.occupied
        cells = _walk(rng, free, 9)
        if cells is None:
            continue
        pts = g.centre_of(np.array([(x, y, 0) for x, y in cells]))
        out = shorten_path(pts, g, free)
        assert _is_subsequence(out, pts)
        assert _length(out) == pytest.approx(_brute_force_shortest(pts, g, free), abs=1e-9)
        checked += 1


def test_an_end_inside_the_inflation_margin_is_left_directly():
    g = OccupancyGrid(np.zeros((20, 20, 1), bool), np.zeros(3), 0.05)
    g.occupied[:, 10, 0] = True  # a wall along x at y = 0.5 … 0.55
    free = ~inflate(g.occupied, 1)
    start = np.array([0.125, 0.475, 0.025])  # in the margin beside the wall
    goal = np.array([0.875, 0.225, 0.025])
    via = [np.array([x, 0.475, 0.025]) for x in (0.225, 0.325, 0.425)]
    pts = np.array([start, *via, goal])
    assert not free[g.index_of(start)]
    assert len(shorten_path(pts, g, free, margin_m=0.0)) == len(pts)  # no laxity: nothing cut
    out = shorten_path(pts, g, free, margin_m=0.1)
    np.testing.assert_allclose(out, [start, goal])


def test_segments_free_vectorised_matches_one_by_one():
    g = _grid()
    g.occupied[5, 3:7, 0] = True
    free = ~g.occupied
    a = g.centre_of((1, 5, 0))
    ends = g.centre_of(np.array([(8, 5, 0), (8, 1, 0), (4, 5, 0), (9, 9, 0)]))
    many = segments_free(free, g, a, ends)
    one = [segments_free(free, g, a, e[None])[0] for e in ends]
    np.testing.assert_array_equal(many, one)
    np.testing.assert_array_equal(many, [False, False, True, True])


# -- the layer on the scenes -------------------------------------------------------------


def test_cluttered_waypoints_are_the_shortened_rollout(world, policy):
    world.reset("cluttered", seed=100000)
    raw = GlobalLayer(policy, clearance_resolution_m=None)
    layer = GlobalLayer(policy)
    task = ReachTask()
    raw.reset(world, task)
    rollout = task.waypoints.copy()
    layer.reset(world, task)
    wps = task.waypoints
    assert raw.fallbacks == layer.fallbacks == 0  # the PPO roll-out reached the goal cell
    # the raw layer hands over the roll-out's cell centres (then the goal) unchanged
    grid = world.static_occupancy(0.1)
    cells = plan_with_policy(policy, grid, world.ee_pos, world.goal_pos)
    np.testing.assert_allclose(rollout[:-1], cells)
    np.testing.assert_array_equal(layer.last_rollout, rollout)
    np.testing.assert_array_equal(wps[-1], world.goal_pos)
    steps = np.linalg.norm(np.diff(np.vstack([world.ee_pos, wps]), axis=0), axis=1)
    assert steps.max() <= layer.spacing_m + 1e-9
    start_len = _length(np.vstack([world.ee_pos, rollout]))
    assert _length(np.vstack([world.ee_pos, wps])) < 0.85 * start_len
    # every waypoint lies on a segment between points of the roll-out polyline's subsequence:
    # the corners of the shortened path are roll-out cell centres (or the start / goal)
    fine, free = layer.clearance_map(world)
    corners = np.vstack([world.ee_pos, rollout])
    turn = [k for k in range(1, len(wps) - 1)
            if np.linalg.norm(np.cross(wps[k] - wps[k - 1], wps[k + 1] - wps[k])) > 1e-9]
    for k in turn:
        assert np.min(np.linalg.norm(corners - wps[k], axis=1)) < 1e-9
    assert free.shape == fine.occupied.shape


def test_clearance_map_blocks_the_pocket_under_an_overhanging_board(world, policy):
    """The arm's wrist rides above the flange: below a board is blocked further than above it."""
    world.reset("cluttered", seed=100000)
    board = next(o for o in load_scene("cluttered").static if np.isclose(o.position[2], 0.36))
    x, y, z = board.position
    under, over = board.position[2] - 0.012, board.position[2] + 0.012
    fine, free = GlobalLayer(policy).clearance_map(world)
    _, free_no_drop = GlobalLayer(policy, arm_drop_m=0.0).clearance_map(world)
    below = np.array([x, y, under - 0.12])  # the same distance from the board, either side
    above = np.array([x, y, over + 0.12])
    assert not free[fine.index_of(below)]
    assert free_no_drop[fine.index_of(below)]
    assert free[fine.index_of(above)]
    assert z > 0.3


def test_a_plan_leaves_the_policy_grid_cached_so_check_does_not_replan(world, policy):
    """The world caches one occupancy grid: building the clearance grid must not make the
    periodic check see a changed map (a replan every period)."""
    world.reset("cluttered", seed=100001)
    layer = GlobalLayer(policy, period_s=0.08)
    task = ReachTask()
    layer.reset(world, task)
    assert world.static_occupancy(layer.resolution_m) is layer._grid_src
    for _ in range(5):
        world.step(np.zeros(6))  # the arm stays at its start, within 0.1 m of waypoint 1
        assert not layer.check(world, task)
    assert layer.plans == 1
    world.reset("narrow", seed=100001)  # a new map does replan
    layer.reset(world, task)
    assert layer.plans == 2
    grid = world.static_occupancy(layer.resolution_m)
    world.reset("cluttered", seed=100001)  # the world builds a new map on a new episode
    assert world.static_occupancy(layer.resolution_m) is not grid
    while world.time_s + 1e-9 < layer.period_s:
        world.step(np.zeros(6))
    assert layer.check(world, task)
    assert layer.plans == 3


def test_no_policy_gives_the_goal_only(world):
    world.reset("cluttered", seed=100000)
    layer = GlobalLayer(None)
    task = ReachTask()
    layer.reset(world, task)
    np.testing.assert_array_equal(task.waypoints, world.goal_pos[None])
    assert layer.fallbacks == 0


@pytest.mark.parametrize("seed", [100000, 100003])
def test_the_floor_reaches_the_goal_on_cluttered(seed):
    """Issue 10: the raw roll-out led the APF floor into a pocket under the shelf board, where
    it oscillated ~0.55 m short of the goal for 20 s (these seeds among them); on the shortened
    roll-out it reaches the goal with a path close to A*+APF's (0.9–1.0 m)."""
    from armreflex.sw.controller import HRLController
    from armreflex.sw.episode import run_episode

    ctl = HRLController.shipped("apf", "fixed")
    w = World(WorldConfig(kinematic=True))
    try:
        geometry = dataclasses.replace(load_scene("cluttered"), dynamic=(), dynamic_count=(0, 0))
        r = run_episode(w, ctl, geometry, seed)
    finally:
        w.close()
        ctl.close()
    assert r.metrics.success and not r.metrics.collision
    assert r.metrics.path_length_m < 2.0
    assert r.stats["global_fallbacks"] == 0


# -- the where-needed step: the goal alone where the map is open -------------------------


def _plan(layer: GlobalLayer, world: World) -> np.ndarray:
    task = ReachTask()
    layer.reset(world, task)
    return task.waypoints.copy()


def test_an_open_map_gets_the_goal_alone(world, policy):
    world.reset("warehouse", seed=1000)
    dense = _plan(GlobalLayer(policy, where_needed=False), world)
    wps = _plan(GlobalLayer(policy), world)
    assert len(dense) > 1  # without the step the free segment is resampled every 0.1 m
    np.testing.assert_array_equal(wps, world.goal_pos[None])


def test_a_blocked_segment_keeps_the_layers_waypoints(world, policy):
    world.reset("cluttered", seed=100000)
    dense = _plan(GlobalLayer(policy, where_needed=False), world)
    wps = _plan(GlobalLayer(policy), world)
    assert len(wps) > 2
    np.testing.assert_array_equal(wps, dense)


def test_no_policy_is_the_goal_only(world):
    world.reset("cluttered", seed=100000)
    np.testing.assert_array_equal(_plan(GlobalLayer(None), world), world.goal_pos[None])


@pytest.mark.parametrize(("mode", "where_needed"), [("global", True),
                                                    ("global-where-needed", True),
                                                    ("global-dense", False)])
def test_the_training_env_lays_the_deployed_waypoints(mode, where_needed):
    env = LocalAvoidEnv({"scenes": ["warehouse", "cluttered"], "predictor": "cv",
                         "waypoints": mode, "time_limit_s": 1.0})
    try:
        assert env._global.where_needed is where_needed
        _, info = env.reset(seed=0, options={"scene": "warehouse", "episode_seed": 1000})
        assert (info["n_waypoints"] == 1) is where_needed
        _, info = env.reset(seed=0, options={"scene": "cluttered", "episode_seed": 100000})
        assert info["n_waypoints"] > 2
    finally:
        env.close()
