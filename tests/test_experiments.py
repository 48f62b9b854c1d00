"""experiments/: each experiment on one episode, their configs, and no patches of the library.

Every experiment calls the library's public seams (planner options, registered variants,
backend hooks) only. :func:`library_patches` is the AST scan behind that rule: it finds
assignments to an attribute (or an item) of anything imported from ``armreflex``,
``setattr``/``delattr`` on it, mutating calls on it, ``sys.path`` edits and imports of
another script. It is checked on every file under experiments/ and scripts/, and on
snippets of the patches the probes used to make (``apf._DEFAULT_GAINS = ...``).
"""

from __future__ import annotations

import ast
import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest

REPO = Path(__file__).resolve().parents[1]
EXPERIMENTS = REPO / "experiments"
SCRIPTS = REPO / "scripts"
MUTATORS = {"pop", "popitem", "update", "setdefault", "clear", "append", "extend", "insert",
            "remove", "__setitem__", "__delitem__", "__setattr__"}


def load_experiment(name: str) -> ModuleType:
    """experiments/NAME.py as a module (as ``python experiments/NAME.py`` would run it)."""
    spec = importlib.util.spec_from_file_location(f"experiment_{name}", EXPERIMENTS / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # as a script's __main__: its dataclasses need it there
    spec.loader.exec_module(module)
    return module


# -- the AST scan -------------------------------------------------------------------------


def _library_names(tree: ast.Module) -> set[str]:
    """Names bound to armreflex modules or objects by the file's imports."""
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "armreflex":
                    names.add(a.asname or a.name.split(".")[0])
        elif isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "armreflex":
            names.update(a.asname or a.name for a in node.names)
    return names


def _root(node: ast.AST) -> str | None:
    """The name an attribute or subscript chain starts from (``a`` of ``a.b[c].d``; None
    through a call: an object a function returned is the caller's, not the library's)."""
    while isinstance(node, ast.Attribute | ast.Subscript):
        node = node.value
    return node.id if isinstance(node, ast.Name) else None


def _targets(node: ast.AST) -> list[ast.AST]:
    """The assignment targets of a statement, tuples unpacked."""
    if isinstance(node, ast.Assign):
        out: list[ast.AST] = list(node.targets)
    elif isinstance(node, ast.AugAssign | ast.AnnAssign):
        out = [node.target]
    elif isinstance(node, ast.Delete):
        out = list(node.targets)
    else:
        return []
    flat: list[ast.AST] = []
    while out:
        t = out.pop()
        if isinstance(t, ast.Tuple | ast.List):
            out.extend(t.elts)
        elif isinstance(t, ast.Starred):
            out.append(t.value)
        else:
            flat.append(t)
    return flat


def library_patches(source: str, scripts: set[str] = frozenset()) -> list[str]:
    """Every patch of the library in ``source``, as ``line: what``; empty when there is none.

    Parameters
    ----------
    source : str
        A Python file's text.
    scripts : set of str
        Module names of the other scripts (their imports are flagged).
    """
    tree = ast.parse(source)
    lib = _library_names(tree)
    found = []
    for node in ast.walk(tree):
        for t in _targets(node):
            if isinstance(t, ast.Attribute | ast.Subscript) and _root(t) in lib:
                found.append(f"{node.lineno}: assigns to {ast.unparse(t)}")
            elif isinstance(t, ast.Attribute | ast.Subscript) and _root(t) == "sys" and \
                    "path" in ast.unparse(t):
                found.append(f"{node.lineno}: edits {ast.unparse(t)}")
        if isinstance(node, ast.Call):
            f = node.func
            if isinstance(f, ast.Name) and f.id in ("setattr", "delattr") and node.args and \
                    _root(node.args[0]) in lib:
                found.append(f"{node.lineno}: {f.id} on {ast.unparse(node.args[0])}")
            if isinstance(f, ast.Attribute) and f.attr in MUTATORS and _root(f.value) in lib:
                found.append(f"{node.lineno}: mutates {ast.unparse(f.value)}")
            if isinstance(f, ast.Attribute) and ast.unparse(f.value) == "sys.path":
                found.append(f"{node.lineno}: edits sys.path")
        if isinstance(node, ast.Import | ast.ImportFrom):
            mods = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""]
            found += [f"{node.lineno}: imports the script {m}" for m in mods
                      if m.split(".")[0] in scripts]
    return found


def _script_files() -> list[Path]:
    return sorted([*EXPERIMENTS.rglob("*.py"), *SCRIPTS.rglob("*.py")])


