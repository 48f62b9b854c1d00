"""The global layer's grid, its observation and the waypoint roll-out of a global policy.

The PPO global layer plans on the static occupancy grid of a scene
(:meth:`armreflex.sim.world.World.static_occupancy`, an
:class:`armreflex.sim.occupancy.OccupancyGrid`). This module is the one
definition of the policy's observation
(:func:`global_observation`) and of the roll-out that turns a policy into
waypoints (:func:`plan_with_policy`); the training env
(``armreflex.training.envs.GlobalPlanEnv``) and the HRL controller share it.
:class:`GlobalLayer` is the deployed layer: the HRL controller runs it, and so
does the local layer's training env, so the local layer learns on the
waypoints it is deployed on.

What is learned and what is not
-------------------------------
* **Learned (PPO):** the route. The policy, trained on GlobalPlan-v0's 0.1 m
  grids, rolls out on the scene's static occupancy at 0.1 m and chooses which
  way round, over or under each obstacle the path goes and in which order.
  When its roll-out misses the goal cell, A* on the same grid stands in and
  :attr:`GlobalLayer.fallbacks` counts it.
* **Post-processing (geometry, no learning):** the roll-out's cell centres
  are a 6-connected staircase with the detours the no-revisit decoding leaves
  in it. :func:`shorten_path` string-pulls it on a finer clearance grid
  (0.05 m, obstacles inflated 0.05 m as A*+APF's, and 0.05 m more below
  obstacles, where the wrist and forearm ride above the flange), keeping a
  corner only where a segment with that clearance cannot skip it, and
  :func:`armreflex.sw.astar_apf.resample` lays the waypoints at most 0.1 m
  apart. An APF tracker that follows the raw staircase is led into pockets
  (up under an overhanging board, round a detour loop beside a partition)
  where attraction and repulsion balance: on the cluttered scene 7 of 10
  floor episodes (seeds 1000–1009) oscillated ~0.55 m short of the goal for
  the whole 20 s.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np
from armreflex.sim.occupancy import OccupancyGrid
from armreflex.sw.astar_apf import PlanningError, inflate, plan_waypoints, resample

logger = logging.getLogger(__name__)

MOVES = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
"""The global layer's actions: one-cell moves +x, −x, +y, −y, +z, −z."""


def global_obs_dim(crop: int) -> int:
    """Length of :func:`global_observation`'s vector."""
    return crop**3 + 6


def global_observation(grid: OccupancyGrid, cell: np.ndarray, goal_cell: np.ndarray,
                       crop: int = 5) -> np.ndarray:
    """The global layer's observation (GlobalPlan-v0 and the HRL controller).

    Layout (float32): the ``crop³`` occupancy window centred on ``cell``
    (x-major, 1 = occupied or outside the grid), then (goal − cell centre)
    in m ÷ 0.5 clipped to ±4, then the cell centre in m (world frame).
    """
    half = crop // 2
    padded = np.pad(grid.occupied, half, constant_values=True)
    c = np.asarray(cell, dtype=int)
    window = padded[c[0]:c[0] + crop, c[1]:c[1] + crop, c[2]:c[2] + crop]
    rel = (np.asarray(goal_cell) - c) * grid.resolution_m / 0.5
    pos = grid.centre_of(c)
    return np.concatenate([window.reshape(-1).astype(np.float32),
                           np.clip(rel, -4.0, 4.0).astype(np.float32),
                           np.clip(pos, -4.0, 4.0).astype(np.float32)])


def _action_scores(policy: Any, obs: np.ndarray) -> np.ndarray:
    """Per-action preference (higher is better) of a global policy at one observation."""
    if hasattr(policy, "logits"):  # armreflex.sw.policy_io.MLPPolicy
        return np.asarray(policy.logits(obs), dtype=np.float64).reshape(6)
    if hasattr(policy, "policy") and hasattr(policy.policy, "get_distribution"):  # SB3 PPO
        import torch as th

        with th.no_grad():
            o = policy.policy.obs_to_tensor(obs)[0]
            probs = policy.policy.get_distribution(o).distribution.probs
        return probs.cpu().numpy().reshape(6)
    action, _ = policy.predict(obs, deterministic=True)
    scores = np.zeros(6)
    scores[int(action)] = 1.0
    return scores


