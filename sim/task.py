"""The reach task: waypoints, the paper's eq.-1 advance, the stall advance and success.

As in panda-gym, the robot (:class:`armreflex.sim.world.World`), the task and
the env are separate. A :class:`ReachTask` holds the path the end effector
follows to the goal and decides when a waypoint counts as reached and when
the episode is a success. It has no reward: the training env
(``armreflex.training.envs``) adds one. The HRL controller, the A*+APF
tracker and the training env all drive the same class; they differ only in
the waypoints they lay and whether the stall advance is on.

Rules
-----
* **Eq. 1** (the paper): while the end effector is within ``eps_m`` (ε = 0.05 m)
  of the current waypoint, move on to the next one. The last waypoint, the
  goal, is never passed.
* **Stall advance** (``stall_s`` set): a waypoint laid next to an obstacle can
  sit inside the potential field's equilibrium, a few centimetres beyond ε.
  When the end effector is within ``2ε`` of an *intermediate* waypoint and has
  not come ``stall_progress_m`` (1 cm) closer for ``stall_s``, the waypoint
  counts as reached. The goal is never skipped.
* **Success**: the end effector within ``goal_tolerance_m`` of the goal,
  ``‖ee − goal‖ ≤ goal_tolerance_m`` (:func:`goal_reached`, which the world's
  termination uses too).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

EPSILON_M = 0.05
"""Paper eq. 1: a waypoint counts as reached within this distance, m."""
GOAL_TOLERANCE_M = 0.02
"""Default success radius around the goal, m."""
STALL_S = 0.8
"""Default stall time of the stall advance, s: shared by the HRL controller and A*+APF."""
STALL_PROGRESS_M = 0.01
"""Progress towards a waypoint that resets the stall timer, m."""


class TaskError(ValueError):
    """A bad task setting or waypoint array (named in the message)."""


def goal_reached(ee: np.ndarray, goal: np.ndarray, tolerance_m: float) -> bool:
    """The one success test: ``‖ee − goal‖ ≤ tolerance_m``.

    Parameters
    ----------
    ee, goal : ndarray (3,)
        End effector and goal, m.
    tolerance_m : float
        Success radius, m.

    Returns
    -------
    bool
    """
    d = np.asarray(ee, dtype=np.float64) - np.asarray(goal, dtype=np.float64)
    return bool(float(np.linalg.norm(d)) <= tolerance_m)


def eq1_advance(
    waypoints: Sequence[np.ndarray] | np.ndarray, index: int, ee: np.ndarray,
    eps_m: float = EPSILON_M,
) -> int:
    """The paper's eq. 1 trigger: move past every waypoint the end effector is within ε of.

    Parameters
    ----------
    waypoints : sequence of ndarray (3,)
        The path; the last one (the goal) is never passed.
    index : int
        Current waypoint index.
    ee : ndarray (3,)
        End-effector position, m.
    eps_m : float
        Trigger distance ε, m.

    Returns
    -------
    int
        The new current waypoint index (≥ ``index``).
    """
    while index < len(waypoints) - 1 and np.linalg.norm(waypoints[index] - ee) < eps_m:
        index += 1
    return index


class ReachTask:
    """Follow waypoints to a goal (see the module docstring).

    Parameters
    ----------
    eps_m : float
        Eq. 1 trigger distance ε, m.
    goal_tolerance_m : float
        Success radius, m.
    stall_s : float or None
        Stall time after which an intermediate waypoint within ``2ε`` counts
        as reached, s; ``None`` switches the stall advance off.

    Attributes
    ----------
    waypoints : ndarray (W, 3)
        The path; the last row is the goal.
    index : int
        The current waypoint.
    stall_skips : int
        Waypoints passed by the stall advance since construction.
    """

    def __init__(self, eps_m: float = EPSILON_M, goal_tolerance_m: float = GOAL_TOLERANCE_M,
                 stall_s: float | None = None) -> None:
        for name, v in (("eps_m", eps_m), ("goal_tolerance_m", goal_tolerance_m)):
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise TaskError(f"ReachTask.{name}: must be a finite number > 0, got {v!r}")
        if stall_s is not None and not (isinstance(stall_s, int | float) and stall_s > 0):
            raise TaskError(f"ReachTask.stall_s: must be > 0 or None, got {stall_s!r}")
        self.eps_m = float(eps_m)
        self.goal_tolerance_m = float(goal_tolerance_m)
        self.stall_s = stall_s
        self.waypoints = np.zeros((0, 3))
        self.index = 0
        self.stall_skips = 0
        self._tail_m = np.zeros(0)
        self._best_dist_m = math.inf
        self._best_time_s = 0.0

    def set_waypoints(self, waypoints: Sequence[np.ndarray] | np.ndarray, time_s: float) -> None:
        """Start following a new path (its last row is the goal) from its first waypoint.

        Raises
        ------
        TaskError
            When ``waypoints`` is not a non-empty (W, 3) array of finite values.
        """
        wps = np.asarray(waypoints, dtype=np.float64)
        if wps.ndim != 2 or wps.shape[1:] != (3,) or len(wps) == 0:
            raise TaskError(f"ReachTask.waypoints: expected a (W>0, 3) array, got {wps.shape}")
        if not np.all(np.isfinite(wps)):
            raise TaskError("ReachTask.waypoints: non-finite value")
        self.waypoints = wps
        self.index = 0
        seg = np.linalg.norm(np.diff(wps, axis=0), axis=1)
        # _tail_m[i]: path length from waypoint i to the goal along the waypoints
        self._tail_m = np.concatenate([np.cumsum(seg[::-1])[::-1], [0.0]])
        self._restart_stall(time_s)

    @property
    def goal(self) -> np.ndarray:
        """The last waypoint, m."""
        return self.waypoints[-1]

    @property
    def waypoint(self) -> np.ndarray:
        """The current waypoint, m."""
        return self.waypoints[self.index]

    def _restart_stall(self, time_s: float) -> None:
        self._best_dist_m, self._best_time_s = math.inf, float(time_s)

    def advance(self, ee: np.ndarray, time_s: float) -> int:
        """Apply eq. 1, then the stall advance; returns how many waypoints were passed.

        Parameters
        ----------
        ee : ndarray (3,)
            End-effector position, m.
        time_s : float
            Simulated time, s.
        """
        before = self.index
        index = eq1_advance(self.waypoints, before, ee, self.eps_m)
        if index != before:
            self.index = index
            self._restart_stall(time_s)
        if self.stall_s is not None and self.index < len(self.waypoints) - 1:
            d = float(np.linalg.norm(self.waypoints[self.index] - ee))
            if d < self._best_dist_m - STALL_PROGRESS_M:
                self._best_dist_m, self._best_time_s = d, float(time_s)
            elif d < 2 * self.eps_m and time_s - self._best_time_s > self.stall_s:
                self.stall_skips += 1
                self.index += 1
                self._restart_stall(time_s)
        return self.index - before

    def remaining_path_m(self, ee: np.ndarray) -> float:
        """Path length from ``ee`` via the current waypoint and the rest to the goal, m."""
        ee = np.asarray(ee, dtype=np.float64)
        return float(np.linalg.norm(self.waypoint - ee)) + float(self._tail_m[self.index])

    def is_success(self, ee: np.ndarray) -> bool:
        """The end effector within ``goal_tolerance_m`` of the goal (:func:`goal_reached`)."""
        return goal_reached(ee, self.goal, self.goal_tolerance_m)
