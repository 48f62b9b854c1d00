"""``armreflex bench``: the paper's experiments on our simulator, with a floor and fair baselines.

Every cell runs seeded episodes with seeds ``seed … seed+N−1``, the same seeds
for every method, through :func:`armreflex.app.evaluate.evaluate` (dynamic
PyBullet physics, metrics from :mod:`armreflex.sim.metrics`). Every scene
table carries:

* the **prior-only floor** (``apf``: the HRL controller with the APF step as
  the action, same waypoints, stall rule and interlock), which every learned
  layer must beat;
* each **baseline at its documented best**: A*+APF with the shared Task
  (waypoint advance and stall rule) and swept repulsion gains, OMPL
  RRT-Connect, DDPG with the interlock;
* the learned rows (SAC only, the full HRL);
* 95 % Wilson intervals on every rate, collisions split into *arm moving*
  (the planner's fault, the headline safety figure) and *arm stopped, struck*,
  and the rest of the failures, *timed out* (neither reached nor collided);
* the spread over training seeds of the headline learned planners
  (:mod:`armreflex.app.seeds`).

The headline cells (the floor and the full HRL on static, dynamic, the three
hard scenes and warehouse, and the cells the targets compare HRL with:
:data:`TARGET_COMPARISONS`) run ``--target-episodes`` episodes (at least
``--episodes``), and so does HRL on the float backend on each headline scene, for the
fixed-against-float check; every other cell runs ``--episodes``. Cells are evaluated and
cached in blocks of :data:`BLOCK` consecutive seeds (``<out>/cells/``), keyed by
the code and models involved, so a longer run reuses a shorter one's episodes and
an interrupted bench resumes at its last block (``--prune`` deletes the blocks a
full run did not use). Results go under ``--out`` (default ``reports/``) as
``bench.md``, ``bench.json`` and PNG plots, embedded in the Markdown. Each
table prints the paper's figure beside ours where the paper has one; where
the learned layers lose, the report says so.

Evaluation is a measurement, not a race: no decision is held because of wall
time (the watchdog counts late decisions instead, outside ``--realtime``), so
the same command gives the same rows on a busy machine as on an idle one;
only the latency columns are timings of this machine.

The bench is three modules and this one: :mod:`armreflex.app.bench_cells` (the
cells and their cache, :class:`~armreflex.app.bench_cells.CellCache`),
:mod:`armreflex.app.bench_tables` (the Markdown and ``bench.json`` data of each
table) and :mod:`armreflex.app.bench_plots` (the figures). :class:`Bench` is the
cell cache with the report it collects.
"""

from __future__ import annotations

import argparse
import datetime
import time
from pathlib import Path
from typing import Any

from armreflex.app import bench_plots as plots
from armreflex.app import bench_tables as tables
from armreflex.app.bench_cells import (
    BLOCK,
    COUNTERS,
    GLOBAL_LAYER_SCENES,
    HEADLINE_METHODS,
    HEADLINE_SCENES,
    METHODS,
    PREDICTION_SCENES,
    PRIOR_IMAGE_FIELDS,
    TARGET_COMPARISONS,
    CellCache,
    _fingerprint,
    available,
)
from armreflex.app.bench_headroom import headroom_table
from armreflex.app.bench_rates import rate_table
from armreflex.app.bench_reflex import distill_table, loop_table
from armreflex.app.bench_tables import (
    ABLATIONS,
    BACKENDLESS,
    FLOOR,
    INDUSTRIAL_SCENES,
    LEARNED,
    LEARNED_BASELINES,
)
from armreflex.app.seeds import table_seeds
from armreflex.common.files import write_atomic, write_json

__all__ = [
    "ABLATIONS", "BACKENDLESS", "BLOCK", "COUNTERS", "FLOOR", "GLOBAL_LAYER_SCENES",
    "HARD_SCENES", "HEADLINE_METHODS", "HEADLINE_SCENES", "INDUSTRIAL_SCENES", "LEARNED",
    "LEARNED_BASELINES", "METHODS", "PREDICTION_SCENES", "PRIOR_IMAGE_FIELDS", "TABLES",
    "TARGET_COMPARISONS", "Bench", "_fingerprint", "main",
]

