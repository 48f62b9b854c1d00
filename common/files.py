"""The one atomic file write and the one place that finds the models and the cache.

Every checkpoint, report, image and policy file in armreflex is written
through :func:`write_atomic`: the bytes go to a temporary file beside the
target, which is renamed over it only once complete, so a crash never leaves
a half-written file. Files come out with mode 0644 (``tempfile.mkstemp``
alone gives 0600).

:func:`models_dir` resolves the trained-model folder in one order:
an explicit argument (the ``--models`` option), then the ``ARMREFLEX_MODELS``
environment variable, then the models packaged with armreflex
(``armreflex.models``; in a checkout, the repository's ``models/``).
:func:`cache_dir` is the user cache (``$XDG_CACHE_HOME/armreflex``, else
``~/.cache/armreflex``) for build products such as exported Verilog and
compiled simulations.

:func:`write_json` gzip-compresses a file whose name ends in ``.gz``, and
:func:`read_text` / :func:`read_json` read one back: the repository keeps the
experiments' per-episode rows as ``X.json.gz``, and a reader given ``X.json``
reads ``X.json.gz`` when ``X.json`` itself is absent, so the commands and paths
the documents cite keep working.
"""

from __future__ import annotations

import gzip
import importlib.resources
import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

FILE_MODE = 0o644
MODELS_ENV = "ARMREFLEX_MODELS"
CACHE_ENV = "XDG_CACHE_HOME"

GZIP_SUFFIX = ".gz"

__all__ = ["FILE_MODE", "GZIP_SUFFIX", "MODELS_ENV", "cache_dir", "models_dir", "read_json",
           "read_text", "write_atomic", "write_json"]


def write_atomic(
    path: str | os.PathLike,
    content: bytes | str | Callable[[Path], Any],
    *,
    mode: int = FILE_MODE,
) -> Path:
    """Write a file atomically: a temporary file in the same folder, then a rename.

    Parameters
    ----------
    path : path-like
        Target file. Its folder is created if missing.
    content : bytes, str or callable
        The bytes or text (UTF-8) to write, or a function that writes the
        file itself given the temporary path (for ``np.savez``,
        ``torch.save``, an SB3 ``model.save`` or an image writer). The
        temporary path keeps the target's suffix, so writers that append
        an extension do not rename it.
    mode : int
        Permission bits of the finished file.

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp"
                                    + "".join(path.suffixes))
    tmp = Path(tmp_name)
    try:
        if callable(content):
            os.close(fd)
            content(tmp)
        else:
            data = content.encode() if isinstance(content, str) else bytes(content)
            with os.fdopen(fd, "wb") as f:
                f.write(data)
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def _json_default(o: Any) -> Any:
    if hasattr(o, "item") and callable(o.item) and getattr(o, "ndim", 1) == 0:
        return o.item()  # numpy scalar
    if hasattr(o, "tolist"):
        return o.tolist()  # numpy array
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def write_json(path: str | os.PathLike, obj: Any) -> Path:
    """Write ``obj`` as indented JSON through :func:`write_atomic` (numpy values allowed).

    A ``path`` ending in ``.gz`` is gzip-compressed (no timestamp in the header, so the
    same ``obj`` always gives the same bytes).
    """
    text = json.dumps(obj, indent=2, default=_json_default) + "\n"
    if str(path).endswith(GZIP_SUFFIX):
        return write_atomic(path, gzip.compress(text.encode(), compresslevel=9, mtime=0))
    return write_atomic(path, text)


def read_text(path: str | os.PathLike) -> str:
    """The UTF-8 text of a file, gzip-decompressed when its name ends in ``.gz``.

    Parameters
    ----------
    path : path-like
        The file. When it does not exist but ``<path>.gz`` does (a report committed
        compressed), that file is read instead.

    Returns
    -------
    str
        The text.

    Raises
    ------
    OSError
        Neither file is readable, or a ``.gz`` file is not gzip or is cut off
        (``gzip.BadGzipFile``).
    UnicodeDecodeError
        The bytes are not UTF-8.
    """
    path = Path(path)
    if not path.exists() and path.suffix != GZIP_SUFFIX:
        packed = path.with_name(path.name + GZIP_SUFFIX)
        if packed.is_file():
            path = packed
    if path.suffix == GZIP_SUFFIX:
        try:
            with gzip.open(path, "rb") as f:
                return f.read().decode()
        except EOFError as exc:  # a cut-off stream: an unreadable file like any other
            raise gzip.BadGzipFile(f"truncated gzip file ({exc})") from None
    return path.read_text(encoding="utf-8")


def read_json(path: str | os.PathLike) -> Any:
    """The JSON value of a file, as :func:`read_text` finds and decompresses it.

    Raises
    ------
    OSError, UnicodeDecodeError
        As :func:`read_text`.
    json.JSONDecodeError
        The text is not JSON.
    """
    return json.loads(read_text(path))


def models_dir(override: str | os.PathLike | None = None) -> Path:
    """The folder of trained models: ``override``, then ``$ARMREFLEX_MODELS``, then packaged.

    Parameters
    ----------
    override : path-like, optional
        An explicit folder (the CLI's ``--models``).

    Returns
    -------
    Path
        The folder (it may not exist when given explicitly; callers report missing files).
    """
    if override is not None and str(override):
        return Path(override)
    env = os.environ.get(MODELS_ENV, "")
    if env:
        return Path(env)
    try:
        return Path(str(importlib.resources.files("armreflex.models")))
    except ModuleNotFoundError:  # not installed with its models: a source tree on sys.path
        return Path(__file__).resolve().parents[1] / "models"


def cache_dir(*parts: str) -> Path:
    """A folder under the user cache for armreflex build products (created on demand)."""
    base = os.environ.get(CACHE_ENV, "") or str(Path.home() / ".cache")
    path = Path(base, "armreflex", *parts)
    path.mkdir(parents=True, exist_ok=True)
    return path
