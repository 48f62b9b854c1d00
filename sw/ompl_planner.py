"""What a user would pick today: RRT-Connect from OMPL in joint space, tracked by the APF tracker.

The planner plans the six joints from the arm's configuration to the
episode's goal configuration (``World.goal_q``) with OMPL's RRT-Connect (or
AORRTC), against the project's collision model: the arm's collision spheres
(:func:`armreflex.sim.kinematics.arm_spheres`) must keep ``margin_m`` from
every static obstacle and from the table
(:func:`armreflex.sim.scene.arm_clearance_estimate`). The path is shortened
with OMPL's path simplifier (vertex reduction, then partial shortcuts), mapped
and tracked in joint space with the potential field's repulsion from the
sensed obstacles (see :class:`OMPLPlanner`); its Cartesian image
(``waypoints``, ``spacing_m`` apart) is kept for plots.

In a scene with moving obstacles it checks, every ``replan_period_s`` (the
global period), whether a moving obstacle at its sensed position blocks the
rest of the path, and if so replans from the current configuration with
every moving obstacle added to the collision model as a sphere at its sensed
position, inflated by ``dynamic_margin_m``. A replan that finds no path keeps the previous one
(counted in :attr:`OMPLPlanner.failed_plans`).

Determinism: OMPL's samplers draw their seeds from one process-wide
generator, so each plan reseeds it (``ompl.util.RNG.setSeed``) from the
episode seed and the plan's number, and stops after a budget of
``max_checks`` validity checks rather than after a wall-clock time. The same
episode therefore gives the same path on an idle or a busy machine, whatever
ran before in the process. The planning time is measured and reported
(:attr:`OMPLPlanner.plan_times_s`), never used.
"""

from __future__ import annotations

import itertools
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from armreflex.sim import kinematics as kin
from armreflex.sim.scene import arm_clearance_estimate
from armreflex.sw.apf import GAINS_PERIOD_S, APFGains, apf_step, gains_at_period
from armreflex.sw.astar_apf import resample

logger = logging.getLogger(__name__)

PLANNERS = ("rrtconnect", "aorrtc")
BLOCK_CHECK_STRIDE = 5  # path samples (0.02 rad apart) between two blocking checks


class OMPLPlanningError(ValueError):
    """A bad planner option or a start/goal configuration in collision."""


@dataclass(frozen=True)
class OMPLConfig:
    """Options of the OMPL baseline.

    Attributes
    ----------
    planner : {"rrtconnect", "aorrtc"}
        OMPL planner.
    range_rad : float
        Largest tree extension, rad (joint-space Euclidean).
    margin_m : float
        Clearance the arm spheres keep from static obstacles and the table, m.
    dynamic_margin_m : float
        Inflation of the moving obstacles at a replan, m.
    resolution : float
        Motion-check resolution as a fraction of the joint space's extent.
    max_checks : int
        Validity-check budget of one plan (a deterministic stop).
    simplify_steps : int
        Steps of vertex reduction and of partial shortcutting.
    spacing_m : float
        Largest distance between consecutive Cartesian waypoints, m.
    replan_period_s : float
        Replanning period in scenes with moving obstacles, s (the global period).
    joint_span_rad : float
        The joint space is the start configuration ± this span, within the
        UR5's limits, rad.
    """

    planner: str = "rrtconnect"
    range_rad: float = 0.3
    margin_m: float = 0.03
    dynamic_margin_m: float = 0.05
    resolution: float = 0.002
    max_checks: int = 200_000
    simplify_steps: int = 200
    spacing_m: float = 0.05
    replan_period_s: float = 0.4
    joint_span_rad: float = np.pi

    def __post_init__(self) -> None:
        if self.planner not in PLANNERS:
            raise OMPLPlanningError(f"planner={self.planner!r}: expected one of {PLANNERS}")
        for name in ("range_rad", "resolution", "spacing_m", "replan_period_s",
                     "joint_span_rad"):
            if not getattr(self, name) > 0:
                raise OMPLPlanningError(f"{name}={getattr(self, name)!r}: must be positive")
        if self.max_checks < 1 or self.simplify_steps < 0:
            raise OMPLPlanningError("max_checks must be >= 1 and simplify_steps >= 0")


