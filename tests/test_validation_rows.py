"""scripts/validation_rows.py: a run's validation rows every N learning steps."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "validation_rows.py"


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True)


def test_rows_at_multiples_and_bad_files(tmp_path):
    csv = tmp_path / "validation.csv"
    csv.write_text("learning_steps,wall_s,success_rate,collision_rate,score\n"
                   "0,1,0.5,0.125,0\n25000,2,0.9,0,0\n50000,3,0.75,0.0625,0\n")
    r = _run(str(csv))
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == f"{csv} (0k … 50k): 50.0 / 12.5 %, 75.0 / 6.2 %"
    assert _run(str(csv), "--every", "25000").stdout.count("%,") == 2
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    odd = tmp_path / "odd.csv"
    odd.write_text("learning_steps,success_rate,collision_rate\n25000,0.5,0\n")
    for args in ([str(bad)], [str(tmp_path / "missing.csv")], [str(csv), "--every", "0"],
                 [str(odd)]):
        r = _run(*args)
        err = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(err) == 1 and err[0].startswith("error:"), args
