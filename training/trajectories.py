"""Obstacle trajectories for the predictor: the targeted motions and the scenes' own.

:func:`armreflex.sim.motion.sample_trajectories` samples the untargeted
motion models, which need nothing but a bounding box. The targeted ones
(``reach``, ``dwell``: :data:`~armreflex.sim.motion.TARGETED_KINDS`) move
relative to the arm and the goal, which the world supplies in an episode
(:meth:`~armreflex.sim.motion.MotionModel.set_targets`). Here a *synthetic
end effector* stands in for the arm: a point that moves in a straight line
toward the goal at a constant speed and stops there. The targets are
refreshed every 40 ms (the decision period) and the models stepped at
200 Hz, as in :class:`~armreflex.sim.world.World`; positions are sampled
every ``dt``.

* :func:`targeted_trajectories`: one targeted kind, a random arm start and
  goal in :data:`~armreflex.sim.motion.WORKSPACE_BOUNDS` (training data of
  ``training/configs/lstm_targeted.toml``);
* :func:`scene_trajectories`: every active moving obstacle of a scene's
  sampled episodes (:func:`~armreflex.sim.scene.sample_task`), the arm going
  from the task's start to its goal: the motions a predictor meets on the
  bench, without the physics.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from armreflex.sim import kinematics as kin
from armreflex.sim.motion import TARGETED_KINDS, WORKSPACE_BOUNDS, MotionModel, make_motion
from armreflex.sim.scene import Scene, sample_task

PHYSICS_DT_S = 1.0 / 200.0
"""Step of the motion models, s (the world's physics rate)."""

AIM_PERIOD_S = 0.04
"""How often the synthetic arm position is handed to the models, s (the decision period)."""


class TrajectoryError(ValueError):
    """Bad arguments for a trajectory sampler."""


def _roll_out(models: Sequence[MotionModel], arm: np.ndarray, goal: np.ndarray,
              arm_speed_mps: float, duration_s: float, dt: float) -> np.ndarray:
    """Step ``models`` aimed at a synthetic arm; positions (len(models), T, 3) every ``dt``."""
    T = round(duration_s / dt) + 1
    sub = max(1, round(dt / PHYSICS_DT_S))
    h = dt / sub
    aim_every = max(1, round(AIM_PERIOD_S / h))
    arm = np.array(arm, dtype=np.float64)
    step = arm_speed_mps * h * aim_every
    for m in models:
        m.set_targets(goal_m=goal, arm_m=arm)
    out = np.empty((len(models), T, 3))
    out[:, 0] = [m.position for m in models]
    tick = 0
    for t in range(1, T):
        for _ in range(sub):
            if tick % aim_every == 0:
                d = goal - arm
                dist = float(np.linalg.norm(d))
                arm = goal.copy() if dist <= step else arm + d / dist * step
                for m in models:
                    m.set_targets(arm_m=arm)
            for m in models:
                m.step(h)
            tick += 1
        out[:, t] = [m.position for m in models]
    return out


def _check(n: int, duration_s: float, dt: float, arm_speed_mps: Sequence[float]) -> None:
    if n < 0 or duration_s <= 0 or dt <= 0:
        raise TrajectoryError(f"need n >= 0, duration_s > 0, dt > 0; got {n}, {duration_s}, {dt}")
    if not 0.0 <= arm_speed_mps[0] <= arm_speed_mps[1]:
        raise TrajectoryError(f"arm_speed_mps={list(arm_speed_mps)}: expected 0 <= low <= high")


def targeted_trajectories(
    kind: str,
    n: int,
    duration_s: float,
    dt: float,
    seed: int,
    *,
    speed_mps: tuple[float, float] = (0.1, 0.5),
    arm_speed_mps: tuple[float, float] = (0.05, 0.2),
) -> np.ndarray:
    """Trajectories of one targeted motion model aimed at a synthetic arm.

    Parameters
    ----------
    kind : str
        One of :data:`~armreflex.sim.motion.TARGETED_KINDS`.
    n : int
        Number of trajectories.
    duration_s : float
        Length of each, s.
    dt : float
        Sample period, s.
    seed : int
        Seed; the same arguments give the same array.
    speed_mps, arm_speed_mps : (float, float)
        Obstacle and synthetic end-effector speed ranges, m/s.

    Returns
    -------
    ndarray, shape (n, T, 3)
        Positions, m, world frame; ``T = round(duration_s / dt) + 1``.

    Raises
    ------
    TrajectoryError
        An untargeted kind or bad sizes.
    """
    if kind not in TARGETED_KINDS:
        raise TrajectoryError(f"targeted_trajectories: {kind!r} is not one of {TARGETED_KINDS}")
    _check(n, duration_s, dt, arm_speed_mps)
    lo, hi = WORKSPACE_BOUNDS
    rng = np.random.default_rng(seed)
    out = np.empty((n, round(duration_s / dt) + 1, 3))
    for i in range(n):
        arm, goal = rng.uniform(lo, hi), rng.uniform(lo, hi)
        speed = float(rng.uniform(*arm_speed_mps))
        model = make_motion({"kind": kind, "bounds": WORKSPACE_BOUNDS.tolist(),
                             "speed_mps": list(speed_mps)}, rng)
        out[i] = _roll_out([model], arm, goal, speed, duration_s, dt)[0]
    return out


def scene_trajectories(
    scene: Scene, n_episodes: int, duration_s: float, dt: float, seed: int,
    *, arm_speed_mps: float = 0.1,
) -> np.ndarray:
    """Trajectories of a scene's moving obstacles over sampled episodes.

    Episode ``i`` samples its task from ``seed + i`` (as the world does), and
    its active obstacles are rolled out with the arm going in a straight line
    from the start's end effector to the goal at ``arm_speed_mps``.

    Parameters
    ----------
    scene : Scene
        A loaded scene (:func:`~armreflex.sim.scene.load_scene`).
    n_episodes : int
        Sampled tasks.
    duration_s, dt : float
        Length of each roll-out and sample period, s.
    seed : int
        First task seed.
    arm_speed_mps : float
        Speed of the synthetic end effector, m/s.

    Returns
    -------
    ndarray, shape (K, T, 3)
        One row per active obstacle of every episode, m, world frame.
    """
    _check(n_episodes, duration_s, dt, (arm_speed_mps, arm_speed_mps))
    rows = [np.zeros((0, round(duration_s / dt) + 1, 3))]
    for i in range(n_episodes):
        task = sample_task(scene, np.random.default_rng(seed + i))
        if task.motions:
            rows.append(_roll_out(task.motions, kin.ee_position(task.start_q), task.goal_pos,
                                  arm_speed_mps, duration_s, dt))
    return np.concatenate(rows)
