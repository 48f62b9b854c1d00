"""scripts/solved_by_any.py: failure kinds per planner and the seeds any planner solves."""

from __future__ import annotations

import importlib
import json
import sys
from pathlib import Path

import pytest

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


@pytest.fixture()
def script(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(SCRIPTS))
    paired = importlib.import_module("paired_outcomes")
    monkeypatch.setattr(paired, "CELLS", tmp_path)
    return importlib.import_module("solved_by_any")


def _episode(seed: int, success: bool, collision: bool = False, moving: bool = False,
             dist: float = 0.0) -> dict:
    return {"seed": seed, "success": success, "collision": collision,
            "collision_arm_moving": moving, "final_goal_distance_m": dist}


def _write_cell(folder: Path, planner: str, scene: str, rows: list[dict], key: str) -> None:
    from armreflex.app.bench import _fingerprint

    cell = {"planner": planner, "scene": scene, "backend": "fixed", "per_episode": rows,
            "cell_key": f"{key}/{_fingerprint(planner, scene)}"}
    (folder / f"{planner}_{key}.json").write_text(json.dumps(cell))


def test_failure_kinds_and_the_union_row(script, tmp_path, capsys, monkeypatch):
    assert script.failure_kind(_episode(0, False, True, True)) == "collision, arm moving"
    assert script.failure_kind(_episode(0, False, True, False)) == "collision, arm stopped"
    assert script.failure_kind(_episode(0, False, dist=0.03)) == "time limit < 5 cm"
    assert script.failure_kind(_episode(0, False, dist=0.1)) == "time limit < 20 cm"
    assert script.failure_kind(_episode(0, False, dist=0.5)) == "time limit, farther"
    # apf solves seeds 0 and 1, hrl 1 and 2: any of them 3 of 4; ddpg lacks seed 3 (no row)
    _write_cell(tmp_path, "apf", "cluttered", [
        _episode(0, True), _episode(1, True), _episode(2, False, True, True),
        _episode(3, False, dist=0.5)], "a")
    _write_cell(tmp_path, "hrl", "cluttered", [
        _episode(0, False, dist=0.1), _episode(1, True), _episode(2, True),
        _episode(3, False, True, False)], "b")
    _write_cell(tmp_path, "ddpg", "cluttered", [_episode(s, True) for s in range(3)], "c")
    monkeypatch.setattr(sys, "argv", ["solved_by_any.py", "--scenes", "cluttered",
                                      "--seed", "0", "--episodes", "4"])
    assert script.main() == 0
    out = capsys.readouterr().out.splitlines()
    assert out[2] == "| cluttered | apf | 2 | 1 | 0 | 0 | 0 | 1 |"
    assert out[3] == "| cluttered | hrl | 2 | 0 | 1 | 0 | 1 | 0 |"
    assert out[4].startswith("| cluttered | **any of them** | 3 (75.0 %) | 1 solved by none |")
    assert len(out) == 5
    monkeypatch.setattr(sys, "argv", [*sys.argv, "--means"])
    assert script.main() == 0
    out = capsys.readouterr().out.splitlines()
    # apf: successes (seeds 0, 1), a moving collision (seed 2), a far time limit (seed 3)
    assert [row.split(" | ")[2:4] for row in out[2:5]] == [
        ["success", "2"], ["collision, arm moving", "1"], ["time limit, farther", "1"]]
    assert out[4].startswith("| cluttered | apf | time limit, farther | 1 | 0.50 |")


def test_no_cells_is_a_one_line_error(script, capsys, monkeypatch):
    monkeypatch.setattr(sys, "argv", ["solved_by_any.py", "--scenes", "cluttered"])
    assert script.main() == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: no planner")


def test_trace_goal_blocked_needs_its_cells(script, tmp_path, capsys, monkeypatch):
    trace = importlib.import_module("trace_goal_blocked")
    monkeypatch.setattr(sys, "argv", ["trace_goal_blocked.py"])
    assert trace.main() == 2  # no cells at all
    _write_cell(tmp_path, "apf", "goal-blocked", [_episode(0, True)], "a")
    assert trace.main() == 2  # nothing to trace: every episode succeeded
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("error:") for line in err)
    assert "no far time limit" in err[1]


def test_longest_open_window(script):
    trace = importlib.import_module("trace_goal_blocked")
    import numpy as np

    # two dwellers' distances over 6 samples: both clear (> 0.2) at samples 1-2 and 4
    d = np.array([[0.1, 0.5], [0.3, 0.3], [0.25, 0.4], [0.3, 0.1], [0.5, 0.5], [0.0, 0.0]])
    assert trace.longest_open_s(d, 0.04, 0.2) == pytest.approx(0.08)
    assert trace.longest_open_s(d, 0.04, 0.6) == 0.0
    with pytest.raises(ValueError, match="no planner"):
        trace.openness(["apf"], range(1000, 1002), 0.2)  # no cells in the empty folder
