"""``armreflex report``: results page and headline block, paired outcomes, failure kinds,
validation rows, and the one-line errors of each.

The bench cells come from a stand-in for :class:`armreflex.app.bench.Bench` (its ``cell`` and
``episodes_for``), so no episode is evaluated here.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from armreflex.app.cli import main
from armreflex.app.report import (
    BenchCells,
    BenchFile,
    CellName,
    ReportError,
    paired,
    sign_test,
    solved,
)
from armreflex.app.report.tables import BEGIN, END, change, headline, results_document


def _cell(success: float, n: int = 200, moving: float = 0.1) -> dict:
    return {"n_episodes": n, "success_rate": success,
            "success_rate_ci95": [success - 0.05, min(1.0, success + 0.05)],
            "collision_rate": moving, "collision_moving_rate": moving,
            "collision_moving_rate_ci95": [0.05, 0.15], "collision_stopped_rate": 0.0}


def _bench(tmp_path: Path, name: str = "bench.json", **tables) -> Path:
    data = {"episodes": 20, "seed": 1000, "target_episodes": 200, "date": "2026-12-18",
            "scenes": {}, **tables}
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return path


def _run(capsys, *argv: str) -> tuple[int, str, str]:
    try:
        code = main(list(argv))
    except SystemExit as exc:  # argparse refusals
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


def _one_error_line(code: int, out: str, err: str) -> str:
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    return lines[0]


# --- tables ---------------------------------------------------------------------------


def test_headline_rows_and_change(tmp_path):
    new = BenchFile.load(_bench(
        tmp_path, scenes={"dynamic-fast": {"apf": _cell(0.8), "hrl": _cell(0.9),
                                           "sac-only": _cell(0.85, 20)}},
        table_industrial={"warehouse": {"apf": {"aggregate": _cell(0.7)},
                                        "hrl": {"aggregate": _cell(0.95)}}}))
    lines = headline(new)
    assert lines[2] == ("| dynamic-fast (n = 200) | 80.0 [75.0, 85.0] / 10.0 | "
                        "90.0 [85.0, 95.0] / 10.0 (Δ +10.0) | 85.0 [80.0, 90.0] / 10.0 (n = 20) "
                        "| — | — | — | — | — |")  # DDPG, A*+APF, OMPL, MPC, reflex
    assert lines[3].startswith("| warehouse (n = 200) | 70.0 [65.0, 75.0] / 10.0 |")
    old = BenchFile.load(_bench(tmp_path, "old.json", scenes={
        "dynamic-fast": {"apf": _cell(0.5), "hrl": _cell(0.6)}}))
    assert "| dynamic-fast | HRL-SAC-PPO | 60 / 10 % (200) | 90 / 10 % (200) | +30.0 |" in \
        change(old, new)


def test_headline_needs_the_floor_and_hrl(tmp_path):
    bench = BenchFile.load(_bench(tmp_path, scenes={"static": {"apf": _cell(1.0)}}))
    with pytest.raises(ReportError, match="floor"):
        headline(bench)


def test_results_writes_the_page_and_the_readme_block(tmp_path, capsys):
    bench = _bench(tmp_path, scenes={"static": {"apf": _cell(1.0), "hrl": _cell(1.0)}},
                   targets={"static": {"apf": _cell(1.0), "sac-only": _cell(1.0, 20),
                                       "hrl": _cell(1.0), "met": True},
                            "checks": [{"check": "static: something", "met": False}]})
    readme = tmp_path / "README.md"
    readme.write_text(f"# title\n\nintro\n{BEGIN}\nold table\n{END}\n\n## more\n")
    out = tmp_path / "docs" / "results.md"
    code, _, err = _run(capsys, "report", "results", "--bench", str(bench), "--out",
                             str(out), "--readme", str(readme))
    assert code == 0, err
    page = out.read_text()
    assert page == results_document(BenchFile.load(bench), "2026-12-18", "..")
    assert "Bench of **2026-12-18**" in page and "| static: something | **missed** |" in page
    text = readme.read_text()
    assert text.startswith("# title\n\nintro\n") and text.endswith(f"{END}\n\n## more\n")
    assert "old table" not in text and "| static (n = 200) | 100.0 [95.0, 100.0]" in text
    assert "[docs/results.md](docs/results.md)" in text
    assert oct(out.stat().st_mode & 0o777) == "0o644"


def test_results_refuses_without_writing(tmp_path, capsys):
    bench = _bench(tmp_path, scenes={"static": {"apf": _cell(1.0), "hrl": _cell(1.0)}})
    out = tmp_path / "results.md"
    readme = tmp_path / "README.md"
    readme.write_text("# no markers here\n")
    err = _one_error_line(*_run(capsys, "report", "results", "--bench", str(bench), "--out",
                                str(out), "--readme", str(readme)))
    assert "headline:begin" in err and not out.exists()
    for bad in ("[1, 2]", "{", '{"scenes": {}}'):
        (tmp_path / "bad.json").write_text(bad)
        _one_error_line(*_run(capsys, "report", "results", "--bench", str(tmp_path / "bad.json"),
                              "--out", str(out), "--no-readme"))
    _one_error_line(*_run(capsys, "report", "results", "--bench", str(tmp_path / "missing.json"),
                          "--out", str(out), "--no-readme"))
    err = _one_error_line(*_run(capsys, "report", "results", "--bench", str(bench), "--out",
                                str(out), "--no-readme", "--date", "18 Dec"))
    assert "YYYY-MM-DD" in err and not out.exists()


def test_change_command(tmp_path, capsys):
    new = _bench(tmp_path, scenes={"static": {"apf": _cell(1.0), "hrl": _cell(0.9)}})
    old = _bench(tmp_path, "old.json", scenes={"static": {"apf": _cell(1.0), "hrl": _cell(1.0)}})
    code, out, _ = _run(capsys, "report", "change", str(old), "--bench", str(new))
    assert code == 0 and "| static | HRL-SAC-PPO | 100 / 10 % (200) | 90 / 10 % (200) | -10.0 |" \
        in out
    _one_error_line(*_run(capsys, "report", "change", str(tmp_path / "none.json"), "--bench",
                          str(new)))


# --- paired ---------------------------------------------------------------------------


def _rows(outcomes: dict[int, bool]) -> list[dict]:
    return [{"seed": s, "success": ok, "collision": not ok, "collision_arm_moving": not ok,
             "final_goal_distance_m": 0.0} for s, ok in outcomes.items()]


class FakeBench:
    """The Bench's ``cell`` and ``episodes_for`` over given rows; records what was asked."""

    def __init__(self, rows: dict[tuple[str, str, str], list[dict]], targets=()) -> None:
        self.rows, self.targets, self.asked = rows, set(targets), []

    def episodes_for(self, planner: str, scene: str) -> int:
        return 200 if (planner, scene) in self.targets else 20

    def cell(self, planner: str, scene: str, backend: str = "fixed",
             episodes: int | None = None) -> dict:
        self.asked.append((planner, scene, backend, episodes))
        return {"per_episode": self.rows[(planner, scene, backend)][:episodes]}


