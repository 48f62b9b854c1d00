"""The ``armreflex`` CLI: help and defaults, version, exit codes, progress on stderr, Ctrl-C.

The table of refused inputs is in ``test_bad_input.py``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from armreflex.app.cli import EXIT_CODES_EPILOG, build_parser, main
from armreflex.app.version import __version__

OWN_COMMANDS = ("demo", "scenes", "eval", "bench", "quantize")


def _run(capsys, argv):
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse: --help, --version and refused options
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def test_scenes_lists_every_shipped_scene(capsys):
    code, out, _ = _run(capsys, ["scenes"])
    assert code == 0
    for name in ("static", "dynamic", "assembly", "warehouse", "narrow", "welding"):
        assert name in out


def test_version(capsys):
    code, out, _ = _run(capsys, ["--version"])
    assert code == 0
    assert out.strip() == f"armreflex {__version__}"
    assert __version__ and __version__[0].isdigit()


@pytest.mark.parametrize("command", OWN_COMMANDS)
def test_every_option_has_help_and_its_default(command):
    p = _subcommands(build_parser())[command]
    text = p.format_help()
    for action in p._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        assert action.help, f"{command} {action.option_strings or action.dest}: no help"
        shown = action.default not in (None, False, argparse.SUPPRESS)
        if shown and action.option_strings:
            assert f"default: {action.default}" in action.help or (
                f"(default: {action.default})" in " ".join(text.split())
            ), f"{command} {action.option_strings[0]}: default {action.default!r} not shown"
    assert EXIT_CODES_EPILOG.splitlines()[0] in text


def test_help_documents_the_exit_codes(capsys):
    code, out, err = _run(capsys, ["eval", "--help"])
    assert code == 0 and err == ""
    for status in ("0 ", "1 ", "2 ", "130 "):
        assert f"\n  {status}" in out
    assert "(default: 20)" in out  # --episodes


def test_errors_go_to_stderr(capsys):
    code, out, err = _run(capsys, ["eval", "--planner", "astar-apf"])  # --scene missing
    assert code == 2 and out == ""
    assert err.startswith("error: armreflex eval: ") and "--scene" in err


def test_missing_models_say_so_and_stop(capsys, tmp_path):
    """An empty --models folder: the learned planner names the missing file, no fallback."""
    env_before = os.environ.get("ARMREFLEX_MODELS")
    code, _, err = _run(capsys, ["eval", "--planner", "hrl", "--scene", "dynamic",
                                   "--episodes", "1", "--models", str(tmp_path), "--quiet"])
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith("pybullet build")]
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error: ")
    assert str(tmp_path) in lines[0]
    assert "Traceback" not in err
    assert os.environ.get("ARMREFLEX_MODELS") == env_before  # restored after the run


def test_malformed_scene_toml_is_refused(capsys, tmp_path):
    bad = tmp_path / "broken.toml"
    bad.write_text("name = 'broken'\n[[static_obstacles\n")
    code, _, err = _run(capsys, ["eval", "--planner", "astar-apf", "--scene", str(bad),
                                 "--episodes", "1"])
    assert code == 2 and "broken.toml" in err and "Traceback" not in err


@pytest.mark.parametrize("flag", ["--quiet", "--no-progress"])
def test_eval_writes_json_quietly(capsys, tmp_path, flag):
    out = tmp_path / "sub" / "res.json"
    code, stdout, err = _run(capsys, ["eval", "--planner", "astar-apf", "--scene", "static",
                                      "--episodes", "1", "--seed", "2", "--json", str(out),
                                      flag])
    assert code == 0 and "astar-apf" in stdout
    assert "ep/s" not in err and "astar-apf@static" not in err  # no bar
    assert (out.stat().st_mode & 0o777) == 0o644
    data = json.loads(out.read_text())
    assert data["episodes"] == 1 and data["scene"] == "static"
    assert 0.0 <= data["aggregate"]["success_rate"] <= 1.0
    assert data["per_episode"][0]["n_decisions"] > 0
    assert data["per_episode"][0]["seed"] == 2


def test_progress_bar_goes_to_stderr(capsys):
    code, stdout, err = _run(capsys, ["eval", "--planner", "astar-apf", "--scene", "static",
                                      "--episodes", "1", "--seed", "3"])
    assert code == 0
    assert "astar-apf@static" in err and "1/1" in err
    assert "astar-apf@static" not in stdout


def _children(pid: int) -> list[int]:
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def _is_our_eval(pid: int) -> bool:
    """A live (not zombie) process running this test's ``armreflex.app.cli eval``."""
    try:
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
        state = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    return b"armreflex.app.cli" in cmd and "zombie" not in state


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs Linux /proc")
@pytest.mark.parametrize("workers", [1, 2])
def test_sigint_stops_eval_and_its_workers(tmp_path, workers):
    """Ctrl-C mid-run: exit 130 within seconds, one line, no traceback, no worker left."""
    err_path = tmp_path / "stderr.txt"
    with err_path.open("w") as err_file:
        proc = subprocess.Popen(
            [sys.executable, "-m", "armreflex.app.cli", "eval", "--planner", "astar-apf",
             "--scene", "static", "--episodes", "5000", "--workers", str(workers), "--json",
             str(tmp_path / "never.json")],
            cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=err_file,
            # a test run started in the background inherits SIGINT ignored (shell job
            # control); the eval under test must see Ctrl-C as a user's terminal would
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        )
    children: list[int] = []
    try:
        deadline = time.monotonic() + 60
        # wait until episodes have completed: a signal during start-up (torch's import,
        # a pybind11 callback) would abort the interpreter instead of interrupting it
        while time.monotonic() < deadline:
            assert proc.poll() is None, err_path.read_text()
            children = _children(proc.pid)
            if re.search(r"\b[1-9]\d*/5000\b", err_path.read_text()) and \
                    len(children) >= workers - 1:
                break
            time.sleep(0.1)
        assert workers == 1 or len(children) >= workers, "the worker processes never started"
        time.sleep(0.5)  # into the next episodes
        proc.send_signal(signal.SIGINT)
        t0 = time.monotonic()
        proc.wait(timeout=30)
        assert time.monotonic() - t0 < 15
    finally:  # never leave processes behind, even when the test fails
        if proc.poll() is None:
            proc.kill()
        for pid in children:
            if _is_our_eval(pid):
                os.kill(pid, signal.SIGKILL)
        proc.wait(timeout=10)
    err = err_path.read_text()
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "error: interrupted" in err
    assert not (tmp_path / "never.json").exists()
    time.sleep(0.5)
    assert [c for c in children if _is_our_eval(c)] == []


