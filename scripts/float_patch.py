"""The float backend with its actor wrapped: the patch the float probes share.

``scripts/float_perturbed.py`` (noise on the actor's output) and
``scripts/random_residual.py`` (the residual's signs randomised) evaluate HRL on the float
backend with its actor replaced by a wrapper. :func:`wrapped_float_actor` swaps
``armreflex.sw.backends.FloatBackend`` for a subclass that wraps the actor it is given, for
the length of a ``with`` block: the backends built in this process and in the workers it
forks inside the block get the wrapper; the original class is back on exit.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from armreflex.sw import backends


@contextmanager
def wrapped_float_actor(wrap: Callable[[Any], Any]) -> Iterator[type[backends.FloatBackend]]:
    """Within the block, every float backend built wraps its actor with ``wrap``.

    Parameters
    ----------
    wrap : callable
        Takes the float actor (an ``MLPPolicy``) and returns the callable the backend runs
        in its place.

    Yields
    ------
    type
        The patched ``FloatBackend`` subclass.
    """
    real = backends.FloatBackend

    class Wrapped(real):  # type: ignore[misc, valid-type]
        def __init__(self, image: Any, actor: Any) -> None:
            super().__init__(image, actor)
            self.actor = wrap(actor)

    backends.FloatBackend = Wrapped
    try:
        yield Wrapped
    finally:
        backends.FloatBackend = real
