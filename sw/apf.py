"""The artificial-potential-field joint step: the prior of the local layer and the A*+APF tracker.

:func:`apf_step` is the one potential field of the project. The SAC layer sees
it as the observation's ``dq_hint`` (:mod:`armreflex.sw.observation`), and the
classical baseline (:class:`armreflex.sw.astar_apf.AStarAPFPlanner`) applies it
as its action:

* attraction of the end effector to the current waypoint, mapped to the
  joints with a damped pseudo-inverse of the flange Jacobian;
* a Khatib repulsion from every obstacle whose surface is within
  ``d0 = 0.5 m`` of the arm, applied at the arm's closest point, mapped with
  the Jacobian transpose of the collision sphere nearest to it and faded out
  near the goal;
* the same repulsion from the table top, with its own, short influence
  radius ``table_d0_m`` (the arm works just above the table: with the
  obstacles' 0.5 m every low goal would sit inside the field);
* the sum clipped to ±``max_dq_rad`` per joint.

The gains are per decision of :data:`GAINS_PERIOD_S` (the 25 Hz loop they were tuned
in). At another decision period a planner steps with :meth:`APFGains.at_period`: the
attraction gain, its cap and the repulsion scale times ``period / GAINS_PERIOD_S``, so
the step is the 40 ms step scaled by the period (the same velocity field at every
rate), clipped to that period's bound. At 40 ms the gains are used unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from armreflex.sim import kinematics
from armreflex.sim.rates import REFERENCE_PERIOD_S

D0_M = 0.5  # paper: influence radius of the potential field
_DAMPING = 0.05**2 * np.eye(3)  # damped least squares, λ = 0.05 m
GAINS_PERIOD_S = REFERENCE_PERIOD_S
"""The decision period the gains are per, s (0.04 s, 25 Hz)."""


@dataclass(frozen=True)
class APFGains:
    """Gains of the potential-field tracker (frozen: a planner option, shared safely).

    A planner built with other gains takes them as
    :attr:`armreflex.sw.planners.PlannerOptions.apf_gains`, e.g.
    ``PlannerOptions(apf_gains=dataclasses.replace(APFGains(), goal_fade_m=0.2))``.

    Attributes
    ----------
    k_att : float
        Attraction gain, 1/decision (of :data:`GAINS_PERIOD_S`): Cartesian step =
        k_att × (waypoint − EE).
    max_step_m : float
        Largest Cartesian attraction step per decision (of :data:`GAINS_PERIOD_S`), m.
    eta : float
        Repulsion coefficient (the paper's η = 10 sets the scale of eq. 8).
    rep_scale : float
        Converts the repulsive force into a joint step, rad per (N·m-equivalent).
    d0_m : float
        Influence radius, m.
    goal_fade_m : float
        Within this distance of the goal the repulsion fades as (d/goal_fade)², m.
        0.3 m, chosen on validation seeds (``experiments/apf_gain_probe.py``): at
        the earlier 0.1 m the goal beside an obstacle sat at the repulsion's
        equilibrium and the floor stalled there.
    table_d0_m : float
        Influence radius of the table top, m.
    """

    k_att: float = 0.5
    max_step_m: float = 0.04
    eta: float = 10.0
    rep_scale: float = 2e-5
    d0_m: float = D0_M
    goal_fade_m: float = 0.3
    table_d0_m: float = 0.1

    def at_period(self, decision_period_s: float) -> APFGains:
        """These gains for decisions of ``decision_period_s``: the same velocity field.

        ``k_att``, ``max_step_m`` and ``rep_scale`` are multiplied by
        ``decision_period_s / GAINS_PERIOD_S``, so :func:`apf_step`'s step (before its
        clip) is the 40 ms step times that ratio. At :data:`GAINS_PERIOD_S` the gains
        are returned unchanged (the same object, bit for bit).

        Parameters
        ----------
        decision_period_s : float
            The loop's decision period, s (> 0).

        Returns
        -------
        APFGains
        """
        if decision_period_s == GAINS_PERIOD_S:
            return self
        if not (isinstance(decision_period_s, int | float) and decision_period_s > 0
                and math.isfinite(decision_period_s)):
            raise ValueError(f"APFGains.at_period: decision_period_s={decision_period_s!r}: "
                             "must be a finite number > 0")
        r = decision_period_s / GAINS_PERIOD_S
        return replace(self, k_att=self.k_att * r, max_step_m=self.max_step_m * r,
                       rep_scale=self.rep_scale * r)


_DEFAULT_GAINS = APFGains()
"""The deployed prior's gains: what :func:`apf_step` uses when it is given none."""


def gains_at_period(gains: APFGains | None, decision_period_s: float) -> APFGains | None:
    """``gains`` (None: the deployed ones) for decisions of ``decision_period_s``.

    At :data:`GAINS_PERIOD_S` it returns ``gains`` itself, None included, so a 25 Hz
    planner is unchanged; at another period :meth:`APFGains.at_period` of them.
    """
    if decision_period_s == GAINS_PERIOD_S:
        return gains
    return (gains or _DEFAULT_GAINS).at_period(decision_period_s)


