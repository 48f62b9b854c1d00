"""Per-episode rows of bench cells and of ``armreflex eval --json`` files.

A *bench cell* is named ``PLANNER@SCENE[/BACKEND]`` (backend ``fixed`` unless given).
Its rows come from the bench's own API, :meth:`armreflex.app.bench.Bench.cell`, with
the parameters of the bench run that wrote ``bench.json`` (its first seed, its episode
counts), so the cell is the one that run measured and the bench's cache answers it.
Only cells that run measured are asked for: ``bench.json`` lists them (the scene,
industrial and ablation tables, the target comparisons, HRL on the float backend).
A cell whose cache no longer matches the code or the models is re-measured by the
bench, as ``armreflex bench`` itself would.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from armreflex.app.report.bench_file import BenchFile, ReportError
from armreflex.common.files import read_json

logger = logging.getLogger(__name__)

BACKENDS = ("fixed", "float", "rtl")
DEFAULT_BENCH = Path("reports/bench.json")
"""The bench file the report commands read unless ``--bench`` names another."""

EVAL_SUFFIXES = (".json", ".json.gz")
"""How an eval JSON file's name ends (``.json.gz``: compressed, as reports/learning keeps them)."""

Rows = dict[int, dict[str, Any]]
"""``{seed: per-episode row}``."""


def by_seed(episodes: list[dict[str, Any]]) -> Rows:
    """Per-episode rows (a cell's or an eval's ``per_episode``) keyed by their seed."""
    return {int(e["seed"]): e for e in episodes}


@dataclass(frozen=True)
class CellName:
    """One bench cell: a planner on a scene with a backend."""

    planner: str
    scene: str
    backend: str = "fixed"

    @classmethod
    def parse(cls, text: str, scene: str | None = None) -> CellName:
        """``PLANNER@SCENE[/BACKEND]``, or ``PLANNER[/BACKEND]`` with ``scene`` given apart."""
        planner, at, rest = text.partition("@")
        name, _, backend = (rest if at else planner).partition("/")
        if not at:
            planner = name
            name = scene or ""
        if not planner or not name:
            raise ReportError(f"{text!r}: give an eval JSON file or a bench cell "
                              "PLANNER@SCENE[/BACKEND] (or PLANNER with --scene)")
        backend = backend or "fixed"
        if backend not in BACKENDS:
            raise ReportError(f"{text!r}: unknown backend {backend!r}; choose from {BACKENDS}")
        return cls(planner, name, backend)

    def __str__(self) -> str:
        return f"{self.planner}@{self.scene}" + ("" if self.backend == "fixed"
                                                 else f"/{self.backend}")