def plan_with_policy(policy: Any, grid: OccupancyGrid, start_xyz: np.ndarray, goal_xyz: np.ndarray,
                     crop: int = 5, max_steps: int = 200,
                     avoid_revisits: bool = True) -> list[np.ndarray]:
    """Roll a trained global policy out on a grid; returns the waypoint cell centres.

    Greedy decoding takes the policy's best move. A deterministic policy on
    an egocentric window can oscillate between two cells whose windows look
    alike; with ``avoid_revisits`` the decoder takes the best-scoring move
    into a free cell not visited yet in this plan (falling back to the best
    free move when every neighbour was visited). Moves into occupied or
    outside cells are never taken.

    Parameters
    ----------
    policy : object
        An ``armreflex.sw.policy_io.MLPPolicy`` (argmax head), an SB3 PPO
        model, or anything with SB3's ``predict``.
    grid : OccupancyGrid
    start_xyz, goal_xyz : ndarray, shape (3,)
        World positions, m.
    crop : int
        Crop of the policy's observation.
    max_steps : int
        Move limit.
    avoid_revisits : bool
        Use the no-revisit decoding (else greedy).

    Returns
    -------
    list of ndarray
        Cell centres visited after the start; the goal cell is last when reached.
    """
    cell, goal = grid.cell_of(start_xyz), grid.cell_of(goal_xyz)
    shape = np.array(grid.occupied.shape)
    visited = {tuple(cell)}
    out: list[np.ndarray] = []
    for _ in range(max_steps):
        if np.array_equal(cell, goal):
            break
        scores = _action_scores(policy, global_observation(grid, cell, goal, crop))
        order = np.argsort(-scores, kind="stable")
        if not avoid_revisits:
            order = order[:1]
        free = []
        for a in order:
            new = cell + MOVES[int(a)]
            if np.all(new >= 0) and np.all(new < shape) and not grid.occupied[tuple(new)]:
                free.append(new)
        if not free:
            continue  # greedy decoding into a wall: stay (the env refuses the move too)
        fresh = [n for n in free if tuple(n) not in visited]
        cell = fresh[0] if fresh else free[0]
        visited.add(tuple(cell))
        out.append(grid.centre_of(cell))
    return out


GLOBAL_RESOLUTION_M = 0.1
"""Cell size of the global layer's grid, m (the PPO layer's training grid)."""
CLEARANCE_RESOLUTION_M = 0.05
"""Cell size of the clearance grid the roll-out is shortened on, m (A*+APF's grid)."""
CLEARANCE_INFLATE_M = 0.05
"""Obstacle inflation of the clearance grid, m (A*+APF's)."""
ARM_DROP_M = 0.05
"""Extra inflation of the clearance grid below obstacles, m: the wrist and forearm ride up to
~0.1 m above the flange point (``kinematics.arm_spheres``), the flange only ~0.03 m below them."""
WAYPOINT_SPACING_M = 0.1
"""Largest distance between consecutive waypoints after shortening, m."""