def test_rtl_demo_states_the_board_time_of_its_simulated_cycles():
    from armreflex.app.demo import board_time_line
    from armreflex.hw_model.image import load_image

    root = Path(__file__).resolve().parents[1]
    rep = json.loads((root / "reports/hw/report.json").read_text())["latency"]
    line = board_time_line(load_image(root / "models/local_sac_image.npz"),
                           [rep["compute_cycles"]] * 3)
    assert f"{rep['compute_us_at_sys_clk']:.3f} µs of compute" in line
    assert f"{rep['link_us']:.2f} µs of link" in line
    assert f"{rep['end_to_end_us']:.2f} µs end to end" in line
    slower = board_time_line(load_image(root / "models/local_sac_image.npz"),
                             [rep["compute_cycles"] + 81] * 3)  # +81 cycles at 81.25 MHz
    assert f"{rep['compute_us_at_sys_clk'] + 81 / 81.25:.3f} µs of compute" in slower


# --- the decision rate (issue 34, item 1) ------------------------------------------------


def _rate_run(capsys, tmp_path, *extra):
    out = tmp_path / "res.json"
    code, _, err = _run(capsys, ["eval", "--planner", "apf", "--scene", "dynamic-fast",
                                 "--episodes", "1", "--seed", "1000", "--json", str(out),
                                 "--quiet", *extra])
    assert code == 0, err
    return json.loads(out.read_text())


def test_eval_runs_the_floor_at_100_hz_and_the_sensor_follows(capsys, tmp_path):
    data = _rate_run(capsys, tmp_path, "--decision-hz", "100")
    row = data["per_episode"][0]
    assert data["decision_hz"] == 100 and data["sensor"]["rate_hz"] == 100.0
    assert row["episode_time_s"] == pytest.approx(0.01 * row["n_decisions"])
    apart = _rate_run(capsys, tmp_path, "--decision-hz", "100", "--sensor-rate-hz", "25")
    assert apart["decision_hz"] == 100 and apart["sensor"]["rate_hz"] == 25.0
    default = _rate_run(capsys, tmp_path)
    assert default["decision_hz"] == 25 and default["sensor"]["rate_hz"] == 25.0
    assert default["per_episode"][0]["episode_time_s"] == pytest.approx(
        0.04 * default["per_episode"][0]["n_decisions"])


def test_a_scenes_world_rate_is_the_default_and_the_option_overrides_it(capsys, tmp_path):
    scene = Path(__file__).resolve().parents[1] / "sim" / "scenes" / "dynamic-fast.toml"
    fifty = tmp_path / "fifty.toml"
    fifty.write_text(scene.read_text() + "\n[world]\ndecision_hz = 50\n")
    data = _rate_run(capsys, tmp_path, "--scene", str(fifty))
    assert data["decision_hz"] == 50 and data["sensor"]["rate_hz"] == 50.0
    assert _rate_run(capsys, tmp_path, "--scene", str(fifty),
                     "--decision-hz", "25")["decision_hz"] == 25


def test_demo_at_100_hz_shows_the_floor_at_both_rates_and_says_why(capsys, tmp_path):
    scene = Path(__file__).resolve().parents[1] / "sim" / "scenes" / "dynamic-fast.toml"
    text, n = re.subn(r"(?m)^time_limit_s = .*$", "time_limit_s = 0.4", scene.read_text())
    assert n == 1
    short = tmp_path / "short.toml"
    short.write_text(text)
    out = tmp_path / "out"
    code, stdout, err = _run(capsys, ["demo", "--decision-hz", "100", "--scene", str(short),
                                      "--out", str(out)])
    assert code == 0, err
    assert ("demo: hrl was trained at 25 Hz; --decision-hz 100 needs a model trained for it: "
            "the demo shows the floor at 25 Hz beside the floor at 100 Hz") in stdout
    assert "apf (floor) at 25 Hz beside apf (floor) at 100 Hz" in stdout
    assert "(10 decisions)" in stdout and "(40 decisions)" in stdout
    for name in ("apf_25hz", "apf_100hz"):
        assert (out / f"path_{name}.png").is_file()
    code, stdout, err = _run(capsys, ["demo", "--decision-hz", "100", "--scene", str(short),
                                      "--planner", "apf", "--no-compare", "--out", str(out)])
    assert code == 0, err
    assert "apf (floor) at 100 Hz on scene" in stdout and "beside" not in stdout