HARD_SCENES = ("dynamic-fast", "goal-blocked", "cluttered")
TABLES = ("static", "dynamic", "hard", "headroom", "rates", "distill", "loop", "latency",
          "ablation", "industrial", "welding", "prediction", "apf", "targets", "seeds")


class Bench(CellCache):
    """Runs the cells, caches each (method, scene, backend) result, and writes the report.

    Parameters
    ----------
    episodes, seed, workers : int
        Episodes per cell, first seed, processes.
    out : Path
        Output folder.
    target_episodes : int
        Episodes of every headline cell (:data:`HEADLINE_METHODS` on
        :data:`HEADLINE_SCENES`); at least ``episodes``.
    fresh : bool
        Ignore the cell cache.
    ray : str, optional
        Run the cells' episodes as Ray tasks (see :mod:`armreflex.common.distributed`).

    Attributes
    ----------
    sections : list of str
        The report's Markdown sections, in order (``bench.md``).
    data : dict
        The report's data by table (``bench.json``).
    """

    def __init__(self, episodes: int, seed: int, workers: int, out: Path,
                 target_episodes: int = 0, fresh: bool = False,
                 ray: str | None = None, decision_hz: int | None = None,
                 interlock: str | None = None) -> None:
        super().__init__(episodes, seed, workers, out, target_episodes, fresh, ray, decision_hz,
                         interlock)
        self.sections: list[str] = []
        self.data: dict[str, Any] = {"episodes": episodes, "seed": seed,
                                     "target_episodes": self.target_episodes}

    # -- tables ------------------------------------------------------------------

    def table_scene(self, scene: str, methods: tuple[str, ...] = METHODS,
                    title: str = "") -> dict[str, Any]:
        """One scene: every shipped method's success, collision classes, path, energy and
        counters."""
        md, out = tables.scene_table(self, scene, available(methods), title)
        self.sections.append(md)
        self.data.setdefault("scenes", {})[scene] = out
        return out

    def table_latency(self, methods: tuple[str, ...], backends: tuple[str, ...]) -> None:
        """Table 2: decision latency per method and per backend, plus the histogram."""
        md, out, hist = tables.latency_table(self, methods, backends)
        self.sections.append(md)
        self.data["table_latency"] = out
        plots.latency_histogram(self.out / "latency_hist.png", hist)

    def table_ablation(self, scenes: tuple[str, ...] = ("dynamic", "dynamic-fast")) -> None:
        """Table 3: the full system vs its ablations and the floor, per dynamic scene."""
        sections, out = tables.ablation_table(self, scenes)
        self.sections += sections
        self.data["table_ablation"] = out

    def apf(self) -> None:
        """Safe distance with and without the potential field's repulsion (dynamic scene)."""
        md, self.data["apf"] = tables.apf_table(self)
        self.sections.append(md)

    def headroom(self) -> None:
        """The MPC teacher and its oracle on the hard scenes, the oracle's failures classified."""
        md, self.data["headroom"] = headroom_table(self, HARD_SCENES, PREDICTION_SCENES)
        self.sections.append(md)

    def rates(self) -> None:
        """The loop at 25, 50 and 100 Hz, with the fixed radii and with SSM."""
        md, self.data["rates"] = rate_table(self)
        self.sections.append(md)

    def distill(self) -> None:
        """The distilled student against its teacher, the oracle and the floor (issue 33)."""
        md, self.data["distill"] = distill_table(self)
        self.sections.append(md)

    def loop(self) -> None:
        """The student at 100 Hz with SSM against itself at 25 Hz and the MPC (issue 34)."""
        md, self.data["loop"] = loop_table(self)
        self.sections.append(md)

    def targets(self) -> None:
        """The learning issue's targets: the learned rows against the floor, fixed vs float."""
        md, self.data["targets"] = tables.targets_table(self)
        self.sections.append(md)

    def table_industrial(self, methods: tuple[str, ...] = METHODS) -> None:
        """Table 4: the three industrial scenes, with the paper's marks beside ours."""
        md, self.data["table_industrial"] = tables.industrial_table(self, available(methods))
        self.sections.append(md)

    def welding(self) -> None:
        """The welding cell: success, path length ± std, max joint acceleration, heat map."""
        md, self.data["welding"] = tables.welding_table(self)
        self.sections.append(md)
        plots.welding_heatmap(self.out / "welding_heatmap.png", self.seed, min(self.episodes, 10))

    def prediction(self) -> None:
        """LSTM vs constant-velocity prediction error: held-out trajectories, the scenes' own."""
        # deferred: torch (the LSTM) and the training package, for this table only
        from armreflex.sw.predictor import LSTMPredictor
        from armreflex.training.lstm import evaluate_heldout, evaluate_scenes, load_config

        lstm_model = LSTMPredictor.load()
        res = evaluate_heldout(lstm_model, load_config().data)
        scenes = evaluate_scenes(lstm_model)
        self.sections.append(tables.prediction_table(res, scenes))
        self.data["prediction"] = res
        self.data["prediction_scenes"] = scenes

    # -- plots and output --------------------------------------------------------------

    def trajectories(self, seed: int,
                     methods: tuple[str, ...] = plots.TRAJECTORY_METHODS) -> None:
        """3-D trajectories of several planners on the same dynamic-scene episode."""
        self.sections.append(plots.trajectory_plots(self.out, seed, methods))

    def write(self, wall_s: float) -> None:
        """Write bench.md and bench.json atomically."""
        cells_s = sum(float(c.get("wall_time_s", 0.0)) for c in self.cells.values())
        head = tables.report_head(self, len(self.cells), cells_s, wall_s)
        md = "\n".join(head + self.sections) + "\n"
        self.out.mkdir(parents=True, exist_ok=True)
        write_atomic(self.out / "bench.md", md)
        self.data["wall_time_s"] = round(wall_s, 1)
        self.data["date"] = datetime.date.today().isoformat()  # the run's, for the reports
        write_json(self.out / "bench.json", self.data)


