"""Why a planner failed: replay an episode and classify its failure (issue 32's headroom).

``armreflex headroom --scene S`` evaluates a planner (by default the privileged
``mpc-oracle``, whose success is the ceiling of the look-ahead teacher), then replays
every failed seed and puts it in one of three classes:

``struck while stopped``
    The episode's first collision came with every joint slower than the metrics'
    stopped threshold (:data:`armreflex.sim.metrics.STOPPED_QD_RADPS`): per ISO/TS 15066
    speed-and-separation monitoring, not the planner's fault.
``no escape``
    A collision with the arm moving, from which no escape was found: from every decision
    of the last :data:`ESCAPE_WINDOW_S` before the contact, none of :data:`N_MOTIONS`
    constant joint-velocity motions at the joint-speed limit (the arm stopping included)
    keeps every arm sphere clear of the obstacles' recorded true paths, the table and the
    static shapes until :data:`AFTER_CONTACT_S` past the contact. The case lists how
    long the striking obstacle took from :data:`WARN_M` of the arm to contact (the time
    the hand needed) and the best dodge's clearance.
``planner failure``
    Every other failure: a collision with an escape that the planner did not take (the
    case says from how long before the contact one existed), or a time-out (a local
    minimum or a horizon too short; the case gives the share of the last two seconds the
    interlock held the arm).

The escape test is kinematic, on the arm's collision spheres (:mod:`armreflex.sim.kinematics`,
which contain the URDF's links), against the obstacles' positions as they were recorded
in the replay. Two approximations, both stated in every report: a targeted hand that
aims at the end effector would re-aim at a dodging arm, and the tested motions are a
finite family, so ``no escape`` means that none of them escapes, not that no motion could.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from armreflex.app.evaluate import evaluate, loop_decision_hz, loop_options
from armreflex.sim import kinematics as kin
from armreflex.sim.scene import Scene, load
from armreflex.sim.world import World, WorldConfig
from armreflex.sw.episode import make_planner, run_episode
from armreflex.sw.mpc_body import ArmBody, fk_batch
from armreflex.sw.mpc_geometry import StaticShapes

logger = logging.getLogger(__name__)

CLASSES = ("struck while stopped", "no escape", "planner failure")
"""The failure classes, in the order of the issue (the first two are unavoidable)."""
ESCAPE_WINDOW_S = 1.0
"""How far before the contact the escape test starts its motions, s."""
AFTER_CONTACT_S = 0.2
"""How long past the contact an escape must stay clear, s."""
WARN_M = 0.30
"""Surface distance at which a striking obstacle counts as reaching for the arm, m."""
N_MOTIONS = 256
"""Constant joint-velocity motions tried per decision: stop, ± each joint alone, the
rest random directions (a seeded generator), each scaled to the joint-speed limit."""
MOTION_SEED = 0x5EED
_BODY = ArmBody(with_fine=False)
TIMEOUT_TAIL_S = 2.0
"""The tail of a timed-out episode whose interlock stops the case reports, s."""


@dataclass(frozen=True)
class FailureCase:
    """One failed episode, classified.

    Attributes
    ----------
    seed : int
    outcome : str
        ``collision, arm moving``, ``collision, arm stopped`` or ``timed out``.
    kind : str
        One of :data:`CLASSES`.
    detail : str
        One line: why this class.
    contact_s : float or None
        Time of the first collision, s.
    hand_time_s : float or None
        From the striking obstacle's first approach within :data:`WARN_M` of the arm to
        the contact, s.
    escape_before_s : float or None
        The earliest decision before the contact from which a tested motion escapes, s
        before the contact (None: none escapes).
    best_clearance_m : float or None
        The best tested motion's smallest clearance, from the earliest decision of the
        window, m (negative: it too collides).
    """

    seed: int
    outcome: str
    kind: str
    detail: str
    contact_s: float | None = None
    hand_time_s: float | None = None
    escape_before_s: float | None = None
    best_clearance_m: float | None = None


@dataclass
class Replay:
    """What a replayed episode recorded at each decision (index 0: after the reset)."""

    time_s: list[float]
    q: list[np.ndarray]
    obstacles: list[np.ndarray]
    collided: list[bool]
    stops: list[int]
    radii: np.ndarray
    dynamic: np.ndarray
    period_s: float
    max_dq_rad: float
    metrics: Any = None


def replay(planner_name: str, scene: Scene, seed: int, decision_hz: int) -> Replay:
    """Run one episode of ``planner_name`` again, deterministically, recording each decision."""
    options = loop_options(None, decision_hz)
    world = World(WorldConfig(decision_period_s=options.decision_period_s))
    planner = make_planner(planner_name, "fixed", options=options)
    rec: Replay | None = None

    def on_step(w: World) -> None:
        nonlocal rec
        if rec is None:  # the first call: the state after the reset is index 0
            rec = Replay([0.0], [first_q], [first_obs], [False], [0], w.obstacle_radii,
                         w.dynamic_mask, w.config.decision_period_s, w.config.max_dq_rad)
        stats = planner.episode_stats() if hasattr(planner, "episode_stats") else {}
        rec.time_s.append(float(w.time_s))
        rec.q.append(w.q)
        rec.obstacles.append(w.obstacle_positions.copy())
        rec.collided.append(bool(w.collided))
        rec.stops.append(int(stats.get("interlock_stops", 0)))

    world.reset(scene, seed)
    first_q, first_obs = world.q, world.obstacle_positions.copy()
    try:
        result = run_episode(world, planner, scene, seed, on_step=on_step)
    finally:
        world.close()
        if hasattr(planner, "close"):
            planner.close()
    assert rec is not None, "an episode has at least one decision"
    rec.metrics = result.metrics
    return rec


def motions(n: int = N_MOTIONS, seed: int = MOTION_SEED) -> np.ndarray:
    """The tested joint-velocity directions (n, 6), each with its largest joint at ±1."""
    fixed = [np.zeros(6)]
    for j in range(6):
        for sign in (1.0, -1.0):
            d = np.zeros(6)
            d[j] = sign
            fixed.append(d)
    rng = np.random.default_rng(seed)
    rand = rng.uniform(-1.0, 1.0, (max(0, n - len(fixed)), 6))
    rand /= np.abs(rand).max(axis=1, keepdims=True)
    return np.concatenate([np.array(fixed), rand])[:n]


def clearance_along(rec: Replay, start: int, steps: int, dirs: np.ndarray,
                    shapes: StaticShapes) -> np.ndarray:
    """Each motion's smallest clearance (m) from decision ``start`` over ``steps`` decisions.

    Clearance is the least surface distance of any arm sphere to a moving obstacle (at
    its recorded position), the table top or a static shape; all motions and steps are
    one batch of forward kinematics (:func:`armreflex.sw.mpc_body.fk_batch`).
    """
    dyn = rec.dynamic
    radii = rec.radii[dyn]
    last = len(rec.obstacles) - 1
    j = np.arange(1, steps + 1)[:, None, None]  # (J, 1, 1)
    q = np.clip(rec.q[start][None, None] + j * rec.max_dq_rad * dirs[None],
                kin.JOINT_LOWER, kin.JOINT_UPPER)  # (J, M, 6)
    centres = _BODY.sphere_centres(fk_batch(q.reshape(-1, 6)).frames)  # (S, J*M, 3)
    centres = centres.reshape(len(kin.SPHERE_RADII_M), steps, len(dirs), 3)
    r = kin.SPHERE_RADII_M[:, None, None]
    c = np.min(centres[..., 2] - r - kin.TABLE_TOP_Z, axis=0)  # (J, M)
    if len(radii):
        obs = np.stack([rec.obstacles[min(start + i, last)][dyn] for i in range(1, steps + 1)])
        gap = np.linalg.norm(centres[:, :, :, None] - obs[None, :, None], axis=-1)  # S,J,M,O
        gap -= r[..., None] + radii
        c = np.minimum(c, gap.min(axis=(0, 3)))
    if len(shapes):
        d = shapes.nearest(centres[..., 0], centres[..., 1], centres[..., 2]) - r
        c = np.minimum(c, d.min(axis=0))
    return c.min(axis=0)


def _hand_time(rec: Replay, contact: int) -> float | None:
    """From the nearest moving obstacle's first approach within :data:`WARN_M` to contact, s."""
    dyn = np.flatnonzero(rec.dynamic)
    if not len(dyn):
        return None
    centres, r = kin.arm_spheres(rec.q[contact])
    gaps = [np.min(np.linalg.norm(centres - rec.obstacles[contact][i], axis=1) - r)
            - rec.radii[i] for i in dyn]
    hand = int(dyn[int(np.argmin(gaps))])
    first = contact
    while first > 0:
        centres, r = kin.arm_spheres(rec.q[first - 1])
        gap = np.min(np.linalg.norm(centres - rec.obstacles[first - 1][hand], axis=1) - r)
        if gap - rec.radii[hand] > WARN_M:
            break
        first -= 1
    return rec.time_s[contact] - rec.time_s[first]


