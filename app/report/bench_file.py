"""A bench run's ``bench.json``, read once: its cells, its parameters and its date.

``armreflex bench`` writes ``bench.json`` beside ``bench.md``. Every table of the
documents is rendered from it, never retyped. This module reads it, refuses a file
that is not a bench's with one line, and says when the bench ran: the file's own
``date`` field, else the date the file was last committed (a checkout whose copy of
the file is unchanged and not shallow), else the file's modification date when it
has changes git has not seen.
"""

from __future__ import annotations

import datetime as dt
import json
import re
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any

CELL_TABLES = ("table_ablation", "table_industrial", "scenes")
"""The bench.json tables whose rows are fixed-backend cells ``{scene: {planner: aggregate}}``."""
DATE_RE = re.compile(r"\d{4}-\d{2}-\d{2}")


class ReportError(ValueError):
    """Bad input to a report command; ``str()`` is one line naming the file, field or value."""


@dataclass(frozen=True)
class BenchFile:
    """The parsed ``bench.json`` of one bench run.

    Attributes
    ----------
    path : Path
        The file.
    data : dict
        Its JSON object.
    """

    path: Path
    data: dict[str, Any]

    @classmethod
    def load(cls, path: str | Path) -> BenchFile:
        """Read ``path``; a missing file or one that is not a bench's is a :class:`ReportError`."""
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except OSError as exc:
            raise ReportError(f"{path}: not readable ({exc.strerror or exc})") from None
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise ReportError(f"{path}: not JSON ({exc})") from None
        if not isinstance(data, dict) or not isinstance(data.get("scenes"), dict):
            raise ReportError(f"{path}: no 'scenes' table (not a bench.json)")
        for key in ("episodes", "seed", "target_episodes"):
            if not isinstance(data.get(key), int):
                raise ReportError(f"{path}: field {key!r} missing or not an integer "
                                  "(not a bench.json)")
        return cls(path, data)

    @property
    def episodes(self) -> int:
        """Episodes of an ordinary cell (``--episodes``)."""
        return int(self.data["episodes"])

    @property
    def target_episodes(self) -> int:
        """Episodes of a headline cell (``--target-episodes``)."""
        return int(self.data["target_episodes"])

    @property
    def seed(self) -> int:
        """First seed of every cell."""
        return int(self.data["seed"])

    def command(self) -> str:
        """The ``armreflex bench`` command that wrote this file."""
        return (f"armreflex bench --episodes {self.episodes} --target-episodes "
                f"{self.target_episodes} --seed {self.seed}")

    def cells(self) -> dict[str, dict[str, dict[str, Any]]]:
        """Every fixed-backend cell's aggregate: ``{scene: {planner: aggregate}}``.

        The scene tables, the industrial table and the ablation table are merged (a
        planner's cell is the same wherever it appears; the industrial table wraps each
        aggregate with its mark).
        """
        cells: dict[str, dict[str, dict[str, Any]]] = {}
        for key in CELL_TABLES:
            table = self.data.get(key) or {}
            if not isinstance(table, dict):
                raise ReportError(f"{self.path}: {key!r} is not a table")
            for scene, rows in table.items():
                if not isinstance(rows, dict):
                    raise ReportError(f"{self.path}: {key}.{scene} is not a table")
                for planner, row in rows.items():
                    agg = row.get("aggregate", row) if isinstance(row, dict) else None
                    if not isinstance(agg, dict) or "success_rate" not in agg:
                        raise ReportError(f"{self.path}: {key}.{scene}.{planner} has no "
                                          "success_rate")
                    cells.setdefault(scene, {})[planner] = agg
        return cells

    def date(self, override: str | None = None) -> str:
        """The bench run's date, ``YYYY-MM-DD`` (see the module docstring for the order)."""
        for text, where in ((override, "--date"), (self.data.get("date"), f"{self.path}: date")):
            if text is not None:
                if not isinstance(text, str) or not DATE_RE.fullmatch(text):
                    raise ReportError(f"{where} {text!r}: give a date as YYYY-MM-DD")
                return text
        found = _git_date(self.path)
        if found:
            return found
        raise ReportError(f"{self.path}: no 'date' field and no unshallow git history to "
                          "date it; pass --date YYYY-MM-DD")


def _git(path: Path, *args: str) -> str | None:
    """``git args`` run in ``path``'s folder; its stdout, or None when git fails or is absent."""
    try:
        out = subprocess.run(["git", *args], cwd=path.parent, capture_output=True, text=True,
                             timeout=30, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def _git_date(path: Path) -> str | None:
    """The commit date of ``path``, its modification date if changed since, or None."""
    name = path.name
    status = _git(path, "status", "--porcelain", "--", name)
    if status is None:
        return None
    if status:  # rewritten since the last commit: the run is the file's own write
        mtime = dt.datetime.fromtimestamp(path.stat().st_mtime, tz=dt.UTC)
        return mtime.strftime("%Y-%m-%d")
    if _git(path, "rev-parse", "--is-shallow-repository") != "false":
        return None  # a shallow clone's one commit is not the bench's
    found = _git(path, "log", "-1", "--format=%cs", "--", name)
    return found if found and DATE_RE.fullmatch(found) else None
