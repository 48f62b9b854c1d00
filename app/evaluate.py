"""Seeded closed-loop evaluation of any planner on any scene, over many episodes.

Episode ``i`` of an evaluation with seed ``K`` uses seed ``K + i``, for every
planner, so methods are compared on the same starts, goals and obstacle
motions. Each episode runs through :func:`armreflex.sw.episode.run_episode`;
metrics come from :mod:`armreflex.sim.metrics` only.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict
from typing import Any

from armreflex.sim.metrics import EpisodeMetrics, aggregate
from armreflex.sim.scene import load_scene
from armreflex.sim.world import World, WorldConfig
from armreflex.sw.episode import make_planner, run_episode

logger = logging.getLogger(__name__)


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