def test_sign_test():
    assert sign_test(0, 0) == 1.0
    assert sign_test(5, 5) == 1.0
    assert sign_test(20, 6) == pytest.approx(0.00936, abs=1e-5)
    assert sign_test(6, 20) == sign_test(20, 6)
    assert sign_test(7, 0) == pytest.approx(2 / 2**7)


def test_paired_eval_files(tmp_path, capsys):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps({"per_episode": _rows({1: True, 2: True, 3: False, 4: True})}))
    b.write_text(json.dumps({"per_episode": _rows({2: False, 3: True, 4: True, 5: True})}))
    code, out, err = _run(capsys, "report", "paired", str(a), str(b))
    assert code == 0, err
    assert out.strip() == ("3 shared seeds (2-4): A 2 successes, B 2; only A 1, only B 1, "
                           "sign test p = 1.000")
    c = tmp_path / "c.json"
    c.write_text(json.dumps({"per_episode": _rows({9: True})}))
    assert "share no seed" in _one_error_line(*_run(capsys, "report", "paired", str(a), str(c)))
    c.write_text(json.dumps({"aggregate": {}}))
    assert "not an eval JSON" in _one_error_line(*_run(capsys, "report", "paired", str(a),
                                                       str(c)))
    _one_error_line(*_run(capsys, "report", "paired", str(a), str(tmp_path / "gone.json")))


