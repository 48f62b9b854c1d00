"""Reports: the documents' tables from the bench, and the analyses behind their figures.

``armreflex report …`` (:mod:`armreflex.app.report.commands`) writes ``docs/results.md``
and the README's headline table from ``reports/bench.json``, and prints paired
comparisons, failure kinds and validation rows. The pieces are importable for
experiment scripts:

* :class:`BenchFile` reads a ``bench.json``; :mod:`~armreflex.app.report.tables` renders it;
* :class:`BenchCells` and :func:`records` give a bench cell's or an eval JSON's
  per-episode rows, the cells read through the bench's own API
  (:meth:`armreflex.app.bench.Bench.cell`), never its cache files;
* :func:`paired` and :func:`sign_test` compare two of them on their shared seeds;
* :func:`failure_kind`, :data:`KINDS` and :func:`full_cells` class failed episodes.
"""

from armreflex.app.report.bench_file import BenchFile, ReportError
from armreflex.app.report.cells import BenchCells, CellName, eval_rows, records
from armreflex.app.report.paired import PairedSplit, paired, sign_test
from armreflex.app.report.solved import KINDS, failure_kind, full_cells

__all__ = ["KINDS", "BenchCells", "BenchFile", "CellName", "PairedSplit", "ReportError",
           "eval_rows", "failure_kind", "full_cells", "paired", "records", "sign_test"]
