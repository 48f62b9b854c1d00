"""``armreflex demo``: the floor beside the learned planner on one seed, as one GIF and a still.

The end-to-end case runs the default showcase seed on a copy of its scene cut
to a 1 s time limit, so that it stays short.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from armreflex.app import demo
from armreflex.app.cli import build_parser, main
from armreflex.sim.render import STATUS_RGBA
from armreflex.sim.scene import load_scene
from armreflex.sim.world import World, WorldConfig
from PIL import Image, ImageSequence

SCENES = Path(demo.__file__).resolve().parents[1] / "sim" / "scenes"
SHORT_S = 1.0


def _run(capsys, argv):
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse refuses options this way
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture()
def short_scene(tmp_path):
    """The demo's scene with its time limit cut to SHORT_S."""
    text = (SCENES / f"{demo.DEFAULT_SCENE}.toml").read_text()
    short, n = re.subn(r"(?m)^time_limit_s = .*$", f"time_limit_s = {SHORT_S}", text)
    assert n == 1
    path = tmp_path / "short.toml"
    path.write_text(short)
    return path


def test_the_cli_defaults_are_the_showcase():
    args = build_parser().parse_args(["demo"])
    assert (args.scene, args.seed, args.planner or demo.DEFAULT_PLANNER, args.compare) == (
        demo.DEFAULT_SCENE, demo.DEFAULT_SEED, demo.DEFAULT_PLANNER, True)
    assert not 1000 <= demo.DEFAULT_SEED < 1200  # not one of the bench's seeds
    assert build_parser().parse_args(["demo", "--no-compare"]).compare is False


@pytest.mark.parametrize("period_s, every", [(0.04, 2), (0.032, 3), (0.1, 1), (0.05, 2),
                                             (0.2, 1)])
def test_frames_are_sampled_at_ten_per_simulated_second_or_more(period_s, every):
    assert demo.frame_every(period_s) == every
    if period_s <= 0.1:
        assert 1.0 / (every * period_s) >= demo.MIN_FPS - 1e-9
    with pytest.raises(ValueError, match="must be > 0"):
        demo.frame_every(0.0)


def test_the_demo_gif_covers_both_episodes_at_640x480_and_10_fps(capsys, tmp_path, short_scene):
    out = tmp_path / "out"
    code, stdout, err = _run(capsys, ["demo", "--scene", str(short_scene), "--out", str(out)])
    assert code == 0, err
    assert "apf (floor) beside hrl (fixed backend)" in stdout
    times = [float(t) for t in re.findall(r": \w[\w ()]* after (\d+\.\d+) s", stdout)]
    assert len(times) == 2 and max(times) <= SHORT_S + 1e-9
    gif = Image.open(out / "demo.gif")
    w, h = gif.size
    assert w >= 2 * 640 and h >= 480  # two panels of 640×480
    assert gif.n_frames >= 10 * max(times)
    amber = np.array(STATUS_RGBA["SLOW"][:3]) * 255  # the hands make the floor's interlock slow
    floor_panels = [np.asarray(f.convert("RGB"), float)[:, :640]
                    for f in ImageSequence.Iterator(gif)]
    slow = [np.abs(p - amber).sum(axis=2).min() < 40 for p in floor_panels]  # no legend there
    assert any(slow) and not all(slow)
    still = Image.open(out / "demo.png")
    assert still.format == "PNG" and still.size == gif.size
    for name in ("apf", "hrl"):
        assert Image.open(out / f"path_{name}.png").format == "PNG"
    assert not list(out.glob(".*"))  # no temporary files left


def test_without_the_comparison_one_panel(capsys, tmp_path, short_scene):
    out = tmp_path / "one"
    code, stdout, err = _run(capsys, ["demo", "--scene", str(short_scene), "--planner", "apf",
                                      "--no-compare", "--seed", "3", "--out", str(out)])
    assert code == 0, err
    assert "beside" not in stdout
    assert Image.open(out / "demo.gif").size == (640, 480)
    assert not (out / "path_hrl.png").exists()


class _Counting:
    """A planner stand-in with the controller's per-status counters."""

    def __init__(self):
        self.status_counts = np.zeros(3, dtype=np.int64)


def test_a_frame_shows_the_worst_status_since_the_last_one():
    world = World(WorldConfig(kinematic=True))
    try:
        world.reset(load_scene(demo.DEFAULT_SCENE), demo.DEFAULT_SEED)
        agent = _Counting()
        rec = demo.FrameRecorder(agent, "test", every=2, size=(160, 120))
        for status in (1, 0, 0, 0, 2, 1):  # SLOW, OK | OK, OK | STOP, SLOW
            agent.status_counts[status] += 1
            world.step(np.zeros(6))
            rec(world)
        r = rec.recording
        assert r.statuses == ["SLOW", "OK", "STOP"]
        assert r.times_s == pytest.approx([0.08, 0.16, 0.24])
        assert [f.shape for f in r.frames] == [(120, 160, 3)] * 3
        assert len(r.clearances_m) == 3
    finally:
        world.close()


def test_panels_are_held_on_their_last_frame_and_the_still_is_the_closest_call():
    def rec(label, n, clearances):
        frames = [np.full((48, 64, 3), 40 * k, dtype=np.uint8) for k in range(n)]
        return demo.Recording(label, frames, [0.08 * (k + 1) for k in range(n)], ["OK"] * n,
                              clearances)

    floor = rec("apf (floor)", 2, [0.05, -0.01])
    learned = rec("hrl", 4, [0.06, 0.04, 0.02, 0.03])
    frames = demo.compose([floor, learned], ["collided", "reached the goal"])
    assert len(frames) == 4 and frames[0].shape == (48, 64 * 2 + 6, 3)
    np.testing.assert_array_equal(frames[2][:, :64], frames[3][:, :64])  # the floor is held
    assert not np.array_equal(frames[2][:, 70:], frames[3][:, 70:])
    assert demo.decisive_index([floor, learned]) == 1  # the floor's collision
    assert demo.decisive_index([learned]) == 2


BAD = {
    "unknown scene": (["--scene", "nowhere"], "nowhere"),
    "unknown planner": (["--planner", "rrt"], "--planner"),
    "unknown backend": (["--backend", "gpu"], "--backend"),
    "negative seed": (["--seed", "-1"], "--seed"),
    "a value for a switch": (["--compare=yes"], "--compare"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_options_fail_with_one_line_before_any_episode(capsys, monkeypatch, tmp_path, case):
    def forbidden(*args, **kwargs):
        raise AssertionError("an episode started: the bad input was not refused up front")

    monkeypatch.setattr("armreflex.app.demo.run_episode", forbidden)
    argv, needle = BAD[case]
    code, _, err = _run(capsys, ["demo", *argv, "--out", str(tmp_path / "o")])
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("pybullet build")]
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0], err