def segments_free(free: np.ndarray, grid: OccupancyGrid, a: np.ndarray, ends: np.ndarray,
                  near_a_m: float = 0.0, near_ends_m: np.ndarray | float = 0.0,
                  occupied: np.ndarray | None = None) -> np.ndarray:
    """Which straight segments ``a``→``ends[k]`` (m) run through free cells only.

    Each segment is sampled every quarter cell from ``a``, and at its end.
    Samples within ``near_a_m`` of ``a`` (``near_ends_m[k]`` of ``ends[k]``)
    are tested against ``occupied`` (the uninflated grid) instead of
    ``free``: an end point that lies in the inflation margin itself (a start
    or goal sampled near an obstacle) may still be left or approached, just
    not through an obstacle.

    Parameters
    ----------
    free : ndarray of bool
        Cells a segment may cross, indexed like ``grid``.
    grid : OccupancyGrid
        The grid whose cells index ``free`` (and ``occupied``).
    a : ndarray (3,)
        Common start of the segments, m.
    ends : ndarray (K, 3)
        Segment ends, m.
    near_a_m, near_ends_m : float, float or ndarray (K,)
        End-point laxity, m (0: none).
    occupied : ndarray of bool, optional
        The uninflated occupancy for the lax samples (default ``grid.occupied``).

    Returns
    -------
    ndarray of bool (K,)
    """
    a = np.asarray(a, dtype=np.float64).reshape(3)
    ends = np.asarray(ends, dtype=np.float64).reshape(-1, 3)
    if len(ends) == 0:
        return np.zeros(0, dtype=bool)
    length = np.linalg.norm(ends - a, axis=1)
    step = 0.25 * grid.resolution_m
    # samples every `step` from a, then the end itself: one segment's samples do not
    # depend on the other segments of the call
    along = np.minimum(np.arange(int(np.ceil(length.max() / step)) + 1)[None, :] * step,
                       length[:, None])
    t = np.divide(along, length[:, None], out=np.zeros_like(along), where=length[:, None] > 0)
    pts = a + t[:, :, None] * (ends - a)[:, None, :]
    idx = grid.cell_of(pts)
    ok = free[idx[..., 0], idx[..., 1], idx[..., 2]]
    near_ends = np.broadcast_to(np.asarray(near_ends_m, dtype=np.float64), length.shape)
    if near_a_m > 0 or np.any(near_ends > 0):
        occ = grid.occupied if occupied is None else occupied
        lax = (along <= near_a_m) | (length[:, None] - along <= near_ends[:, None])
        ok = np.where(lax, ~occ[idx[..., 0], idx[..., 1], idx[..., 2]], ok)
    return ok.all(axis=1)