class BenchCells:
    """The cells of one bench run, their rows read through the bench's own API.

    Parameters
    ----------
    bench_file : BenchFile
        The run's ``bench.json``; its folder is the bench's output folder (``cells/``).
    workers : int
        Worker processes, should the bench have to re-measure a cell.
    bench : object, optional
        Stands in for :class:`armreflex.app.bench.Bench` (tests): ``cell(planner,
        scene, backend, episodes)`` and ``episodes_for(planner, scene)``.
    """

    def __init__(self, bench_file: BenchFile, *, workers: int = 1, bench: Any = None) -> None:
        self.file = bench_file
        self.workers = workers
        self._bench = bench
        self._cells = bench_file.cells()

    def bench(self) -> Any:
        """The :class:`~armreflex.app.bench.Bench` of this run's parameters (made once)."""
        if self._bench is None:
            # deferred: the bench loads the simulator (PyBullet) and the planners, which
            # `report results` and `report validation` never need
            from armreflex.app.bench import Bench

            f = self.file
            self._bench = Bench(f.episodes, f.seed, self.workers, f.path.parent,
                                target_episodes=f.target_episodes)
        return self._bench

    def planners(self) -> list[str]:
        """Every planner with a fixed-backend cell in ``bench.json``."""
        return sorted({p for rows in self._cells.values() for p in rows})

    def episodes(self, cell: CellName) -> int | None:
        """Episodes of ``cell`` as the bench run measured it, or None when it did not."""
        f = self.file
        if cell.backend == "fixed":
            agg = self._cells.get(cell.scene, {}).get(cell.planner)
            if agg is not None:
                return int(agg["n_episodes"])
            if cell.planner not in self.planners() or cell.scene not in self._scenes():
                return None
            n = int(self.bench().episodes_for(cell.planner, cell.scene))
            return n if n > f.episodes else None  # a target comparison: run at the headline n
        if cell.backend == "float":
            if (cell.planner == "hrl"
                    and f"{cell.scene}/fixed_minus_float_pp" in (f.data.get("targets") or {})):
                return f.target_episodes
            if cell.scene == "dynamic" and f"{cell.planner}/float" in (
                    f.data.get("table_latency") or {}):
                return f.episodes
        return None

    def _scenes(self) -> set[str]:
        return set(self._cells) | set(self.file.data.get("targets") or {})

    def rows(self, cell: CellName) -> Rows:
        """``{seed: row}`` of ``cell``; a cell the run did not measure is a :class:`ReportError`."""
        if cell.planner not in self.planners():
            raise ReportError(f"{cell}: unknown planner {cell.planner!r}; {self.file.path} "
                              f"has {', '.join(self.planners())}")
        n = self.episodes(cell)
        if n is None:
            raise ReportError(f"{cell}: no such cell in {self.file.path} (scenes: "
                              f"{', '.join(sorted(self._scenes()))}; the float backend only "
                              "for HRL's headline cells)")
        res = self.bench().cell(cell.planner, cell.scene, cell.backend, n)
        rows = by_seed(res["per_episode"])
        agg = self._cells.get(cell.scene, {}).get(cell.planner) if cell.backend == "fixed" else None
        if agg is not None and round(agg["success_rate"] * n) != sum(
                bool(e["success"]) for e in rows.values()):
            logger.warning("%s: the cached episodes differ from %s; rerun armreflex bench",
                           cell, self.file.path)
        return rows


def eval_rows(path: str | Path) -> Rows:
    """``{seed: row}`` of an ``armreflex eval --json`` file; other files: :class:`ReportError`.

    A ``.json.gz`` file is read decompressed, and ``X.json`` is read from ``X.json.gz``
    when only that exists (:func:`armreflex.common.files.read_text`).
    """
    path = Path(path)
    try:
        data = read_json(path)
    except OSError as exc:
        raise ReportError(f"{path}: not readable ({exc.strerror or exc})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ReportError(f"{path}: not JSON ({exc})") from None
    rows = data.get("per_episode") if isinstance(data, dict) else None
    if (not isinstance(rows, list) or not rows
            or not all(isinstance(e, dict) and "seed" in e and "success" in e for e in rows)):
        raise ReportError(f"{path}: not an eval JSON (no per_episode rows with seed and success)")
    return by_seed(rows)


def records(side: str, cells: BenchCells | None = None, scene: str | None = None) -> Rows:
    """``{seed: row}`` of an eval JSON file or a bench cell ``PLANNER@SCENE[/BACKEND]``.

    Parameters
    ----------
    side : str
        A path ending in ``.json`` or ``.json.gz`` (or an existing file), else a cell name.
    cells : BenchCells, optional
        The bench run to read cells from (default: :data:`DEFAULT_BENCH`).
    scene : str, optional
        The scene of a cell named ``PLANNER[/BACKEND]``.
    """
    if side.endswith(EVAL_SUFFIXES) or Path(side).is_file():
        return eval_rows(side)
    cell = CellName.parse(side, scene)
    if cells is None:
        cells = BenchCells(BenchFile.load(DEFAULT_BENCH))
    return cells.rows(cell)
