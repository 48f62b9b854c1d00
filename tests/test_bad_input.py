"""The whole table of bad inputs: each is refused up front with one line and exit status 2.

Every case names the option or field and the value in a single ``error:``
line on stderr, and fails before any episode runs (``run_episode`` is made
to blow up if it is ever reached). Most cases run in-process through
:func:`armreflex.app.cli.main`; a few run as a subprocess to show that no
traceback reaches the user.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from armreflex.app import cli
from armreflex.app.cli import MAX_EPISODES, MAX_SEED, available_cpus, main
from armreflex.sim.motion import MAX_PATH_POINTS, MAX_SPEED_MPS
from armreflex.sim.scene import (
    MAX_BELTS,
    MAX_OBSTACLES,
    MAX_SAMPLING_TRIES,
    MAX_SCENE_FILE_BYTES,
    MAX_TIME_LIMIT_S,
)

EVAL = ["eval", "--planner", "astar-apf", "--scene", "static", "--episodes", "2"]

SCENE = """
name = "bad"
{top}
[sampling]
start_region = [[0.35, -0.5, 0.15], [0.6, -0.3, 0.45]]
goal_region = [[0.35, 0.3, 0.15], [0.6, 0.5, 0.45]]
{sampling}
{dynamic}"""
ONE_MOVING = """[[dynamic_obstacles]]
radius_m = 0.05
motion = {{ kind = "{kind}", bounds = [[0.3, -0.3, 0.2], [0.7, 0.3, 0.5]]{motion} }}
"""


def scene_text(
    top: str = "", sampling: str = "", motion: str = "", kind: str = "turning", moving: bool = True
) -> str:
    """A valid scene (with one moving obstacle when ``moving``), plus the given TOML lines."""
    dynamic = ONE_MOVING.format(kind=kind, motion=motion) if moving else ""
    return SCENE.format(top=top, sampling=sampling, dynamic=dynamic)


def _many(key: str, n: int) -> str:
    return f"{key} = [" + ", ".join(["{}"] * n) + "]"


# (scene TOML text or bytes, substrings of the message)
SCENE_CASES = {
    "100k static obstacles": (
        scene_text(top=_many("static_obstacles", 100_000)),
        ["static_obstacles", "100000", f"cap of {MAX_OBSTACLES}"],
    ),
    "100k moving obstacles": (
        scene_text(top=_many("dynamic_obstacles", 100_000), moving=False),
        ["dynamic_obstacles", "100000"],
    ),
    "max_tries 1e9, impossible goal": (
        scene_text(sampling="max_tries = 1000000000").replace(
            "goal_region = [[0.35, 0.3, 0.15], [0.6, 0.5, 0.45]]",
            "goal_region = [[0.93, -0.05, 0.05], [0.95, 0.0, 0.06]]",
        ),
        ["sampling.max_tries", "1000000000", str(MAX_SAMPLING_TRIES)],
    ),
    "speed 1e6 m/s": (
        scene_text(motion=", speed_mps = [0.1, 1e6]"),
        ["dynamic_obstacles[0].motion.speed_mps", "1e+06", f"{MAX_SPEED_MPS:g} m/s"],
    ),
    "single speed 1e6 m/s": (
        scene_text(motion=", speed_mps = 1000000.0", kind="linear_bounce"),
        ["motion.speed_mps", "1e+06"],
    ),
    "typo sped_mps": (
        scene_text(motion=", sped_mps = [0.1, 0.5]"),
        ["dynamic_obstacles[0].motion.sped_mps", "unknown field"],
    ),
    "typo in a stop_and_go table": (
        scene_text(motion=", stop = 1.0", kind="stop_and_go"),
        ["dynamic_obstacles[0].motion.stop", "unknown field"],
    ),
    "flag not a boolean": (
        scene_text(motion=', planar = "yes"', kind="linear_bounce"),
        ["dynamic_obstacles[0].motion.planar", "'yes'"],
    ),
    "yaw rate 1e6 rad/s": (
        scene_text(motion=", yaw_rate_radps = 1e6"),
        ["motion.yaw_rate_radps", "1e+06"],
    ),
    "conveyor path too long": (
        scene_text(kind="conveyor").replace(
            'bounds = [[0.3, -0.3, 0.2], [0.7, 0.3, 0.5]]',
            "path = [" + ", ".join(["[0.5, 0.0, 0.1]"] * (MAX_PATH_POINTS + 1)) + "]",
        ),
        ["dynamic_obstacles[0].motion.path", str(MAX_PATH_POINTS + 1)],
    ),
    "too many belts": (
        scene_text(top=_many("belts", MAX_BELTS + 1)),
        ["belts", str(MAX_BELTS + 1)],
    ),
    "time limit 1e9 s": (
        scene_text(top="time_limit_s = 1e9"),
        ["time_limit_s", "1000000000.0", f"{MAX_TIME_LIMIT_S}"],
    ),
    "decision rate 30 Hz in [world]": (
        scene_text(top="[world]\ndecision_hz = 30"),
        ["world.decision_hz", "30 Hz", "whole number of 200 Hz physics steps"],
    ),
    "typo in [world]": (
        scene_text(top="[world]\ndecision_rate = 100"), ["world.decision_rate", "unknown field"],
    ),
    "typo in [sampling]": (
        scene_text(sampling="max_try = 5"),
        ["sampling.max_try", "unknown field"],
    ),
    "binary file": (bytes(range(256)) * 4, ["bad.toml", "not UTF-8"]),
    "garbage text": ("\x00\x01 ][ = = }", ["bad.toml", "malformed TOML"]),
    "file over the size cap": (
        "# " + "x" * MAX_SCENE_FILE_BYTES + "\n" + scene_text(),
        ["bad.toml", f"cap of {MAX_SCENE_FILE_BYTES} bytes"],
    ),
}


@pytest.fixture(autouse=True)
def no_episode_may_run(monkeypatch):
    """Every case must be refused before the first episode: reaching one fails the test."""

    def forbidden(*args, **kwargs):
        raise AssertionError("an episode started: the bad input was not refused up front")

    monkeypatch.setattr("armreflex.app.evaluate.run_episode", forbidden)
    monkeypatch.setattr("armreflex.app.demo.run_episode", forbidden)


def _refused(capsys, argv: list[str]) -> str:
    """Run the CLI in-process; return its one stderr line, checking exit status 2."""
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse refuses options this way
        code = exc.code
    out, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("pybullet build")]
    assert code == 2, (code, out, err)
    assert len(lines) == 1, err
    assert lines[0].startswith("error: "), err
    assert "Traceback" not in err and ".tmp" not in err
    return lines[0]


TOO_MANY_WORKERS = str(available_cpus() + 1)
BLOCKER = "{tmp}/a_file"  # a plain file where a folder is needed
INSIDE = BLOCKER + "/res.json"

# (argv, substrings of the message); "{tmp}" is the test's temporary folder
OPTION_CASES: dict[str, tuple[list[str], list[str]]] = {
    "episodes 1e9": (
        [*EVAL, "--episodes", "1000000000"], ["--episodes", "1000000000", str(MAX_EPISODES)]
    ),
    "episodes 0": ([*EVAL, "--episodes", "0"], ["--episodes", "0"]),
    "episodes negative": ([*EVAL, "--episodes", "-3"], ["--episodes", "-3", "negative"]),
    "episodes not a number": ([*EVAL, "--episodes", "ten"], ["--episodes", "'ten'"]),
    "workers 1000": ([*EVAL, "--workers", "1000"], ["--workers", "1000"]),
    "workers above the CPUs": (
        [*EVAL, "--workers", TOO_MANY_WORKERS], ["--workers", TOO_MANY_WORKERS]
    ),
    "workers 0": ([*EVAL, "--workers", "0"], ["--workers", "0"]),
    "seed -1": ([*EVAL, "--seed", "-1"], ["--seed", "-1"]),
    "seed 2**32": ([*EVAL, "--seed", str(MAX_SEED + 1)], ["--seed", str(MAX_SEED + 1)]),
    "last seed past the cap": (
        [*EVAL, "--seed", str(MAX_SEED)], ["--seed", str(MAX_SEED), str(MAX_SEED + 1)]
    ),
    "unknown planner": (
        ["eval", "--planner", "rrt", "--scene", "static"], ["--planner", "rrt"]
    ),
    "unknown backend": ([*EVAL, "--backend", "gpu"], ["--backend", "gpu"]),
    "unknown scene": (
        ["eval", "--planner", "astar-apf", "--scene", "nowhere"], ["nowhere", "unknown scene"]
    ),
    "scene is a folder": (
        ["eval", "--planner", "astar-apf", "--scene", "{tmp}"], ["{tmp}", "cannot read"]
    ),
    "json under a file": ([*EVAL, "--json", INSIDE], ["--json", INSIDE, "not a folder"]),
    "json is a folder": ([*EVAL, "--json", "{tmp}"], ["--json", "{tmp}", "is a folder"]),
    "demo out is a file": (["demo", "--out", BLOCKER], ["--out", BLOCKER]),
    "demo seed -1": (["demo", "--seed", "-1"], ["--seed", "-1"]),
    "bench out is a file": (["bench", "--out", BLOCKER], ["--out", BLOCKER]),
    "bench workers 1000": (["bench", "--workers", "1000"], ["--workers", "1000"]),
    "bench episodes 1e9": (["bench", "--episodes", "1000000000"], ["--episodes", "1000000000"]),
    "bench prune with only": (["bench", "--only", "static", "--prune"], ["--prune", "--only"]),
    "quantize out is a folder": (
        ["quantize", BLOCKER, "--out", "{tmp}"], ["--out", "{tmp}", "is a folder"]
    ),
    "quantize model missing": (
        ["quantize", "{tmp}/none.zip", "--out", "{tmp}/img.npz"], ["{tmp}/none.zip", "no such file"]
    ),
    "models folder missing": (
        [*EVAL, "--models", "{tmp}/none"], ["--models", "{tmp}/none", "no such folder"]
    ),
    "dropout 1.5": ([*EVAL, "--dropout", "1.5"], ["--dropout", "1.5"]),
    "sensor noise 1 m": ([*EVAL, "--sensor-noise-m", "1"], ["--sensor-noise-m", "1"]),
    "sensor rate 0": ([*EVAL, "--sensor-rate-hz", "0"], ["--sensor-rate-hz", "0"]),
    "decision rate 30 Hz": (
        [*EVAL, "--decision-hz", "30"], ["--decision-hz", "30 Hz", "whole number of 200 Hz"]
    ),
    "decision rate 200 Hz": ([*EVAL, "--decision-hz", "200"], ["--decision-hz", "25-100 Hz"]),
    "decision rate not a number": ([*EVAL, "--decision-hz", "fast"], ["--decision-hz", "'fast'"]),
    "demo decision rate 33 Hz": (["demo", "--decision-hz", "33"], ["--decision-hz", "33 Hz"]),
    "bench decision rate 1000 Hz": (["bench", "--decision-hz", "1000"], ["--decision-hz", "1000"]),
    "hrl at 100 Hz": (
        ["eval", "--planner", "hrl", "--scene", "static", "--decision-hz", "100"],
        ["error: hrl was trained at 25 Hz; --decision-hz 100 needs a model trained for it"],
    ),
    "demo hrl at 100 Hz": (
        ["demo", "--planner", "hrl", "--decision-hz", "100", "--out", "{tmp}/o"],
        ["hrl was trained at 25 Hz; --decision-hz 100", "--planner apf --no-compare"],
    ),
    "hw verify 1e9 vectors": (
        ["hw", "verify", "--vectors", "1000000000"], ["--vectors", "1000000000", "100000"]
    ),
    "hw export 1000 lanes": (
        ["hw", "export", "{tmp}/img.npz", "--out", "{tmp}", "--lanes", "1000"],
        ["--lanes", "1000", "25"],
    ),
    "hw build unknown board": (
        ["hw", "build", "--board", "de10", "--out", "{tmp}"], ["--board", "de10"]
    ),
    "train sweep bad seeds": (
        ["train", "local", "--seeds", "1,x"], ["--seeds", "'1,x'"]
    ),
}


def option_case(case: str, tmp_path: Path) -> tuple[list[str], list[str]]:
    """The case's argv and message substrings for this test's temporary folder."""
    (tmp_path / "a_file").write_text("not a folder\n")
    argv, needles = OPTION_CASES[case]
    return [a.format(tmp=tmp_path) for a in argv], [n.format(tmp=tmp_path) for n in needles]


@pytest.mark.parametrize("case", list(OPTION_CASES))
def test_bad_option_is_refused(capsys, tmp_path, case):
    argv, needles = option_case(case, tmp_path)
    line = _refused(capsys, argv)
    for needle in needles:
        assert needle in line, (needle, line)


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into a read-only folder")
def test_read_only_json_folder_is_refused_before_the_run(capsys, tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        line = _refused(capsys, [*EVAL, "--json", str(ro / "res.json")])
    finally:
        ro.chmod(0o755)
    assert "--json" in line and str(ro / "res.json") in line and "Permission denied" in line


@pytest.mark.skipif(not Path("/sys/kernel").is_dir(), reason="needs Linux sysfs")
def test_unwritable_system_folder_is_refused_even_as_root(capsys):
    """sysfs takes no new files, for root too: the probe finds that out before the run."""
    line = _refused(capsys, [*EVAL, "--json", "/sys/armreflex-results.json"])
    assert line.startswith("error: --json /sys/armreflex-results.json: cannot write in /sys")


def test_json_write_failure_names_the_option_not_a_temp_file(capsys, tmp_path, monkeypatch):
    """A write that fails after the check still names --json and the path, never a temp file."""
    target = tmp_path / "res.json"

    def full_disk(path, obj):
        raise OSError(28, "No space left on device", str(tmp_path / ".res.json.x1y2.tmp.json"))

    monkeypatch.setattr("armreflex.common.files.write_json", full_disk)
    monkeypatch.setattr(
        "armreflex.app.evaluate.evaluate",
        lambda *a, **k: {"episodes": 0, "aggregate": {}},
    )
    line = _refused(capsys, [*EVAL, "--json", str(target), "--quiet"])
    assert line == f"error: --json {target}: cannot write: No space left on device"


@pytest.mark.parametrize("case", list(SCENE_CASES))
def test_bad_scene_is_refused(capsys, tmp_path, case):
    text, needles = SCENE_CASES[case]
    path = tmp_path / "bad.toml"
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    line = _refused(capsys, ["eval", "--planner", "astar-apf", "--scene", str(path)])
    assert str(path) in line
    for needle in needles:
        assert needle in line, (needle, line)


def test_good_scene_text_loads(tmp_path):
    """The template the scene cases edit is itself valid, so each case fails for its own edit."""
    from armreflex.sim.scene import load_scene

    for kind in ("turning", "linear_bounce", "stop_and_go"):
        path = tmp_path / f"{kind}.toml"
        path.write_text(scene_text(kind=kind))
        assert len(load_scene(path).dynamic) == 1


def _subprocess(argv: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "armreflex.app.cli", *argv],
        cwd=cwd, capture_output=True, text=True, timeout=120,
    )


@pytest.mark.parametrize("case", ["seed -1", "workers 1000", "binary file", "speed 1e6 m/s"])
def test_no_traceback_from_the_console(tmp_path, case):
    """As the user sees it: exit status 2, one stderr line, no traceback."""
    if case in SCENE_CASES:
        text, needles = SCENE_CASES[case]
        path = tmp_path / "bad.toml"
        path.write_bytes(text if isinstance(text, bytes) else text.encode())
        argv = ["eval", "--planner", "astar-apf", "--scene", str(path)]
    else:
        argv, needles = option_case(case, tmp_path)
    res = _subprocess(argv, tmp_path)
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()
             and not ln.startswith("pybullet build")]
    assert res.returncode == 2, res.stderr
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    assert "Traceback" not in res.stderr and res.stdout == ""
    for needle in needles:
        assert needle in lines[0]


def test_caps_are_documented():
    """Each cap is named in the module docstring users read."""
    from armreflex.sim import motion, scene

    for name in ("MAX_SCENE_FILE_BYTES", "MAX_OBSTACLES", "MAX_BELTS", "MAX_TIME_LIMIT_S",
                 "MAX_SAMPLING_TRIES", "MAX_SPEED_MPS"):
        assert name in scene.__doc__, name
    assert "MAX_SPEED_MPS" in motion.__doc__ and "MAX_YAW_RATE_RADPS" in motion.__doc__
    for name in ("MAX_EPISODES", "MAX_SEED", "available_cpus"):
        assert name in cli.__doc__, name
