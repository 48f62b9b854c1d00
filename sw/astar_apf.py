"""The paper's classical baseline: A* over a voxel map, tracked by an artificial potential field.

* **A\\*** runs once per episode (and again when the static map changes) over a
  boolean voxel grid of the static obstacles in Cartesian space, 26-connected,
  with the Euclidean heuristic. Occupied voxels are inflated by
  ``inflate_m`` so that the path keeps the wrist clear, not just the flange
  point. The voxel path is shortened by line-of-sight pruning and resampled to
  waypoints at most ``spacing_m`` apart.
* **APF** tracks the waypoints at every decision: an attraction of the end
  effector to the current waypoint (mapped to the joints with a damped
  pseudo-inverse of the flange Jacobian) plus a Khatib repulsion from every
  obstacle whose surface is within ``d0 = 0.5 m`` of the arm, applied at the
  arm's collision sphere nearest to the obstacle and mapped with that
  sphere's Jacobian transpose. The sum is clipped to ±0.1 rad per joint.

The planner talks to the world only through :class:`armreflex.sim.world.World`'s
public state, so the same code runs closed loop on every scene.
"""

from __future__ import annotations

import heapq
import itertools
import logging
from dataclasses import dataclass

import numpy as np
from armreflex.sim import kinematics
from armreflex.sw.global_plan import eq1_advance

logger = logging.getLogger(__name__)

