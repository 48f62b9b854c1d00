"""Headless rendering: 3-D trajectory plots (PNG), EE heat maps (PNG) and GIFs.

Everything here works without a display: matplotlib runs on its Agg
back end and PyBullet's ``ER_TINY_RENDERER`` rasterises on the CPU.
matplotlib and Pillow are imported lazily so that importing the simulator
does not pull them in. Files are written atomically (temporary file, then
``os.replace``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pybullet as pb
from armreflex.common.files import write_atomic
from armreflex.sim.world import DYNAMIC_RGBA, GOAL_RGBA, STATIC_RGBA

if TYPE_CHECKING:
    from armreflex.sim.scene import Scene
    from armreflex.sim.world import World

FRAME_SIZE = (320, 240)
"""Default GIF frame (width, height), px."""


def render_frame(
    world: World,
    width: int = FRAME_SIZE[0],
    height: int = FRAME_SIZE[1],
    *,
    target: Sequence[float] = (0.35, 0.0, 0.25),
    distance_m: float = 1.6,
    yaw_deg: float = 50.0,
    pitch_deg: float = -30.0,
) -> np.ndarray:
    """Rasterise the world's current state with PyBullet's tiny renderer.

    Parameters
    ----------
    world : World
        A world after ``reset``.
    width, height : int
        Image size, px.
    target, distance_m, yaw_deg, pitch_deg
        Orbit camera around ``target`` (m, world frame).

    Returns
    -------
    ndarray, shape (height, width, 3), uint8
    """
    c = world.client_id
    view = pb.computeViewMatrixFromYawPitchRoll(
        list(target), distance_m, yaw_deg, pitch_deg, 0.0, 2, physicsClientId=c
    )
    proj = pb.computeProjectionMatrixFOV(55.0, width / height, 0.05, 5.0, physicsClientId=c)
    _, _, rgba, _, _ = pb.getCameraImage(
        width, height, view, proj, renderer=pb.ER_TINY_RENDERER, physicsClientId=c
    )
    img = np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)
    return img[:, :, :3].copy()


LEGEND = (("moving obstacle", DYNAMIC_RGBA), ("static obstacle", STATIC_RGBA),
          ("goal", GOAL_RGBA))
"""The GIF's legend: the world's visual colours (:mod:`armreflex.sim.world`)."""


def render_gif(
    path: str | Path,
    frames: Sequence[np.ndarray],
    fps: float = 10.0,
    *,
    title: str = "",
    times_s: Sequence[float] | None = None,
) -> Path:
    """Write frames as an animated GIF (looping), each with a title, the time and a legend.

    Parameters
    ----------
    path : str or Path
        Output file.
    frames : sequence of ndarray (H, W, 3) uint8
        At least one frame, all the same size.
    fps : float
        Playback rate, frames/s.
    title : str
        Drawn on a banner at the top of every frame.
    times_s : sequence of float, optional
        Simulated time of each frame, s (drawn bottom left).

    Returns
    -------
    Path
        The written file.
    """
    from PIL import Image

    if len(frames) == 0:
        raise ValueError("render_gif: no frames")
    if not fps > 0:
        raise ValueError(f"render_gif: fps must be > 0, got {fps}")
    if times_s is not None and len(times_s) != len(frames):
        raise ValueError(f"render_gif: {len(times_s)} times for {len(frames)} frames")
    imgs = [_annotate(Image.fromarray(np.asarray(f, dtype=np.uint8)), title,
                      None if times_s is None else times_s[k]) for k, f in enumerate(frames)]
    return write_atomic(path, lambda tmp: imgs[0].save(
        tmp, format="GIF", save_all=True, append_images=imgs[1:],
        duration=round(1000 / fps), loop=0, optimize=False,
    ))


def _annotate(img: Any, title: str, time_s: float | None) -> Any:
    """Title banner, simulated time and colour legend drawn onto one frame."""
    from PIL import ImageDraw

    draw = ImageDraw.Draw(img)
    w, h = img.size
    if title:
        draw.rectangle((0, 0, w, 13), fill=(255, 255, 255))
        draw.text((3, 1), title, fill=(0, 0, 0))
    if time_s is not None:
        draw.text((4, h - 13), f"t = {time_s:5.2f} s", fill=(0, 0, 0))
    y = 17
    for label, rgba in LEGEND:
        colour = tuple(int(255 * c) for c in rgba[:3])
        draw.rectangle((w - 96, y, w - 88, y + 8), fill=colour, outline=(0, 0, 0))
        draw.text((w - 84, y - 1), label, fill=(0, 0, 0))
        y += 12
    return img


def _box_edges(centre: np.ndarray, half: np.ndarray, yaw: float) -> list[np.ndarray]:
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * half
    corners = corners @ R.T + centre
    edges = []
    for i in range(8):
        for j in range(i + 1, 8):
            if bin(i ^ j).count("1") == 1:
                edges.append(corners[[i, j]])
    return edges


def _draw_scene(ax: object, scene: Scene) -> None:
    labels = iter(["static obstacles"])  # one legend entry for all the wireframes
    for o in scene.static:
        if o.shape == "box":
            for e in _box_edges(o.position, o.half_extents_m, o.yaw_rad):
                ax.plot(e[:, 0], e[:, 1], e[:, 2], color="0.45", lw=0.8,
                        label=next(labels, None))
        else:
            t = np.linspace(0, 2 * np.pi, 25)
            for z in (-o.height_m / 2, o.height_m / 2):
                ax.plot(
                    o.position[0] + o.radius_m * np.cos(t),
                    o.position[1] + o.radius_m * np.sin(t),
                    np.full_like(t, o.position[2] + z),
                    color="0.45",
                    lw=0.8,
                    label=next(labels, None),
                )
    for i, b in enumerate(scene.belts):
        ax.plot(b[:, 0], b[:, 1], b[:, 2], color="tab:brown", lw=3, alpha=0.5,
                label="conveyor belts" if i == 0 else None)


def plot_trajectory_png(
    path: str | Path,
    ee_traj: np.ndarray,
    obstacles_traj: np.ndarray | None = None,
    goal: np.ndarray | None = None,
    start: np.ndarray | None = None,
    scene: Scene | None = None,
    title: str = "",
    dynamic_mask: np.ndarray | None = None,
) -> Path:
    """3-D plot of an episode: EE path, obstacle paths, start, goal, static shapes.

    Parameters
    ----------
    path : str or Path
        Output PNG.
    ee_traj : ndarray, shape (T, 3)
        End-effector positions, m.
    obstacles_traj : ndarray, shape (T, N, 3), optional
        Obstacle centres over time, m.
    goal, start : ndarray, shape (3,), optional
        Markers, m (start defaults to ``ee_traj[0]``).
    scene : Scene, optional
        Draws the static obstacles (wireframes) and belts.
    title : str
        Plot title.
    dynamic_mask : ndarray of bool, shape (N,), optional
        Which obstacles move (only those get a path; default: all).

    Returns
    -------
    Path
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ee = np.asarray(ee_traj, dtype=np.float64).reshape(-1, 3)
    fig = plt.figure(figsize=(6.4, 5.2), dpi=100)
    ax = fig.add_subplot(projection="3d")
    if scene is not None:
        _draw_scene(ax, scene)
    if obstacles_traj is not None:
        obs = np.asarray(obstacles_traj, dtype=np.float64)
        if obs.ndim == 3 and obs.shape[1] > 0:
            mask = np.ones(obs.shape[1], bool) if dynamic_mask is None else np.asarray(dynamic_mask)
            for k in np.flatnonzero(mask):
                ax.plot(
                    obs[:, k, 0],
                    obs[:, k, 1],
                    obs[:, k, 2],
                    color="tab:red",
                    lw=0.8,
                    alpha=0.6,
                    label="moving obstacles" if k == np.flatnonzero(mask)[0] else None,
                )
                ax.scatter(*obs[-1, k], color="tab:red", s=25,
                           label="moving obstacles at the end" if k == np.flatnonzero(mask)[0]
                           else None)
    ax.plot(ee[:, 0], ee[:, 1], ee[:, 2], color="tab:blue", lw=1.8, label="end effector")
    s = ee[0] if start is None else np.asarray(start)
    ax.scatter(*s, color="tab:green", s=50, marker="o", label="start")
    if goal is not None:
        ax.scatter(*np.asarray(goal), color="gold", edgecolor="k", s=90, marker="*", label="goal")
    ax.scatter(0, 0, 0, color="k", s=30, marker="^", label="UR5 base")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_xlim(-0.1, 0.9)
    ax.set_ylim(-0.6, 0.6)
    ax.set_zlim(0.0, 0.8)
    if title:
        ax.set_title(title, fontsize=10)
    ax.legend(loc="upper left", fontsize=7)
    try:
        out = write_atomic(path, lambda tmp: fig.savefig(tmp, format="png"))
    finally:
        plt.close(fig)
    return out


