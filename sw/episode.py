"""One seeded closed-loop episode of any planner.

:func:`run_episode` is the loop every evaluation, the demo, the quantiser's
closed-loop check and the latency benchmark run: reset the world and the
planner, then ``act`` and ``step`` until the episode ends. Metrics come from
:mod:`armreflex.sim.metrics` only. The multi-episode driver (seeds, worker
processes, tables) is :mod:`armreflex.app.evaluate`. Planners are built by name
in :mod:`armreflex.sw.planners` (:func:`make_planner`, :data:`PLANNERS`,
:class:`PlannerOptions`, re-exported here).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from armreflex.sim.metrics import EpisodeMetrics
from armreflex.sim.scene import Scene
from armreflex.sim.world import World
from armreflex.sw.planners import PLANNERS, PlannerOptions, make_planner

__all__ = ["PLANNERS", "EpisodeResult", "Planner", "PlannerOptions", "make_planner",
           "run_episode"]


class Planner(Protocol):
    """What the evaluation loop drives: reset once per episode, act once per decision."""

    name: str

    def reset(self, world: World) -> None:
        """Prepare for the world's freshly reset episode."""

    def act(self, world: World) -> np.ndarray:
        """Return the joint step Δq (rad, shape (6,)) for the current state."""

    # Optional: ``episode_stats() -> dict[str, int]``, this episode's counters
    # (late decisions, holds, interlock stops, replans …), added to its row.




@dataclass
class EpisodeResult:
    """One episode's metrics and, when recorded, its trajectories.

    Attributes
    ----------
    metrics : EpisodeMetrics
    ee_path : ndarray, shape (T, 3)
        End-effector positions at each decision, m.
    obstacle_paths : ndarray, shape (T, N, 3)
        Obstacle centres at each decision, m.
    waypoints : ndarray, shape (W, 3)
        The waypoints the planner laid, if it has any.
    frames : list of ndarray
        RGB frames for a GIF (only with ``frame_every > 0``).
    frame_times_s : list of float
        Simulated time of each frame, s.
    stats : dict of str to int
        The planner's counters for this episode (``episode_stats``), if it has any.
    """

    metrics: EpisodeMetrics
    ee_path: np.ndarray
    obstacle_paths: np.ndarray
    start_pos: np.ndarray
    goal_pos: np.ndarray
    waypoints: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    frames: list[np.ndarray] = field(default_factory=list)
    frame_times_s: list[float] = field(default_factory=list)
    stats: dict[str, int] = field(default_factory=dict)


def run_episode(
    world: World,
    planner: Planner,
    scene: Scene,
    seed: int,
    *,
    frame_every: int = 0,
    on_step: Callable[[World], None] | None = None,
) -> EpisodeResult:
    """Run one seeded episode closed loop and return its metrics and paths."""
    world.reset(scene, seed)
    planner.reset(world)
    ee, obs, frames, times = [world.ee_pos.copy()], [world.obstacle_positions.copy()], [], []
    while not world.done:
        t0 = time.perf_counter()
        dq = planner.act(world)
        latency_s = time.perf_counter() - t0
        world.step(dq, latency_s=latency_s)
        ee.append(world.ee_pos.copy())
        obs.append(world.obstacle_positions.copy())
        if frame_every and world.n_decisions % frame_every == 0:
            frames.append(world.render_frame())
            times.append(float(world.time_s))
        if on_step is not None:
            on_step(world)
    return EpisodeResult(
        metrics=world.episode_metrics(),
        ee_path=np.array(ee),
        obstacle_paths=np.array(obs),
        start_pos=ee[0],
        goal_pos=world.goal_pos.copy(),
        waypoints=np.asarray(getattr(planner, "waypoints", np.zeros((0, 3)))),
        frames=frames,
        frame_times_s=times,
        stats=dict(planner.episode_stats()) if hasattr(planner, "episode_stats") else {},
    )