def plan_joint_path(
    scene: Any,
    start_q: np.ndarray,
    goal_q: np.ndarray,
    seed: int,
    config: OMPLConfig | None = None,
    dyn_pos: np.ndarray | None = None,
    dyn_r: np.ndarray | None = None,
) -> np.ndarray | None:
    """A collision-free joint path from ``start_q`` to ``goal_q``, or None.

    Parameters
    ----------
    scene : Scene
        Supplies the static obstacles.
    start_q, goal_q : ndarray (6,)
        Joint configurations, rad.
    seed : int
        Seed of this plan (OMPL's generator is reseeded with it).
    config : OMPLConfig, optional
    dyn_pos : ndarray (N, 3), optional
        Moving obstacles to avoid as spheres at these centres, m (those the start
        or goal configuration already overlaps are left out: the tracker's repulsion
        handles them).
    dyn_r : ndarray (N,), optional
        Their radii, already inflated, m.

    Returns
    -------
    ndarray (P, 6) or None
        The simplified path, start first and goal last; None when no path
        was found within the check budget.

    Raises
    ------
    OMPLPlanningError
        When the start or the goal configuration is itself in collision.
    """
    from ompl import util as ou

    cfg = config or OMPLConfig()
    dyn_pos = np.zeros((0, 3)) if dyn_pos is None else np.asarray(dyn_pos, dtype=np.float64)
    dyn_r = np.zeros(0) if dyn_r is None else np.asarray(dyn_r, dtype=np.float64)
    start_q = np.asarray(start_q, dtype=np.float64)
    goal_q = np.asarray(goal_q, dtype=np.float64)

    def clear(q: np.ndarray) -> bool:
        obstacle_m, table_m = arm_clearance_estimate(scene, q, dyn_pos, dyn_r)
        return obstacle_m > cfg.margin_m and table_m > cfg.margin_m

    if len(dyn_pos):  # a moving obstacle already at the start or goal is the field's job
        dyn_pos, dyn_r = _clear_of_ends(start_q, goal_q, dyn_pos, dyn_r, cfg.margin_m)
    for name, q in (("start", start_q), ("goal", goal_q)):
        if not clear(q):
            raise OMPLPlanningError(f"OMPL: the {name} configuration is in collision")

    ou.setLogLevel(ou.LOG_NONE)
    ou.RNG.setSeed(int(seed) % 2_147_483_646 + 1)  # before any sampler of this plan exists
    return _solve(_joint_space(start_q, goal_q, cfg), clear, start_q, goal_q, cfg)


