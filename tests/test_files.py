"""Reports kept gzip-compressed: ``write_json``/``read_json`` round trip, the ``X.json`` to
``X.json.gz`` fallback, and ``armreflex report paired`` reading them."""

from __future__ import annotations

import gzip
import json

import pytest
from armreflex.app.report.bench_file import ReportError
from armreflex.app.report.cells import eval_rows, records
from armreflex.common.files import read_json, read_text, write_json

EVAL = {"planner": "apf", "aggregate": {"n_episodes": 2},
        "per_episode": [{"seed": 1000, "success": True}, {"seed": 1001, "success": False}]}


def test_a_gz_name_is_written_compressed_and_the_same_bytes_each_time(tmp_path):
    a, b = tmp_path / "a.json.gz", tmp_path / "b.json.gz"
    write_json(a, EVAL)
    write_json(b, EVAL)
    assert a.read_bytes()[:2] == b"\x1f\x8b"  # the gzip magic
    assert a.read_bytes() == b.read_bytes()  # no timestamp in the header
    assert json.loads(gzip.decompress(a.read_bytes())) == EVAL
    assert read_json(a) == EVAL
    write_json(tmp_path / "plain.json", EVAL)
    assert (tmp_path / "plain.json").read_text().startswith("{")


def test_a_missing_json_is_read_from_its_gz_and_a_present_one_wins(tmp_path):
    write_json(tmp_path / "x.json.gz", EVAL)
    assert read_json(tmp_path / "x.json") == EVAL
    (tmp_path / "x.json").write_text('{"plain": true}')
    assert read_json(tmp_path / "x.json") == {"plain": True}
    with pytest.raises(FileNotFoundError):
        read_text(tmp_path / "none.json")


def test_a_cut_off_or_foreign_gz_is_an_os_error(tmp_path):
    write_json(tmp_path / "x.json.gz", EVAL)
    cut = tmp_path / "cut.json.gz"
    cut.write_bytes((tmp_path / "x.json.gz").read_bytes()[:20])
    with pytest.raises(OSError, match="truncated"):
        read_text(cut)
    foreign = tmp_path / "foreign.json.gz"
    foreign.write_text("{}")
    with pytest.raises(OSError):
        read_text(foreign)


def test_report_paired_reads_compressed_eval_files(tmp_path):
    write_json(tmp_path / "a.json.gz", EVAL)
    rows = {1000: EVAL["per_episode"][0], 1001: EVAL["per_episode"][1]}
    assert eval_rows(tmp_path / "a.json.gz") == rows
    assert eval_rows(tmp_path / "a.json") == rows  # the cited name of a compressed file
    assert records(str(tmp_path / "a.json.gz")) == rows  # a file, not a bench cell name
    (tmp_path / "bad.json.gz").write_bytes(b"\x1f\x8b\x08\x00")
    with pytest.raises(ReportError, match=r"bad\.json\.gz: not readable"):
        eval_rows(tmp_path / "bad.json.gz")