def classify_collision(rec: Replay, seed: int, scene: Scene) -> FailureCase:
    """A moving-arm collision: was there an escape in the window before the contact?"""
    contact = rec.collided.index(True)
    t_c = rec.time_s[contact]
    shapes = StaticShapes(scene.static)
    dirs = motions()
    after = round(AFTER_CONTACT_S / rec.period_s)
    window = range(max(0, contact - round(ESCAPE_WINDOW_S / rec.period_s)), contact)
    escape_from, best0 = None, None
    for k in window:
        worst = clearance_along(rec, k, contact - k + after, dirs, shapes)
        if best0 is None:
            best0 = float(worst.max())
        if worst.max() > 0.0:
            escape_from = t_c - rec.time_s[k]
            break
    hand = _hand_time(rec, contact)
    hand_text = "—" if hand is None else f"{hand:.2f} s"
    if escape_from is None:
        return FailureCase(seed, "collision, arm moving", "no escape",
                           f"no tested motion escapes from any decision of the last "
                           f"{ESCAPE_WINDOW_S:g} s; the hand needed {hand_text} from "
                           f"{WARN_M:g} m; best dodge's clearance {best0:+.3f} m",
                           t_c, hand, None, best0)
    return FailureCase(seed, "collision, arm moving", "planner failure",
                       f"an escape existed {escape_from:.2f} s before the contact; the hand "
                       f"needed {hand_text} from {WARN_M:g} m", t_c, hand, escape_from, best0)