def _clear_of_ends(start_q: np.ndarray, goal_q: np.ndarray, dyn_pos: np.ndarray,
                   dyn_r: np.ndarray, margin_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The moving obstacles farther than ``margin_m`` from the arm at both ends of the plan."""
    keep = np.ones(len(dyn_pos), dtype=bool)
    for q in (start_q, goal_q):
        centres, radii = kin.arm_spheres(q)
        d = np.linalg.norm(centres[:, None] - dyn_pos[None], axis=2) - radii[:, None]
        keep &= np.min(d, axis=0) - dyn_r > margin_m
    return dyn_pos[keep], dyn_r[keep]


def _joint_space(start_q: np.ndarray, goal_q: np.ndarray, cfg: OMPLConfig) -> Any:
    """OMPL's 6-D joint space, ``joint_span_rad`` around the start within the joint limits.

    The bounds always take in the goal.
    """
    from ompl import base as ob

    space = ob.RealVectorStateSpace(6)
    bounds = ob.RealVectorBounds(6)
    lo = np.maximum(start_q - cfg.joint_span_rad, kin.JOINT_LOWER)
    hi = np.minimum(start_q + cfg.joint_span_rad, kin.JOINT_UPPER)
    for j in range(6):
        bounds.setLow(j, float(min(lo[j], goal_q[j])))
        bounds.setHigh(j, float(max(hi[j], goal_q[j])))
    space.setBounds(bounds)
    return space


def _solve(space: Any, clear: Callable[[np.ndarray], bool], start_q: np.ndarray,
           goal_q: np.ndarray, cfg: OMPLConfig) -> np.ndarray | None:
    """Plan from ``start_q`` to ``goal_q`` in ``space`` within ``max_checks`` validity checks.

    Returns
    -------
    ndarray (P, 6) or None
        The simplified path with the exact ends; None without an exact solution.
    """
    from ompl import base as ob
    from ompl import geometric as og

    setup = og.SimpleSetup(space)
    checks = [0]

    def valid(state: Any) -> bool:
        checks[0] += 1
        return clear(np.array([state[j] for j in range(6)]))

    setup.setStateValidityChecker(valid)
    si = setup.getSpaceInformation()
    si.setStateValidityCheckingResolution(cfg.resolution)
    start, goal = space.allocState(), space.allocState()
    for j in range(6):
        start[j], goal[j] = float(start_q[j]), float(goal_q[j])
    setup.setStartAndGoalStates(start, goal)
    planner = og.RRTConnect(si) if cfg.planner == "rrtconnect" else og.AORRTC(si)
    planner.setRange(cfg.range_rad)
    setup.setPlanner(planner)
    setup.solve(ob.PlannerTerminationCondition(lambda: checks[0] >= cfg.max_checks))
    if not setup.haveExactSolutionPath():
        return None
    path = setup.getSolutionPath()
    if cfg.simplify_steps:
        simplifier = og.PathSimplifier(si)
        simplifier.reduceVertices(path, cfg.simplify_steps, cfg.simplify_steps // 2)
        simplifier.partialShortcutPath(path, cfg.simplify_steps, cfg.simplify_steps // 2)
    out = np.array([[path.getState(k)[j] for j in range(6)]
                    for k in range(path.getStateCount())])
    out[0], out[-1] = start_q, goal_q
    return out


def cartesian_waypoints(joint_path: np.ndarray, goal_xyz: np.ndarray,
                        spacing_m: float) -> np.ndarray:
    """The end effector's waypoints along a joint path, ``spacing_m`` apart, ending at the goal.

    Parameters
    ----------
    joint_path : ndarray (P, 6)
        Joint configurations, rad.
    goal_xyz : ndarray (3,)
        The exact goal, m (the last waypoint).
    spacing_m : float
        Largest distance between consecutive waypoints, m.

    Returns
    -------
    ndarray (W, 3)
        Waypoints after the first configuration's end effector.
    """
    ee = np.array([kin.ee_position(q) for q in densify(joint_path)])
    # keep the points at least spacing_m apart along the path, then the exact goal
    keep, last = [ee[0]], ee[0]
    for p in ee[1:-1]:
        if np.linalg.norm(p - last) >= spacing_m:
            keep.append(p)
            last = p
    keep.append(np.asarray(goal_xyz, dtype=np.float64))
    return resample(np.array(keep), spacing_m)[1:]


class OMPLPlanner:
    """OMPL RRT-Connect in joint space, tracked along the joint path.

    The tracker steps toward the point ``lookahead`` samples ahead of the
    nearest point of the (densely resampled) joint path, clipped to ±max_dq,
    plus the potential field's repulsion (:func:`armreflex.sw.apf.apf_step`
    with no attraction) from the sensed moving obstacles. (The path already
    keeps ``margin_m`` from the static ones; repulsion from those pushed the
    arm off the path into its neighbours.) Tracking the path's
    Cartesian image with the A*+APF tracker instead stalls beside the static
    obstacles the path grazes (its repulsion and the Jacobian attraction find
    an equilibrium there), so the joint path is followed in joint space.

    At a decision period other than 40 ms the tracking step and the repulsion are
    the 40 ms ones scaled by ``period / 0.04`` (the same velocity field,
    :meth:`armreflex.sw.apf.APFGains.at_period`), clipped to the world's bound.

    Parameters
    ----------
    config : OMPLConfig, optional
        Planning options.
    gains : APFGains, optional
        Gains of the repulsion.
    lookahead : int
        Samples (0.02 rad apart) the tracking target leads the nearest path point.
    """

    name = "ompl"

    def __init__(self, config: OMPLConfig | None = None, gains: APFGains | None = None,
                 lookahead: int = 5) -> None:
        self.config = config or OMPLConfig()
        self.gains = gains or APFGains()
        self.lookahead = lookahead
        self.plan_times_s: list[float] = []
        self.failed_plans = 0
        self.replans = 0
        self.joint_path = np.zeros((0, 6))
        self.waypoints = np.zeros((0, 3))
        self._dense = np.zeros((0, 6))
        self._k = 0
        self._plans = 0
        self._next_replan_s = np.inf

    def episode_stats(self) -> dict[str, int]:
        """This episode's replans (the path was blocked) and plans that found no path."""
        return {"replans": self.replans, "failed_plans": self.failed_plans}

    def _plan(self, world: Any, with_dynamic: bool) -> bool:
        st = world.snapshot()
        pos = rad = None
        if with_dynamic:
            dyn = np.asarray(st.dynamic_mask, dtype=bool)
            pos = np.asarray(st.obstacle_positions, dtype=np.float64)[dyn]
            rad = np.asarray(st.obstacle_radii, dtype=np.float64)[dyn] \
                + self.config.dynamic_margin_m
        seed = int(world.seed) * 1009 + self._plans
        self._plans += 1
        t0 = time.perf_counter()
        try:
            path = plan_joint_path(world.scene, st.q, world.goal_q, seed, self.config, pos, rad)
        except OMPLPlanningError as exc:
            if not with_dynamic:
                raise
            logger.debug("OMPL replan skipped: %s", exc)
            path = None
        self.plan_times_s.append(time.perf_counter() - t0)
        if path is None:
            self.failed_plans += 1
            return False
        self.joint_path = path
        self._dense = densify(path)
        self._k = 0
        self.waypoints = cartesian_waypoints(path, world.goal_pos, self.config.spacing_m)
        return True

    def reset(self, world: Any) -> None:
        """Plan the episode's first path (static obstacles and the table only)."""
        self.plan_times_s, self.failed_plans, self.replans, self._plans = [], 0, 0, 0
        if not self._plan(world, with_dynamic=False):
            # no path within the budget: go straight in joint space and let the field cope
            self.joint_path = np.array([world.q, world.goal_q])
            self._dense, self._k = densify(self.joint_path), 0
            self.waypoints = np.asarray(world.goal_pos, dtype=np.float64)[None]
        has_dynamic = bool(np.any(np.asarray(world.snapshot().dynamic_mask, dtype=bool)))
        self._next_replan_s = self.config.replan_period_s if has_dynamic else np.inf

    def act(self, world: Any) -> np.ndarray:
        """Check the path at the global period among moving obstacles, then one tracking step."""
        st = world.snapshot()
        if st.time_s + 1e-9 >= self._next_replan_s:
            self._next_replan_s = st.time_s + self.config.replan_period_s
            if self._blocked(world, st):
                self._plan(world, with_dynamic=True)
        q = np.asarray(st.q, dtype=np.float64)
        ahead = self._dense[self._k:self._k + 4 * self.lookahead]
        self._k += int(np.argmin(np.max(np.abs(ahead - q), axis=1)))
        target = self._dense[min(self._k + self.lookahead, len(self._dense) - 1)]
        max_dq, period = world.config.max_dq_rad, world.config.decision_period_s
        moving = np.asarray(st.dynamic_mask, dtype=bool)
        repulsion = apf_step(q, st.ee_pos, st.ee_pos, st.goal_pos, st.arm_points_m[moving],
                             st.obstacle_points_m[moving], gains_at_period(self.gains, period),
                             max_dq, frames=st.dh_frames, spheres_m=st.spheres_m)
        track = target - q
        if period != GAINS_PERIOD_S:
            track = track * (period / GAINS_PERIOD_S)
        return np.clip(np.clip(track, -max_dq, max_dq) + repulsion, -max_dq, max_dq)

    def _blocked(self, world: Any, st: Any) -> bool:
        """Whether a moving obstacle, where it is sensed now, blocks the rest of the path."""
        dyn = np.asarray(st.dynamic_mask, dtype=bool)
        if not dyn.any():
            return False
        pos = np.asarray(st.obstacle_positions, dtype=np.float64)[dyn]
        rad = np.asarray(st.obstacle_radii, dtype=np.float64)[dyn]
        for q in self._dense[self._k::BLOCK_CHECK_STRIDE]:
            obstacle_m, _ = arm_clearance_estimate(world.scene, q, pos, rad)
            if obstacle_m <= self.config.margin_m:
                self.replans += 1
                return True
        return False


def densify(joint_path: np.ndarray, step_rad: float = 0.02) -> np.ndarray:
    """Resample a joint path so that no joint moves more than ``step_rad`` between samples."""
    dense = [joint_path[0]]
    for a, b in itertools.pairwise(joint_path):
        n = max(1, int(np.ceil(np.max(np.abs(b - a)) / step_rad)))
        dense.extend(a + (b - a) * (k / n) for k in range(1, n + 1))
    return np.array(dense)
