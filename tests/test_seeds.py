"""The bench's training-seed table: seed discovery, per-seed models folders, the interval."""

from __future__ import annotations

import shutil

import pytest
from armreflex.app import bench as bench_mod
from armreflex.app import seeds
from armreflex.common.files import MODELS_ENV, models_dir

SHARED = ("global_ppo.npz", "lstm.pt", "local_sac.npz", "local_sac_image.npz")


@pytest.fixture()
def models(tmp_path, monkeypatch):
    """A models folder with the full HRL's files and a seed 1 (the SAC-only actor)."""
    folder = tmp_path / "models"
    (folder / "seeds").mkdir(parents=True)
    for name in SHARED:
        shutil.copy(models_dir() / name, folder / name)
    shutil.copy(models_dir() / "sac_only.npz", folder / "seeds" / "local_sac_seed1.npz")
    shutil.copy(models_dir() / "sac_only_image.npz",
                folder / "seeds" / "local_sac_seed1_image.npz")
    monkeypatch.setenv(MODELS_ENV, str(folder))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    return folder


def test_the_interval_is_students_t_over_the_seeds() -> None:
    mean, lo, hi = seeds.seed_interval([0.5, 0.6, 0.7])
    assert mean == pytest.approx(0.6)
    assert (lo, hi) == pytest.approx((0.6 - 4.303 * 0.1 / 3 ** 0.5, 0.6 + 4.303 * 0.1 / 3 ** 0.5))
    assert seeds.seed_interval([0.9]) == (0.9, None, None)
    assert seeds.seed_interval([1.0, 1.0]) == (1.0, 1.0, 1.0)


def test_seeds_are_found_and_each_gets_its_own_models_folder(models) -> None:
    assert seeds.seed_actors("hrl") == {0: models / "local_sac.npz",
                                        1: models / "seeds" / "local_sac_seed1.npz"}
    assert seeds.seed_actors("sac-only") == {}  # neither shipped nor trained here
    assert seeds.seed_models_dir("hrl", 0) == models.resolve()
    folder = seeds.seed_models_dir("hrl", 1)
    assert ((folder / "local_sac.npz").read_bytes()
            == (models / "seeds" / "local_sac_seed1.npz").read_bytes())
    assert ((folder / "local_sac_image.npz").read_bytes()
            == (models / "seeds" / "local_sac_seed1_image.npz").read_bytes())
    assert (folder / "global_ppo.npz").resolve() == (models / "global_ppo.npz").resolve()
    with pytest.raises(ValueError, match="training seed 2"):
        seeds.seed_models_dir("hrl", 2)
    (models / "seeds" / "local_sac_seed1_image.npz").unlink()
    with pytest.raises(ValueError, match=r"local_sac_seed1\.npz: no accelerator image"):
        seeds.seed_actors("hrl")


def test_the_table_evaluates_each_seed_with_its_own_actor(models, tmp_path) -> None:
    bench = bench_mod.Bench(1, 1000, 1, tmp_path / "out")
    out = seeds.table_seeds(bench, planners=("hrl", "sac-only"), scenes=("static",))
    assert "sac-only" not in out  # no actor in this models folder: no rows
    per_seed = out["hrl"]["static"]["per_seed"]
    assert sorted(per_seed) == [0, 1]
    assert len(bench.cells) == 3  # two seeds and the floor: the models folder is in the key
    blocks = {c["blocks"][0] for p, c in bench.cells.items() if p.startswith("hrl@")}
    assert len(blocks) == 2  # and in the cache key (the actor files differ)
    assert out["hrl"]["static"]["floor"]["n_episodes"] == 1
    table = bench.sections[-1]
    assert "| seed 0 | seed 1 |" in table and "| HRL-SAC-PPO | static |" in table
    assert bench.data["seeds"] is out
