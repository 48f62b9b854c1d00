"""The installed armreflex version, read from the package metadata.

The one place the version is read (``armreflex --version``); the package root
re-exports it as ``armreflex.__version__``. It imports nothing of armreflex, so
the CLI's ``--help`` and ``--version`` stay light.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

__all__ = ["__version__"]

try:
    __version__: str = version("armreflex")
    """The distribution's version (``pyproject.toml``'s ``project.version``)."""
except PackageNotFoundError:  # a source tree on sys.path, not installed
    __version__ = "0+unknown"
