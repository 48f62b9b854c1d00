"""Bad input to the CLI gives one ``error:`` line and a non-zero exit, never a traceback."""

from __future__ import annotations

import json

import pytest
from armreflex.app.cli import main


def _run(capsys, argv):
    with pytest.raises(SystemExit) as exc:
        raise SystemExit(main(argv))
    out, err = capsys.readouterr()
    return exc.value.code, out, err


def test_scenes_lists_every_shipped_scene(capsys):
    code, out, _ = _run(capsys, ["scenes"])
    assert code == 0
    for name in ("static", "dynamic", "assembly", "warehouse", "narrow", "welding"):
        assert name in out


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["eval", "--planner", "astar-apf", "--scene", "no_such_scene", "--episodes", "1"],
         "no_such_scene"),
        (["eval", "--planner", "hrl", "--scene", "dynamic", "--episodes", "1",
          "--backend", "fixed"], ""),
    ],
)
def test_eval_errors_are_one_line(capsys, tmp_path, monkeypatch, argv, needle):
    monkeypatch.chdir(tmp_path)  # no models/ here: learned planners must say so cleanly
    code, _, err = _run(capsys, argv)
    assert code == 2
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith("pybullet build")]
    assert len(lines) == 1 and lines[0].startswith("error: ")
    assert needle in lines[0]
    assert "Traceback" not in err


def test_malformed_scene_toml_is_refused(capsys, tmp_path):
    bad = tmp_path / "broken.toml"
    bad.write_text("name = 'broken'\n[[static_obstacles\n")
    code, _, err = _run(capsys, ["eval", "--planner", "astar-apf", "--scene", str(bad),
                                 "--episodes", "1"])
    assert code == 2 and "broken.toml" in err and "Traceback" not in err


def test_negative_episode_count_is_refused(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["eval", "--planner", "astar-apf", "--scene", "static", "--episodes", "-3"])
    assert exc.value.code == 2
    assert "negative" in capsys.readouterr().err


def test_eval_writes_json(capsys, tmp_path):
    out = tmp_path / "res.json"
    code, stdout, _ = _run(capsys, ["eval", "--planner", "astar-apf", "--scene", "static",
                                    "--episodes", "1", "--seed", "2", "--json", str(out),
                                    "--quiet"])
    assert code == 0 and "astar-apf" in stdout
    data = json.loads(out.read_text())
    assert data["episodes"] == 1 and data["scene"] == "static"
    assert 0.0 <= data["aggregate"]["success_rate"] <= 1.0
    assert data["per_episode"][0]["n_decisions"] > 0
    assert data["per_episode"][0]["seed"] == 2