def classify(planner_name: str, scene: Scene, seed: int, decision_hz: int) -> FailureCase | None:
    """Replay ``seed`` and classify its failure (None: it succeeded)."""
    rec = replay(planner_name, scene, seed, decision_hz)
    m = rec.metrics
    if m.success:
        return None
    if m.collision and not m.collision_arm_moving:
        return FailureCase(seed, "collision, arm stopped", "struck while stopped",
                           f"struck by a {m.collision_kind or 'moving obstacle'} with the arm "
                           "stopped (ISO/TS 15066: not the planner's fault)",
                           rec.time_s[rec.collided.index(True)] if True in rec.collided else None)
    if m.collision:
        return classify_collision(rec, seed, scene)
    tail = round(TIMEOUT_TAIL_S / rec.period_s)
    held = (rec.stops[-1] - rec.stops[max(0, len(rec.stops) - 1 - tail)]) / max(1, tail)
    return FailureCase(seed, "timed out", "planner failure",
                       f"timed out {m.final_goal_distance_m:.3f} m from the goal; the "
                       f"interlock stopped {held:.0%} of the last {TIMEOUT_TAIL_S:g} s")


def headroom(planner_name: str, scene: str, episodes: int, seed: int,
             decision_hz: int | None = None, workers: int = 1,
             rows: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    """Evaluate (or take ``rows``), then classify every failed seed.

    Returns
    -------
    dict
        ``aggregate`` (the evaluation's), ``cases`` (one :class:`FailureCase` dict per
        failure), ``by_class`` (counts per :data:`CLASSES`), and the settings.
    """
    sc = load(scene)
    hz = loop_decision_hz(decision_hz, sc)
    result = None
    if rows is None:
        result = evaluate(planner_name, scene, episodes=episodes, seed=seed, backend="fixed",
                          workers=workers, progress=False, decision_hz=hz)
        rows = result["per_episode"]
    failed = [int(r["seed"]) for r in rows if not r["success"]]
    cases = []
    for s in failed:
        case = classify(planner_name, sc, s, hz)
        if case is None:  # the replay must reproduce the row: evaluation is deterministic
            raise RuntimeError(f"seed {s}: failed in evaluation but succeeded in the replay")
        logger.info("seed %d: %s (%s)", s, case.kind, case.detail)
        cases.append(asdict(case))
    by_class = {c: sum(1 for x in cases if x["kind"] == c) for c in CLASSES}
    return {"planner": planner_name, "scene": scene, "episodes": len(rows), "seed": seed,
            "decision_hz": hz, "successes": len(rows) - len(failed),
            "aggregate": None if result is None else result["aggregate"],
            "cases": cases, "by_class": by_class,
            "method": {"escape_window_s": ESCAPE_WINDOW_S, "after_contact_s": AFTER_CONTACT_S,
                       "warn_m": WARN_M, "motions": N_MOTIONS}}


def format_cases(report: dict[str, Any]) -> str:
    """The report as Markdown: a line of counts, then one row per failed seed."""
    counts = ", ".join(f"{k} {v}" for k, v in report["by_class"].items())
    lines = [f"{report['planner']} on {report['scene']} ({report['decision_hz']} Hz): "
             f"{report['successes']} of {report['episodes']} succeeded; failures: {counts}", ""]
    if report["cases"]:
        lines += ["| seed | outcome | class | why |", "|---|---|---|---|"]
        lines += [f"| {c['seed']} | {c['outcome']} | {c['kind']} | {c['detail']} |"
                  for c in report["cases"]]
    return "\n".join(lines)


__all__ = ["CLASSES", "FailureCase", "Replay", "classify",
           "classify_collision", "clearance_along", "format_cases",
           "headroom", "motions", "replay"]
