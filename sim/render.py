"""Headless rendering: 3-D trajectory plots (PNG), EE heat maps (PNG) and GIFs.

Everything here works without a display: matplotlib runs on its Agg
back end and PyBullet's ``ER_TINY_RENDERER`` rasterises on the CPU.
matplotlib and Pillow are imported lazily so that importing the simulator
does not pull them in. Files are written atomically (temporary file, then
``os.replace``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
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
"""Default frame (width, height), px (the gymnasium envs' ``render``)."""
DEMO_FRAME_SIZE = (640, 480)
"""The demo's frame (width, height) per panel, px."""


@dataclass(frozen=True)
class Camera:
    """An orbit camera around ``target`` (PyBullet's yaw/pitch convention, z up).

    Attributes
    ----------
    target : tuple of float
        Point looked at, m (world frame).
    distance_m : float
        Camera–target distance, m.
    yaw_deg, pitch_deg : float
        Orbit angles, degrees.
    fov_deg : float
        Vertical field of view, degrees.
    near_m, far_m : float
        Clipping planes, m.
    """

    target: tuple[float, float, float] = (0.35, 0.0, 0.25)
    distance_m: float = 1.6
    yaw_deg: float = 50.0
    pitch_deg: float = -30.0
    fov_deg: float = 55.0
    near_m: float = 0.05
    far_m: float = 5.0

    def matrices(self, width: int, height: int) -> tuple[list[float], list[float]]:
        """PyBullet's view and projection matrices (16 floats each, column-major)."""
        view = pb.computeViewMatrixFromYawPitchRoll(
            list(self.target), self.distance_m, self.yaw_deg, self.pitch_deg, 0.0, 2)
        proj = pb.computeProjectionMatrixFOV(self.fov_deg, width / height, self.near_m,
                                             self.far_m)
        return list(view), list(proj)


DEFAULT_CAMERA = Camera()
"""The camera of :func:`render_frame` unless another is given."""
DEMO_CAMERA = Camera(target=(0.42, 0.0, 0.3), distance_m=1.3, yaw_deg=45.0, pitch_deg=-35.0)
"""The demo's camera: the arm, the reaching zone and the goal fill the frame."""


def render_frame(
    world: World,
    width: int = FRAME_SIZE[0],
    height: int = FRAME_SIZE[1],
    *,
    camera: Camera = DEFAULT_CAMERA,
) -> np.ndarray:
    """Rasterise the world's current state with PyBullet's tiny renderer.

    Parameters
    ----------
    world : World
        A world after ``reset``.
    width, height : int
        Image size, px.
    camera : Camera
        Where the picture is taken from.

    Returns
    -------
    ndarray, shape (height, width, 3), uint8
    """
    view, proj = camera.matrices(width, height)
    _, _, rgba, _, _ = pb.getCameraImage(
        width, height, view, proj, renderer=pb.ER_TINY_RENDERER, physicsClientId=world.client_id
    )
    img = np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)
    return img[:, :, :3].copy()


def project_spheres(
    centres_m: np.ndarray, radii_m: np.ndarray, camera: Camera, width: int, height: int
) -> tuple[np.ndarray, np.ndarray]:
    """Where spheres appear in a frame of :func:`render_frame` taken with ``camera``.

    Parameters
    ----------
    centres_m : ndarray, shape (S, 3)
        Sphere centres, m (world frame).
    radii_m : ndarray, shape (S,)
        Sphere radii, m.
    camera : Camera
        The frame's camera.
    width, height : int
        The frame's size, px.

    Returns
    -------
    centres_px : ndarray, shape (S, 2)
        Image coordinates (x right, y down), px.
    radii_px : ndarray, shape (S,)
        Apparent radii, px (0 for a sphere behind the camera).
    """
    view, proj = camera.matrices(width, height)
    V = np.asarray(view, dtype=np.float64).reshape(4, 4).T  # PyBullet is column-major
    P = np.asarray(proj, dtype=np.float64).reshape(4, 4).T
    c = np.asarray(centres_m, dtype=np.float64).reshape(-1, 3)
    clip = np.c_[c, np.ones(len(c))] @ (P @ V).T
    w = clip[:, 3]
    ahead = w > 1e-9
    safe_w = np.where(ahead, w, 1.0)
    xy = np.c_[(clip[:, 0] / safe_w + 1.0) * 0.5 * width,
               (1.0 - clip[:, 1] / safe_w) * 0.5 * height]
    focal_px = P[1, 1] * 0.5 * height  # the apparent size shrinks with the clip w (depth)
    r = np.where(ahead, np.asarray(radii_m, dtype=np.float64) * focal_px / safe_w, 0.0)
    return xy, r


STATUS_RGBA = {"SLOW": (1.0, 0.65, 0.0, 1.0), "STOP": (0.85, 0.0, 0.6, 1.0)}
"""Colours of the interlock statuses drawn on the arm (OK draws nothing)."""
STATUSES = ("OK", "SLOW", "STOP")
"""The interlock statuses :func:`draw_interlock` knows (``Status`` names in hw_model)."""


