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


def test_a_sphere_at_the_camera_target_projects_to_the_frame_centre():
    cam = render.DEMO_CAMERA
    xy, r = render.project_spheres(np.array([cam.target, cam.target]), np.array([0.05, 0.1]),
                                   cam, 640, 480)
    np.testing.assert_allclose(xy, [[320.0, 240.0], [320.0, 240.0]], atol=1e-6)
    # 55° vertical field of view at 1.3 m: 0.1 m is 240 / tan(27.5°) · 0.1 / 1.3 px
    expected = 240.0 / np.tan(np.radians(27.5)) * 0.1 / 1.3
    np.testing.assert_allclose(r, [expected / 2, expected], rtol=1e-6)
    behind = np.array(cam.target) + 10.0 * (np.array(cam.target) - _eye(cam))
    _, r_far = render.project_spheres(np.array([behind]), np.array([0.1]), cam, 640, 480)
    assert 0 < r_far[0] < expected  # farther away, smaller


def _eye(cam):
    """The camera position, from PyBullet's view matrix (the inverse of its rigid motion)."""
    view, _ = cam.matrices(640, 480)
    V = np.asarray(view).reshape(4, 4).T
    return -V[:3, :3].T @ V[:3, 3]


@pytest.mark.parametrize("status", ["SLOW", "STOP"])
def test_the_interlock_is_drawn_on_the_arm_in_its_status_colour(status):
    frame = np.full((120, 160, 3), 128, dtype=np.uint8)
    centres, radii = np.array([[80.0, 60.0]]), np.array([20.0])
    ok = render.draw_interlock(frame, centres, radii, "OK")
    np.testing.assert_array_equal(ok, frame)  # OK draws nothing
    marked = render.draw_interlock(frame, centres, radii, status)
    np.testing.assert_array_equal(frame, np.full_like(frame, 128))  # the input is kept
    colour = np.array(render.STATUS_RGBA[status][:3]) * 255
    inside = marked[60, 80].astype(float)
    assert np.abs(inside - colour).sum() < np.abs(frame[60, 80] - colour).sum()  # tinted
    np.testing.assert_array_equal(marked[110:, :30], frame[110:, :30])  # far from the arm
    assert (marked != frame).any(axis=2).sum() > np.pi * 20**2 * 0.9
    other = "STOP" if status == "SLOW" else "SLOW"
    assert not np.array_equal(marked, render.draw_interlock(frame, centres, radii, other))
    with pytest.raises(ValueError, match="'HALT' is not one of"):
        render.draw_interlock(frame, centres, radii, "HALT")


def test_panels_side_by_side_with_labels_and_a_held_last_frame(tmp_path):
    a = np.full((48, 64, 3), 10, dtype=np.uint8)
    b = np.full((48, 32, 3), 250, dtype=np.uint8)
    both = render.side_by_side([a, b], gap_px=4)
    assert both.shape == (48, 100, 3)
    np.testing.assert_array_equal(both[:, :64], a)
    np.testing.assert_array_equal(both[:, 68:], b)
    with pytest.raises(ValueError, match="different heights"):
        render.side_by_side([a, b[:40]])
    labelled = render.label_panel(a, "apf (floor)", 1.25)
    assert (labelled != a).any() and labelled.shape == a.shape
    gif = render.render_gif(tmp_path / "held.gif", [a, a.copy() + 1], fps=12.5, hold_last_s=1.5)
    g = Image.open(gif)
    durations = []
    for k in range(g.n_frames):
        g.seek(k)
        durations.append(g.info["duration"])
    assert durations == [80, 1580]


def test_the_legend_lists_only_what_the_frames_show():
    assert [lb for lb, _ in render.legend_for(static_obstacles=False, interlock=True)] == [
        "moving obstacle", "goal", "interlock SLOW", "interlock STOP"]
    assert render.legend_for() == render.LEGEND
