"""Training-seed spread of the headline learned planners, for ``armreflex bench``.

Seed 0 of a learned planner is its shipped actor (``models/<stem>.npz``); seed
``K`` ≥ 1 is ``models/seeds/<stem>_seed<K>.npz`` with its accelerator image
``<stem>_seed<K>_image.npz`` (``scripts/train_all.sh`` trains and ships them,
``scripts/quantize_all.sh`` quantises them). Each seed is evaluated through a
models folder that is the shipped one with that actor and image in its place
(symbolic links under the user cache), exported as ``$ARMREFLEX_MODELS``: the
bench's cells, their cache keys (which hash the model files) and its worker
processes then treat a seed like any other model.

The interval across seeds is Student's t on the per-seed rates (k seeds, k − 1
degrees of freedom): it holds the spread between training runs and each
run's evaluation noise at the table's episode count.
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from armreflex.app.bench_tables import FLOOR
from armreflex.app.evaluate import models_override
from armreflex.app.paper import LABELS
from armreflex.common.files import cache_dir, models_dir
from armreflex.sw.controller import SPECS

if TYPE_CHECKING:
    from armreflex.app.bench import Bench

logger = logging.getLogger(__name__)

SEED_PLANNERS = ("hrl", "sac-only")
"""The headline learned planners trained with several seeds."""
SEED_SCENES = ("dynamic", "dynamic-fast", "goal-blocked", "cluttered", "warehouse")
"""Scenes of the seed table (static is at 100 % for every seed and the floor)."""
SEED_EPISODES = 60
"""Episodes per seed and scene (capped at the bench's headline count); three of the
headline cells' 20-seed blocks, so seed 0 reuses them."""
T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262)
"""Student's t 0.975 quantile for 1 … 9 degrees of freedom."""
SEEDS_FOLDER = "seeds"


def seed_actors(planner: str, models: Path | None = None) -> dict[int, Path]:
    """The actors of ``planner`` by training seed: 0 is the shipped one.

    Parameters
    ----------
    planner : str
        A learned planner of :data:`armreflex.sw.controller.SPECS`.
    models : Path, optional
        The models folder (default :func:`models_dir`).

    Returns
    -------
    dict
        ``{seed: actor .npz}``, sorted by seed; only seeds whose actor exists.

    Raises
    ------
    ValueError
        A seed's actor without its accelerator image.
    """
    models = models_dir(models)
    spec = SPECS[planner]
    stem = Path(spec.actor).stem
    found = {0: models / spec.actor} if (models / spec.actor).is_file() else {}
    pattern = re.compile(rf"{re.escape(stem)}_seed(\d+)\.npz")
    for path in sorted((models / SEEDS_FOLDER).glob(f"{stem}_seed*.npz")):
        m = pattern.fullmatch(path.name)
        if m is None:
            continue
        image = path.with_name(f"{path.stem}_image.npz")
        if not image.is_file():
            raise ValueError(f"{path}: no accelerator image {image.name}; run "
                             "scripts/quantize_all.sh")
        found[int(m.group(1))] = path
    return dict(sorted(found.items()))


def seed_models_dir(planner: str, seed: int, models: Path | None = None) -> Path:
    """A models folder that is ``models`` with seed ``seed``'s actor and image for ``planner``.

    Seed 0 is ``models`` itself. Otherwise the folder (under the user cache) holds
    a link to each of the shipped files, the planner's actor and image linked
    to the seed's instead.
    """
    models = models_dir(models).resolve()
    if seed == 0:
        return models
    actor = seed_actors(planner, models).get(seed)
    if actor is None:
        raise ValueError(f"{planner}: no actor for training seed {seed} under "
                         f"{models / SEEDS_FOLDER}")
    spec = SPECS[planner]
    folder = cache_dir("seed_models", f"{Path(spec.actor).stem}_seed{seed}")
    for old in folder.iterdir():
        old.unlink()
    links = {p.name: p for p in models.iterdir() if p.is_file()}
    links[spec.actor] = actor
    links[spec.image] = actor.with_name(f"{actor.stem}_image.npz")
    for name, target in links.items():
        (folder / name).symlink_to(target.resolve())
    return folder