def test_paired_bench_cells_through_the_bench_api(tmp_path):
    path = _bench(tmp_path, scenes={"cluttered": {"apf": _cell(0.5, 4), "hrl": _cell(0.75, 4)}},
                  targets={"cluttered/fixed_minus_float_pp": 0.0})
    fake = FakeBench({("apf", "cluttered", "fixed"): _rows({0: True, 1: True, 2: False, 3: False}),
                      ("hrl", "cluttered", "fixed"): _rows({0: False, 1: True, 2: True, 3: True}),
                      ("hrl", "cluttered", "float"): _rows({s: True for s in range(200)})})
    cells = BenchCells(BenchFile.load(path), bench=fake)
    split = paired(cells.rows(CellName.parse("hrl@cluttered")),
                   cells.rows(CellName.parse("apf", "cluttered")))
    assert (split.only_a, split.only_b, split.successes_a, split.successes_b) == (2, 1, 3, 2)
    assert fake.asked == [("hrl", "cluttered", "fixed", 4), ("apf", "cluttered", "fixed", 4)]
    assert len(cells.rows(CellName.parse("hrl@cluttered/float"))) == 200  # the headline n
    with pytest.raises(ReportError, match="unknown planner 'hrl-x'"):
        cells.rows(CellName.parse("hrl-x@cluttered"))
    with pytest.raises(ReportError, match="no such cell"):
        cells.rows(CellName.parse("hrl@static"))
    with pytest.raises(ReportError, match="no such cell"):
        cells.rows(CellName.parse("apf@cluttered/float"))
    with pytest.raises(ReportError, match="unknown backend"):
        CellName.parse("hrl@cluttered/gpu")
    with pytest.raises(ReportError, match="PLANNER@SCENE"):
        CellName.parse("hrl")


def test_paired_command_unknown_planner_is_one_line(tmp_path, capsys, monkeypatch):
    path = _bench(tmp_path, scenes={"static": {"apf": _cell(1.0), "hrl": _cell(1.0)}})
    monkeypatch.setattr(BenchCells, "bench", lambda self: FakeBench({}))
    err = _one_error_line(*_run(capsys, "report", "paired", "nope@static", "apf@static",
                                "--bench", str(path)))
    assert "unknown planner 'nope'" in err


# --- solved-by-any ----------------------------------------------------------------------


def _episode(seed: int, success: bool, collision: bool = False, moving: bool = False,
             dist: float = 0.0) -> dict:
    return {"seed": seed, "success": success, "collision": collision,
            "collision_arm_moving": moving, "final_goal_distance_m": dist}


def test_failure_kinds():
    assert solved.failure_kind(_episode(0, False, True, True)) == "collision, arm moving"
    assert solved.failure_kind(_episode(0, False, True, False)) == "collision, arm stopped"
    assert solved.failure_kind(_episode(0, False, dist=0.03)) == "time limit < 5 cm"
    assert solved.failure_kind(_episode(0, False, dist=0.1)) == "time limit < 20 cm"
    assert solved.failure_kind(_episode(0, False, dist=0.5)) == "time limit, farther"


def _solved_setup(tmp_path, monkeypatch) -> tuple[Path, FakeBench]:
    # apf solves seeds 0 and 1, hrl 1 and 2: any of them 3 of 4; ddpg's cell has 3 seeds
    rows = {
        ("apf", "cluttered", "fixed"): [_episode(0, True), _episode(1, True),
                                        _episode(2, False, True, True),
                                        _episode(3, False, dist=0.5)],
        ("hrl", "cluttered", "fixed"): [_episode(0, False, dist=0.1), _episode(1, True),
                                        _episode(2, True), _episode(3, False, True, False)],
        ("ddpg", "cluttered", "fixed"): [_episode(s, True) for s in range(3)]}
    path = _bench(tmp_path, seed=0, scenes={"cluttered": {
        "apf": _cell(0.5, 4), "hrl": _cell(0.5, 4), "ddpg": _cell(1.0, 3)}})
    fake = FakeBench(rows)
    monkeypatch.setattr(BenchCells, "bench", lambda self: fake)
    return path, fake


