"""The installed armreflex version, read from the package metadata.

``armreflex`` itself is a PEP 420 namespace package with no module of its
own, so it cannot carry ``__version__``; this module is where the version
lives (``armreflex.app.version.__version__``, shown by ``armreflex --version``).
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

__all__ = ["__version__"]

try:
    __version__: str = version("armreflex")
    """The distribution's version (``pyproject.toml``'s ``project.version``)."""
except PackageNotFoundError:  # a source tree on sys.path, not installed
    __version__ = "0+unknown"