def seed_interval(values: Sequence[float]) -> tuple[float, float | None, float | None]:
    """Mean of per-seed rates and its 95 % Student-t interval (None with one seed)."""
    k = len(values)
    if k == 0:
        raise ValueError("seed_interval: no values")
    mean = sum(values) / k
    if k < 2:
        return mean, None, None
    sd = math.sqrt(sum((v - mean) ** 2 for v in values) / (k - 1))
    t = T975[k - 2] if k - 2 < len(T975) else 1.96
    half = t * sd / math.sqrt(k)
    return mean, max(0.0, mean - half), min(1.0, mean + half)


def _mean_ci(values: Sequence[float]) -> str:
    mean, lo, hi = seed_interval(values)
    if lo is None or hi is None:
        return f"{100 * mean:.1f} % (one seed)"
    return f"{100 * mean:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]"


def table_seeds(bench: Bench, planners: Sequence[str] = SEED_PLANNERS,
                scenes: Sequence[str] = SEED_SCENES) -> dict[str, Any]:
    """The seed table: each seed's success / collisions, their mean and interval, the floor's.

    Parameters
    ----------
    bench : Bench
        The bench whose cells (and cache) evaluate each seed.
    planners, scenes : sequence of str
        Rows of the table.

    Returns
    -------
    dict
        ``{planner: {scene: {"per_seed": {seed: aggregate}, "success": [mean, lo, hi],
        "collision_moving": [mean, lo, hi], "floor": aggregate}}}`` (the floor on the same
        seeds), also stored as ``bench.data["seeds"]``.
    """
    n = min(bench.target_episodes, SEED_EPISODES)
    actors = {p: seed_actors(p) for p in planners}
    seeds = sorted({s for a in actors.values() for s in a})
    rows = [
        f"### Training seeds ({n} episodes per seed and scene, seeds from {bench.seed})", "",
        "Each seed: success / collisions with the arm moving (fixed backend). Seed 0 is the "
        "shipped model of the other tables; seed K is the same training run with `--seed K` "
        "(`models/seeds/`, `scripts/train_all.sh`). Mean over seeds with the 95 % Student-t "
        "interval across them (it holds the run-to-run spread and each seed's evaluation "
        f"noise at n = {n}).", "",
        "| planner | scene | " + " | ".join(f"seed {s}" for s in seeds)
        + " | success, mean [95 % CI] | collisions, mean [95 % CI] | prior only, same seeds |",
        "|---|---|" + "---|" * len(seeds) + "---|---|---|",
    ]
    out: dict[str, Any] = {}
    for planner in planners:
        if not actors[planner]:
            logger.info("seed table: no actor of %s under %s", planner, models_dir())
            continue
        for scene in scenes:
            per_seed: dict[int, dict[str, Any]] = {}
            for seed in actors[planner]:
                with models_override(seed_models_dir(planner, seed)):
                    per_seed[seed] = bench.agg(planner, scene, episodes=n)
            cells = [f"{100 * per_seed[s]['success_rate']:.1f} / "
                     f"{100 * per_seed[s]['collision_moving_rate']:.1f} %"
                     if s in per_seed else "not trained" for s in seeds]
            succ = [a["success_rate"] for a in per_seed.values()]
            coll = [a["collision_moving_rate"] for a in per_seed.values()]
            floor = bench.agg(FLOOR, scene, episodes=n)
            rows.append(f"| {LABELS[planner]} | {scene} | " + " | ".join(cells)
                        + f" | {_mean_ci(succ)} | {_mean_ci(coll)} | "
                        f"{100 * floor['success_rate']:.1f} / "
                        f"{100 * floor['collision_moving_rate']:.1f} % |")
            out.setdefault(planner, {})[scene] = {
                "per_seed": per_seed, "success": list(seed_interval(succ)),
                "collision_moving": list(seed_interval(coll)), "floor": floor}
    rows.append("")
    bench.sections.append("\n".join(rows))
    bench.data["seeds"] = out
    return out