def test_solved_by_any_table_and_means(tmp_path, capsys, monkeypatch):
    path, fake = _solved_setup(tmp_path, monkeypatch)
    args = ("report", "solved-by-any", "--bench", str(path), "--scenes", "cluttered",
            "--seed", "0", "--episodes", "4")
    code, out, err = _run(capsys, *args)
    assert code == 0, err
    lines = out.splitlines()
    assert lines[2] == "| cluttered | apf | 2 | 1 | 0 | 0 | 0 | 1 |"
    assert lines[3] == "| cluttered | hrl | 2 | 0 | 1 | 0 | 1 | 0 |"
    assert lines[4].startswith("| cluttered | **any of them** | 3 (75.0 %) | 1 solved by none |")
    assert len(lines) == 5
    assert ("ddpg", "cluttered", "fixed", 3) not in fake.asked  # too few seeds: never asked
    code, out, _ = _run(capsys, *args, "--means")
    lines = out.splitlines()
    assert code == 0
    # apf: successes (seeds 0, 1), a moving collision (seed 2), a far time limit (seed 3)
    assert [row.split(" | ")[2:4] for row in lines[2:5]] == [
        ["success", "2"], ["collision, arm moving", "1"], ["time limit, farther", "1"]]
    assert lines[4].startswith("| cluttered | apf | time limit, farther | 1 | 0.50 |")


def test_solved_by_any_without_cells_is_one_line(tmp_path, capsys, monkeypatch):
    path, _ = _solved_setup(tmp_path, monkeypatch)
    err = _one_error_line(*_run(capsys, "report", "solved-by-any", "--bench", str(path),
                                "--scenes", "goal-blocked"))
    assert "no planner" in err


def test_full_cells_keeps_target_comparisons(tmp_path):
    # hrl-nolstm on cluttered is not in bench.json's tables but is a target comparison
    path = _bench(tmp_path, seed=0, scenes={"cluttered": {"apf": _cell(1.0, 2)}},
                  table_ablation={"dynamic": {"hrl-nolstm": _cell(1.0, 20)}})
    fake = FakeBench({("hrl-nolstm", "cluttered", "fixed"): [_episode(s, True)
                                                             for s in range(200)]},
                     targets={("hrl-nolstm", "cluttered")})
    cells = BenchCells(BenchFile.load(path), bench=fake)
    got = solved.full_cells("cluttered", ["hrl-nolstm", "sac-only"], range(0, 200), cells)
    assert list(got) == ["hrl-nolstm"] and fake.asked == [("hrl-nolstm", "cluttered", "fixed",
                                                           200)]


# --- validation -----------------------------------------------------------------------


def test_validation_rows_and_bad_files(tmp_path, capsys):
    csv = tmp_path / "validation.csv"
    csv.write_text("learning_steps,wall_s,success_rate,collision_rate,score\n"
                   "0,1,0.5,0.125,0\n25000,2,0.9,0,0\n50000,3,0.75,0.0625,0\n")
    code, out, err = _run(capsys, "report", "validation", str(csv))
    assert code == 0, err
    assert out.strip() == f"{csv} (0k … 50k): 50.0 / 12.5 %, 75.0 / 6.2 %"
    assert _run(capsys, "report", "validation", str(csv), "--every", "25000")[1].count("%,") == 2
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    odd = tmp_path / "odd.csv"
    odd.write_text("learning_steps,success_rate,collision_rate\n25000,0.5,0\n")
    for args in ([str(bad)], [str(tmp_path / "missing.csv")], [str(csv), "--every", "0"],
                 [str(odd)]):
        _one_error_line(*_run(capsys, "report", "validation", *args))
