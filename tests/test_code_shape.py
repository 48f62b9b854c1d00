"""Readable modules (issue 31, item 5), checked on the source with an AST scan.

Two rules over the packages (``app``, ``common``, ``hw_model``, ``rtl``, ``sim``,
``sw``, ``training`` and the root ``armreflex_pkg``):

* no function or method is longer than :data:`MAX_FUNCTION_LINES` lines
  (from its ``def`` line to its last line, docstring included);
* an import inside a function defers a heavy or optional dependency: either the
  module is one of :data:`DEFERRABLE` (or under one of :data:`DEFERRABLE_PREFIXES`),
  or the import carries a comment that says why, containing ``deferred`` or
  ``lazy`` (``# deferred: torch``), on one of its lines or in the comment lines
  right above it.

Both hold over the whole tree; the modules split by the readability work
(:data:`CLEAN`) are also checked on their own, so a missing one is noticed.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("app", "common", "hw_model", "rtl", "sim", "sw", "training", "armreflex_pkg")
MAX_FUNCTION_LINES = 80
DEFERRABLE = frozenset({
    "torch", "ray", "ompl", "cocotb", "cocotb_tools", "stable_baselines3", "matplotlib",
    "amaranth_boards", "pybullet_data", "PIL", "imageio",
})
"""Top-level modules an import inside a function may defer without a comment: heavy
(torch, SB3, Ray, matplotlib) or optional (OMPL, cocotb, the board files)."""
DEFERRABLE_PREFIXES = ("amaranth.back", "amaranth.build", "amaranth.sim", "yowasp")
"""Module prefixes that may be deferred likewise: Amaranth's back ends and the YoWASP tools."""
REASON = re.compile(r"#.*\b(deferred|lazy)\b", re.IGNORECASE)
CLEAN = (
    "armreflex_pkg/__init__.py",
    "app/bench.py", "app/bench_cells.py", "app/bench_tables.py", "app/bench_plots.py",
    "sim/world.py", "sim/arm.py", "sim/physics.py", "sim/obstacle_field.py",
    "sim/collision.py", "sim/snapshot.py", "sim/static_map.py",
    "training/learners.py", "training/train_config.py", "training/building.py",
    "training/callbacks.py", "training/warm_start.py", "training/evaluation.py",
    "training/export.py", "training/manifest.py",
)
"""Modules that already follow both rules (the splits of issue 31)."""


def _deferrable(module: str) -> bool:
    return module.split(".")[0] in DEFERRABLE or module.startswith(DEFERRABLE_PREFIXES)


def _has_reason(lines: list[str], first: int, last: int) -> bool:
    """A ``deferred``/``lazy`` comment on lines ``first … last`` (1-based) or right above."""
    if any(REASON.search(line) for line in lines[first - 1:last]):
        return True
    k = first - 2
    while k >= 0 and lines[k].strip().startswith("#"):
        if REASON.search(lines[k]):
            return True
        k -= 1
    return False


def _groups(imports: list[ast.Import | ast.ImportFrom]) -> list[list[ast.Import | ast.ImportFrom]]:
    """Runs of imports on consecutive lines: one comment above a run explains all of it."""
    runs: list[list[ast.Import | ast.ImportFrom]] = []
    for imp in imports:
        if runs and imp.lineno == runs[-1][-1].end_lineno + 1:
            runs[-1].append(imp)
        else:
            runs.append([imp])
    return runs


def _imported(node: ast.Import | ast.ImportFrom) -> list[str]:
    if isinstance(node, ast.ImportFrom):
        return [("." * node.level) + (node.module or "")]
    return [a.name for a in node.names]


def _inner_imports(func: ast.AST) -> list[ast.Import | ast.ImportFrom]:
    """Imports in ``func``'s own body (a nested function reports its own)."""
    found, todo = [], list(ast.iter_child_nodes(func))
    while todo:
        node = todo.pop()
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda):
            continue
        if isinstance(node, ast.Import | ast.ImportFrom):
            found.append(node)
        todo.extend(ast.iter_child_nodes(node))
    return sorted(found, key=lambda n: n.lineno)


def scan_source(source: str, name: str) -> list[str]:
    """``file:function:reason`` for each breach of the two rules in one module's source."""
    lines = source.splitlines()
    out = []
    for func in ast.walk(ast.parse(source)):
        if not isinstance(func, ast.FunctionDef | ast.AsyncFunctionDef):
            continue
        n = func.end_lineno - func.lineno + 1
        if n > MAX_FUNCTION_LINES:
            out.append(f"{name}:{func.name}:{n} lines (> {MAX_FUNCTION_LINES})")
        for run in _groups(_inner_imports(func)):
            if _has_reason(lines, run[0].lineno, run[-1].end_lineno):
                continue
            for imp in run:
                bad = [m for m in _imported(imp) if not _deferrable(m.lstrip("."))]
                if bad:
                    out.append(f"{name}:{func.name}:import of {', '.join(bad)} inside the "
                               f"function (line {imp.lineno}) without a deferred/lazy comment")
    return out


def violations(files: list[Path] | None = None) -> list[str]:
    """Every breach in ``files`` (default: every module of :data:`PACKAGES`)."""
    if files is None:
        files = [f for p in PACKAGES for f in sorted((ROOT / p).rglob("*.py"))]
    out = []
    for f in files:
        out += scan_source(f.read_text(), str(f.relative_to(ROOT)))
    return out


def test_the_scan_finds_a_long_function_and_an_unexplained_import():
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_FUNCTION_LINES))
    source = (f"def long():\n{body}\n\n"
              "def inner():\n    import json\n    import torch\n"
              "    # deferred: a cycle with the world\n    from x import y\n"
              "    import z  # lazy: optional\n    from . import w\n")
    source = source.replace("    from . import w\n", "    pass\n    from . import w\n")
    first = MAX_FUNCTION_LINES + 4  # the line of `import json`
    found = scan_source(source, "m.py")
    assert found == [f"m.py:long:{MAX_FUNCTION_LINES + 1} lines (> {MAX_FUNCTION_LINES})",
                     f"m.py:inner:import of json inside the function (line {first}) without "
                     "a deferred/lazy comment",
                     f"m.py:inner:import of . inside the function (line {first + 6}) without "
                     "a deferred/lazy comment"]
    assert scan_source("def ok():\n    return 1\n", "m.py") == []


def test_the_split_modules_are_readable():
    files = [ROOT / f for f in CLEAN]
    assert all(f.is_file() for f in files), [f for f in files if not f.is_file()]
    assert violations(files) == []


def test_no_long_function_and_no_unexplained_inner_import():
    found = violations()
    assert not found, "\n".join(found)