def shorten_path(points: np.ndarray, grid: OccupancyGrid, free: np.ndarray,
                 margin_m: float = 0.0) -> np.ndarray:
    """String-pull a polyline on a clearance grid: its shortest shortcut through free segments.

    The result is the shortest subsequence of ``points`` (first and last
    kept, order kept) whose every hop is either a :func:`segments_free`
    segment or a step to the next point of the input. A step to the next
    point is always allowed, so a stretch the clearance grid cannot vouch
    for (a narrow passage, a point inside the inflation margin) is kept as
    the input has it: the route, its order and its side of each obstacle
    stay the input's, while loops and staircases that a free segment can cut
    are cut. Points outside ``free`` get ``margin_m`` of end-point laxity.

    Parameters
    ----------
    points : ndarray (P, 3)
        The polyline, m (the start first, the goal last).
    grid : OccupancyGrid
        The clearance grid (its cells index ``free``).
    free : ndarray of bool
        Cells a segment may cross (the grid's free cells after inflation).
    margin_m : float
        End-point laxity of :func:`segments_free` for points outside ``free``, m.

    Returns
    -------
    ndarray (Q, 3), Q ≤ P: a subsequence of ``points``.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    p = len(pts)
    if p <= 2:
        return pts.copy()
    idx = grid.cell_of(pts)
    lax = np.where(free[idx[:, 0], idx[:, 1], idx[:, 2]], 0.0, float(margin_m))
    cost = np.full(p, np.inf)
    parent = np.zeros(p, dtype=int)
    cost[0] = 0.0
    for i in range(p - 1):
        ends = pts[i + 1:]
        ok = segments_free(free, grid, pts[i], ends, lax[i], lax[i + 1:])
        ok[0] = True  # the input's own next step
        via = cost[i] + np.linalg.norm(ends - pts[i], axis=1)
        better = ok & (via < cost[i + 1:] - 1e-12)
        cost[i + 1:][better] = via[better]
        parent[i + 1:][better] = i
    keep = [p - 1]
    while keep[-1] != 0:
        keep.append(int(parent[keep[-1]]))
    return pts[keep[::-1]]


class GlobalLayer:
    """The deployed global layer: the PPO roll-out, shortened on a clearance grid, and replans.

    One implementation for the HRL controller and for the local layer's
    training env (``waypoints = "global"``), so the local layer learns on the
    waypoints it is deployed on. A plan is

    1. **the learned part**: :func:`plan_with_policy` rolls the PPO policy
       out on the world's static occupancy grid at ``resolution_m`` (0.1 m,
       the grid it was trained on). The roll-out chooses the route: around
       which side of each obstacle, over or under, in which order. When it
       does not reach the goal cell, A* on the same grid replaces it and the
       fallback is counted (:attr:`fallbacks`);
    2. **the post-processing**: the start, the roll-out's cell centres and
       the goal are string-pulled (:func:`shorten_path`) on a finer
       clearance grid (``clearance_resolution_m``, obstacles inflated by
       ``inflate_m``, the grid A*+APF plans on) and resampled to
       ``spacing_m``. The roll-out is a 6-connected staircase of cell
       centres, with detours (loops, back-and-forth moves) that the
       no-revisit decoding leaves in it; an APF tracker that follows such a
       staircase drives the arm into pockets, e.g. up under an overhanging
       board, where attraction and repulsion balance and the arm oscillates
       short of the goal. Shortening keeps only the corners that a segment
       with ``inflate_m`` of clearance (``inflate_m + arm_drop_m`` below
       obstacles) cannot skip, so the route stays the policy's while the
       waypoints become a taut, clear path;
    3. **where needed** (``where_needed``, on by default): when the shortened
       waypoints, string-pulled once more from the start, leave the single
       segment from the start to the goal (free on the clearance grid), the
       goal alone is the plan. On an open map the dense line of waypoints
       0.1 m apart only slows a local layer down (the goal is what it would
       steer to anyway); on dynamic-fast the floor went from 66.5 % to
       80.5 % behind it (n = 200, ``experiments/waypoints_where_needed.py``), and
       where the map needs a route (cluttered) the waypoints are the same.

    The PPO layer is what decides the route: a straight start–goal line
    instead (no global layer) leaves the floor at 0/10 on cluttered (tuning
    seeds 100000–100009), the raw roll-out at 4/10, the shortened roll-out at
    10/10. :attr:`fallbacks` counts the plans where A* stood in for it.

    Every ``period_s`` :meth:`check` replans from the end effector if the
    static map changed or the arm strayed more than ``replan_distance_m``
    from its waypoint.

    Parameters
    ----------
    policy : object or None
        A global policy (see :func:`plan_with_policy`); None: the goal is the
        only waypoint (SAC-only, the end-to-end baselines).
    period_s : float
        Period of the map and deviation check, s.
    replan_distance_m : float
        Deviation from the current waypoint that triggers a replan, m.
    resolution_m : float
        Cell size of the policy's grid, m.
    clearance_resolution_m : float or None
        Cell size of the clearance grid the roll-out is shortened on, m;
        None: no shortening (the raw roll-out, the layer before issue 10).
    inflate_m : float
        Obstacle inflation of the clearance grid, m.
    spacing_m : float
        Largest distance between consecutive waypoints, m.
    arm_drop_m : float
        Extra inflation below obstacles on the clearance grid, m (the arm's
        volume above the flange: see :data:`ARM_DROP_M`).
    where_needed : bool
        Hand over the goal alone where the start–goal segment is free on the
        clearance grid (step 3); False: the shortened roll-out on every map
        (the layer before the where-needed step). No effect without shortening.

    Attributes
    ----------
    plans, fallbacks : int
        Plans made and plans where A* replaced the roll-out (all episodes).
    latency_s : list of float
        Wall time of each plan, s.
    last_rollout : ndarray (W, 3)
        The last plan's roll-out (cell centres, then the goal), before shortening.
    """

    def __init__(self, policy: Any | None, period_s: float = 0.4,
                 replan_distance_m: float = 0.25,
                 resolution_m: float = GLOBAL_RESOLUTION_M,
                 clearance_resolution_m: float | None = CLEARANCE_RESOLUTION_M,
                 inflate_m: float = CLEARANCE_INFLATE_M,
                 spacing_m: float = WAYPOINT_SPACING_M,
                 arm_drop_m: float = ARM_DROP_M,
                 where_needed: bool = True) -> None:
        self.policy = policy
        self.where_needed = bool(where_needed)
        self.period_s = float(period_s)
        self.replan_distance_m = float(replan_distance_m)
        self.resolution_m = float(resolution_m)
        self.clearance_resolution_m = (None if clearance_resolution_m is None
                                       else float(clearance_resolution_m))
        self.inflate_m = float(inflate_m)
        self.spacing_m = float(spacing_m)
        self.arm_drop_m = float(arm_drop_m)
        self.plans = 0
        self.fallbacks = 0
        self.latency_s: list[float] = []
        self.last_rollout: np.ndarray = np.zeros((0, 3))
        self._grid_src: Any = None
        self._clearance: tuple[OccupancyGrid, np.ndarray] | None = None
        self._next_s = 0.0

    def _maps(self, world: Any) -> tuple[OccupancyGrid, tuple[OccupancyGrid, np.ndarray] | None]:
        """The policy's grid and the clearance grid with its free mask (rebuilt on a new map)."""
        grid = world.static_occupancy(self.resolution_m)
        res = self.clearance_resolution_m
        if res is None:
            self._clearance = None
        elif grid is not self._grid_src or self._clearance is None:
            fine = world.static_occupancy(res)
            cells = int(np.ceil(self.inflate_m / fine.resolution_m - 1e-9))
            blocked = inflate(fine.occupied, cells)
            for _ in range(int(np.ceil(self.arm_drop_m / fine.resolution_m - 1e-9))):
                blocked[:, :, :-1] |= blocked[:, :, 1:]
            self._clearance = (fine, ~blocked)
            if res != self.resolution_m:
                # the world caches one grid: make the policy's grid the cached one again,
                # so that check()'s identity test sees no change until the map changes
                grid = world.static_occupancy(self.resolution_m)
        self._grid_src = grid
        return grid, self._clearance

    def clearance_map(self, world: Any) -> tuple[OccupancyGrid, np.ndarray] | None:
        """The clearance grid of the world's map and its free mask (None: no shortening)."""
        return self._maps(world)[1]

    def waypoints(self, world: Any, start: np.ndarray) -> np.ndarray:
        """Plan waypoints from ``start`` to the world's goal, m (W, 3); the goal is last."""
        goal = np.asarray(world.goal_pos, dtype=np.float64)
        start = np.asarray(start, dtype=np.float64)
        if self.policy is None:
            return goal[None].copy()
        grid, clearance = self._maps(world)
        cells = plan_with_policy(self.policy, grid, start, goal)
        reached = len(cells) > 0 and np.array_equal(grid.cell_of(cells[-1]), grid.cell_of(goal))
        if not reached and not np.array_equal(grid.cell_of(start), grid.cell_of(goal)):
            self.fallbacks += 1
            try:
                cells = list(plan_waypoints(grid, start, goal, spacing_m=self.resolution_m))
            except PlanningError:
                cells = []
        pts = [c for c in cells if np.linalg.norm(c - goal) > 1e-9]
        self.last_rollout = np.array([*pts, goal])
        if clearance is None:
            return self.last_rollout.copy()
        fine, free = clearance
        margin = self.inflate_m + fine.resolution_m
        path = shorten_path(np.array([start, *pts, goal]), fine, free, margin_m=margin)
        wps = resample(path, self.spacing_m)[1:]
        if self.where_needed and len(shorten_path(np.array([start, *wps]), fine, free,
                                                  margin_m=margin)) <= 2:
            return wps[-1:].copy()  # the start-goal segment is free: the goal alone
        return wps

    def plan(self, world: Any, task: Any, start: np.ndarray) -> None:
        """Plan from ``start``; hand the waypoints to ``task`` (a ``sim.task.ReachTask``)."""
        t0 = time.perf_counter()
        task.set_waypoints(self.waypoints(world, np.asarray(start, dtype=np.float64)),
                           float(world.time_s))
        self.plans += 1
        self.latency_s.append(time.perf_counter() - t0)

    def reset(self, world: Any, task: Any) -> None:
        """The episode's first plan, from the end effector."""
        self._next_s = float(world.time_s) + self.period_s
        self.plan(world, task, np.asarray(world.ee_pos, dtype=np.float64))

    def check(self, world: Any, task: Any) -> bool:
        """The periodic check; replans and returns True when the map changed or the arm strayed."""
        if self.policy is None or world.time_s + 1e-9 < self._next_s:
            return False
        self._next_s = float(world.time_s) + self.period_s
        ee = np.asarray(world.ee_pos, dtype=np.float64)
        map_changed = world.static_occupancy(self.resolution_m) is not self._grid_src
        strayed = float(np.linalg.norm(task.waypoint - ee)) > self.replan_distance_m
        if not (map_changed or strayed):
            return False
        logger.debug("global layer: replanning (map changed=%s, strayed=%s)", map_changed, strayed)
        self.plan(world, task, ee)
        return True
