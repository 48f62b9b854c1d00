"""``armreflex report …``: the documents' tables and the analyses behind their figures.

* ``report results``: ``docs/results.md`` (every table of the bench, each with its command,
  dated) and the README's headline block between ``<!-- headline:begin -->`` and
  ``<!-- headline:end -->``, both from ``reports/bench.json``;
* ``report paired A B``: where two evaluations on the same seeds part, with the sign test;
* ``report solved-by-any``: failures by kind per planner and the seeds any planner solves;
* ``report validation FILE…``: a run's validation rows every N learning steps;
* ``report change OLD``: an earlier bench run's rows beside the current one's.

Bad input (a missing file, a file of the wrong kind, an unknown planner or cell) is one
``error: …`` line and exit status 2, before anything is written; files are written
atomically (:func:`armreflex.common.files.write_atomic`).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from armreflex.app.report.bench_file import BenchFile, ReportError
from armreflex.app.report.cells import DEFAULT_BENCH, EVAL_SUFFIXES, BenchCells, records
from armreflex.app.report.paired import paired
from armreflex.app.report.solved import PLANNERS, SCENES, solved_by_any
from armreflex.app.report.tables import change, headline_block, replace_block, results_document
from armreflex.app.report.validation import line as validation_line
from armreflex.common.files import write_atomic

RESULTS = Path("docs/results.md")
README = Path("README.md")


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value}: give a count of at least 1")
    return value


def _write(path: Path, text: str) -> None:
    try:
        write_atomic(path, text)
    except OSError as exc:
        raise ReportError(f"{path}: cannot write ({exc.strerror or exc})") from None


def _cmd_results(args: argparse.Namespace) -> int:
    bench = BenchFile.load(args.bench)
    date = bench.date(args.date)
    out = Path(args.out)
    plots = Path(os.path.relpath(bench.path.parent, out.parent)).as_posix()
    document = results_document(bench, date, plots)
    readme_text = None
    if not args.no_readme:
        readme = Path(args.readme)
        try:
            old = readme.read_text()
        except OSError as exc:
            raise ReportError(f"{readme}: not readable ({exc.strerror or exc})") from None
        link = Path(os.path.relpath(out, readme.parent)).as_posix()
        readme_text = replace_block(old, headline_block(bench, date, link), str(readme))
    _write(out, document)  # everything was checked above: nothing is written on bad input
    print(f"wrote {out} (bench of {date})")
    if readme_text is not None:
        _write(Path(args.readme), readme_text)
        print(f"rewrote the headline block of {args.readme}")
    return 0


def _cmd_paired(args: argparse.Namespace) -> int:
    cells = None
    if not all(s.endswith(EVAL_SUFFIXES) or Path(s).is_file() for s in (args.a, args.b)):
        cells = BenchCells(BenchFile.load(args.bench), workers=args.workers)
    a = records(args.a, cells, args.scene)
    b = records(args.b, cells, args.scene)
    print(paired(a, b, (args.a, args.b)).line())
    return 0


def _cmd_solved(args: argparse.Namespace) -> int:
    cells = BenchCells(BenchFile.load(args.bench), workers=args.workers)
    seeds = range(args.seed, args.seed + args.episodes)
    print("\n".join(solved_by_any(cells, args.scenes, args.planners, seeds, args.means)))
    return 0


def _cmd_validation(args: argparse.Namespace) -> int:
    print("\n".join(validation_line(Path(f), args.every) for f in args.files))
    return 0


def _cmd_change(args: argparse.Namespace) -> int:
    print("\n".join(change(BenchFile.load(args.old), BenchFile.load(args.bench))))
    return 0


def _add_bench_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--bench", default=str(DEFAULT_BENCH), metavar="FILE",
                   help="the bench run's bench.json (its folder holds the bench's cells/)")


def _add_workers_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=_positive, default=1,
                   help="worker processes, should the bench re-measure a stale cell")


def add_report_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``armreflex report`` and its commands on the CLI's sub-parsers ``sub``."""
    parser = sub.add_parser("report", help="the documents' tables and the analyses behind them",
                            description="The documents' tables from the bench's bench.json, "
                            "and the analyses behind their figures. A bench cell whose cache "
                            "no longer matches the code or models is re-measured, as "
                            "`armreflex bench` would.")
    rsub = parser.add_subparsers(dest="report_command", required=True, metavar="REPORT")

    p = rsub.add_parser("results", help="write docs/results.md and the README's headline "
                        "table from reports/bench.json")
    _add_bench_option(p)
    p.add_argument("--out", default=str(RESULTS), help="the results page to write")
    p.add_argument("--readme", default=str(README),
                   help="the README whose headline block is rewritten")
    p.add_argument("--no-readme", action="store_true", help="leave the README alone")
    p.add_argument("--date", default=None, metavar="YYYY-MM-DD",
                   help="the bench run's date (default: bench.json's 'date', else git's)")
    p.set_defaults(func=_cmd_results)

    p = rsub.add_parser("paired", help="where two evaluations on the same seeds part, with "
                        "the two-sided sign test")
    for side in ("a", "b"):
        p.add_argument(side, metavar=side.upper(),
                       help="an `armreflex eval --json` file (.json or .json.gz) or a bench cell "
                       "PLANNER@SCENE[/BACKEND] (backend fixed unless given)")
    p.add_argument("--scene", default=None, help="the scene of a cell named PLANNER[/BACKEND]")
    _add_bench_option(p)
    _add_workers_option(p)
    p.set_defaults(func=_cmd_paired)

    p = rsub.add_parser("solved-by-any", help="failures by kind per planner, and the seeds "
                        "any of them solves, from the bench's cells")
    p.add_argument("--scenes", nargs="+", default=list(SCENES), help="scenes")
    p.add_argument("--planners", nargs="+", default=list(PLANNERS), help="planners")
    p.add_argument("--seed", type=int, default=1000, help="first seed")
    p.add_argument("--episodes", type=_positive, default=200, help="seeds per scene")
    p.add_argument("--means", action="store_true",
                   help="instead: the mean final distance, path, time, interlock slows and "
                   "replans of each planner's successes and failure kinds")
    _add_bench_option(p)
    _add_workers_option(p)
    p.set_defaults(func=_cmd_solved)

    p = rsub.add_parser("validation", help="training runs' validation rows every N learning "
                        "steps (<model>.ckpt/validation.csv)")
    p.add_argument("files", nargs="+", metavar="FILE", help="validation.csv files")
    p.add_argument("--every", type=_positive, default=50000, help="learning steps")
    p.set_defaults(func=_cmd_validation)

    p = rsub.add_parser("change", help="an earlier bench run's rows beside this one's")
    p.add_argument("old", metavar="OLD",
                   help="the earlier bench.json (e.g. git show REV:reports/bench.json > old.json)")
    _add_bench_option(p)
    p.set_defaults(func=_cmd_change)
