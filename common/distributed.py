"""Ray as the distributed engine: episode chunks and training runs as Ray tasks.

The local process pool stays the default everywhere. With ``--ray`` the same
work units (the chunks of seeds of :mod:`armreflex.app.evaluate`, the runs of
a training sweep) become Ray tasks, on a local Ray instance (``--ray`` alone)
or on an existing cluster (``--ray HOST:PORT`` or ``--ray auto``). Every node
needs the same armreflex version installed (its packaged models included);
the scene travels with the task, so workers need no scene files.

Results come back in submission order, so a distributed run gives exactly the
per-episode rows of a local one: each episode depends on its seed alone.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator, Sequence
from typing import Any

logger = logging.getLogger(__name__)

LOCAL = "local"
"""``--ray`` given without an address: start a private Ray instance on this machine."""


class DistributedError(RuntimeError):
    """Ray is missing or the cluster cannot be reached."""


def _init(address: str, num_cpus: int | None) -> Any:
    try:
        import ray
    except ImportError as exc:  # pragma: no cover - ray is a dependency
        raise DistributedError("--ray needs Ray: pip install 'armreflex[cluster]'") \
            from exc
    if ray.is_initialized():
        return ray
    kwargs: dict[str, Any] = {"logging_level": logging.WARNING, "log_to_driver": False,
                              "include_dashboard": False}
    try:
        if address == LOCAL:
            ray.init(num_cpus=num_cpus, **kwargs)
        else:
            ray.init(address=address, **kwargs)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise DistributedError(f"--ray {address}: cannot connect to a Ray cluster "
                               f"({str(exc).splitlines()[0] if str(exc) else exc})") from exc
    return ray


def ray_map(
    func: Callable[..., Any],
    argsets: Sequence[tuple[Any, ...]],
    address: str = LOCAL,
    *,
    num_cpus: int | None = None,
    on_result: Callable[[Any], None] | None = None,
) -> list[Any]:
    """Run ``func(*args)`` for every ``args`` in ``argsets`` as Ray tasks.

    Parameters
    ----------
    func : callable
        A module-level function (Ray pickles it by reference).
    argsets : sequence of tuple
        One tuple of positional arguments per task.
    address : str
        ``"local"`` for a private instance, else a cluster address
        (``"HOST:PORT"`` or ``"auto"``).
    num_cpus : int, optional
        CPUs of a private instance (default: all of this machine).
    on_result : callable, optional
        Called with each result as it arrives, in submission order (a
        progress bar's update).

    Returns
    -------
    list
        The results, in the order of ``argsets``.

    Raises
    ------
    DistributedError
        When Ray cannot start or reach the cluster.
    """
    ray = _init(address, num_cpus)
    remote = ray.remote(num_cpus=1)(func)
    refs = [remote.remote(*args) for args in argsets]
    out = []
    try:
        for result in _in_order(ray, refs):
            out.append(result)
            if on_result is not None:
                on_result(result)
    except KeyboardInterrupt:
        for ref in refs:
            ray.cancel(ref, force=True)
        raise
    return out


def _in_order(ray: Any, refs: list[Any]) -> Iterator[Any]:
    for ref in refs:
        yield ray.get(ref)


def shutdown() -> None:
    """Disconnect from Ray (and stop a private instance)."""
    try:
        import ray
    except ImportError:  # pragma: no cover
        return
    if ray.is_initialized():
        ray.shutdown()
