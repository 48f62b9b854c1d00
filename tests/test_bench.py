"""The bench's cell cache: blocks of seeds, reused across cell sizes, keyed by code and models."""

from __future__ import annotations

import pytest
from armreflex.app import bench as bench_mod
from armreflex.app import bench_cells, bench_tables


@pytest.fixture()
def counted(monkeypatch):
    """Counts the episodes the bench actually evaluates (blocks of 2 seeds)."""
    monkeypatch.setattr(bench_cells, "BLOCK", 2)
    calls: list[tuple[int, int]] = []
    real = bench_cells.evaluate

    def evaluate(planner, scene, *, episodes, seed, **kw):
        calls.append((seed, episodes))
        return real(planner, scene, episodes=episodes, seed=seed, **kw)

    monkeypatch.setattr(bench_cells, "evaluate", evaluate)
    return calls


def test_a_longer_cell_reuses_a_shorter_ones_blocks(tmp_path, counted) -> None:
    short = bench_mod.Bench(2, 1000, 1, tmp_path).cell("apf", "static")
    assert counted == [(1000, 2)]
    long = bench_mod.Bench(3, 1000, 1, tmp_path).cell("apf", "static")
    assert counted == [(1000, 2), (1002, 1)]  # only the new seed ran
    assert [e["seed"] for e in long["per_episode"]] == [1000, 1001, 1002]
    assert long["per_episode"][:2] == short["per_episode"]
    assert long["aggregate"]["n_episodes"] == 3 and len(long["blocks"]) == 2
    # --fresh ignores the cache
    bench_mod.Bench(2, 1000, 1, tmp_path, fresh=True).cell("apf", "static")
    assert counted[-1] == (1000, 2)


def test_a_changed_model_file_is_measured_again(tmp_path, counted, monkeypatch) -> None:
    bench_mod.Bench(1, 1000, 1, tmp_path).cell("apf", "static")
    monkeypatch.setattr(bench_cells, "_fingerprint", lambda planner, scene, hz=None: "other")
    bench_mod.Bench(1, 1000, 1, tmp_path).cell("apf", "static")
    assert counted == [(1000, 1), (1000, 1)]


def test_an_edited_scene_is_measured_again_and_only_its_cells(tmp_path, counted) -> None:
    from armreflex.sim.scene import resolve_scene_path

    scene = tmp_path / "mine.toml"
    scene.write_text(resolve_scene_path("static").read_text())
    bench_mod.Bench(1, 1000, 1, tmp_path).cell("apf", str(scene))
    bench_mod.Bench(1, 1000, 1, tmp_path).cell("apf", "static")
    bench_mod.Bench(1, 1000, 1, tmp_path).cell("apf", str(scene))  # unchanged: reused
    assert len(counted) == 2
    scene.write_text(scene.read_text() + "\n# edited\n")
    bench_mod.Bench(1, 1000, 1, tmp_path).cell("apf", str(scene))
    bench_mod.Bench(1, 1000, 1, tmp_path).cell("apf", "static")  # another scene: reused
    assert len(counted) == 3


def test_headline_cells_are_the_floor_and_hrl_on_the_headline_scenes(tmp_path) -> None:
    b = bench_mod.Bench(20, 1000, 1, tmp_path, target_episodes=200)
    assert b.episodes_for("hrl", "warehouse") == b.episodes_for("apf", "cluttered") == 200
    assert b.episodes_for("ompl", "static") == b.episodes_for("hrl", "assembly") == 20
    # and the cells the targets compare HRL with
    assert b.episodes_for("sac-only", "cluttered") == 200
    assert b.episodes_for("sac-only", "narrow") == b.episodes_for("hrl", "narrow") == 200
    assert b.episodes_for("apf", "narrow") == 200
    assert b.episodes_for("hrl-nolstm", "dynamic-fast") == 200
    assert b.episodes_for("hrl-nolstm", "goal-blocked") == 200
    assert b.episodes_for("sac-only", "static") == b.episodes_for("hrl-nolstm", "dynamic") == 20


def test_prune_keeps_only_the_blocks_a_run_used(tmp_path, counted) -> None:
    bench_mod.Bench(2, 1000, 1, tmp_path).cell("apf", "static")  # blocks 1000+2
    b = bench_mod.Bench(1, 1000, 1, tmp_path)
    b.cell("apf", "static", episodes=1)  # a new block 1000+1
    assert b.prune() == 1
    assert len(list((tmp_path / "cells").glob("*.json"))) == 1


