"""The installed armreflex version, read from the package metadata.

The CLI's version (``armreflex --version``). The package root reads the same
metadata for ``armreflex.__version__`` itself, since it sits above the layers
and imports none of them but the env registration (``tests/test_layering.py``).
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

__all__ = ["__version__"]

try:
    __version__: str = version("armreflex")
    """The distribution's version (``pyproject.toml``'s ``project.version``)."""
except PackageNotFoundError:  # a source tree on sys.path, not installed
    __version__ = "0+unknown"
