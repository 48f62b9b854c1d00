"""Installed, not editable, and run from an unrelated folder: the shipped models are found.

The wheel built from this checkout is installed with ``pip install --target``
into a temporary folder that goes first on ``PYTHONPATH`` (the dependencies
come from this environment), and every command runs with that folder's copy
of armreflex from another temporary folder. The test asserts that the copy is
the one imported, and runs ``demo``, ``eval --planner hrl``, ``hw verify`` and
one ``bench`` table.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    wheels = tmp_path_factory.mktemp("wheel")
    site = tmp_path_factory.mktemp("site")
    def pip(*args: str) -> None:
        done = subprocess.run([sys.executable, "-m", "pip", *args], capture_output=True,
                              text=True, timeout=600)
        assert done.returncode == 0, done.stderr[-2000:]

    pip("wheel", "-q", "--no-deps", "--no-build-isolation", "-w", str(wheels), str(ROOT))
    pip("install", "-q", "--no-deps", "--target", str(site), *map(str, wheels.glob("*.whl")))
    elsewhere = tmp_path_factory.mktemp("elsewhere")
    env = {**os.environ, "PYTHONPATH": str(site)}  # the user cache is shared: no rebuilds
    env.pop("ARMREFLEX_MODELS", None)
    return site, elsewhere, env


def _run(installed, *args: str, timeout: int = 600) -> subprocess.CompletedProcess:
    _, elsewhere, env = installed
    return subprocess.run([sys.executable, "-m", "armreflex.app.cli", *args], cwd=elsewhere,
                          env=env, capture_output=True, text=True, timeout=timeout)


def test_the_installed_copy_and_its_packaged_models_are_used(installed):
    site, elsewhere, env = installed
    code = ("import armreflex.sim, armreflex.common.files as f; "
            "print(armreflex.sim.__file__); print(f.models_dir())")
    done = subprocess.run([sys.executable, "-c", code], cwd=elsewhere, env=env,
                          capture_output=True, text=True, timeout=120)
    sim_file, models = done.stdout.split()
    assert sim_file.startswith(str(site)) and models.startswith(str(site))
    assert (Path(models) / "local_sac_image.npz").is_file()


def test_the_installed_root_registers_the_envs_and_has_a_version(installed):
    """``import armreflex`` from the wheel: its own ``__init__``, the envs, the version."""
    site, elsewhere, env = installed
    code = ("import sys, importlib.metadata as md, gymnasium as gym, armreflex; "
            "print(armreflex.__file__); print(armreflex.__version__ == md.version('armreflex')); "
            "print('armreflex/LocalAvoid-v0' in gym.registry, 'torch' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], cwd=elsewhere, env=env,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    root, same_version, registered, torch = done.stdout.split()
    assert root == str(site / "armreflex" / "__init__.py")
    assert (same_version, registered, torch) == ("True", "True", "False")


def test_demo_eval_verify_and_a_bench_table_run_from_another_folder(installed):
    _, elsewhere, _ = installed
    demo = _run(installed, "demo", "--scene", "static", "--seed", "3", "--out", "demo")
    assert demo.returncode == 0, demo.stderr[-2000:]
    assert "hrl (fixed backend)" in demo.stdout
    assert (elsewhere / "demo" / "demo.png").is_file()
    assert (elsewhere / "demo" / "demo.gif").is_file()

    ev = _run(installed, "eval", "--planner", "hrl", "--scene", "static", "--episodes", "1",
              "--seed", "1000", "--backend", "fixed", "--json", "eval.json", "--quiet")
    assert ev.returncode == 0, ev.stderr[-2000:]
    assert json.loads((elsewhere / "eval.json").read_text())["per_episode"][0]["seed"] == 1000

    hw = _run(installed, "hw", "verify", "--vectors", "20")
    assert hw.returncode == 0, hw.stderr[-2000:]
    assert "shipped image" in hw.stdout
    assert not (elsewhere / "build").exists()  # build products go to the user cache

    bench = _run(installed, "bench", "--only", "static", "--episodes", "1", "--out", "rep")
    assert bench.returncode == 0, bench.stderr[-2000:]
    assert "prior only" in (elsewhere / "rep" / "bench.md").read_text()
