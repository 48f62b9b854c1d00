"""The paper's classical baseline: A* over a voxel map, tracked by an artificial potential field.

* **A\\*** runs once per episode (and again when the static map changes) over a
  boolean voxel grid of the static obstacles in Cartesian space, 26-connected,
  with the Euclidean heuristic. Occupied voxels are inflated by
  ``inflate_m`` so that the path keeps the wrist clear, not just the flange
  point. The voxel path is shortened by line-of-sight pruning and resampled to
  waypoints at most ``spacing_m`` apart.
* **APF** (:func:`armreflex.sw.apf.apf_step`) tracks the waypoints at every
  decision; the waypoints advance through the same
  :class:`armreflex.sim.task.ReachTask` as the HRL controller's: the paper's
  eq. 1 and the stall advance (``stall_s``), so the baseline is not left in a
  potential-field equilibrium beside a waypoint that the learned planner
  would skip. Its repulsion gains (:data:`TUNED_GAINS`) come from a sweep on
  training seeds (``scripts/sweep_astar_apf.py``, ``reports/astar_sweep.md``).

The planner reads the world through its per-decision snapshot
(:meth:`armreflex.sim.world.World.snapshot`) and PyBullet's clearance of the
obstacles, so the same code runs closed loop on every scene.
"""

from __future__ import annotations

import heapq
import itertools
import logging

import numpy as np
from armreflex.sim.occupancy import OccupancyGrid
from armreflex.sim.task import STALL_S, ReachTask
from armreflex.sw.apf import APFGains, apf_step, gains_at_period

logger = logging.getLogger(__name__)

_NEIGHBOURS = np.array(
    [d for d in itertools.product((-1, 0, 1), repeat=3) if d != (0, 0, 0)], dtype=np.int64
)
_STEP_COST = np.linalg.norm(_NEIGHBOURS, axis=1)


class PlanningError(ValueError):
    """A* found no path between the start and the goal."""


def inflate(occupied: np.ndarray, cells: int) -> np.ndarray:
    """Dilate a boolean voxel grid by a cube of ``cells`` voxels on each side.

    Parameters
    ----------
    occupied : ndarray of bool, shape (nx, ny, nz)
    cells : int
        Dilation radius in voxels (0 returns a copy).

    Returns
    -------
    ndarray of bool, same shape.
    """
    out = occupied.copy()
    for _ in range(max(0, cells)):
        grown = out.copy()
        for axis in range(3):
            grown |= np.roll(out, 1, axis=axis) & _edge_mask(out.shape, axis, 1)
            grown |= np.roll(out, -1, axis=axis) & _edge_mask(out.shape, axis, -1)
        out = grown
    return out


def _edge_mask(shape: tuple[int, ...], axis: int, shift: int) -> np.ndarray:
    mask = np.ones(shape, dtype=bool)
    index = [slice(None)] * 3
    index[axis] = 0 if shift > 0 else -1
    mask[tuple(index)] = False
    return mask


def _nearest_free(free: np.ndarray, idx: tuple[int, int, int]) -> tuple[int, int, int] | None:
    if free[idx]:
        return idx
    cells = np.argwhere(free)
    if len(cells) == 0:
        return None
    k = int(np.argmin(np.sum((cells - np.array(idx)) ** 2, axis=1)))
    return tuple(int(v) for v in cells[k])


def astar(
    free: np.ndarray, start: tuple[int, int, int], goal: tuple[int, int, int]
) -> list[tuple[int, int, int]] | None:
    """A* over a 26-connected voxel grid.

    Parameters
    ----------
    free : ndarray of bool, shape (nx, ny, nz)
        True where the end effector may pass.
    start, goal : tuple of int
        Voxel indices; both must be free.

    Returns
    -------
    list of voxel indices from start to goal, or None when no path exists.
    """
    shape = np.array(free.shape)
    goal_arr = np.array(goal)
    g_cost = {start: 0.0}
    parent: dict[tuple[int, int, int], tuple[int, int, int]] = {}
    heap = [(float(np.linalg.norm(np.array(start) - goal_arr)), 0.0, start)]
    closed: set[tuple[int, int, int]] = set()
    while heap:
        _, g, node = heapq.heappop(heap)
        if node in closed:
            continue
        if node == goal:
            path = [node]
            while node in parent:
                node = parent[node]
                path.append(node)
            return path[::-1]
        closed.add(node)
        nbrs = np.array(node) + _NEIGHBOURS
        ok = np.all((nbrs >= 0) & (nbrs < shape), axis=1)
        nbrs, costs = nbrs[ok], _STEP_COST[ok]
        keep = free[nbrs[:, 0], nbrs[:, 1], nbrs[:, 2]]
        nbrs, costs = nbrs[keep], costs[keep]
        h = np.linalg.norm(nbrs - goal_arr, axis=1)
        for nb, c, hn in zip(map(tuple, nbrs.tolist()), costs, h, strict=True):
            if nb in closed:
                continue
            ng = g + float(c)
            if ng < g_cost.get(nb, np.inf):
                g_cost[nb] = ng
                parent[nb] = node
                heapq.heappush(heap, (ng + float(hn), ng, nb))
    return None


def _line_free(free: np.ndarray, a: np.ndarray, b: np.ndarray) -> bool:
    n = int(np.ceil(np.max(np.abs(b - a)) * 2)) + 1
    pts = np.rint(a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)).astype(np.int64)
    return bool(np.all(free[pts[:, 0], pts[:, 1], pts[:, 2]]))


