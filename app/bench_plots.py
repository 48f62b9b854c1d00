"""The bench's figures: the latency histogram, the welding heat map, 3-D trajectories.

Each function writes PNG files atomically into the bench's output folder and
returns nothing but what the Markdown needs. The heat map and the
trajectories run their own seeded episodes (:func:`armreflex.sw.episode.run_episode`,
dynamic physics), outside the cell cache.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from armreflex.app.paper import LABELS
from armreflex.common.files import write_atomic
from armreflex.sim.render import plot_heatmap_png, plot_trajectory_png
from armreflex.sim.scene import load_scene
from armreflex.sim.world import World, WorldConfig
from armreflex.sw.episode import make_planner, run_episode
from tqdm import tqdm

TRAJECTORY_METHODS = ("hrl", "apf", "ddpg")
"""The planners whose trajectories the dynamic-scene figure puts side by side."""


def latency_histogram(path: Path, series: dict[str, list[float]]) -> None:
    """Histogram of the per-episode mean decision latency (ms) of each series, log x axis."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for name, vals in series.items():
        v = np.asarray(vals, dtype=float)
        v = v[np.isfinite(v) & (v > 0)]
        if v.size:
            ax.hist(v, bins=30, alpha=0.5, label=name)
    ax.set_xlabel("mean decision latency per episode (ms)")
    ax.set_ylabel("episodes")
    ax.set_xscale("log")
    ax.set_title("decision latency, dynamic scene")
    ax.legend(fontsize=7)
    fig.tight_layout()
    try:
        write_atomic(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    finally:
        plt.close(fig)


def welding_heatmap(path: Path, seed: int, episodes: int) -> None:
    """Heat map of HRL's flange positions over ``episodes`` welding episodes from ``seed``."""
    scene = load_scene("welding")
    world = World(WorldConfig())
    planner = make_planner("hrl", "fixed")
    pts = []
    try:
        for s in tqdm(range(seed, seed + episodes), desc="welding heat map", unit="ep"):
            pts.append(run_episode(world, planner, scene, s).ee_path)
    finally:
        world.close()
    plot_heatmap_png(path, np.vstack(pts), scene=scene,
                     title=f"welding cell: EE positions, HRL, {episodes} episodes")


def trajectory_plots(out: Path, seed: int,
                     methods: tuple[str, ...] = TRAJECTORY_METHODS) -> str:
    """3-D trajectories of several planners on the same dynamic-scene episode.

    Writes ``<out>/trajectory_<method>.png`` per planner.

    Returns
    -------
    str
        The Markdown section that shows them.
    """
    scene = load_scene("dynamic")
    world = World(WorldConfig())
    try:
        for m in tqdm(methods, desc="trajectory plots", unit="plot"):
            r = run_episode(world, make_planner(m, "fixed"), scene, seed)
            outcome = "success" if r.metrics.success else (
                "collision" if r.metrics.collision else "timeout")
            plot_trajectory_png(
                out / f"trajectory_{m}.png", r.ee_path, r.obstacle_paths, r.goal_pos,
                r.start_pos, scene, title=f"{LABELS[m]}, dynamic scene, seed {seed}: "
                f"{outcome}", dynamic_mask=world.dynamic_mask.copy())
    finally:
        world.close()
    return (f"### 3-D trajectories (dynamic scene, seed {seed})\n\n"
            + " ".join(f"![{LABELS[m]}](trajectory_{m}.png)" for m in methods) + "\n")