def _check_args(args: argparse.Namespace) -> set[str]:
    """The tables ``--only`` asks for (all without it); ValueError on a bad combination."""
    only = set(TABLES if not args.only else args.only.split(","))
    unknown = only - set(TABLES)
    if unknown:
        raise ValueError(f"--only: unknown table(s) {sorted(unknown)}; choose from {TABLES}")
    if getattr(args, "prune", False) and args.only:
        raise ValueError("--prune: needs every table (no --only), since it deletes the cached "
                         "blocks this run did not use")
    return only


def run_tables(bench: Bench, only: set[str], seed: int) -> None:
    """Fill ``bench``'s report with the tables of ``only``, in the report's order."""
    if "static" in only:
        bench.table_scene("static", title="Table 1 — static scene")
    if "dynamic" in only:
        bench.table_scene("dynamic", title="Dynamic scene")
        bench.trajectories(seed)
    if "hard" in only:
        for scene in HARD_SCENES:
            bench.table_scene(scene, title=f"Hard scene: {scene}")
    if "headroom" in only:
        bench.headroom()
    if "rates" in only:
        bench.rates()
    if "distill" in only:
        bench.distill()
    if "loop" in only:
        bench.loop()
    if "latency" in only:
        bench.table_latency(("apf", "astar-apf", "ompl", "ddpg", "hrl"), ("fixed", "float"))
    if "ablation" in only:
        bench.table_ablation()
    if "industrial" in only:
        bench.table_industrial()
    if "welding" in only:
        bench.welding()
    if "prediction" in only:
        bench.prediction()
    if "apf" in only:
        bench.apf()
    if "targets" in only:
        bench.targets()
    if "seeds" in only:
        table_seeds(bench)


def main(args: argparse.Namespace) -> int:
    """Entry point of ``armreflex bench``."""
    only = _check_args(args)
    bench = Bench(args.episodes, args.seed, args.workers, Path(args.out),
                  target_episodes=args.target_episodes, fresh=args.fresh,
                  ray=getattr(args, "ray", None),
                  decision_hz=getattr(args, "decision_hz", None),
                  interlock=getattr(args, "interlock", None))
    t0 = time.perf_counter()
    run_tables(bench, only, args.seed)
    bench.write(time.perf_counter() - t0)
    if getattr(args, "prune", False):
        print(f"removed {bench.prune()} cached blocks this run did not use")
    print(f"wrote {bench.out / 'bench.md'} and {bench.out / 'bench.json'}")
    return 0