def test_a_retrained_actor_re_measures_hrl_but_not_the_floor(tmp_path, monkeypatch) -> None:
    """The floor reads only the interlock of its image: new actor weights keep its cells."""
    import dataclasses
    import shutil

    from armreflex.common.files import MODELS_ENV, models_dir
    from armreflex.hw_model.image import load_image

    for name in ("global_ppo.npz", "lstm.pt", "local_sac.npz", "local_sac_image.npz"):
        shutil.copy(models_dir() / name, tmp_path / name)
    monkeypatch.setenv(MODELS_ENV, str(tmp_path))
    before = {p: bench_mod._fingerprint(p, "static") for p in ("apf", "hrl")}
    shipped = load_image(tmp_path / "local_sac_image.npz")
    other = dataclasses.replace(shipped, biases=[b // 2 for b in shipped.biases])
    other.save(tmp_path / "local_sac_image.npz")
    (tmp_path / "local_sac.npz").write_bytes(b"another actor")
    after = {p: bench_mod._fingerprint(p, "static") for p in ("apf", "hrl")}
    assert after["apf"] == before["apf"]
    assert after["hrl"] != before["hrl"]


def test_targets_check_fixed_against_float_on_every_headline_scene(tmp_path, monkeypatch):
    """The float cells of the check are HRL's on each headline scene at the headline count."""
    asked: list[tuple[str, str, str, int | None]] = []

    def agg(self, planner, scene, backend="fixed", episodes=None):
        asked.append((planner, scene, backend, episodes))
        off = 0.02 if (backend, scene) == ("float", "cluttered") else 0.0  # 2 points apart
        return {"success_rate": 0.5 + off, "collision_moving_rate": 0.1, "n_episodes": 8,
                "success_rate_ci95": (0.4, 0.6), "path_length_m_mean_success": 1.0,
                "energy_j_mean_success": 1.0}

    monkeypatch.setattr(bench_mod.Bench, "agg", agg)
    b = bench_mod.Bench(2, 1000, 1, tmp_path, target_episodes=8)
    b.targets()
    floats = {s for p, s, backend, n in asked if backend == "float" and p == "hrl" and n == 8}
    assert floats == set(bench_mod.HEADLINE_SCENES)
    verdict = {c["check"].split(":")[0]: c["met"] for c in b.data["targets"]["checks"]
               if "float" in c["check"]}
    assert verdict["cluttered"] is False and verdict["static"] is True


def test_a_loss_to_a_baseline_says_whether_the_intervals_part() -> None:
    """The verdict names the baseline HRL loses to, with n, and whether it is within noise."""
    def cell(rate, ci, n):
        return {"success_rate": rate, "success_rate_ci95": ci, "n_episodes": n,
                "collision_moving_rate": 0.0}

    close = {"apf": cell(0.98, (0.95, 0.99), 200), "hrl": cell(0.995, (0.972, 0.999), 200),
             "ddpg": cell(1.0, (0.839, 1.0), 20)}
    text = bench_tables.verdict("dynamic", close)[0]
    assert "DDPG" in text and "**loses**" in text and "within the 95 % intervals" in text
    far = {**close, "hrl": cell(0.735, (0.67, 0.791), 200),
           "ddpg": cell(0.865, (0.811, 0.906), 200)}
    assert "outside the 95 % intervals" in bench_tables.verdict("dynamic-fast", far)[0]
    weaker = {**close, "ddpg": cell(0.9, (0.7, 0.97), 20)}
    assert "loses" not in bench_tables.verdict("static", weaker)[0]


def test_a_table_is_written_from_the_cells_the_bench_holds(tmp_path, counted) -> None:
    """The split keeps the report path: cells → a table → bench.md and bench.json."""
    import json

    b = bench_mod.Bench(1, 1000, 1, tmp_path / "rep")
    out = b.table_scene("static", methods=("apf",), title="Table 1 — static scene")
    assert out["apf"]["n_episodes"] == 1 and counted == [(1000, 1)]
    b.write(1.0)
    md = (tmp_path / "rep" / "bench.md").read_text()
    assert "### Table 1 — static scene" in md
    assert "| prior only (APF step as the action) | 1 |" in md
    data = json.loads((tmp_path / "rep" / "bench.json").read_text())
    assert data["scenes"]["static"]["apf"]["n_episodes"] == 1 and data["episodes"] == 1


def test_the_public_names_stay_importable_from_the_bench() -> None:
    """Other modules (the seeds table, the report commands) import these from app.bench."""
    for name in ("Bench", "FLOOR", "BLOCK", "METHODS", "HEADLINE_SCENES", "HEADLINE_METHODS",
                 "TARGET_COMPARISONS", "COUNTERS", "TABLES", "_fingerprint", "main"):
        assert hasattr(bench_mod, name), name
    assert issubclass(bench_mod.Bench, bench_cells.CellCache)
