"""The host protocol over the SPI byte interface, in front of the accelerator's streams.

A transaction is one CS_n-low period. Its first byte is a command; the bytes
after it are data, big-endian (high byte first). Every word the host writes
is buffered in a FIFO; ``START`` then streams the buffered request into the
accelerator at one word per cycle, so the decision's compute time is the
accelerator's own (:func:`armreflex.rtl.gateware.top.accelerator_latency`),
not the link's. The ``D_L`` action words are kept in registers until the
next ``START``.

Commands (see docs/board.md for the byte-level timing):

=====  ================  ====================================================
code   name              data
=====  ================  ====================================================
0x01   WRITE_OBS         ``D_0`` int16 observation words (host → FPGA)
0x02   WRITE_GEO         ``G`` int16 geometry words (host → FPGA)
0x03   START             none: start the buffered decision
0x04   WRITE_REQUEST     ``D_0`` observation then ``G`` geometry words; starts
                         the decision after the last word
0x80   READ_STATUS       flags, decisions (u32) (FPGA → host, 5 bytes)
0x81   READ_ACTION       ``D_L`` int16 action words
0x82   READ_CYCLES       engine cycles of the last decision (u32)
0x83   READ_MIN_D2       smallest squared distance (u40, zero-extended)
0x84   READ_RESULT       flags, ``D_L`` action words, min_d2 (u40), cycles (u32)
=====  ================  ====================================================

A write command first empties the FIFO(s) it writes (WRITE_REQUEST both),
so a request can be rewritten until START.

Flags byte: bit 0 ``inflight`` (started, action words not all back), bit 1
``done`` (the action words of the last START are held), bit 2 ``error``
(sticky; set by a write while in flight, a FIFO overflow, a START without a
whole request buffered or while in flight, or an unknown command; cleared by
READ_STATUS), bits 4:3 the interlock :class:`~armreflex.hw_model.interlock.Status`
of the last decision, bit 5 the engine's ``busy``. Read data is a snapshot
taken when the command byte arrives.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence

from amaranth.hdl import Array, Cat, Module, ResetInserter, Signal, signed, unsigned
from amaranth.lib import stream, wiring
from amaranth.lib.fifo import SyncFIFOBuffered
from amaranth.lib.wiring import In, Out
from armreflex.hw_model import formats as fmt
from armreflex.hw_model.interlock import D2_BITS
from armreflex.rtl.gateware.spi import byte_signature

WORD = signed(fmt.ACT_BITS)
MIN_D2_BYTES = 5
COUNTER_BYTES = 4


class Command(enum.IntEnum):
    """Command bytes of the host link."""

    WRITE_OBS = 0x01
    WRITE_GEO = 0x02
    START = 0x03
    WRITE_REQUEST = 0x04
    READ_STATUS = 0x80
    READ_ACTION = 0x81
    READ_CYCLES = 0x82
    READ_MIN_D2 = 0x83
    READ_RESULT = 0x84


class Flag(enum.IntFlag):
    """Bits of the flags byte (bits 4:3 hold the interlock status)."""

    INFLIGHT = 0x01
    DONE = 0x02
    ERROR = 0x04
    ENGINE_BUSY = 0x20


STATUS_SHIFT = 3


def response_bytes(cmd: Command, act_words: int) -> int:
    """Reply bytes that follow the command byte of a read command (0 for START).

    Parameters
    ----------
    cmd : Command
        A read command or START (write lengths are ``2 ·`` the words written).
    act_words : int
        ``D_L``.

    Returns
    -------
    int
    """
    return {
        Command.START: 0,
        Command.READ_STATUS: 1 + COUNTER_BYTES,
        Command.READ_ACTION: 2 * act_words,
        Command.READ_CYCLES: COUNTER_BYTES,
        Command.READ_MIN_D2: MIN_D2_BYTES,
        Command.READ_RESULT: 1 + 2 * act_words + MIN_D2_BYTES + COUNTER_BYTES,
    }[cmd]


def request_frame(obs: Sequence[int], geo: Sequence[int]) -> bytes:
    """The WRITE_REQUEST transaction of one decision, as the host sends it.

    Parameters
    ----------
    obs, geo : sequence of int
        int16 observation and geometry words.

    Returns
    -------
    bytes
        Command byte, then every word big-endian.
    """
    words = [int(w) for w in (*obs, *geo)]
    bad = [w for w in words if not -(1 << 15) <= w < (1 << 15)]
    if bad:
        raise ValueError(f"request_frame: word {bad[0]} is outside int16")
    return bytes([Command.WRITE_REQUEST]) + b"".join(w.to_bytes(2, "big", signed=True)
                                                      for w in words)


def parse_result(data: bytes, act_words: int) -> dict:
    """Decode the reply bytes of READ_RESULT (the bytes after the command byte).

    Parameters
    ----------
    data : bytes
        ``response_bytes(Command.READ_RESULT, act_words)`` bytes.
    act_words : int
        ``D_L``.

    Returns
    -------
    dict
        ``flags`` (int), ``status`` (int), ``action`` (list of int),
        ``min_d2`` and ``cycles`` (int).
    """
    n = response_bytes(Command.READ_RESULT, act_words)
    if len(data) != n:
        raise ValueError(f"parse_result: {len(data)} bytes, expected {n}")
    flags = data[0]
    action = [int.from_bytes(data[1 + 2 * i: 3 + 2 * i], "big", signed=True)
              for i in range(act_words)]
    k = 1 + 2 * act_words
    return {"flags": flags, "status": (flags >> STATUS_SHIFT) & 3, "action": action,
            "min_d2": int.from_bytes(data[k: k + MIN_D2_BYTES], "big"),
            "cycles": int.from_bytes(data[k + MIN_D2_BYTES:], "big")}


class HostLink(wiring.Component):
    """Command decoder, request FIFOs and result registers between SPI bytes and streams.

    Parameters
    ----------
    obs_words : int
        ``D_0``, observation words per decision.
    geo_words : int
        ``G``, geometry words per decision.
    act_words : int
        ``D_L``, action words per decision.

    Members
    -------
    bytes : In(byte_signature())
        From :class:`~armreflex.rtl.gateware.spi.SpiSlave`.
    obs : Out(stream.Signature(signed(16)))
        To the accelerator's ``obs``.
    geo : Out(stream.Signature(signed(16)))
        To the accelerator's ``geo``.
    act : In(stream.Signature(signed(16)))
        From the accelerator's ``act``.
    acc_busy : In(1)
        Accelerator ``busy``.
    acc_status : In(2)
        Accelerator ``status``.
    acc_min_d2 : In(34)
        Accelerator ``min_d2``.
    acc_cycles : In(32)
        Accelerator ``cycles``.
    acc_decisions : In(32)
        Accelerator ``decisions``.
    inflight : Out(1)
        A decision is running (flag bit 0).
    done : Out(1)
        The last decision's action words are held (flag bit 1).
    error : Out(1)
        Sticky error (flag bit 2).
    """

    def __init__(self, obs_words: int, geo_words: int, act_words: int) -> None:
        for name, v in (("obs_words", obs_words), ("geo_words", geo_words),
                        ("act_words", act_words)):
            if int(v) < 1:
                raise ValueError(f"HostLink: {name} must be ≥ 1, got {v}")
        self.obs_words, self.geo_words, self.act_words = int(obs_words), int(geo_words), int(
            act_words)
        super().__init__({
            "bytes": In(byte_signature()),
            "obs": Out(stream.Signature(WORD)),
            "geo": Out(stream.Signature(WORD)),
            "act": In(stream.Signature(WORD)),
            "acc_busy": In(1), "acc_status": In(2), "acc_min_d2": In(unsigned(D2_BITS)),
            "acc_cycles": In(32), "acc_decisions": In(32),
            "inflight": Out(1), "done": Out(1), "error": Out(1),
        })

    @property
    def resp_bytes(self) -> int:
        """Length of the longest read response (READ_RESULT)."""
        return response_bytes(Command.READ_RESULT, self.act_words)

    def elaborate(self, platform):
        m = Module()
        b = self.bytes
        ofifo, gfifo, clears = self._request_fifos(m)
        act, beat = self._action_words(m)
        fields = self._read_fields(m, act)
        nbits = 8 * self.resp_bytes
        resp = Signal(nbits)
        m.d.comb += b.tx_data.eq(resp[nbits - 8:])

        cmd = Signal(8)
        hi = Signal(8)
        phase = Signal()
        widx = Signal(range(self.obs_words + self.geo_words + 1))
        start = Signal()  # registered: the START check sees the FIFO levels after the last push
        word = Signal(16)
        m.d.comb += [word.eq(Cat(b.rx_data, hi)), ofifo.w_data.eq(word), gfifo.w_data.eq(word)]

        with m.If(start):
            whole = (ofifo.level == self.obs_words) & (gfifo.level == self.geo_words)
            with m.If(~self.inflight & whole):
                m.d.sync += [self.inflight.eq(1), self.done.eq(0), beat.eq(0)]
            with m.Else():
                m.d.sync += self.error.eq(1)
        m.d.sync += start.eq(0)

        with m.If(b.rx_valid & b.rx_first):
            m.d.sync += [cmd.eq(b.rx_data), phase.eq(0), widx.eq(0)]
            self._command_byte(m, fields, resp, nbits, start, clears)
        with m.Elif(b.rx_valid):
            m.d.sync += resp.eq(resp << 8)
            self._payload_byte(m, (ofifo, gfifo), cmd, hi, phase, widx, start)
        return m

    def _request_fifos(self, m: Module) -> tuple[SyncFIFOBuffered, SyncFIFOBuffered,
                                                 tuple[Signal, Signal]]:
        """The observation and geometry FIFOs, drained into ``obs``/``geo`` while in flight.

        Returns the two FIFOs and their clear strobes (``clear_obs``,
        ``clear_geo``): a write command empties the FIFO(s) it writes, so a
        request can always be rewritten.
        """
        clear_obs, clear_geo = Signal(), Signal()
        ofifo = SyncFIFOBuffered(width=16, depth=self.obs_words)
        gfifo = SyncFIFOBuffered(width=16, depth=self.geo_words)
        m.submodules.obs_fifo = ResetInserter(clear_obs)(ofifo)
        m.submodules.geo_fifo = ResetInserter(clear_geo)(gfifo)
        for fifo, s in ((ofifo, self.obs), (gfifo, self.geo)):
            m.d.comb += [s.valid.eq(fifo.r_rdy & self.inflight), s.payload.eq(fifo.r_data),
                         fifo.r_en.eq(s.ready & self.inflight)]
        return ofifo, gfifo, (clear_obs, clear_geo)

    def _action_words(self, m: Module) -> tuple[Array, Signal]:
        """The action-word registers, filled in order while in flight, and their beat counter.

        The last word ends the decision: ``inflight`` falls and ``done`` rises.
        """
        act = Array(Signal(WORD, name=f"act{i}") for i in range(self.act_words))
        beat = Signal(range(self.act_words + 1))
        m.d.comb += self.act.ready.eq(self.inflight)
        with m.If(self.act.valid & self.act.ready):
            m.d.sync += [act[beat].eq(self.act.payload), beat.eq(beat + 1)]
            with m.If(beat == self.act_words - 1):
                m.d.sync += [self.inflight.eq(0), self.done.eq(1), beat.eq(0)]
        return act, beat

    def _read_fields(self, m: Module, act: Array) -> dict:
        """The fields each read command sends, most significant first, by command."""
        flags = Signal(8)
        m.d.comb += flags.eq(Cat(self.inflight, self.done, self.error, self.acc_status,
                                 self.acc_busy))
        min_d2 = Signal(8 * MIN_D2_BYTES)
        m.d.comb += min_d2.eq(self.acc_min_d2)
        act_be = [a.as_unsigned() for a in act]
        return {
            Command.READ_STATUS: [flags, self.acc_decisions],
            Command.READ_ACTION: act_be,
            Command.READ_CYCLES: [self.acc_cycles],
            Command.READ_MIN_D2: [min_d2],
            Command.READ_RESULT: [flags, *act_be, min_d2, self.acc_cycles],
        }

    def _command_byte(self, m: Module, fields: dict, resp: Signal, nbits: int, start: Signal,
                      clears: tuple[Signal, Signal]) -> None:
        """Decode a frame's first byte, the command.

        A read loads its response into ``resp`` (READ_STATUS also clears the
        sticky error); START raises ``start``; a write clears the FIFO(s) it
        writes, or sets the error while a decision is in flight; an unknown
        command sets the error.
        """
        b = self.bytes
        clear_obs, clear_geo = clears
        with m.Switch(b.rx_data):
            for code, parts in fields.items():
                with m.Case(code):
                    packed = Cat(*reversed(parts))
                    m.d.sync += resp.eq(packed << (nbits - len(packed)))
                    if code == Command.READ_STATUS:
                        m.d.sync += self.error.eq(0)
            with m.Case(Command.START):
                m.d.sync += start.eq(1)
            with m.Case(Command.WRITE_OBS, Command.WRITE_GEO, Command.WRITE_REQUEST):
                with m.If(self.inflight):
                    m.d.sync += self.error.eq(1)
                with m.Else():
                    m.d.comb += [
                        clear_obs.eq(b.rx_data != Command.WRITE_GEO),
                        clear_geo.eq(b.rx_data != Command.WRITE_OBS),
                    ]
            with m.Default():
                m.d.sync += self.error.eq(1)

    def _payload_byte(self, m: Module, fifos: tuple[SyncFIFOBuffered, SyncFIFOBuffered],
                      cmd: Signal, hi: Signal, phase: Signal, widx: Signal,
                      start: Signal) -> None:
        """A byte after the command: under a write, half of a big-endian word.

        The high byte waits in ``hi``; the low byte pushes the word into the
        observation FIFO (WRITE_OBS, or the first ``obs_words`` words of
        WRITE_REQUEST) or the geometry FIFO. A push while in flight or into a
        full FIFO sets the error; WRITE_REQUEST's last word raises ``start``.
        """
        b = self.bytes
        ofifo, gfifo = fifos
        with m.If((cmd == Command.WRITE_OBS) | (cmd == Command.WRITE_GEO)
                  | (cmd == Command.WRITE_REQUEST)):
            m.d.sync += phase.eq(~phase)
            with m.If(~phase):
                m.d.sync += hi.eq(b.rx_data)
            with m.Elif(self.inflight):
                m.d.sync += self.error.eq(1)
            with m.Else():
                to_obs = (cmd == Command.WRITE_OBS) | (
                    (cmd == Command.WRITE_REQUEST) & (widx < self.obs_words))
                with m.If(to_obs):
                    m.d.comb += ofifo.w_en.eq(1)
                    with m.If(~ofifo.w_rdy):
                        m.d.sync += self.error.eq(1)
                with m.Else():
                    m.d.comb += gfifo.w_en.eq(1)
                    with m.If(~gfifo.w_rdy):
                        m.d.sync += self.error.eq(1)
                m.d.sync += widx.eq(widx + 1)
                with m.If((cmd == Command.WRITE_REQUEST)
                          & (widx == self.obs_words + self.geo_words - 1)):
                    m.d.sync += start.eq(1)


__all__ = ["STATUS_SHIFT", "Command", "Flag", "HostLink", "parse_result", "request_frame",
           "response_bytes"]
