"""The one valid/ready stream driver of the testbenches (cocotb and the Amaranth simulator).

:class:`StreamDriver` holds the handshake logic of one decision: it feeds
words into one or more source streams of the DUT (``obs``, ``geo``), takes
beats from one sink stream (``act``, or the interlock's ``result``), and
optionally inserts seeded random gaps on both sides. It is pure Python: a
testbench reads the DUT's handshake outputs once per cycle, calls
:meth:`StreamDriver.step`, and drives what it returns before the next rising
edge. The DUT's ``ready`` and ``valid`` outputs depend on registers only, so
the transfers that the next edge makes are known at that point, and
:meth:`StreamDriver.step` counts them.

:func:`amaranth_decision` is the adapter for Amaranth ``async`` testbenches;
:mod:`armreflex.rtl.harness.dut` has the cocotb one.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

DEFAULT_TIMEOUT_CYCLES = 100_000


class StreamTimeoutError(RuntimeError):
    """A decision did not finish within the testbench's cycle budget (DUT deadlocked)."""


@dataclass
class Drive:
    """What the testbench drives in one cycle.

    Attributes
    ----------
    valid : dict of str to int
        ``valid`` of every source stream.
    payload : dict of str to int
        ``payload`` of every source stream that is valid.
    ready : int
        ``ready`` of the sink stream.
    """

    valid: dict[str, int]
    payload: dict[str, int]
    ready: int


@dataclass
class StreamDriver:
    """Feed source words and collect sink beats for one decision.

    Parameters
    ----------
    sources : mapping of str to sequence of int
        Words per source stream, in order.
    sink_beats : int
        Beats to collect from the sink.
    rng : numpy Generator, optional
        With it, random gaps: a source offers its next word with probability
        ``p_valid`` and the sink is ready with probability ``p_ready``.
    p_valid, p_ready : float
        Gap probabilities (used only with ``rng``).
    timeout_cycles : int
        Cycles after which :meth:`step` raises :class:`StreamTimeoutError`.
    """

    sources: Mapping[str, Sequence[int]]
    sink_beats: int
    rng: np.random.Generator | None = None
    p_valid: float = 0.75
    p_ready: float = 0.7
    timeout_cycles: int = DEFAULT_TIMEOUT_CYCLES
    sent: dict[str, int] = field(init=False)
    got: list = field(init=False, default_factory=list)
    cycles: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        self.sent = dict.fromkeys(self.sources, 0)

    @property
    def inputs_done(self) -> bool:
        """Every source word has been transferred."""
        return all(self.sent[k] == len(w) for k, w in self.sources.items())

    @property
    def done(self) -> bool:
        """Every sink beat has been collected."""
        return len(self.got) >= self.sink_beats

    def idle(self) -> Drive:
        """Nothing offered, sink not ready."""
        return Drive(dict.fromkeys(self.sources, 0), {}, 0)

    def step(self, ready: Mapping[str, int], sink_valid: int, sink_payload=None) -> Drive:
        """One cycle: choose the drive and count the transfers the next edge makes.

        Parameters
        ----------
        ready : mapping of str to int
            The DUT's ``ready`` of every source stream, this cycle.
        sink_valid : int
            The sink's ``valid``, this cycle.
        sink_payload : value or callable, optional
            The sink's payload; a callable is called (to read it) only when a
            beat transfers.

        Returns
        -------
        Drive
        """
        self.cycles += 1
        if self.cycles > self.timeout_cycles:
            raise StreamTimeoutError(
                f"decision not done after {self.timeout_cycles} cycles: sent "
                f"{self.sent} of {({k: len(w) for k, w in self.sources.items()})} words, got "
                f"{len(self.got)} of {self.sink_beats} beats (DUT deadlocked?)")
        rng = self.rng
        valid, payload = {}, {}
        for name, words in self.sources.items():
            i = self.sent[name]
            v = i < len(words) and (rng is None or rng.random() < self.p_valid)
            valid[name] = int(v)
            if v:
                payload[name] = int(words[i])
                self.sent[name] += int(bool(ready[name]))
        rd = int(rng is None or rng.random() < self.p_ready)
        if rd and sink_valid and not self.done:
            self.got.append(sink_payload() if callable(sink_payload) else sink_payload)
        return Drive(valid, payload, rd)


async def amaranth_decision(ctx, driver: StreamDriver, sources: Mapping[str, object],
                            sink) -> int:
    """Run one decision in an Amaranth ``async`` testbench.

    Parameters
    ----------
    ctx : amaranth.sim context
        The testbench context.
    driver : StreamDriver
        Its words and gaps.
    sources : mapping of str to stream interface
        The DUT's source streams by the driver's names.
    sink : stream interface
        The DUT's sink stream.

    Returns
    -------
    int
        Cycles from the first driven cycle to the last beat, both counted.
    """
    while not driver.done:
        d = driver.step({k: ctx.get(s.ready) for k, s in sources.items()}, ctx.get(sink.valid),
                        lambda: ctx.get(sink.payload))
        for k, s in sources.items():
            ctx.set(s.valid, d.valid[k])
            if d.valid[k]:
                ctx.set(s.payload, d.payload[k])
        ctx.set(sink.ready, d.ready)
        await ctx.tick()
    for s in sources.values():
        ctx.set(s.valid, 0)
    ctx.set(sink.ready, 0)
    return driver.cycles
