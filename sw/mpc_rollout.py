"""The MPC's roll-outs: K feedback policies stepped over H decisions, and their scores.

A candidate is a feedback policy, not a fixed sequence of joint steps. At every
roll-out step ``h`` candidate ``k`` applies

    Δq = clip( J⁺(q) · (attract[k, h] · a(q) + dodge[k, h]) + joint[k, h] ),

where ``a(q)`` is the APF step's attraction (``k_att`` times the way to the
candidate's current waypoint, capped at ``max_step_m``), recomputed from the
roll-out's own configuration, ``J⁺`` its damped pseudo-inverse, ``dodge`` a
Cartesian step of the flange and ``joint`` an open-loop joint offset. Pure
sequences are the special case ``attract = dodge = 0``. One candidate can be
the floor itself (:attr:`Candidates.apf`): the whole APF step
(:func:`armreflex.sw.apf.apf_step`, repulsion included), recomputed along its
roll-out from the roll-out model's closest points; its first step is the
floor's action exactly. Issue 32's probe found feedback candidates decisive:
open-loop noise around a plan rarely finds the way round a hand that is still
coming.

The waypoints advance inside a roll-out by the paper's eq. 1, as the task does;
a roll-out that comes within ``goal_tolerance_m`` of the goal stops paying cost
(the episode would have ended there): without that rule, hands converging on
the end effector held the probe 2 cm short of the goal until it timed out.
The roll-out model is kinematic (``q + Δq``, clipped to the joint limits, as the
world's target is), and the interlock's fixed-radii rule scales each step as the
real gate will (:class:`GateModel`; :class:`SsmGateModel` for the speed-and-separation
rule): near a hand the arm dodges at half speed.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from armreflex.hw_model.interlock import InterlockConfig
from armreflex.sim import kinematics as kin
from armreflex.sim.rates import REFERENCE_PERIOD_S
from armreflex.sw.apf import APFGains, apf_step
from armreflex.sw.mpc_body import ArmBody, Kinematics, damped_pinv_step, fk_batch
from armreflex.sw.mpc_config import MPCSettings
from armreflex.sw.mpc_geometry import (
    StaticDistance,
    StaticShapes,
    apf_rows,
    body_distances,
    link_distances,
    table_rows,
)

PLAN_STEP_S = REFERENCE_PERIOD_S
"""The roll-outs' step, s: the MPC plans in 40 ms steps at every loop rate (at 100 Hz it
replans every 10 ms and applies a quarter of the plan's first step,
:class:`armreflex.sw.mpc.MPCBackend`)."""
CHUNK_CONFIGS = 256
"""Configurations scored at once (see :mod:`armreflex.sw.mpc_geometry` on chunk sizes)."""
SELF_EVERY = 3
"""Self-collision is measured at every third roll-out step (it changes slowly)."""


@dataclass
class Candidates:
    """K feedback policies over H steps (module docstring).

    Attributes
    ----------
    attract : ndarray (K, H)
        Scale of the APF attraction.
    dodge_m : ndarray (K, H, 3)
        Cartesian step of the flange added to it, m.
    joint_rad : ndarray (K, H, 6)
        Open-loop joint offsets, rad.
    apf : int or None
        The candidate that is the APF step itself, if any.
    """

    attract: np.ndarray
    dodge_m: np.ndarray
    joint_rad: np.ndarray
    apf: int | None = None

    def __len__(self) -> int:
        return len(self.attract)


@dataclass(frozen=True)
class GateModel:
    """The interlock's fixed-radii rule (``InterlockConfig.mode == "radii"``) in the roll-outs.

    A step is scaled by 0 (stop) or ``slow_factor`` (slow) when an interlock sphere's
    centre is within ``stop_m`` or ``slow_m`` of a moving obstacle's centre at the
    step's start: near a hand the arm dodges at half speed, and the roll-outs know it.

    Attributes
    ----------
    stop_m, slow_m : float
        Centre-to-centre thresholds, m.
    slow_factor : float
    """

    stop_m: float
    slow_m: float
    slow_factor: float
    needs_motion = False
    """The rule reads positions only (:class:`SsmGateModel` also reads velocities)."""

    def factor(self, spheres: np.ndarray, centres: np.ndarray,
               sphere_vel: np.ndarray | None = None,
               obstacle_vel: np.ndarray | None = None) -> np.ndarray:
        """The gate's scale per configuration: spheres (S, K, 3), centres (M, 3) → (K,).

        The velocities are :class:`SsmGateModel`'s inputs; this rule ignores them.
        """
        if not len(centres):
            return np.ones(spheres.shape[1])
        # |s − c|² = |s|² − 2 s·c + |c|², the cross term one matrix product
        d2 = (np.einsum("skx,skx->sk", spheres, spheres)[..., None] - 2.0 * (spheres @ centres.T)
              + np.einsum("mx,mx->m", centres, centres)).min(axis=(0, 2))
        return np.where(d2 < self.stop_m**2, 0.0,
                        np.where(d2 < self.slow_m**2, self.slow_factor, 1.0))


@dataclass(frozen=True)
class SsmGateModel:
    """The interlock's speed-and-separation rule (``InterlockConfig.mode == "ssm"``) in the
    roll-outs, in floats (:mod:`armreflex.hw_model.interlock` has the rule and its integers).

    For arm sphere ``i`` at ``p`` moving at ``w`` and obstacle ``j`` at ``o`` moving at
    ``u``, with the surface distance ``d = |p − o| − r_i − r_obs`` and ``ê = (p − o) / |p −
    o|``: ``S_p = max(u·ê, v_min)·(T_r + T_s) + |w|·(T_r + T_s/2) + C``; a pair with ``d <
    S_p`` stops the step unless the step retreats from it (``w·(p − o) > 0``, the retreat
    rule: then it only slows), and one with ``d < S_p + M_slow`` slows it. The roll-outs
    take ``u`` from the forecast's consecutive centres and ``w`` from the configuration's
    last step (a feedback candidate's step is decided after its gate is judged) or, on a
    fixed path, from the step itself.

    Attributes
    ----------
    sphere_radii_m : ndarray (S,)
    obstacle_radius_m, margin_m, slow_margin_m : float
        ``r_obs``, ``C`` and ``M_slow``, m.
    obstacle_time_s, sphere_time_s : float
        ``T_r + T_s`` and ``T_r + T_s/2``, s.
    min_speed_mps : float
        ``v_min``, m/s.
    retreat : bool
    slow_factor : float
    """

    sphere_radii_m: np.ndarray
    obstacle_radius_m: float
    margin_m: float
    slow_margin_m: float
    obstacle_time_s: float
    sphere_time_s: float
    min_speed_mps: float
    retreat: bool
    slow_factor: float
    needs_motion = True
    """The rule reads the spheres' and the obstacles' velocities."""

    @classmethod
    def from_config(cls, cfg: InterlockConfig) -> SsmGateModel:
        """The model of an SSM :class:`~armreflex.hw_model.interlock.InterlockConfig`."""
        return cls(np.asarray(cfg.sphere_radii_m, dtype=np.float64),
                   float(cfg.obstacle_radius_m), float(cfg.margin_m),
                   float(cfg.slow_margin_m), cfg.reaction_time_s + cfg.stop_time_s,
                   cfg.reaction_time_s + 0.5 * cfg.stop_time_s,
                   float(cfg.min_closing_speed_mps), bool(cfg.retreat), float(cfg.slow_factor))

    def factor(self, spheres: np.ndarray, centres: np.ndarray,
               sphere_vel: np.ndarray | None = None,
               obstacle_vel: np.ndarray | None = None) -> np.ndarray:
        """The gate's scale per configuration (K,).

        Parameters
        ----------
        spheres : ndarray (S, K, 3)
        centres : ndarray (M, 3)
        sphere_vel : ndarray (S, K, 3), optional
            m/s (None: at rest).
        obstacle_vel : ndarray (M, 3), optional
            m/s (None: at rest).
        """
        if not len(centres):
            return np.ones(spheres.shape[1])
        e = spheres[:, :, None, :] - centres[None, None]  # (S, K, M, 3): p − o
        dist = np.sqrt(np.einsum("skmx,skmx->skm", e, e))
        closing = (np.einsum("skmx,mx->skm", e, obstacle_vel) / np.maximum(dist, 1e-9)
                   if obstacle_vel is not None else np.zeros_like(dist))
        s_p = np.maximum(closing, self.min_speed_mps) * self.obstacle_time_s + self.margin_m
        if sphere_vel is not None:
            s_p = s_p + (np.linalg.norm(sphere_vel, axis=-1) * self.sphere_time_s)[..., None]
        d = dist - self.sphere_radii_m[:, None, None] - self.obstacle_radius_m
        stop = d < s_p
        if self.retreat and sphere_vel is not None:
            stop &= np.einsum("skx,skmx->skm", sphere_vel, e) <= 0.0
        slow = (d < s_p + self.slow_margin_m).any(axis=(0, 2))
        return np.where(stop.any(axis=(0, 2)), 0.0, np.where(slow, self.slow_factor, 1.0))


def gate_model(cfg: InterlockConfig) -> GateModel | SsmGateModel:
    """The roll-outs' model of an interlock configuration (either rule)."""
    if cfg.mode == "ssm":
        return SsmGateModel.from_config(cfg)
    return GateModel(cfg.stop_distance_m, cfg.slow_distance_m, cfg.slow_factor)


def _obstacle_vel(problem: Problem, h: int) -> np.ndarray:
    """The forecast obstacles' velocities at roll-out step ``h``, m/s (M, 3)."""
    c = problem.centres
    h = min(h, len(c) - 2)
    return (c[h + 1] - c[h]) / PLAN_STEP_S if len(c) > 1 else np.zeros_like(c[0])


@dataclass
class Problem:
    """What one decision's roll-outs start from and are scored against.

    Attributes
    ----------
    q0, prev_dq : ndarray (6,)
        Joint angles now, rad, and the last applied step, rad.
    waypoints : ndarray (W, 3)
        The task's waypoints; the last is the goal, m.
    index : int
        The current waypoint.
    eps_m : float
        Eq. 1's ε, m.
    centres : ndarray (H + 1, M, 3)
        The moving obstacles' centres now and at each roll-out step, m.
    radii : ndarray (M,)
    hint_rad : ndarray (6,)
        The floor's action now (the APF candidate's first step), rad.
    shapes : StaticShapes
    static : StaticDistance or None
        Distance to the static shapes used by the costs (None: no shapes).
    max_dq_rad : float
    gate : GateModel or SsmGateModel or None
        The interlock as the roll-outs model it (None: not modelled).
    """

    q0: np.ndarray
    prev_dq: np.ndarray
    waypoints: np.ndarray
    index: int
    eps_m: float
    centres: np.ndarray
    radii: np.ndarray
    hint_rad: np.ndarray
    shapes: StaticShapes
    static: StaticDistance | None
    max_dq_rad: float = 0.1
    gate: GateModel | SsmGateModel | None = None
    tail_m: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        seg = np.linalg.norm(np.diff(self.waypoints, axis=0), axis=1)
        self.tail_m = np.concatenate([np.cumsum(seg[::-1])[::-1], [0.0]])

    @property
    def goal(self) -> np.ndarray:
        """The last waypoint, m."""
        return self.waypoints[-1]


@dataclass
class Rollout:
    """K roll-outs of H steps; step ``h`` is the state after the ``h``-th action.

    Attributes
    ----------
    actions : ndarray (K, H, 6)
        The joint steps the policies ask for, rad (the interlock model may scale what
        moves the roll-out: :class:`GateModel`).
    q : ndarray (H, K, 6)
    ee : ndarray (H, K, 3)
    remaining_m : ndarray (H, K)
        Path left to the goal via the candidate's current waypoint, m.
    reached : ndarray of bool (H, K)
        Within the goal tolerance at this step or before.
    frames : ndarray (7, H, K, 4, 4)
        The DH frames of every state (frame-major, as :attr:`Kinematics.frames`).
    """

    actions: np.ndarray
    q: np.ndarray
    ee: np.ndarray
    remaining_m: np.ndarray
    reached: np.ndarray
    frames: np.ndarray


class Timer:
    """Per-decision time of the MPC's parts, for the benchmark.

    Thread CPU time (``time.thread_time``), so that the breakdown does not depend on
    what else the machine runs; ``add`` takes and returns that clock's readings.
    """

    PARTS = ("prediction", "sampling", "fk", "policy", "costs")

    def __init__(self) -> None:
        self.now: dict[str, float] = dict.fromkeys(self.PARTS, 0.0)
        self.history: dict[str, list[float]] = {k: [] for k in self.PARTS}

    def add(self, part: str, t0: float) -> float:
        """Charge the time since ``t0`` to ``part``; returns the current time."""
        t = time.thread_time()
        self.now[part] += t - t0
        return t

    def close_decision(self) -> None:
        """File this decision's times and start the next one."""
        for k in self.PARTS:
            self.history[k].append(self.now[k])
            self.now[k] = 0.0


def _waypoint_distance(problem: Problem, index: np.ndarray,
                       ee: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 1 inside the roll-outs: pass every waypoint the flange is within ε of.

    Returns the new waypoint indices and the flange's distance to those waypoints, m.
    """
    last = len(problem.waypoints) - 1
    if last == 0:  # the goal alone (where the start-goal segment is free)
        v = problem.waypoints[0] - ee
        return index, np.sqrt(np.einsum("ki,ki->k", v, v))
    while True:
        v = problem.waypoints[index] - ee
        d = np.sqrt(np.einsum("ki,ki->k", v, v))
        move = (d < problem.eps_m) & (index < last)
        if not move.any():
            return index, d
        index = index + move


def _progress(problem: Problem, settings: MPCSettings, index: np.ndarray, ee: np.ndarray,
              reached: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The waypoint indices, remaining path (m) and reached flags after a roll-out step."""
    index, d = _waypoint_distance(problem, index, ee)
    if len(problem.waypoints) == 1:
        near = d <= settings.goal_tolerance_m
    else:
        g = ee - problem.goal
        near = np.einsum("ki,ki->k", g, g) <= settings.goal_tolerance_m**2
    return index, d + problem.tail_m[index], near if reached is None else reached | near


def _attraction(settings: MPCSettings, ee: np.ndarray, wp: np.ndarray) -> np.ndarray:
    """The APF step's Cartesian attraction, capped at ``max_step_m`` (K, 3)."""
    step = settings.k_att * (wp - ee)
    norm = np.sqrt(np.einsum("ki,ki->k", step, step))[:, None]
    return step * np.minimum(1.0, settings.max_step_m / np.maximum(norm, 1e-12))


def _apf_action(problem: Problem, body: ArmBody, k: Kinematics, row: int, q: np.ndarray,
                wp: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """The floor's APF step at one roll-out configuration (closest points from the model)."""
    frames = k.frames[:, row]
    points = body.place(frames[:, None])[0]
    arm, near = apf_rows(body, points, problem.shapes, centres, problem.radii)
    return apf_step(q, k.ee[row], wp, problem.goal, arm, near, APFGains(),
                    max_dq_rad=problem.max_dq_rad, frames=frames,
                    spheres_m=points[:, body.spheres].T, table=table_rows(body, points))


def _gate(problem: Problem, body: ArmBody, frames: np.ndarray, h: int,
          last: tuple[np.ndarray, int] | None) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The interlock model's scale of each configuration's step at roll-out step ``h``.

    ``last`` is the spheres (S, K or 1, 3) of an earlier step and how many steps earlier
    (the velocity an SSM model judges). Returns the scale and the spheres now (None
    without a model).
    """
    if problem.gate is None:
        return None, None
    spheres = body.sphere_centres(frames)
    if not problem.gate.needs_motion:
        return problem.gate.factor(spheres, problem.centres[h]), spheres
    vel = None if last is None else (spheres - last[0]) / (last[1] * PLAN_STEP_S)
    return problem.gate.factor(spheres, problem.centres[h], vel,
                               _obstacle_vel(problem, h)), spheres


def _spheres_before(problem: Problem, body: ArmBody) -> tuple[np.ndarray, int] | None:
    """The spheres one step before the decision (at ``q0 − prev_dq``), for an SSM model."""
    if problem.gate is None or not problem.gate.needs_motion:
        return None
    before = fk_batch((problem.q0 - problem.prev_dq)[None]).frames
    return body.sphere_centres(before), 1


def rollout(problem: Problem, cand: Candidates, settings: MPCSettings, body: ArmBody,
            timer: Timer) -> Rollout:
    """Roll the candidates out (module docstring).

    The feedback law (the attraction through the damped pseudo-inverse, and the
    interlock model's scale) is evaluated every ``settings.feedback_every`` steps and
    held in between, where only the open-loop offsets change; the states in between
    get their kinematics in one batch after the loop. The floor's candidate is
    recomputed at every one of its first ``apf_steps`` steps.

    Parameters
    ----------
    problem : Problem
    cand : Candidates
    settings : MPCSettings
    body : ArmBody
        The APF candidate's (with the interlock's spheres).
    timer : Timer
        Charged with the forward kinematics (``fk``) and the feedback law (``policy``).

    Returns
    -------
    Rollout
    """
    K, H = cand.attract.shape
    every = settings.feedback_every
    index = np.full(K, problem.index)
    actions = np.empty((K, H, 6))
    qs, ees = np.empty((H, K, 6)), np.empty((H, K, 3))
    frames = np.empty((7, H, K, 4, 4))
    known = np.zeros(H, dtype=bool)  # states whose kinematics the loop computed
    lo, hi = kin.JOINT_LOWER, kin.JOINT_UPPER
    t = time.thread_time()
    k0 = fk_batch(problem.q0[None])  # step 0: one configuration for all candidates
    t = timer.add("fk", t)
    q, k = np.repeat(problem.q0[None], K, axis=0), k0
    last = _spheres_before(problem, body)
    for h in range(H):
        if h % every == 0:
            ee = np.broadcast_to(k.ee, (K, 3))
            index = _waypoint_distance(problem, index, ee)[0]
            cart = _attraction(settings, ee, problem.waypoints[index])
            cart *= cand.attract[:, h, None]
            cart += cand.dodge_m[:, h]
            jac = k.jacobian if h else np.broadcast_to(k0.jacobian, (K, 3, 6))
            feedback = damped_pinv_step(jac, cart, settings.damping_m)
            gate, now = _gate(problem, body, k.frames, h, last)
            last = None if now is None else (now, every)
        a = feedback + cand.joint_rad[:, h]
        if cand.apf is not None and h < settings.apf_steps:
            r = cand.apf
            if h == 0:
                a[r] = problem.hint_rad
            else:  # the floor's own step, from its own kinematics when the batch has none
                kr, row = (k, r) if known[h - 1] else (fk_batch(q[r: r + 1]), 0)
                wp = problem.waypoints[_waypoint_distance(problem, index[r: r + 1],
                                                          kr.ee[row: row + 1])[0][0]]
                a[r] = _apf_action(problem, body, kr, row, q[r], wp, problem.centres[h])
        np.clip(a, -problem.max_dq_rad, problem.max_dq_rad, out=a)
        actions[:, h] = a  # the plan: what the policies ask for
        if gate is not None:
            a *= gate[:, None]
        q = q + a
        np.clip(q, lo, hi, out=q)
        qs[h] = q
        t = timer.add("policy", t)
        if (h + 1) % every == 0:
            k = fk_batch(q)
            ees[h], frames[:, h], known[h] = k.ee, k.frames, True
        t = timer.add("fk", t)
    if not known.all():  # the states the feedback skipped, in one batch
        rest = np.flatnonzero(~known)
        kk = fk_batch(qs[rest].reshape(-1, 6))
        ees[rest] = kk.ee.reshape(len(rest), K, 3)
        frames[:, rest] = kk.frames.reshape(7, len(rest), K, 4, 4)
    t = timer.add("fk", t)
    remaining, reached = _path_progress(problem, settings, ees)
    timer.add("policy", t)
    return Rollout(actions, qs, ees, remaining, reached, frames)


def _path_progress(problem: Problem, settings: MPCSettings,
                   ees: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Remaining path (H, N) and reached flags (H, N) along flange paths ``ees`` (H, N, 3)."""
    H, N, _ = ees.shape
    index = np.full(N, problem.index)
    remaining, reached = np.empty((H, N)), np.zeros((H, N), dtype=bool)
    for h in range(H):
        index, remaining[h], reached[h] = _progress(problem, settings, index, ees[h],
                                                    reached[h - 1] if h else None)
    return remaining, reached


def _integrate(problem: Problem, actions: np.ndarray,
               scale: np.ndarray | None = None) -> np.ndarray:
    """The states (H, N, 6) of joint-step sequences (N, H, 6), each step scaled by ``scale``."""
    N, H, _ = actions.shape
    qs = np.empty((H, N, 6))
    q = np.repeat(problem.q0[None], N, axis=0)
    for h in range(H):
        a = actions[:, h] if scale is None else actions[:, h] * scale[h][:, None]
        q = np.clip(q + a, kin.JOINT_LOWER, kin.JOINT_UPPER)
        qs[h] = q
    return qs


def rollout_open_loop(problem: Problem, plans: np.ndarray, settings: MPCSettings,
                      body: ArmBody, timer: Timer) -> Rollout:
    """Roll fixed joint-step sequences out, every step's kinematics in one batch.

    With the interlock model, the gate is judged once on the path the steps make
    unscaled, and the path is then integrated again with those scales (one
    fixed-point pass instead of H sequential ones: the scale of a step changes
    only where a roll-out enters or leaves the slow zone).

    Parameters
    ----------
    plans : ndarray (N, H, 6)
        Joint steps, rad (clipped to ``max_dq_rad`` here).
    body : ArmBody
        Places the capsules for the interlock model.
    """
    N, H, _ = plans.shape
    t = time.thread_time()
    actions = np.clip(plans, -problem.max_dq_rad, problem.max_dq_rad)
    qs = _integrate(problem, actions)
    k = fk_batch(qs.reshape(-1, 6))
    if problem.gate is not None:
        before = fk_batch(problem.q0[None]).frames
        starts = np.concatenate([np.broadcast_to(before, (7, N, 4, 4)),
                                 k.frames[:, : (H - 1) * N]], axis=1)
        spheres = body.sphere_centres(starts).reshape(-1, H, N, 3)
        if problem.gate.needs_motion:  # each step's own motion: the next start (the end)
            ends = np.concatenate([spheres[:, 1:], body.sphere_centres(
                k.frames[:, (H - 1) * N:]).reshape(-1, 1, N, 3)], axis=1)
            vel = (ends - spheres) / PLAN_STEP_S
            scale = np.stack([problem.gate.factor(spheres[:, h], problem.centres[h], vel[:, h],
                                                  _obstacle_vel(problem, h))
                              for h in range(H)])
        else:
            scale = np.stack([problem.gate.factor(spheres[:, h], problem.centres[h])
                              for h in range(H)])
        if np.any(scale < 1.0):
            qs = _integrate(problem, actions, scale)
            k = fk_batch(qs.reshape(-1, 6))
    t = timer.add("fk", t)
    ee = k.ee.reshape(H, N, 3)
    remaining, reached = _path_progress(problem, settings, ee)
    timer.add("policy", t)
    return Rollout(actions, qs, ee, remaining, reached, k.frames.reshape(7, H, N, 4, 4))


def _barrier(d: np.ndarray, margin: float | np.ndarray, weight: float, hit: float) -> np.ndarray:
    """``weight · max(0, margin − d)² + hit · max(0, −d)`` (the clearance and penetration costs)."""
    return weight * np.maximum(margin - d, 0.0) ** 2 + hit * np.maximum(-d, 0.0)


def score(problem: Problem, ro: Rollout, settings: MPCSettings, body: ArmBody,
          timer: Timer) -> np.ndarray:
    """The cost of every roll-out (lower is better), shape (K,); ``body`` places the costs'
    points (no interlock spheres needed).

    Per step, while the roll-out has not reached the goal: the remaining path
    (``progress``), the clearance barriers of the moving obstacles (their margin
    growing with the look-ahead time), the static shapes, the table and the
    other links, and the joint limits; at the horizon, ``terminal`` times the
    remaining path; over the sequence, the smoothness and energy of Δq.
    """
    s = settings
    t = time.thread_time()
    H, K = ro.remaining_m.shape
    alive = np.ones((H, K))
    alive[1:] = ~ro.reached[:-1]
    step_cost = s.progress * ro.remaining_m
    lim = kin.JOINT_UPPER - s.joint_limit_margin_rad
    step_cost += s.joint_limit * (np.maximum(np.abs(ro.q) - lim, 0.0) ** 2).sum(axis=-1)
    chunk = max(1, CHUNK_CONFIGS // K)
    for h0 in range(0, H, chunk):
        h1 = min(H, h0 + chunk)
        frames = ro.frames[:, h0:h1].reshape(7, -1, 4, 4)
        a, b = (e.reshape(h1 - h0, K, 3, -1) for e in body.capsule_ends(frames))
        fine = None
        if problem.static is not None:
            fine = np.take(body.place(frames), body.fine, axis=-1).reshape(h1 - h0, K, 3, -1)
        dist = body_distances(body, a, b, problem.centres[1 + h0: 1 + h1], problem.radii, fine,
                              problem.static)
        look_s = PLAN_STEP_S * np.arange(h0 + 1, h1 + 1)[:, None, None]
        margin = s.obstacle_margin_m + s.margin_growth_mps * look_s
        c = _barrier(dist.moving_m, margin, s.obstacle_clearance, s.hit).sum(axis=-1)
        c += _barrier(dist.table_m, s.table_margin_m, s.table_clearance, s.hit)
        if problem.static is not None:
            c += _barrier(dist.static_m, s.static_margin_m, s.static_clearance, s.hit)
        step_cost[h0:h1] += c
        rows = [h for h in range(h0, h1) if h % SELF_EVERY == SELF_EVERY - 1]
        if rows:
            r = np.array(rows) - h0
            sd = link_distances(body, a[r], b[r])
            step_cost[rows] += s.hit * np.maximum(s.self_margin_m - sd, 0.0)
    total = (alive * step_cost).sum(axis=0)
    total += s.terminal * alive[-1] * ro.remaining_m[-1]
    a = ro.actions
    jerk = np.diff(a, axis=1, prepend=np.broadcast_to(problem.prev_dq, (K, 1, 6)))
    total += (alive.T * (s.smoothness * (jerk**2).sum(axis=-1)
                         + s.energy * (a**2).sum(axis=-1))).sum(axis=1)
    timer.add("costs", t)
    return total
