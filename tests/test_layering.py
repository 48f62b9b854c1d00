"""The one direction of imports (docs/ARCHITECTURE.md), checked on the source."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN = {
    "common": {"hw_model", "sim", "rtl", "sw", "training", "app"},
    "hw_model": {"sim", "rtl", "sw", "training", "app"},
    "sim": {"hw_model", "rtl", "sw", "training", "app"},
    "rtl": {"sim", "sw", "training", "app"},
    "sw": {"training", "app"},
    "training": {"app"},
    "armreflex_pkg": {"common", "hw_model", "sim", "rtl", "sw", "app"},  # the root: the env ids
}


def _imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = [node.module or ""] if isinstance(node, ast.ImportFrom) else (
            [a.name for a in node.names] if isinstance(node, ast.Import) else [])
        for name in names:
            parts = name.split(".")
            if len(parts) > 1 and parts[0] == "armreflex":
                out.add(parts[1])
    return out


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_no_import_points_up(package):
    bad = {str(f.relative_to(ROOT)): sorted(_imports(f) & FORBIDDEN[package])
           for f in sorted((ROOT / package).rglob("*.py"))}
    bad = {f: b for f, b in bad.items() if b}
    assert not bad, f"imports against the layering: {bad}"