D0_M = 0.5  # paper: influence radius of the potential field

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
    occupied: np.ndarray,
    origin_m: np.ndarray,
    resolution_m: float,
    start_xyz: np.ndarray,
    goal_xyz: np.ndarray,
    *,
    inflate_m: float = 0.05,
    spacing_m: float = 0.1,
) -> np.ndarray:
    """Cartesian waypoints from ``start_xyz`` to ``goal_xyz`` around static obstacles.

    Parameters
    ----------
    occupied : ndarray of bool, shape (nx, ny, nz)
        Static occupancy; voxel (i, j, k) is centred at ``origin_m + (ijk + 0.5) * resolution_m``.
    origin_m : ndarray, shape (3,)
        World position of the grid's lower corner, m.
    resolution_m : float
        Voxel edge, m.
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
    origin = np.asarray(origin_m, dtype=np.float64)
    start_xyz = np.asarray(start_xyz, dtype=np.float64)
    goal_xyz = np.asarray(goal_xyz, dtype=np.float64)
    free = ~inflate(occupied, int(np.ceil(inflate_m / resolution_m - 1e-9)))
    shape = np.array(occupied.shape)

    def to_idx(p: np.ndarray) -> tuple[int, int, int]:
        i = np.clip(np.floor((p - origin) / resolution_m).astype(np.int64), 0, shape - 1)
        return tuple(int(v) for v in i)

    s = _nearest_free(free, to_idx(start_xyz))
    g = _nearest_free(free, to_idx(goal_xyz))
    path = astar(free, s, g) if s is not None and g is not None else None
    if path is None:
        raise PlanningError(f"A*: no path from {start_xyz.round(3)} to goal {goal_xyz.round(3)}")
    corners = [origin + (p + 0.5) * resolution_m for p in prune(free, path)]
    pts = np.vstack([start_xyz, *corners[1:-1], goal_xyz])
    return resample(pts, spacing_m)[1:]


@dataclass
class APFGains:
    """Gains of the potential-field tracker.

    Attributes
    ----------
    k_att : float
        Attraction gain, 1/decision: Cartesian step = k_att × (waypoint − EE).
    max_step_m : float
        Largest Cartesian attraction step per decision, m.
    eta : float
        Repulsion coefficient (the paper's η = 10 sets the scale of eq. 8).
    rep_scale : float
        Converts the repulsive force into a joint step, rad per (N·m-equivalent).
    d0_m : float
        Influence radius, m.
    goal_fade_m : float
        Within this distance of the goal the repulsion fades as (d/goal_fade)², m.
    """

    k_att: float = 0.5
    max_step_m: float = 0.04
    eta: float = 10.0
    rep_scale: float = 2e-5
    d0_m: float = D0_M
    goal_fade_m: float = 0.1


class AStarAPFPlanner:
    """A* waypoints + APF tracking, the paper's classical baseline.

    Parameters
    ----------
    resolution_m : float
        Voxel edge of the A* grid, m.
    gains : APFGains, optional
        Potential-field gains.
    """

    name = "astar-apf"

    def __init__(self, resolution_m: float = 0.05, gains: APFGains | None = None) -> None:
        self.resolution_m = resolution_m
        self.gains = gains or APFGains()
        self.waypoints = np.zeros((0, 3))
        self.index = 0

    def reset(self, world) -> None:
        """Plan the A* waypoints for the world's current episode."""
        grid = world.static_occupancy(self.resolution_m)
        self.waypoints = plan_waypoints(
            grid.occupied, grid.origin, grid.resolution_m, world.ee_pos, world.goal_pos
        )
        self.index = 0
        logger.debug("A*: %d waypoints", len(self.waypoints))

    @property
    def waypoint(self) -> np.ndarray:
        """The waypoint being tracked, m."""
        return self.waypoints[self.index]

    def act(self, world) -> np.ndarray:
        """One APF decision: a joint step Δq in rad, clipped to ±max_dq."""
        ee = world.ee_pos
        self.index = eq1_advance(self.waypoints, self.index, ee)
        cl = world.clearance()
        return apf_step(world.q, ee, self.waypoint, world.goal_pos, cl.arm_points,
                        cl.obstacle_points, self.gains, world.config.max_dq_rad)


def apf_step(
    q: np.ndarray,
    ee: np.ndarray,
    waypoint: np.ndarray,
    goal: np.ndarray,
    arm_points: np.ndarray,
    obstacle_points: np.ndarray,
    gains: APFGains | None = None,
    max_dq_rad: float = 0.1,
) -> np.ndarray:
    """The potential-field joint step: attraction to the waypoint plus repulsion.

    Attraction: the Cartesian step ``k_att·(waypoint − EE)``, capped at
    ``max_step_m``, through a damped pseudo-inverse of the flange Jacobian.
    Repulsion (Khatib): for every obstacle whose closest point is within
    ``d0`` of the arm, ``η (1/d − 1/d0) / d²`` along the outward normal at the
    arm's closest point, mapped with that point's Jacobian transpose and
    faded out near the goal (Ge & Cui). The sum is clipped to ±max_dq.

    Parameters
    ----------
    q : ndarray (6,)
        Joint angles, rad.
    ee, waypoint, goal : ndarray (3,)
        End effector, current waypoint and final goal, m.
    arm_points, obstacle_points : ndarray (N, 3)
        Closest arm point and closest obstacle point per obstacle, m.
    gains : APFGains, optional
    max_dq_rad : float
        Per-joint clip, rad.

    Returns
    -------
    ndarray (6,), rad.
    """
    g = gains or APFGains()
    q = np.asarray(q, dtype=np.float64)
    ee = np.asarray(ee, dtype=np.float64)
    step = g.k_att * (np.asarray(waypoint, dtype=np.float64) - ee)
    norm = np.linalg.norm(step)
    if norm > g.max_step_m:
        step *= g.max_step_m / norm
    J = kinematics.position_jacobian(q)
    dq = J.T @ np.linalg.solve(J @ J.T + 0.05**2 * np.eye(3), step)
    a = np.asarray(arm_points, dtype=np.float64).reshape(-1, 3)
    o = np.asarray(obstacle_points, dtype=np.float64).reshape(-1, 3)
    away = a - o
    d = np.linalg.norm(away, axis=1)
    near = np.flatnonzero((d < g.d0_m) & (d > 1e-9))
    if len(near):
        di = np.maximum(d[near], 0.01)
        n = away[near] / d[near, None]
        magnitude = g.eta * (1.0 / di - 1.0 / g.d0_m) / di**2
        centres, _ = kinematics.arm_spheres(q)
        nearest = np.argmin(
            np.linalg.norm(centres[None, :, :] - a[near, None, :], axis=2), axis=1
        )
        Jp = kinematics.point_jacobians(q, a[near], kinematics.SPHERE_LINKS[nearest])
        rep = g.rep_scale * np.einsum("p,pij,pi->j", magnitude, Jp, n)
        # Ge & Cui's modified repulsion: fade it out near the goal, so that the
        # goal is not left at an equilibrium beside an obstacle (GNRON).
        fade = min(1.0, float(np.linalg.norm(np.asarray(goal) - ee)) / g.goal_fade_m) ** 2
        dq = dq + fade * rep
    return np.clip(dq, -max_dq_rad, max_dq_rad)
