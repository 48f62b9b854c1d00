"""An SPI slave (mode 0, MSB first) clocked by the system clock.

SCLK, CS_n and MOSI are asynchronous to the system clock. Each goes through a
two-flip-flop synchroniser (:class:`amaranth.lib.cdc.FFSynchronizer`); SCLK
edges are then detected in the system clock domain, MOSI is sampled on a
detected rising edge and MISO changes on a detected falling edge. Nothing is
clocked by SCLK, so the block needs no clock-domain crossing beyond the
synchronisers and no timing constraint on SCLK.

Timing, with ``T`` the system clock period:

* a pin change is seen :data:`SYNC_CYCLES` (3) cycles later at most
  (two synchroniser stages plus the edge register);
* MISO changes at most ``SYNC_CYCLES·T`` after SCLK falls, and the master
  samples it half an SCLK period after the fall, so each SCLK half period
  must be at least ``(SYNC_CYCLES + 1)·T``: **f_SCLK ≤ f_sys / 8**
  (:func:`max_sclk_hz`), which leaves one ``T`` for pad and board delays;
* CS_n must fall at least ``4·T`` before the first SCLK rise and stay high at
  least ``4·T`` between transactions.

The byte side (:func:`byte_signature`) hands every received byte to the
protocol layer (:class:`armreflex.rtl.gateware.host_link.HostLink`) with a
one-cycle ``rx_valid`` pulse, and sends ``tx_data`` as the next byte: it is
taken at the SCLK fall that ends a byte, at least ``4·T`` after that byte's
``rx_valid``, so a register updated on ``rx_valid`` is in time. The first
byte of a transaction is sent as 0x00.
"""

from __future__ import annotations

from amaranth.hdl import Cat, Module, Signal
from amaranth.lib import wiring
from amaranth.lib.cdc import FFSynchronizer
from amaranth.lib.wiring import In, Out

SYNC_STAGES = 2
SYNC_CYCLES = SYNC_STAGES + 1
SCLK_DIVISOR = 2 * (SYNC_CYCLES + 1)


def max_sclk_hz(sys_clk_hz: float) -> float:
    """Highest SCLK frequency the slave supports at a system clock of ``sys_clk_hz``.

    Parameters
    ----------
    sys_clk_hz : float
        System clock, Hz.

    Returns
    -------
    float
        ``sys_clk_hz / 8`` (see the module docstring for why).
    """
    return sys_clk_hz / SCLK_DIVISOR


def byte_signature() -> wiring.Signature:
    """The byte interface, as seen from the SPI slave (the protocol layer flips it).

    Members
    -------
    rx_data : Out(8)
        The byte just received (valid with ``rx_valid``).
    rx_valid : Out(1)
        One-cycle pulse per received byte.
    rx_first : Out(1)
        With ``rx_valid``: the byte is the first of its transaction (the command).
    tx_data : In(8)
        The byte to send next.
    """
    return wiring.Signature({
        "rx_data": Out(8), "rx_valid": Out(1), "rx_first": Out(1), "tx_data": In(8),
    })


class SpiSlave(wiring.Component):
    """SPI mode 0 slave with synchronised inputs.

    Members
    -------
    sclk : In(1)
        SPI clock from the master (asynchronous).
    cs_n : In(1)
        Chip select, active low (asynchronous).
    mosi : In(1)
        Master out, slave in (asynchronous).
    miso : Out(1)
        Slave out, master in.
    miso_oe : Out(1)
        Drive MISO (high while CS_n is low, as seen after the synchroniser).
    active : Out(1)
        A transaction is open (synchronised ``~cs_n``).
    bytes : Out(byte_signature())
        Received bytes and the next byte to send.
    """

    def __init__(self) -> None:
        super().__init__({
            "sclk": In(1), "cs_n": In(1, init=1), "mosi": In(1),
            "miso": Out(1), "miso_oe": Out(1), "active": Out(1),
            "bytes": Out(byte_signature()),
        })

    @property
    def latency(self) -> int:
        """System clock cycles from a pin change to the cycle that acts on it."""
        return SYNC_CYCLES

    def elaborate(self, platform):
        m = Module()
        sclk, cs_n, mosi = Signal(), Signal(init=1), Signal()
        m.submodules.sync_sclk = FFSynchronizer(self.sclk, sclk, stages=SYNC_STAGES)
        m.submodules.sync_cs = FFSynchronizer(self.cs_n, cs_n, stages=SYNC_STAGES, init=1)
        m.submodules.sync_mosi = FFSynchronizer(self.mosi, mosi, stages=SYNC_STAGES)
        sclk_d = Signal()
        m.d.sync += sclk_d.eq(sclk)
        rise, fall = Signal(), Signal()
        m.d.comb += [rise.eq(sclk & ~sclk_d), fall.eq(~sclk & sclk_d)]

        bit = Signal(range(8))
        shift_in = Signal(7)
        shift_out = Signal(8)
        first = Signal(init=1)
        b = self.bytes
        m.d.comb += [
            self.active.eq(~cs_n),
            self.miso_oe.eq(~cs_n),
            self.miso.eq(shift_out[7]),
            b.rx_data.eq(Cat(mosi, shift_in)),
            b.rx_first.eq(first),
        ]
        with m.If(cs_n):
            m.d.sync += [bit.eq(0), first.eq(1), shift_out.eq(0)]
        with m.Else():
            with m.If(rise):
                m.d.sync += [shift_in.eq(Cat(mosi, shift_in[:6])), bit.eq(bit + 1)]
                with m.If(bit == 7):
                    m.d.comb += b.rx_valid.eq(1)
                    m.d.sync += first.eq(0)
            with m.If(fall):
                with m.If(bit == 0):
                    m.d.sync += shift_out.eq(b.tx_data)
                with m.Else():
                    m.d.sync += shift_out.eq(shift_out << 1)
        return m


__all__ = ["SCLK_DIVISOR", "SYNC_CYCLES", "SpiSlave", "byte_signature", "max_sclk_hz"]
