"""Headless rendering writes real PNG and GIF files."""

import numpy as np
import pytest
from armreflex.sim import render
from armreflex.sim.world import World, WorldConfig
from PIL import Image


def test_png_gif_and_heatmap(tmp_path):
    w = World(WorldConfig(kinematic=True))
    w.reset("welding", 0)
    ee, obs, frames = [w.ee_pos], [w.obstacle_positions], [w.render_frame()]
    for _ in range(6):
        J, e = w.jacobian(), w.goal_pos - w.ee_pos
        w.step(J.T @ np.linalg.solve(J @ J.T + 1e-3 * np.eye(3), e))
        ee.append(w.ee_pos)
        obs.append(w.obstacle_positions)
    frames.append(w.render_frame())
    assert frames[0].shape == (240, 320, 3) and frames[0].dtype == np.uint8
    assert frames[0].std() > 5  # not a blank image
    assert not np.array_equal(frames[0], frames[1])  # the arm moved
    png = render.plot_trajectory_png(
        tmp_path / "t.png",
        np.array(ee),
        np.array(obs),
        w.goal_pos,
        scene=w.scene,
        title="welding",
        dynamic_mask=w.dynamic_mask,
    )
    gif = render.render_gif(tmp_path / "sub" / "a.gif", frames, fps=5)
    heat = render.plot_heatmap_png(tmp_path / "h.png", np.array(ee), scene=w.scene)
    assert Image.open(png).format == "PNG" and Image.open(heat).format == "PNG"
    g = Image.open(gif)
    assert g.format == "GIF" and g.n_frames == 2
    assert not list(tmp_path.glob("**/.*"))  # no temporary files left
    w.close()


def test_gif_frames_carry_a_title_the_time_and_a_legend(tmp_path):
    from armreflex.sim.render import render_gif
    from PIL import Image

    frames = [np.full((120, 160, 3), 200, dtype=np.uint8) for _ in range(2)]
    plain = render_gif(tmp_path / "plain.gif", frames)
    marked = render_gif(tmp_path / "marked.gif", frames, title="hrl: dynamic, seed 0",
                        times_s=[0.12, 0.24])
    a = np.asarray(Image.open(plain).convert("RGB"))
    b = np.asarray(Image.open(marked).convert("RGB"))
    assert (a[:13] != b[:13]).any()  # the title banner
    assert (a[-13:, :60] != b[-13:, :60]).any()  # the time
    with pytest.raises(ValueError, match="2 times for 1 frames"):
        render_gif(tmp_path / "x.gif", frames[:1], times_s=[0.0, 1.0])
