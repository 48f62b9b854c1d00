"""scripts/readme_tables.py: the README's tables printed from a bench.json."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "readme_tables.py"


def _cell(success: float, n: int = 200) -> dict:
    return {"n_episodes": n, "success_rate": success, "success_rate_ci95": [success - 0.05,
                                                                           success + 0.05],
            "collision_moving_rate": 0.1}


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True)


def test_headline_and_change_rows(tmp_path):
    old, new = tmp_path / "old.json", tmp_path / "new.json"
    old.write_text(json.dumps({"scenes": {"dynamic-fast": {"apf": _cell(0.5), "hrl": _cell(0.6)}},
                               "table_industrial": {}}))
    new.write_text(json.dumps({
        "scenes": {"dynamic-fast": {"apf": _cell(0.8), "hrl": _cell(0.9),
                                    "sac-only": _cell(0.85, 20)}},
        "table_industrial": {"warehouse": {"apf": {"aggregate": _cell(0.7)},
                                           "hrl": {"aggregate": _cell(0.95)}}}}))
    r = _run("headline", "--bench", str(new))
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[2].startswith("| dynamic-fast (n = 200) | 80.0 % [75.0, 85.0] / 10.0 % | "
                               "90.0 % [85.0, 95.0] / 10.0 % (Δ +10.0) | 85 / 10 % | — |")
    assert lines[3].startswith("| warehouse (n = 200) |")
    r = _run("change", str(old), "--bench", str(new))
    assert r.returncode == 0, r.stderr
    assert "| dynamic-fast | HRL-SAC-PPO | 60 / 10 % (200) | 90 / 10 % (200) | +30.0 |" in r.stdout


def test_a_file_that_is_not_a_bench_is_one_line(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("[1, 2]")
    for args in (("headline", "--bench", str(bad)), ("headline", "--bench", str(tmp_path / "no")),
                 ("change", "--bench", str(bad))):
        r = _run(*args)
        assert r.returncode == 2 and r.stdout == ""
        assert r.stderr.startswith("error: ") and r.stderr.count("\n") == 1
