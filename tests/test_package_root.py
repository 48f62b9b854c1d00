"""``import armreflex``: a regular package root that registers the envs and gives the version.

As ``import panda_gym`` does: the gymnasium ids are registered with string entry
points, so neither torch nor PyBullet is imported, and ``armreflex.__version__``
is the distribution's. Each check runs in a fresh interpreter, where nothing else
has been imported yet.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
IDS = ("armreflex/LocalAvoid-v0", "armreflex/GlobalPlan-v0", "armreflex/EndToEnd-v0")


def _python(code: str) -> str:
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300, cwd=ROOT.parent)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


def test_import_armreflex_registers_the_envs_without_torch_or_pybullet():
    out = _python(
        "import sys, importlib.metadata as md\n"
        "import armreflex\n"
        "import gymnasium as gym\n"
        f"print(all(i in gym.registry for i in {IDS!r}))\n"
        "print('torch' in sys.modules, 'pybullet' in sys.modules,"
        " 'stable_baselines3' in sys.modules)\n"
        "print(armreflex.__version__ == md.version('armreflex'))\n"
        "print(armreflex.__spec__.origin is not None)\n"  # a regular package, not a namespace
    )
    assert out.split() == ["True", "False", "False", "False", "True", "True"]


def test_gym_make_after_import_armreflex_builds_the_env():
    out = _python(
        "import gymnasium as gym, armreflex\n"
        "env = gym.make('armreflex/LocalAvoid-v0', config={'scenes': ['static'],"
        " 'predictor': 'none'})\n"
        "obs, _ = env.reset(seed=0)\n"
        "print(type(env.unwrapped).__name__, obs.shape == env.observation_space.shape)\n"
        "env.close()\n"
    )
    assert out.split()[-2:] == ["LocalAvoidEnv", "True"]


def test_the_subpackages_still_resolve_to_their_folders():
    out = _python(
        "import armreflex, armreflex.sim.world, armreflex.hw_model, armreflex.app.cli\n"
        "print(armreflex.__file__); print(armreflex.sim.world.__file__)\n"
        "print(armreflex.hw_model.__file__); print(armreflex.app.cli.__file__)\n"
    )
    root, world, hw, cli = (Path(p) for p in out.split())
    assert root.name == "__init__.py" and root.parent.name in ("armreflex_pkg", "armreflex")
    assert world.parts[-2:] == ("sim", "world.py") and hw.parent.name == "hw_model"
    assert cli.parts[-2:] == ("app", "cli.py")


def test_the_root_imports_only_the_registration():
    """The root sits above every layer, so it must stay light: the ids and nothing else."""
    tree = ast.parse((ROOT / "armreflex_pkg" / "__init__.py").read_text())
    modules = {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
    modules |= {a.name for node in ast.walk(tree) if isinstance(node, ast.Import)
                for a in node.names}
    ours = {m for m in modules if m and m.startswith("armreflex")}
    assert ours == {"armreflex.training.registration"}


def test_pyproject_maps_the_root_beside_the_folders():
    import tomllib

    tool = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert tool["package-dir"]["armreflex"] == "armreflex_pkg"
    assert tool["package-dir"]["armreflex.sim"] == "sim"
    assert "armreflex" in tool["packages"]