def plot_heatmap_png(
    path: str | Path,
    ee_positions: np.ndarray,
    *,
    bounds_xy: Sequence[Sequence[float]] = ((0.0, 0.9), (-0.6, 0.6)),
    resolution_m: float = 0.02,
    scene: Scene | None = None,
    title: str = "",
) -> Path:
    """Top-view (x–y) heat map of end-effector positions.

    Parameters
    ----------
    path : str or Path
        Output PNG.
    ee_positions : ndarray, shape (M, 3)
        EE samples (e.g. every decision of many episodes), m.
    bounds_xy : ((x0, x1), (y0, y1))
        Plot area, m.
    resolution_m : float
        Bin size, m.
    scene : Scene, optional
        Outlines the static obstacles' footprints and the belts.
    title : str
        Plot title.

    Returns
    -------
    Path
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = np.asarray(ee_positions, dtype=np.float64).reshape(-1, 3)
    (x0, x1), (y0, y1) = bounds_xy
    bx = np.arange(x0, x1 + resolution_m, resolution_m)
    by = np.arange(y0, y1 + resolution_m, resolution_m)
    h, _, _ = np.histogram2d(p[:, 0], p[:, 1], bins=[bx, by])
    fig, ax = plt.subplots(figsize=(5.6, 5.2), dpi=100)
    im = ax.imshow(h.T, origin="lower", extent=(x0, x1, y0, y1), cmap="inferno", aspect="equal")
    fig.colorbar(im, ax=ax, label="EE samples per cell")
    if scene is not None:
        for o in scene.static:
            if o.shape == "box":
                e = _box_edges(o.position, o.half_extents_m, o.yaw_rad)
                for seg in e:
                    ax.plot(seg[:, 0], seg[:, 1], color="c", lw=0.8)
            else:
                ax.add_patch(plt.Circle(o.position[:2], o.radius_m, fill=False, color="c"))
        for b in scene.belts:
            ax.plot(b[:, 0], b[:, 1], color="w", lw=2, alpha=0.6)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if title:
        ax.set_title(title, fontsize=10)
    try:
        out = write_atomic(path, lambda tmp: fig.savefig(tmp, format="png"))
    finally:
        plt.close(fig)
    return out