def apf_step(
    q: np.ndarray,
    ee: np.ndarray,
    waypoint: np.ndarray,
    goal: np.ndarray,
    arm_points: np.ndarray,
    obstacle_points: np.ndarray,
    gains: APFGains | None = None,
    max_dq_rad: float = 0.1,
    *,
    frames: np.ndarray | None = None,
    spheres_m: np.ndarray | None = None,
    table: tuple[np.ndarray, np.ndarray] | None = None,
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
    frames : ndarray (7, 4, 4), optional
        :func:`~armreflex.sim.kinematics.dh_frames` at ``q`` (e.g.
        :attr:`armreflex.sim.world.WorldState.dh_frames`), so that no kinematics is repeated.
    spheres_m : ndarray (S, 3), optional
        The arm's collision-sphere centres at ``q``.
    table : (ndarray (3,), ndarray (3,)), optional
        The closest arm point and table-top point
        (:attr:`armreflex.sim.world.WorldState.table_arm_point_m`, ``table_point_m``):
        the table repels with ``table_d0_m``. Without it the table is not seen.

    Returns
    -------
    ndarray (6,), rad.
    """
    # every reduction below and in its helpers is the one np.linalg.norm / np.clip would
    # do (the same values bit for bit), without their per-call wrappers: this runs every
    # decision
    g = gains or _DEFAULT_GAINS
    q = np.asarray(q, dtype=np.float64)
    ee = np.asarray(ee, dtype=np.float64)
    dq, frames = _attraction(g, q, ee, waypoint, frames)
    a, away, d, d0, live = _repulsion_pairs(g, arm_points, obstacle_points, table)
    near = np.flatnonzero((d < d0) & live)
    if len(near):
        dq = dq + _faded_repulsion(g, q, ee, goal, a, away, d, d0, near, frames, spheres_m)
    return np.minimum(np.maximum(dq, -max_dq_rad), max_dq_rad)


def _attraction(g: APFGains, q: np.ndarray, ee: np.ndarray, waypoint: np.ndarray,
                frames: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """The attractive joint step of :func:`apf_step`, and the DH frames at ``q``.

    The Cartesian step ``k_att·(waypoint − EE)``, capped at ``max_step_m``,
    through the damped pseudo-inverse of the flange Jacobian. ``frames`` are
    computed when not given.
    """
    step = g.k_att * (np.asarray(waypoint, dtype=np.float64) - ee)
    norm = math.sqrt(step.dot(step))
    if norm > g.max_step_m:
        step *= g.max_step_m / norm
    if frames is None:
        frames = kinematics.dh_frames(q)
    J = kinematics.position_jacobian(q, frames)
    return J.T @ np.linalg.solve(J @ J.T + _DAMPING, step), frames


def _repulsion_pairs(g: APFGains, arm_points: np.ndarray, obstacle_points: np.ndarray,
                     table: tuple[np.ndarray, np.ndarray] | None
                     ) -> tuple[np.ndarray, ...]:
    """The repelling pairs of :func:`apf_step`: each obstacle's, then the table's.

    Returns
    -------
    (ndarray, ndarray, ndarray, ndarray, ndarray)
        Per pair: the arm point ``a`` (P, 3), the vector ``away`` from the
        obstacle to the arm (P, 3), its length ``d``, the influence distance
        ``d0`` and ``live`` (a direction exists). The table's pair is always
        live, its normal up (its distance negated when the arm is below the
        top face).
    """
    a = np.asarray(arm_points, dtype=np.float64).reshape(-1, 3)
    away = a - np.asarray(obstacle_points, dtype=np.float64).reshape(-1, 3)
    d = np.sqrt(np.add.reduce(away * away, axis=1))
    live = d > 1e-9
    d0 = np.full(len(a), g.d0_m)
    if table is not None:
        # the table's normal is up even when the arm is below its top face
        ta = np.asarray(table[0], dtype=np.float64)
        tv = ta - np.asarray(table[1], dtype=np.float64)
        td = math.sqrt(tv.dot(tv))
        if tv[2] < 0.0 or td <= 1e-9:
            tv, td = np.array([0.0, 0.0, 1.0]), -td
        a, away = np.vstack([a, ta]), np.vstack([away, tv])
        d, d0 = np.append(d, td), np.append(d0, g.table_d0_m)
        live = np.append(live, True)
    return a, away, d, d0, live


def _faded_repulsion(g: APFGains, q: np.ndarray, ee: np.ndarray, goal: np.ndarray,
                     a: np.ndarray, away: np.ndarray, d: np.ndarray, d0: np.ndarray,
                     near: np.ndarray, frames: np.ndarray, spheres_m: np.ndarray | None
                     ) -> np.ndarray:
    """The repulsive joint step of :func:`apf_step` from the pairs ``near``, goal-faded.

    Khatib's ``η (1/d − 1/d0) / d²`` (``d`` floored at 1 cm) along each pair's
    outward normal, mapped with the Jacobian transpose at its arm point on the
    link of the nearest collision sphere, scaled by ``rep_scale`` and by Ge &
    Cui's fade ``min(1, |goal − EE| / goal_fade_m)²``.
    """
    dn = d[near]
    di = np.maximum(dn, 0.01)
    n = away[near] / np.sqrt(np.add.reduce(away[near] ** 2, axis=1))[:, None]
    magnitude = g.eta * (1.0 / di - 1.0 / d0[near]) / di**2
    centres = kinematics.arm_spheres(q, frames)[0] if spheres_m is None else spheres_m
    an = a[near]
    gap = centres[None, :, :] - an[:, None, :]
    nearest = np.argmin(np.sqrt(np.add.reduce(gap * gap, axis=2)), axis=1)
    Jp = kinematics.point_jacobians(q, an, kinematics.SPHERE_LINKS[nearest], frames)
    rep = g.rep_scale * np.einsum("p,pij,pi->j", magnitude, Jp, n)
    # Ge & Cui's modified repulsion: fade it out near the goal, so that the
    # goal is not left at an equilibrium beside an obstacle (GNRON).
    to_goal = np.asarray(goal, dtype=np.float64) - ee
    fade = min(1.0, math.sqrt(to_goal.dot(to_goal)) / g.goal_fade_m) ** 2
    return fade * rep
