"""The bench's cells and their cache: which cells run how many episodes, and blocks of seeds.

A *cell* is one planner on one scene with one backend, evaluated on seeds
``seed … seed+N−1`` through :func:`armreflex.app.evaluate.evaluate`. The
headline cells (:data:`HEADLINE_METHODS` on :data:`HEADLINE_SCENES`, and
:data:`TARGET_COMPARISONS`) run the ``target_episodes``, every other cell
``episodes``. :class:`CellCache` evaluates a cell in blocks of :data:`BLOCK`
consecutive seeds and caches each block as ``<out>/cells/<hash>.json``, keyed
by planner, scene, backend, its seeds and :func:`_fingerprint` (the code, the
scene file and the model files involved), so a longer run reuses a shorter
one's episodes, an interrupted bench resumes at its last block, and a
retrained model or an edited scene is re-measured.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from armreflex.app.evaluate import episode_metrics, evaluate
from armreflex.common.files import models_dir, write_json
from armreflex.hw_model.image import load_image
from armreflex.sim.metrics import aggregate
from armreflex.sim.scene import resolve_scene_path
from armreflex.sw.controller import GLOBAL_POLICY, SPECS
from armreflex.sw.mpc_config import CONFIG_FILE as MPC_CONFIG

MPC_METHODS = ("mpc-cv", "mpc", "mpc-oracle")
"""The sampling MPC (:mod:`armreflex.sw.mpc`): constant-velocity and LSTM prediction, then
the privileged true-future oracle, a measuring instrument (never a baseline to beat)."""
PRIVILEGED = ("mpc-oracle",)
"""Rows that see what no robot could (the obstacles' true future): the headroom, left out
of every "best planner" comparison."""
REFLEX_METHODS = ("reflex", "reflex-oracle", "reflex-nolstm", "reflex-goal")
"""The distilled students: the shipped one and its ablations (issue 33), each in the tables
where its model is shipped (:func:`shipped`)."""
METHODS = ("apf", "astar-apf", "ompl", "ddpg", "sac-only", "hrl", *MPC_METHODS, *REFLEX_METHODS)
"""Rows of every scene table: the floor, the baselines, the learned planners, then the MPC
teacher and its oracle."""
HEADLINE_SCENES = ("static", "dynamic", "dynamic-fast", "goal-blocked", "cluttered",
                   "warehouse")
HEADLINE_METHODS = ("apf", "hrl")
"""The rows of the headline cells: the prior-only floor and the full HRL."""
GLOBAL_LAYER_SCENES = ("cluttered", "warehouse", "narrow")
"""Scenes where the global layer must earn its place: HRL beats SAC only there."""
PREDICTION_SCENES = ("dynamic-fast", "goal-blocked")
"""Scenes where the LSTM must earn its place: full HRL beats the no-LSTM variant there."""
TARGET_COMPARISONS = (*(("sac-only", sc) for sc in GLOBAL_LAYER_SCENES), ("hrl", "narrow"),
                      ("apf", "narrow"), ("sac-only", "dynamic-fast"),
                      *(("hrl-nolstm", sc) for sc in PREDICTION_SCENES),
                      *(("ddpg", sc) for sc in ("dynamic-fast", "goal-blocked", "cluttered",
                                                "warehouse")),
                      *((m, sc) for m in MPC_METHODS for sc in HEADLINE_SCENES),
                      ("mpc", "narrow"), ("mpc-oracle", "narrow"),
                      *(("reflex", sc) for sc in (*HEADLINE_SCENES, "narrow")),
                      *((m, sc) for m in REFLEX_METHODS[1:]
                        for sc in (*PREDICTION_SCENES, "cluttered")))
"""Cells the targets compare HRL with (it beats SAC only where the global layer should
count, the no-LSTM variant where prediction should), HRL's own and the floor's cells where
that scene is not a headline one, SAC only on dynamic-fast (where a 20-episode cell put
it far above HRL), and DDPG, the end-to-end baseline that scores highest on the validation
seeds, on the hard scenes and warehouse: headline counts too; and the three MPC planners
on every headline scene (the teacher, its constant-velocity twin, and the oracle whose
success is each scene's headroom), the teacher and the oracle on narrow too; the distilled
student (``reflex``) on every headline scene and narrow, and its ablations on the three
hard scenes (issue 33's targets)."""
BLOCK = 20
"""Consecutive seeds per cached block of a cell."""
COUNTERS = (("late_decisions", "late"), ("holds", "holds"), ("interlock_stops", "stops"),
            ("replans", "replans"), ("goal_handovers", "handovers"))
"""Per-episode counters summed in the tables (key in the row, column label)."""
PRIOR_IMAGE_FIELDS = ("obs_layout_version", "n_spheres", "n_obstacles", "pos_frac", "stop_sq",
                      "slow_sq", "slow_factor", "action_max_rad")
"""What the prior-only floor reads of its image (:class:`armreflex.sw.prior.PriorBackend`:
the interlock, its slots and the slow gate; the actor's weights are unused)."""


def shipped(planner: str, models: Path | None = None) -> bool:
    """False for a learned planner whose actor is not in ``models`` (default: the models
    folder): an ablation not trained yet has no row. The MPC and the baselines: True."""
    spec = SPECS.get(planner)
    return spec is None or (models_dir(models) / spec.actor).is_file()


def available(methods: tuple[str, ...]) -> tuple[str, ...]:
    """The ``methods`` that are :func:`shipped`, in order."""
    return tuple(m for m in methods if shipped(m))


class CellCache:
    """Evaluates cells in cached blocks of seeds (see the module docstring).

    Parameters
    ----------
    episodes, seed, workers : int
        Episodes per cell, first seed, processes.
    out : Path
        Output folder; the blocks go to ``<out>/cells/``.
    target_episodes : int
        Episodes of every headline cell; at least ``episodes``.
    fresh : bool
        Ignore the cached blocks (and overwrite them).
    ray : str, optional
        Run the cells' episodes as Ray tasks (see :mod:`armreflex.common.distributed`).
    decision_hz : int, optional
        The loop's decision rate (``--decision-hz``; default: each scene's, else 25 Hz);
        a rate other than 25 Hz is part of the cache keys.
    interlock : {"image", "radii", "ssm"}, optional
        The interlock every planner's image runs under (``--interlock``; default: its
        own); one other than the image's own is part of the cache keys.

    Attributes
    ----------
    cells : dict
        The cells this run asked for, by a key of planner, scene, backend, episodes,
        seed and models folder.
    used : set of Path
        The block files this run read or wrote (:meth:`prune` keeps only those).
    """

    def __init__(self, episodes: int, seed: int, workers: int, out: Path,
                 target_episodes: int = 0, fresh: bool = False,
                 ray: str | None = None, decision_hz: int | None = None,
                 interlock: str | None = None) -> None:
        self.episodes, self.seed, self.workers, self.out = episodes, seed, workers, out
        self.ray = ray
        self.decision_hz = decision_hz
        self.interlock = interlock
        # 25 Hz and the image's own interlock keep the keys of the cells cached before the
        # rate and the interlock were settings
        self._rate_key = "" if decision_hz in (None, 25) else f"@{decision_hz}Hz"
        if interlock not in (None, "image"):
            self._rate_key += f"/interlock={interlock}"
        self.target_episodes = max(target_episodes, episodes)
        self.fresh = fresh
        self.cells: dict[str, dict[str, Any]] = {}
        self.used: set[Path] = set()

    def episodes_for(self, planner: str, scene: str) -> int:
        """Episodes of the cell ``planner`` × ``scene``: the headline count for headline cells."""
        headline = ((planner in HEADLINE_METHODS and scene in HEADLINE_SCENES)
                    or (planner, scene) in TARGET_COMPARISONS)
        return self.target_episodes if headline else self.episodes

    def cell(self, planner: str, scene: str, backend: str = "fixed",
             episodes: int | None = None) -> dict[str, Any]:
        """Evaluate one cell, or reuse it from this run or the cell cache.

        The cell's seeds are evaluated in blocks of :data:`BLOCK`; each block is
        cached (``<out>/cells/``) under a key of planner, scene, backend, its
        seeds and the SHA-256 of the code, the scene file and the model files
        involved, so a longer run reuses a shorter one's episodes, an
        interrupted bench resumes, and a retrained model or an edited scene is
        re-measured.

        Returns
        -------
        dict
            ``planner``, ``scene``, ``backend``, ``realtime``, ``sensor``,
            ``episodes``, ``seed``, ``wall_time_s``, ``aggregate``
            (:func:`armreflex.sim.metrics.aggregate`), ``blocks`` (their cache
            keys) and ``per_episode`` (the rows, in seed order).
        """
        n = episodes or self.episodes_for(planner, scene)
        key = f"{planner}@{scene}/{backend}/{n}/{self.seed}/{models_dir()}{self._rate_key}"
        if key in self.cells:
            return self.cells[key]
        fp = _fingerprint(planner, scene, self.decision_hz)
        blocks = [self._block(planner, scene, backend, start,
                              min(BLOCK, self.seed + n - start), fp)
                  for start in range(self.seed, self.seed + n, BLOCK)]
        rows = [e for b in blocks for e in b["per_episode"]]
        res = {**{k: blocks[0][k] for k in ("planner", "scene", "backend", "realtime",
                                            "sensor")},
               "episodes": n, "seed": self.seed,
               "wall_time_s": round(sum(float(b["wall_time_s"]) for b in blocks), 2),
               "aggregate": aggregate([episode_metrics(e) for e in rows]),
               "blocks": [b["cell_key"] for b in blocks], "per_episode": rows}
        self.cells[key] = res
        return res

    def _block(self, planner: str, scene: str, backend: str, start: int, n: int,
               fp: str) -> dict[str, Any]:
        """Seeds ``start … start+n−1`` of a cell, from the cache or evaluated and cached."""
        key = f"{planner}@{scene}/{backend}/{start}+{n}/{fp}{self._rate_key}"
        path = self.out / "cells" / (hashlib.sha256(key.encode()).hexdigest()[:20] + ".json")
        self.used.add(path)
        if path.is_file() and not self.fresh:
            return json.loads(path.read_text())
        res = evaluate(planner, scene, episodes=n, seed=start, backend=backend,
                       workers=self.workers, progress=True, ray_address=self.ray,
                       decision_hz=self.decision_hz, interlock=self.interlock)
        res["cell_key"] = key
        write_json(path, res)
        return res

    def agg(self, planner: str, scene: str, backend: str = "fixed",
            episodes: int | None = None) -> dict[str, Any]:
        """A cell's aggregate, plus the per-episode counters summed over its episodes.

        Each counter of :data:`COUNTERS` gives ``<key>_total`` (None where no row has it).
        """
        res = self.cell(planner, scene, backend, episodes)
        out = dict(aggregate([episode_metrics(e) for e in res["per_episode"]]))
        for key, _ in COUNTERS:
            vals = [e[key] for e in res["per_episode"] if key in e]
            out[f"{key}_total"] = int(sum(vals)) if vals else None
        return out

    def prune(self) -> int:
        """Delete the cached blocks this run did not use (old code or models); their count."""
        stale = [p for p in (self.out / "cells").glob("*.json") if p not in self.used]
        for p in stale:
            p.unlink()
        return len(stale)


def _fingerprint(planner: str, scene: str, decision_hz: int | None = None) -> str:
    """SHA-256 over the packages' source, the scene's TOML and the model files a planner uses.

    Only the cell's own scene file counts, so editing one scene re-measures
    that scene's cells and no other. At a ``decision_hz`` other than 25 Hz a learned
    planner's files are those of its model for that rate, where one is shipped
    (:meth:`armreflex.sw.controller.PlannerSpec.at_rate`).
    """
    h = hashlib.sha256()
    root = Path(__file__).resolve().parent.parent
    files = []
    for package in ("common", "hw_model", "sim", "sw"):
        files += sorted((root / package).rglob("*.py"))
    for f in files:
        h.update(f.read_bytes())
    h.update(resolve_scene_path(scene).read_bytes())
    spec = SPECS.get(planner)
    if spec is not None and decision_hz is not None:
        spec = spec.at_rate(decision_hz)
    if planner in MPC_METHODS:  # its settings, its prediction and waypoints, the floor's gate
        h.update(MPC_CONFIG.read_bytes())
        for name in (GLOBAL_POLICY, "lstm.pt"):
            f = models_dir() / name
            h.update(f.read_bytes() if f.is_file() else b"missing")
        h.update(_prior_image_key(models_dir() / SPECS["apf"].image))
    elif spec is not None:
        prior_only = bool(spec.prior_only and spec.actor)
        names = [GLOBAL_POLICY, "lstm.pt"]
        names += [spec.actor, spec.image] if spec.actor and not prior_only else []
        for name in names:
            f = models_dir() / name
            h.update(f.read_bytes() if f.is_file() else b"missing")
        if prior_only:
            h.update(_prior_image_key(models_dir() / spec.image))
    return h.hexdigest()[:16]


def _prior_image_key(path: Path) -> bytes:
    """The image fields the floor uses, as bytes: retraining the actor keeps its cells."""
    if not path.is_file():
        return b"missing"
    image = load_image(path)
    return repr([(f, getattr(image, f)) for f in PRIOR_IMAGE_FIELDS]).encode()