@pytest.mark.parametrize("path", _script_files(), ids=lambda p: str(p.relative_to(REPO)))
def test_no_file_under_experiments_or_scripts_patches_the_library(path):
    found = library_patches(path.read_text(), {p.stem for p in _script_files()})
    if path.is_relative_to(SCRIPTS):  # the tools there may still share a module
        found = [f for f in found if "assigns" in f or "setattr" in f or "mutates" in f]
    assert found == []


@pytest.mark.parametrize("snippet", [
    # the old apf_gain_probe.py:48
    "from armreflex.sw import apf\nimport dataclasses\n"
    "apf._DEFAULT_GAINS = dataclasses.replace(apf.APFGains(), goal_fade_m=0.3)\n",
    # waypoints_where_needed.py: the controller's class and its global layer swapped
    "from armreflex.sw import controller\ncontroller.HRLController.__init__ = init\n",
    "from armreflex.sw import controller\ncontroller.GlobalLayer = layers['dense']\n",
    # predictive_apf.py: a method and a function swapped at once, a spec added and removed
    "from armreflex.sw import controller, local_obs\n"
    "local_obs.LocalObserver.observe, local_obs.apf_step = observe, step\n",
    "from armreflex.sw import controller\ncontroller.SPECS['apf-cv'] = cv\n",
    "from armreflex.sw import controller\ncontroller.SPECS.pop('apf-cv', None)\n",
    # float_patch.py, and the same with setattr or through a class imported by name
    "from armreflex.sw import backends\nbackends.FloatBackend = Wrapped\n",
    "import armreflex.sw.backends as b\nsetattr(b, 'FloatBackend', Wrapped)\n",
    "from armreflex.sw.controller import HRLController\nHRLController.act = act\n",
    "from armreflex.sw.controller import SPECS\nSPECS['apf-direct'] = spec\n",
    "import armreflex.sw.apf\narmreflex.sw.apf._DEFAULT_GAINS += 1\n",
    # sys.path tricks and imports between scripts
    "import sys\nsys.path.insert(0, 'scripts')\n",
    "from probe_eval import summary\n",
])
def test_the_scan_finds_the_old_patches(snippet):
    assert library_patches(snippet, {"probe_eval"}), snippet


def test_the_scan_lets_public_use_through():
    ok = ("import dataclasses\nfrom armreflex.sw.apf import APFGains\n"
          "from armreflex.sw.planners import PlannerOptions, register_spec\n"
          "from armreflex.sw.controller import SPECS\n"
          "opts = PlannerOptions(apf_gains=dataclasses.replace(APFGains(), d0_m=0.4))\n"
          "register_spec('x', dataclasses.replace(SPECS['apf'], predictor='cv'))\n"
          "args = object()\nargs.config = 1\nrows = {}\nrows.setdefault('a', 1)\n")
    assert library_patches(ok) == []


# -- the configs ----------------------------------------------------------------------------


def test_experiment_configs_load_and_are_not_shipped():
    from armreflex.training import lstm as lstm_training
    from armreflex.training.cli import CONFIG_DIR
    from armreflex.training.learners import load_config

    configs = sorted((EXPERIMENTS / "configs").glob("*.toml"))
    assert {c.stem for c in configs} >= {"local_gamma99", "local_s2_alpha0", "local_s2_alpha10",
                                        "local_s2_gain1", "local_fade_scratch", "lstm_targeted"}
    for c in configs:
        if c.stem.startswith("lstm"):
            assert {"reach", "dwell"} <= set(lstm_training.load_config(c).data.kinds)
        else:
            assert load_config(c)["run"]["algo"] == "sac"  # its base path resolves
        assert not (CONFIG_DIR / c.name).exists()  # not package data
    s2 = load_config(EXPERIMENTS / "configs" / "local_s2_alpha10.toml")
    assert s2["algo"]["prior_alpha"] == 10.0 and s2["run"]["total_steps"] == 450000
    assert load_config(EXPERIMENTS / "configs" / "local_gamma99.toml")["algo"]["gamma"] == 0.99


def test_no_config_or_experiment_cites_a_readme_heading():
    files = [*EXPERIMENTS.rglob("*.*"), *(REPO / "training" / "configs").rglob("*.toml")]
    cited = [str(f.relative_to(REPO)) for f in files if "README" in f.read_text()]
    assert cited == []


# -- each experiment on one episode ------------------------------------------------------


def _json(path: Path) -> dict:
    return json.loads(path.read_text())


def test_apf_gain_probe_runs(tmp_path, capsys):
    out = tmp_path / "row.json"
    assert load_experiment("apf_gain_probe").main(
        ["--scene", "static", "--goal-fade-m", "0.2", "--episodes", "1", "--workers", "1",
         "--json", str(out)]) == 0
    res = _json(out)
    assert res["apf_gains"]["goal_fade_m"] == 0.2 and len(res["per_episode"]) == 1
    assert "apf@static gains {'goal_fade_m': 0.2}: success" in capsys.readouterr().out


