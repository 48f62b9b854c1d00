"""Seeded closed-loop evaluation of any planner on any scene.

Episode ``i`` of an evaluation with seed ``K`` uses seed ``K + i``, for every
planner, so methods are compared on the same starts, goals and obstacle
motions. Metrics come from :mod:`armreflex.sim.metrics` only.
"""

from __future__ import annotations

import json
import logging
import math
import os
import tempfile
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from armreflex.sim.metrics import EpisodeMetrics, aggregate
from armreflex.sim.scene import Scene, load_scene
from armreflex.sim.world import World, WorldConfig

logger = logging.getLogger(__name__)


class Planner(Protocol):
    """What the evaluation loop drives: reset once per episode, act once per decision."""

    name: str

    def reset(self, world: World) -> None:
        """Prepare for the world's freshly reset episode."""

    def act(self, world: World) -> np.ndarray:
        """Return the joint step Δq (rad, shape (6,)) for the current state."""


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
    """

    metrics: EpisodeMetrics
    ee_path: np.ndarray
    obstacle_paths: np.ndarray
    start_pos: np.ndarray
    goal_pos: np.ndarray
    waypoints: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    frames: list[np.ndarray] = field(default_factory=list)


def make_planner(name: str, backend: str = "float") -> Planner:
    """Build a planner by its CLI name.

    Parameters
    ----------
    name : str
        ``astar-apf``, ``astar-attract`` (A* without repulsion) or a learned
        planner of :data:`armreflex.sw.controller.SPECS` (``hrl``,
        ``hrl-nointerlock``, ``hrl-nolstm``, ``hrl-fixed``, ``sac-only``, ``ddpg``).
    backend : {"float", "fixed", "rtl"}
        Accelerator backend of the local SAC actor (learned planners only).
    """
    if name in ("astar-apf", "astar-attract"):
        from armreflex.sw.astar_apf import APFGains, AStarAPFPlanner

        if name == "astar-attract":  # the APF ablation: no repulsion
            return AStarAPFPlanner(gains=APFGains(rep_scale=0.0))
        return AStarAPFPlanner()
    from armreflex.sw.controller import SPECS, make_learned_planner

    if name in SPECS:
        return make_learned_planner(name, backend=backend)
    raise ValueError(f"unknown planner {name!r}; choose astar-apf or one of {sorted(SPECS)}")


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
    ee, obs, frames = [world.ee_pos.copy()], [world.obstacle_positions.copy()], []
    while not world.done:
        t0 = time.perf_counter()
        dq = planner.act(world)
        latency_s = time.perf_counter() - t0
        world.step(dq, latency_s=latency_s)
        ee.append(world.ee_pos.copy())
        obs.append(world.obstacle_positions.copy())
        if frame_every and world.n_decisions % frame_every == 0:
            frames.append(world.render_frame())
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
    )


def episode_metrics(row: dict[str, Any]) -> EpisodeMetrics:
    """An :class:`EpisodeMetrics` from one ``per_episode`` row (which also holds its seed)."""
    return EpisodeMetrics(**{k: v for k, v in row.items() if k != "seed"})


def _run_chunk(planner_name: str, backend: str, scene_src: str, seeds: Sequence[int]) -> list[dict]:
    import torch

    torch.set_num_threads(1)
    scene = load_scene(scene_src)
    world = World(WorldConfig())
    planner = make_planner(planner_name, backend)
    out = []
    try:
        for s in seeds:
            metrics = run_episode(world, planner, scene, int(s)).metrics
            out.append({"seed": int(s), **asdict(metrics)})
    finally:
        world.close()
    return out


def evaluate(
    planner: str,
    scene: str,
    *,
    episodes: int,
    seed: int,
    backend: str = "float",
    workers: int = 1,
    progress: bool = True,
) -> dict[str, Any]:
    """Evaluate one planner on one scene over seeded episodes.

    Parameters
    ----------
    planner : str
        Planner name, see :func:`make_planner`.
    scene : str
        Scene name or TOML path.
    episodes : int
        Number of episodes (seeds ``seed … seed + episodes − 1``).
    seed : int
        First episode seed.
    backend : str
        Accelerator backend for learned planners.
    workers : int
        Processes; episodes are split into contiguous seed chunks.
    progress : bool
        Show a progress bar.

    Returns
    -------
    dict
        ``aggregate`` metrics, the ``episodes`` list and run metadata.
    """
    from tqdm import tqdm

    src = load_scene(scene)  # validate before forking workers
    probe = make_planner(planner, backend)  # fail fast on missing models
    close = getattr(probe, "close", None)
    if close is not None:
        close()
    seeds = list(range(seed, seed + episodes))
    t0 = time.perf_counter()
    results: list[dict] = []
    bar = tqdm(total=episodes, desc=f"{planner}@{src.name}", disable=not progress, unit="ep")
    if workers <= 1:
        for s in seeds:
            results.extend(_run_chunk(planner, backend, src.source, [s]))
            bar.update(1)
    else:
        chunks = [seeds[i::workers] for i in range(workers) if seeds[i::workers]]
        # many small chunks keep the bar moving and the workers balanced
        small = [c[j : j + 5] for c in chunks for j in range(0, len(c), 5)]
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = [pool.submit(_run_chunk, planner, backend, src.source, c) for c in small]
            for fut in futures:
                part = fut.result()
                results.extend(part)
                bar.update(len(part))
    bar.close()
    results.sort(key=lambda m: m["seed"])  # workers finish out of order
    metrics = [episode_metrics(m) for m in results]
    return {
        "planner": planner,
        "scene": src.name,
        "backend": backend,
        "episodes": episodes,
        "seed": seed,
        "wall_time_s": round(time.perf_counter() - t0, 2),
        "aggregate": aggregate(metrics),
        "per_episode": results,
    }


_TABLE_COLUMNS = (
    ("success_rate", "success", "{:.1%}"),
    ("collision_rate", "collision", "{:.1%}"),
    ("path_length_m_mean", "path m", "{:.2f}"),
    ("energy_j_mean", "energy J", "{:.1f}"),
    ("min_clearance_m_mean", "min clr m", "{:.3f}"),
    ("max_joint_acc_radps2_mean", "max acc rad/s²", "{:.2f}"),
    ("latency_mean_ms_mean", "lat ms", "{:.3f}"),
    ("latency_p99_ms_mean", "p99 ms", "{:.3f}"),
    ("episode_time_s_mean", "time s", "{:.2f}"),
)


def _fmt(value: Any, spec: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "—"
    return spec.format(value)


def format_table(summaries: dict[str, dict[str, Any]], title: str = "") -> str:
    """Render aggregate metrics of one or more runs as a Markdown table."""
    header = ["method", "n", *(c[1] for c in _TABLE_COLUMNS)]
    rows = [f"**{title}**", ""] if title else []
    rows += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for name, summary in summaries.items():
        agg = summary["aggregate"]
        cells = [name, str(summary["episodes"])]
        cells += [_fmt(agg.get(key), spec) for key, _, spec in _TABLE_COLUMNS]
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows)


def write_json(path: str | os.PathLike, obj: Any) -> None:
    """Write JSON atomically (temporary file in the same folder, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(obj, f, indent=2, default=_json_default)
            f.write("\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