def draw_interlock(
    frame: np.ndarray, centres_px: np.ndarray, radii_px: np.ndarray, status: str
) -> np.ndarray:
    """Colour the arm in a frame with the interlock's status: SLOW amber, STOP magenta.

    Each arm sphere gets a translucent disc and a ring in the status colour,
    and the status is written beside the highest sphere. OK draws nothing.

    Parameters
    ----------
    frame : ndarray, shape (H, W, 3), uint8
        The frame (not modified).
    centres_px, radii_px : ndarray
        The arm's spheres in the frame (:func:`project_spheres`), px.
    status : {"OK", "SLOW", "STOP"}
        The interlock's status.

    Returns
    -------
    ndarray, shape (H, W, 3), uint8
        A new frame.
    """
    from PIL import Image, ImageDraw  # Pillow only where frames are drawn

    if status not in STATUSES:
        raise ValueError(f"draw_interlock: status {status!r} is not one of {STATUSES}")
    out = np.array(frame, dtype=np.uint8, copy=True)
    if status == "OK" or len(centres_px) == 0:
        return out
    rgb = tuple(int(255 * v) for v in STATUS_RGBA[status][:3])
    base = Image.fromarray(out)
    layer = Image.new("RGBA", base.size, (0, 0, 0, 0))
    draw = ImageDraw.Draw(layer)
    for (x, y), r in zip(np.asarray(centres_px), np.asarray(radii_px), strict=True):
        if r > 0:
            draw.ellipse((x - r, y - r, x + r, y + r), fill=(*rgb, 90), outline=(*rgb, 255),
                         width=3)
    img = Image.alpha_composite(base.convert("RGBA"), layer).convert("RGB")
    top = int(np.argmin(np.asarray(centres_px)[:, 1]))
    x, y = np.asarray(centres_px)[top]
    font = _font(max(12, img.size[1] // 24))
    box = ImageDraw.Draw(img).textbbox((0, 0), status, font=font)
    tx = int(np.clip(x + radii_px[top] + 4, 0, img.size[0] - box[2] - 6))
    ty = int(np.clip(y - radii_px[top] - box[3] - 6, 0, img.size[1] - box[3] - 6))
    d = ImageDraw.Draw(img)
    d.rectangle((tx - 3, ty - 2, tx + box[2] + 3, ty + box[3] + 3), fill=rgb)
    d.text((tx, ty), status, fill=(255, 255, 255), font=font)
    return np.asarray(img)


def side_by_side(panels: Sequence[np.ndarray], gap_px: int = 6) -> np.ndarray:
    """Panels of the same height next to each other, with a white gap between them.

    Parameters
    ----------
    panels : sequence of ndarray (H, W_i, 3) uint8
        At least one panel.
    gap_px : int
        Gap between panels, px.

    Returns
    -------
    ndarray, shape (H, sum W_i + gaps, 3), uint8
    """
    if len(panels) == 0:
        raise ValueError("side_by_side: no panels")
    h = {p.shape[0] for p in panels}
    if len(h) != 1:
        raise ValueError(f"side_by_side: panels of different heights {sorted(h)}")
    gap = np.full((h.pop(), gap_px, 3), 255, dtype=np.uint8)
    parts: list[np.ndarray] = []
    for k, p in enumerate(panels):
        parts.extend([gap, p] if k else [p])
    return np.ascontiguousarray(np.hstack(parts))


def label_panel(frame: np.ndarray, label: str, time_s: float | None = None) -> np.ndarray:
    """A panel's label (top left, below the title banner) and its clock (bottom left).

    Parameters
    ----------
    frame : ndarray, shape (H, W, 3), uint8
        The panel (not modified).
    label : str
        What the panel shows (planner, outcome).
    time_s : float, optional
        The panel's simulated time, s.

    Returns
    -------
    ndarray, shape (H, W, 3), uint8
    """
    from PIL import Image, ImageDraw  # Pillow only where frames are drawn

    img = Image.fromarray(np.asarray(frame, dtype=np.uint8))
    draw = ImageDraw.Draw(img)
    h = img.size[1]
    font = _font(max(11, h // 26))
    top = _banner_height(h) + 4
    if label:
        box = draw.textbbox((6, top), label, font=font)
        draw.rectangle((box[0] - 3, box[1] - 2, box[2] + 3, box[3] + 2), fill=(255, 255, 255))
        draw.text((6, top), label, fill=(0, 0, 0), font=font)
    if time_s is not None:
        _clock(draw, h, time_s, font)
    return np.asarray(img)


LEGEND = (("moving obstacle", DYNAMIC_RGBA), ("static obstacle", STATIC_RGBA),
          ("goal", GOAL_RGBA))
"""The GIF's legend: the world's visual colours (:mod:`armreflex.sim.world`)."""
INTERLOCK_LEGEND = LEGEND + tuple((f"interlock {s}", STATUS_RGBA[s]) for s in ("SLOW", "STOP"))
"""The legend of frames that show the interlock's status on the arm."""


def legend_for(*, static_obstacles: bool = True,
               interlock: bool = False) -> tuple[tuple[str, tuple[float, ...]], ...]:
    """The legend entries a frame needs.

    Parameters
    ----------
    static_obstacles : bool
        The scene has static obstacles.
    interlock : bool
        The frames show the interlock's status on the arm (:func:`draw_interlock`).
    """
    entries = INTERLOCK_LEGEND if interlock else LEGEND
    return tuple(e for e in entries if static_obstacles or e[1] != STATIC_RGBA)


def render_gif(
    path: str | Path,
    frames: Sequence[np.ndarray],
    fps: float = 10.0,
    *,
    title: str = "",
    times_s: Sequence[float] | None = None,
    legend: Sequence[tuple[str, Sequence[float]]] = LEGEND,
    hold_last_s: float = 0.0,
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
    legend : sequence of (label, rgba)
        Colour legend, top right (colours in 0–1).
    hold_last_s : float
        Extra time the last frame stays up before the loop restarts, s.

    Returns
    -------
    Path
        The written file.
    """
    from PIL import Image  # Pillow only where frames are drawn

    if len(frames) == 0:
        raise ValueError("render_gif: no frames")
    if not fps > 0:
        raise ValueError(f"render_gif: fps must be > 0, got {fps}")
    if not hold_last_s >= 0:
        raise ValueError(f"render_gif: hold_last_s must be >= 0, got {hold_last_s}")
    if times_s is not None and len(times_s) != len(frames):
        raise ValueError(f"render_gif: {len(times_s)} times for {len(frames)} frames")
    imgs = [Image.fromarray(annotate(f, title, None if times_s is None else times_s[k], legend))
            for k, f in enumerate(frames)]
    durations = [round(1000 / fps)] * len(imgs)
    durations[-1] += round(1000 * hold_last_s)
    return write_atomic(path, lambda tmp: imgs[0].save(
        tmp, format="GIF", save_all=True, append_images=imgs[1:],
        duration=durations if len(imgs) > 1 else durations[0], loop=0, optimize=False,
    ))


def write_png(path: str | Path, frame: np.ndarray) -> Path:
    """Write one RGB frame as a PNG file (atomically)."""
    from PIL import Image  # Pillow only where frames are drawn

    img = Image.fromarray(np.asarray(frame, dtype=np.uint8))
    return write_atomic(path, lambda tmp: img.save(tmp, format="PNG"))


def annotate(
    frame: np.ndarray,
    title: str = "",
    time_s: float | None = None,
    legend: Sequence[tuple[str, Sequence[float]]] = LEGEND,
) -> np.ndarray:
    """Title banner, simulated time and colour legend drawn onto a copy of one frame.

    Parameters
    ----------
    frame : ndarray, shape (H, W, 3), uint8
    title : str
        Banner text (none when empty).
    time_s : float, optional
        Simulated time, s, bottom left.
    legend : sequence of (label, rgba)
        Colour legend, top right (colours in 0–1; none when empty).

    Returns
    -------
    ndarray, shape (H, W, 3), uint8
    """
    from PIL import Image, ImageDraw  # Pillow only where frames are drawn

    img = Image.fromarray(np.asarray(frame, dtype=np.uint8))
    draw = ImageDraw.Draw(img)
    w, h = img.size
    font = _font(max(11, h // 26))
    banner = _banner_height(h)
    if title:
        draw.rectangle((0, 0, w, banner), fill=(255, 255, 255))
        draw.text((4, 2), title, fill=(0, 0, 0), font=_font(banner - 3))
    if time_s is not None:
        _clock(draw, h, time_s, font)
    line = font.size + 4 if hasattr(font, "size") else 12
    width = max((draw.textbbox((0, 0), lb, font=font)[2] for lb, _ in legend), default=0)
    x, y = w - width - line - 8, banner + 4
    for label, rgba in legend:
        colour = tuple(int(255 * c) for c in rgba[:3])
        draw.rectangle((x - 2, y - 1, w - 2, y + line - 1), fill=(255, 255, 255))
        draw.rectangle((x, y + 1, x + line - 6, y + line - 5), fill=colour, outline=(0, 0, 0))
        draw.text((x + line - 2, y), label, fill=(0, 0, 0), font=font)
        y += line
    return np.asarray(img)


def _banner_height(h: int) -> int:
    """Height of the title banner of an ``h`` px high frame, px."""
    return max(13, h // 20)


def _clock(draw: Any, h: int, time_s: float, font: Any) -> None:
    """``t = … s`` on a white box at the bottom left."""
    text = f"t = {time_s:5.2f} s"
    box = draw.textbbox((6, 0), text, font=font)
    y = h - box[3] - 6
    draw.rectangle((3, y - 2, box[2] + 3, h - 3), fill=(255, 255, 255))
    draw.text((6, y), text, fill=(0, 0, 0), font=font)


def _font(size_px: int) -> Any:
    """Pillow's default font at ``size_px`` (its fixed bitmap font on Pillow < 10.1)."""
    from PIL import ImageFont  # Pillow only where frames are drawn

    try:
        return ImageFont.load_default(size=size_px)
    except TypeError:  # Pillow < 10.1 has one size only
        return ImageFont.load_default()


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