def test_predictive_apf_runs(tmp_path, capsys):
    assert load_experiment("predictive_apf").main(
        ["--planners", "apf-cv", "--scenes", "dynamic", "--episodes", "1",
         "--json-dir", str(tmp_path)]) == 0
    assert len(_json(tmp_path / "apf-cv_predictive_dynamic.json")["per_episode"]) == 1
    assert "dynamic apf-cv fixed, predictive APF: success" in capsys.readouterr().out


def test_random_residual_runs(tmp_path, capsys):
    assert load_experiment("random_residual").main(
        ["--scenes", "static", "--episodes", "1", "--json-dir", str(tmp_path)]) == 0
    res = _json(tmp_path / "hrl_signflip_static.json")
    assert res["backend"] == "float" and len(res["per_episode"]) == 1
    assert "residual signs random: success" in capsys.readouterr().out


def test_float_perturbed_runs(tmp_path, capsys):
    out = tmp_path / "fp.json"
    assert load_experiment("float_perturbed").main(
        ["--scenes", "static", "--episodes", "1", "--json", str(out)]) == 0
    assert _json(out)["scenes"]["static"]["n_episodes"] == 1
    assert "static hrl float + noise 6e-05 rad: success" in capsys.readouterr().out


def test_direct_floor_runs(tmp_path, capsys):
    out = tmp_path / "df.json"
    assert load_experiment("direct_floor").main(
        ["--scenes", "static", "--episodes", "1", "--workers", "1", "--json", str(out)]) == 0
    assert _json(out)["planner"] == "apf-direct"
    assert capsys.readouterr().out.startswith("static: success")


def test_interlock_predicted_runs(tmp_path, capsys):
    out = tmp_path / "ip.json"
    assert load_experiment("interlock_predicted").main(
        ["--models", str(REPO / "models"), "--out", str(tmp_path / "models"), "--planners",
         "apf", "--scenes", "static", "--episodes", "1", "--json", str(out)]) == 0
    assert "pred" in _json(out)["interlock"] and (tmp_path / "models" / "lstm.pt").is_file()
    assert "static apf: success" in capsys.readouterr().out


def test_ssm_settings_runs(tmp_path, capsys):
    out = tmp_path / "ssm.json"
    assert load_experiment("ssm_settings").main(
        ["--scene", "static", "--rates", "25", "--episodes", "1", "--variant", "no-retreat",
         "retreat=false", "--json", str(out)]) == 0
    assert [r["label"] for r in _json(out)["rows"]] == ["radii", "ssm", "ssm, no-retreat"]
    assert "static apf 25 Hz ssm, no-retreat: success" in capsys.readouterr().out
    assert load_experiment("ssm_settings").main(["--variant", "x", "nope=1"]) == 2


def test_mpc_settings_runs(tmp_path, capsys):
    out = tmp_path / "mpc.json"
    exp = load_experiment("mpc_settings")
    assert exp.main(["--scenes", "static", "--episodes", "1", "--planner", "mpc-cv",
                     "--variant", "K16", "sampler.samples=16", "--json", str(out)]) == 0
    rows = _json(out)["rows"]
    assert [r["label"] for r in rows] == ["shipped", "K16"] and rows[0]["only_variant"] == 0
    assert "static K16: success" in capsys.readouterr().out
    assert exp.main(["--variant", "x", "sampler.nope=1"]) == 2
    assert exp.main(["--episodes", "1", "--variant", "x", "sampler.samples=0"]) == 2
    assert "--variant x: sampler.samples = 0" in capsys.readouterr().err
    assert exp.main(["--seed", "1190", "--episodes", "20"]) == 2  # the bench's seeds


def test_waypoints_where_needed_runs(tmp_path, capsys):
    out = tmp_path / "wn.json"
    assert load_experiment("waypoints_where_needed").main(
        ["--planners", "hrl", "--scenes", "static", "--episodes", "1", "--goal-handover",
         "0.05", "--eval-dir", str(tmp_path), "--json", str(out)]) == 0
    rows = _json(out)["scenes"]["static"]["hrl"]
    assert set(rows) == {"dense", "where-needed"} and "goal_handovers" in rows["dense"]
    assert (tmp_path / "hrl_dense_handover0.05_static.json").is_file()
    assert "static hrl where-needed: success" in capsys.readouterr().out


def test_approach_profile_runs(tmp_path, capsys):
    mod = load_experiment("approach_profile")
    out = tmp_path / "ap.json"
    assert mod.main(["--planners", "apf", "--scenes", "static", "--episodes", "1",
                     "--json", str(out)]) == 0
    assert _json(out)["rows"][0]["episodes"] == 1
    assert mod.main(["--planners", "apf", "--scenes", "static", "--trace", "1000",
                     "--every", "40"]) == 0
    assert "apf on static, seed 1000:" in capsys.readouterr().out