def prune(free: np.ndarray, path: list[tuple[int, int, int]]) -> list[np.ndarray]:
    """Shorten a voxel path by line-of-sight pruning (greedy, from the start)."""
    pts = [np.array(p, dtype=np.float64) for p in path]
    out, i = [pts[0]], 0
    while i < len(pts) - 1:
        j = len(pts) - 1
        while j > i + 1 and not _line_free(free, pts[i], pts[j]):
            j -= 1
        out.append(pts[j])
        i = j
    return out


def resample(points: np.ndarray, spacing_m: float) -> np.ndarray:
    """Insert points so that consecutive waypoints are at most ``spacing_m`` apart."""
    out = [points[0]]
    for a, b in itertools.pairwise(points):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / spacing_m)))
        out.extend(a + (b - a) * (k / n) for k in range(1, n + 1))
    return np.array(out)


def plan_waypoints(
    grid: OccupancyGrid,
    start_xyz: np.ndarray,
    goal_xyz: np.ndarray,
    *,
    inflate_m: float = 0.05,
    spacing_m: float = 0.1,
) -> np.ndarray:
    """Cartesian waypoints from ``start_xyz`` to ``goal_xyz`` around static obstacles.

    Parameters
    ----------
    grid : OccupancyGrid
        Static occupancy (:mod:`armreflex.sim.occupancy` convention).
    start_xyz, goal_xyz : ndarray, shape (3,)
        World positions, m.
    inflate_m : float
        Obstacle inflation, m.
    spacing_m : float
        Largest distance between consecutive waypoints, m.

    Returns
    -------
    ndarray, shape (W, 3)
        Waypoints after the start; the last one is exactly ``goal_xyz``.

    Raises
    ------
    PlanningError
        When the goal cannot be reached in the grid.
    """
    start_xyz = np.asarray(start_xyz, dtype=np.float64)
    goal_xyz = np.asarray(goal_xyz, dtype=np.float64)
    free = ~inflate(grid.occupied, int(np.ceil(inflate_m / grid.resolution_m - 1e-9)))
    s = _nearest_free(free, grid.index_of(start_xyz))
    g = _nearest_free(free, grid.index_of(goal_xyz))
    path = astar(free, s, g) if s is not None and g is not None else None
    if path is None:
        raise PlanningError(f"A*: no path from {start_xyz.round(3)} to goal {goal_xyz.round(3)}")
    corners = [grid.centre_of(p) for p in prune(free, path)]
    pts = np.vstack([start_xyz, *corners[1:-1], goal_xyz])
    return resample(pts, spacing_m)[1:]


TUNED_GAINS = APFGains(rep_scale=1e-5, goal_fade_m=0.1)
"""The A*+APF baseline's gains: the best point of ``scripts/sweep_astar_apf.py`` on
training seeds (``reports/astar_sweep.md``; the script fails if this is not it), its
goal fade included (0.1 m beat the learned planners' 0.3 m there). The learned planners'
``dq_hint`` keeps :class:`~armreflex.sw.apf.APFGains`' defaults, the prior their last
training stage ran behind."""


class AStarAPFPlanner:
    """A* waypoints + APF tracking, the paper's classical baseline.

    Parameters
    ----------
    resolution_m : float
        Voxel edge of the A* grid, m.
    gains : APFGains, optional
        Potential-field gains.
    stall_s : float or None
        The shared stall advance (:class:`~armreflex.sim.task.ReachTask`); None: off.
    """

    name = "astar-apf"

    def __init__(self, resolution_m: float = 0.05, gains: APFGains | None = None,
                 stall_s: float | None = STALL_S) -> None:
        self.resolution_m = resolution_m
        self.gains = gains or APFGains()
        self.stall_s = stall_s
        self.task = ReachTask(stall_s=stall_s)
        self._step_gains = self.gains

    def episode_stats(self) -> dict[str, int]:
        """This episode's stall skips."""
        return {"stall_skips": self.task.stall_skips}

    def reset(self, world) -> None:
        """Plan the A* waypoints for the world's current episode.

        The APF step runs at the world's decision period (:meth:`APFGains.at_period`).
        """
        self._step_gains = gains_at_period(self.gains, world.config.decision_period_s)
        self.task = ReachTask(goal_tolerance_m=world.config.goal_tolerance_m,
                              stall_s=self.stall_s)
        grid = world.static_occupancy(self.resolution_m)
        self.task.set_waypoints(plan_waypoints(grid, world.ee_pos, world.goal_pos), world.time_s)
        logger.debug("A*: %d waypoints", len(self.task.waypoints))

    @property
    def waypoints(self) -> np.ndarray:
        """The A* waypoints of this episode, m (W, 3)."""
        return self.task.waypoints

    @property
    def waypoint(self) -> np.ndarray:
        """The waypoint being tracked, m."""
        return self.task.waypoint

    def act(self, world) -> np.ndarray:
        """One APF decision: a joint step Δq in rad, clipped to the world's ±max_dq.

        The obstacles' closest points come from PyBullet
        (:meth:`~armreflex.sim.world.World.clearance`), the table's from the
        snapshot, as the HRL controller sees it.
        """
        st = world.snapshot()
        self.task.advance(st.ee_pos, st.time_s)
        cl = world.clearance()
        return apf_step(st.q, st.ee_pos, self.task.waypoint, st.goal_pos, cl.arm_points,
                        cl.obstacle_points, self._step_gains, world.config.max_dq_rad,
                        frames=st.dh_frames, spheres_m=st.spheres_m,
                        table=(st.table_arm_point_m, st.table_point_m))
