"""The bench's distillation and reflex-loop tables: their targets' arithmetic and rendering."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from armreflex.app import bench_reflex as brx
from armreflex.app.bench import Bench
from armreflex.app.bench_rates import runs_at

REPO_MODELS = Path(__file__).resolve().parents[1] / "models"


def _agg(success: float, moving: float, n: int = 200) -> dict:
    return {"success_rate": success, "collision_moving_rate": moving, "n_episodes": n,
            "success_rate_ci95": (max(0.0, success - 0.05), min(1.0, success + 0.05))}


def _cell(successes: list[bool]) -> dict:
    return {"per_episode": [{"seed": 1000 + i, "success": ok} for i, ok in enumerate(successes)]}


@pytest.fixture
def models(tmp_path, monkeypatch):
    """A models folder of links to the shipped files, as ``$ARMREFLEX_MODELS``."""
    folder = tmp_path / "models"
    folder.mkdir()
    for f in REPO_MODELS.iterdir():
        if f.is_file() and not f.name.startswith("reflex_100hz"):
            (folder / f.name).symlink_to(f)
    monkeypatch.setenv("ARMREFLEX_MODELS", str(folder))
    return folder


def test_a_hard_scene_needs_the_headroom_share_a_paired_win_and_few_collisions():
    rows = {"apf": _agg(0.80, 0.10), "mpc-oracle": _agg(1.00, 0.0), "mpc": _agg(0.95, 0.02),
            "reflex": _agg(0.94, 0.03)}
    win = _cell([True] * 20 + [True] * 20)
    floor = _cell([True] * 20 + [False] * 20)
    success, moving = brx._scene_checks("dynamic-fast", rows, {"reflex": win, "apf": floor})
    assert success["met"] and "94.0 % against 94.0 %" in success["figure"]  # 0.8 + 0.7 × 0.2
    assert "only reflex 20, only floor 0" in success["figure"]
    assert moving["met"] and "against 3.0 %" in moving["figure"]  # min(10/2, 2 + 1)
    rows["reflex"] = _agg(0.93, 0.031)
    success, moving = brx._scene_checks("dynamic-fast", rows, {"reflex": win, "apf": floor})
    assert not success["met"] and not moving["met"]
    tie = brx._scene_checks("dynamic-fast", {**rows, "reflex": _agg(0.99, 0.0)},
                            {"reflex": floor, "apf": floor})[0]
    assert not tie["met"]  # above the share, but no paired win over the floor


def test_an_easy_scene_needs_the_floors_success_and_collisions_at_most():
    rows = {"apf": _agg(0.99, 0.01), "reflex": _agg(0.99, 0.01)}
    (check,) = brx._scene_checks("static", rows, {})
    assert check["met"]
    (check,) = brx._scene_checks("static", {**rows, "reflex": _agg(0.99, 0.015)}, {})
    assert not check["met"]


def test_the_accelerator_check_reads_the_hw_report_and_needs_three_seeds(tmp_path):
    path = tmp_path / "hw" / "report.json"
    missing = brx._hw_check("SSM", path, "under SSM")
    assert not missing["met"] and f"armreflex hw report --out {path.parent}" in missing["figure"]
    path.parent.mkdir()
    rep = {"latency": {"compute_us_at_sys_clk": 4.84, "compute_cycles": 393, "sys_clk_mhz": 81.25},
           "seeds": [1], "fmax_mhz_median": 94.0, "median_timing_met": True,
           "image": "image models/reflex_image.npz, under SSM (the shipped SSM settings)"}
    path.write_text(json.dumps(rep))
    assert not brx._hw_check("SSM", path, "under SSM")["met"]  # one seed is not a median
    path.write_text(json.dumps({**rep, "seeds": [1, 2, 3]}))
    other = brx._hw_check("the student", path, "reflex_oracle_image.npz")
    assert not other["met"] and "not of reflex_oracle_image.npz" in other["figure"]
    ok = brx._hw_check("SSM", path, "under SSM")
    assert ok["met"] and "4.84 µs (393 cycles at 81.25 MHz)" in ok["figure"]


def test_the_host_check_reads_the_decision_benchmark(tmp_path):
    path = tmp_path / "decision.json"
    missing = brx._host_check(path)["figure"]
    assert "benchmarks/bench_decision.py" in missing and "decision.json" in missing
    rows = {"fixed": {"mean_ms": 0.4, "p99_ms": 0.9}, "fixed @100 Hz": {"mean_ms": 0.45,
                                                                       "p99_ms": 1.2}}
    path.write_text(json.dumps({"results": rows}))
    check = brx._host_check(path)
    assert not check["met"] and "fixed @100 Hz: 0.45 ms mean, 1.20 ms p99" in check["figure"]
    rows["fixed @100 Hz"]["p99_ms"] = 1.0
    path.write_text(json.dumps({"results": rows}))
    assert brx._host_check(path)["met"]


def test_a_learned_planner_runs_at_the_rates_it_has_a_model_for(models):
    assert runs_at("apf", 100) and runs_at("mpc", 50)
    assert runs_at("hrl", 25) and not runs_at("hrl", 100)
    assert runs_at("reflex", 25) and not runs_at("reflex", 100)
    (models / "reflex_100hz.npz").symlink_to(REPO_MODELS / "reflex.npz")
    assert runs_at("reflex", 100) and not runs_at("reflex", 50)
    assert not runs_at("reflex-goal", 25) or (models / "reflex_goal.npz").is_file()


def test_without_a_100_hz_student_the_loop_targets_are_missed_with_how_to_make_it(models,
                                                                                   tmp_path):
    text, out = brx.loop_table(Bench(20, 1000, 1, tmp_path / "out"))
    assert out["rows"] == {}
    first = out["checks"][0]
    assert not first["met"] and "training/configs/distill_100hz.toml" in first["figure"]
    assert "| reflex at 100 Hz |" in text and "**missed**" in text


def test_the_distillation_section_renders_every_row_and_marks_each_target():
    out = {"students": ["reflex"],
           "scenes": {"static": {"rows": {"apf": _agg(1.0, 0.0), "reflex": _agg(1.0, 0.0),
                                          "reflex/float": _agg(1.0, 0.0)}}},
           "checks": [brx._check("a target", "its figure", False),
                      brx._check("another", "figure", True)]}
    text = "\n".join(brx.distill_markdown(out, "armreflex bench --only distill"))
    assert "Command: `armreflex bench --only distill`." in text
    row = next(line for line in text.splitlines() if line.startswith("| static |"))
    assert row.count("—") == 3  # HRL, mpc, mpc-oracle: no cell
    assert "| a target | its figure | **missed** |" in text and "| another | figure | met |" in text
