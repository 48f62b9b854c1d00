"""`armreflex hw …` subcommands (through add_hw_parser, as app/cli.py wires them)."""

from __future__ import annotations

import argparse
import shutil

import pytest
from armreflex.app.hw_cli import add_hw_parser
from armreflex.hw_model.image import random_image


def _run(argv):
    parser = argparse.ArgumentParser(prog="armreflex")
    add_hw_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return args.func(args)


@pytest.fixture()
def small_image(tmp_path):
    path = tmp_path / "small.npz"
    random_image(6, (5,), seed=2, n_spheres=1, n_obstacles=1, act_dim=2, lut_bits=6).save(path)
    return path


def test_export_writes_verilog(small_image, tmp_path, capsys):
    assert _run(["hw", "export", str(small_image), "--out", str(tmp_path / "v"),
                 "--lanes", "2"]) == 0
    text = (tmp_path / "v" / "armreflex_accel.v").read_text()
    assert "module armreflex_accel" in text
    assert "wrote" in capsys.readouterr().out


@pytest.mark.skipif(shutil.which("iverilog") is None, reason="iverilog not installed")
def test_verify_reports_zero_mismatches(small_image, capsys):
    assert _run(["hw", "verify", "--vectors", "40", "--seed", "3", "--image", str(small_image),
                 "--lanes", "2"]) == 0
    out = capsys.readouterr().out
    assert "compared 40 vectors, mismatched 0" in out


def test_bad_image_is_one_line_error(tmp_path, capsys):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not an npz")
    assert _run(["hw", "export", str(bad), "--out", str(tmp_path / "v")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err
    assert _run(["hw", "verify", "--vectors", "5", "--image", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err and "Traceback" not in err


def test_layout_mismatch_is_noted(small_image, tmp_path, capsys):
    assert _run(["hw", "export", str(small_image), "--out", str(tmp_path / "v"),
                 "--lanes", "2"]) == 0
    assert "observation layout v1" in capsys.readouterr().out