def test_trace_backends_runs(capsys):
    assert load_experiment("trace_backends").main(["static", "1000"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("fixed: success") and "first decision with the hands" in out


def test_trace_goal_blocked_runs_on_an_eval_file(tmp_path, capsys):
    mod = load_experiment("trace_goal_blocked")
    far = {"seed": 1000, "success": False, "collision": False, "collision_arm_moving": False,
           "final_goal_distance_m": 0.5}
    rows = tmp_path / "rows.json"
    rows.write_text(json.dumps({"per_episode": [far]}))
    assert mod.main(["--rows", str(rows), "--episodes", "1"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("seed 1000 (success ") and "  obstacle 1 " in out
    rows.write_text(json.dumps({"per_episode": [{**far, "success": True}]}))
    assert mod.main(["--rows", str(rows)]) == 2  # every episode succeeded
    assert mod.main(["--openness", "--bench", str(tmp_path / "none.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "no far time limit" in err[0] and "none.json" in err[1]
    import numpy as np

    # two dwellers' distances over 6 samples: both clear (> 0.2) at samples 1-2 and 4
    d = np.array([[0.1, 0.5], [0.3, 0.3], [0.25, 0.4], [0.3, 0.1], [0.5, 0.5], [0.0, 0.0]])
    assert mod.longest_open_s(d, 0.04, 0.2) == pytest.approx(0.08)
    assert mod.longest_open_s(d, 0.04, 0.6) == 0.0


@pytest.mark.slow
def test_reward_budget_runs(tmp_path, capsys):
    out = tmp_path / "rb.json"
    assert load_experiment("reward_budget").main(
        ["--floor", "--scene", "static", "--episodes", "1", "--json", str(out)]) == 0
    res = _json(out)
    assert res["policy"] == "floor" and len(res["episodes"]) == 1
    assert "| outcome | episodes |" in capsys.readouterr().out


# -- the shell drivers -----------------------------------------------------------------------


def _sh(name: str, *args: str, **env: str) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", str(EXPERIMENTS / name), *args], capture_output=True,
                          text=True, env={**os.environ, **env}, timeout=600)


@pytest.mark.parametrize("name", ["lstm_targeted.sh", "stage2_knobs.sh", "reflex_validation.sh",
                                  "where_needed_trained.sh"])
def test_a_driver_without_a_step_prints_its_usage(name):
    r = _sh(name)
    assert r.returncode == 2 and "usage:" in r.stderr


def test_stage2_knobs_checks_its_checkpoint_and_configs(tmp_path):
    r = _sh("stage2_knobs.sh", str(tmp_path))
    assert r.returncode == 2 and "not a resumable checkpoint" in r.stderr
    (tmp_path / "model.zip").write_bytes(b"")
    (tmp_path / "state.json").write_text('{"learning_steps": 400000, "seed": 0}')
    r = _sh("stage2_knobs.sh", str(tmp_path), "nope")
    assert r.returncode == 2 and "experiments/configs/local_s2_nope.toml" in r.stderr
    for name in ("alpha10", "alpha0", "gain1"):  # the driver's default experiments
        assert (EXPERIMENTS / "configs" / f"local_s2_{name}.toml").is_file()


@pytest.mark.slow
@pytest.mark.parametrize(("name", "exp"), [("lstm_targeted.sh", "lstm_targeted"),
                                           ("where_needed_trained.sh", "where_needed")])
def test_a_driver_evaluates_its_committed_models_on_one_episode(tmp_path, name, exp):
    if not (REPO / "models" / "experiments" / exp / "local_sac_image.npz").is_file():
        pytest.skip(f"models/experiments/{exp} is not in this checkout")
    r = _sh(name, "eval", OUT=str(tmp_path / "out"), EPISODES="1", SCENES="static")
    assert r.returncode == 0, r.stderr[-2000:]
    rows = sorted(p.name for p in (tmp_path / "out" / "eval").rglob("*.json"))
    assert rows and all("static" in n for n in rows)


def test_every_experiment_runs_as_a_script_from_anywhere(tmp_path):
    """``python experiments/X.py --help`` from another folder: no path tricks needed."""
    for path in sorted(EXPERIMENTS.glob("*.py")):
        r = subprocess.run([sys.executable, str(path), "--help"], capture_output=True,
                           text=True, cwd=tmp_path, timeout=120)
        assert r.returncode == 0 and "usage:" in r.stdout, (path.name, r.stderr[-1000:])
