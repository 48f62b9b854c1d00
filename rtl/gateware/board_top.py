"""The accelerator behind the SPI host link, and its top level for a ULX3S-25F board.

:class:`SpiAccelerator` is SPI slave + :class:`~.host_link.HostLink` +
:class:`~.top.Accelerator` with plain one-bit SPI ports: what the cocotb
host-link test simulates. :class:`BoardTop` adds the board: the 25 MHz
oscillator, an EHXPLLL to the system clock, a reset held until the PLL
locks, the SPI pins on the GPIO header (:data:`HOST_SPI_PINS`) and the LEDs
(:data:`LEDS`).
"""

from __future__ import annotations

from amaranth.hdl import ClockDomain, ClockSignal, Instance, Module, Signal
from amaranth.lib import wiring
from amaranth.lib.cdc import ResetSynchronizer
from amaranth.lib.wiring import In, Out, connect
from armreflex.hw_model.codec import image_geometry_length
from armreflex.hw_model.image import AcceleratorImage
from armreflex.hw_model.interlock import Status
from armreflex.rtl.gateware.host_link import HostLink
from armreflex.rtl.gateware.spi import SpiSlave
from armreflex.rtl.gateware.top import Accelerator, accelerator_latency

BOARD_CLK_HZ = 25e6
#: 25 MHz · 13 / 4: the shipped 69-64-64-6 actor's 393 cycles take 4.837 µs (≤ 5 µs from
#: 78.6 MHz up), with room below the placements' Fmax for the seed spread (seed 2: 88.9 MHz);
#: docs/board.md gives the seeds it is timed at
DEFAULT_SYS_CLK_HZ = 81.25e6
#: SPI signal → ULX3S GPIO connector pin (amaranth-boards ``gpio`` 0; silkscreen GP0…GP3).
HOST_SPI_PINS = {"cs_n": "0+", "clk": "1+", "copi": "2+", "cipo": "3+"}
#: LED index → what it shows.
LEDS = {0: "decision in flight", 1: "result held (done)", 2: "error flag",
        3: "last status SLOW", 4: "last status STOP", 5: "PLL locked", 7: "heartbeat (~1 Hz)"}

_VCO_HZ = (400e6, 800e6)
_PFD_HZ = (3.125e6, 400e6)


def pll_params(f_in_hz: float, f_out_hz: float) -> dict[str, int]:
    """EHXPLLL dividers for an exact ``f_out_hz`` from ``f_in_hz`` (CLKOP feedback).

    Parameters
    ----------
    f_in_hz, f_out_hz : float
        Reference and output frequencies, Hz.

    Returns
    -------
    dict
        ``CLKI_DIV``, ``CLKFB_DIV``, ``CLKOP_DIV``, ``CLKOP_CPHASE`` (as
        yowasp-ecppll computes them: 25 → 75 MHz gives 1, 3, 8, 4).

    Raises
    ------
    ValueError
        When no divider set gives exactly ``f_out_hz`` within the VCO and PFD ranges.
    """
    for clki in range(1, 129):
        pfd = f_in_hz / clki
        if not _PFD_HZ[0] <= pfd <= _PFD_HZ[1]:
            continue
        for fb in range(1, 81):
            if abs(pfd * fb - f_out_hz) > 1e-3:
                continue
            ops = [op for op in range(1, 129) if _VCO_HZ[0] <= f_out_hz * op <= _VCO_HZ[1]]
            if ops:  # the VCO nearest the middle of its range, as yowasp-ecppll picks it
                op = min(ops, key=lambda o: abs(f_out_hz * o - sum(_VCO_HZ) / 2))
                return {"CLKI_DIV": clki, "CLKFB_DIV": fb, "CLKOP_DIV": op,
                        "CLKOP_CPHASE": op // 2}
    raise ValueError(f"sys_clk_hz: no EHXPLLL setting gives exactly {f_out_hz:.0f} Hz "
                     f"from {f_in_hz:.0f} Hz")


class SpiAccelerator(wiring.Component):
    """The accelerator reached through the SPI host link, one clock domain.

    Parameters
    ----------
    image : AcceleratorImage
        The actor (weights initialised from it).
    lanes : int
        MAC lanes.

    Members
    -------
    sclk, cs_n, mosi : In(1)
        SPI from the host (asynchronous).
    miso : Out(1)
        SPI to the host.
    miso_oe : Out(1)
        Drive MISO.
    inflight, done, error : Out(1)
        Host-link flags (see :mod:`~.host_link`).
    status : Out(2)
        Interlock status of the last decision.
    """

    def __init__(self, image: AcceleratorImage, lanes: int) -> None:
        self.image, self.lanes = image, lanes
        self.geo_words = image_geometry_length(image)
        super().__init__({
            "sclk": In(1), "cs_n": In(1, init=1), "mosi": In(1),
            "miso": Out(1), "miso_oe": Out(1),
            "inflight": Out(1), "done": Out(1), "error": Out(1), "status": Out(2),
        })

    @property
    def latency(self) -> int:
        """Compute cycles per decision, START to the last action word held."""
        return accelerator_latency(self.image, self.lanes)

    def elaborate(self, platform):
        m = Module()
        m.submodules.spi = spi = SpiSlave()
        m.submodules.link = link = HostLink(self.image.obs_dim, self.geo_words,
                                            self.image.act_dim)
        m.submodules.accel = acc = Accelerator(self.image, self.lanes)
        connect(m, spi.bytes, link.bytes)
        connect(m, link.obs, acc.obs)
        connect(m, link.geo, acc.geo)
        connect(m, acc.act, link.act)
        m.d.comb += [
            spi.sclk.eq(self.sclk), spi.cs_n.eq(self.cs_n), spi.mosi.eq(self.mosi),
            self.miso.eq(spi.miso), self.miso_oe.eq(spi.miso_oe),
            link.acc_busy.eq(acc.busy), link.acc_status.eq(acc.status),
            link.acc_min_d2.eq(acc.min_d2), link.acc_cycles.eq(acc.cycles),
            link.acc_decisions.eq(acc.decisions),
            self.inflight.eq(link.inflight), self.done.eq(link.done),
            self.error.eq(link.error), self.status.eq(acc.status),
        ]
        return m


def host_spi_resource():
    """The ``host_spi`` resource (peripheral role) on the ULX3S GPIO header, LVCMOS33."""
    from amaranth.build import Attrs
    from amaranth_boards.resources import SPIResource

    p = HOST_SPI_PINS
    return SPIResource("host_spi", 0, cs_n=p["cs_n"], clk=p["clk"], copi=p["copi"],
                       cipo=p["cipo"], conn=("gpio", 0), role="peripheral",
                       attrs=Attrs(IO_TYPE="LVCMOS33"))


class BoardTop(wiring.Component):
    """ULX3S-25F top: PLL, reset, SPI pins, LEDs around :class:`SpiAccelerator`.

    The platform must carry :func:`host_spi_resource`
    (:func:`armreflex.rtl.flow.board.board_platform` adds it).

    Parameters
    ----------
    image : AcceleratorImage
        The actor.
    lanes : int
        MAC lanes.
    sys_clk_hz : float
        System clock made by the PLL from the 25 MHz oscillator.

    Members
    -------
    (none: everything is on platform resources)
    """

    def __init__(self, image: AcceleratorImage, lanes: int,
                 sys_clk_hz: float = DEFAULT_SYS_CLK_HZ) -> None:
        self.image, self.lanes, self.sys_clk_hz = image, lanes, float(sys_clk_hz)
        self.pll = pll_params(BOARD_CLK_HZ, self.sys_clk_hz)
        super().__init__({})

    def elaborate(self, platform):
        m = Module()
        clk25 = platform.request("clk25", 0)
        pll_clk, locked = Signal(name="pll_clk"), Signal(name="pll_locked")
        p = self.pll
        m.submodules.pll = Instance(
            "EHXPLLL",
            a_FREQUENCY_PIN_CLKI=str(int(BOARD_CLK_HZ / 1e6)),
            a_FREQUENCY_PIN_CLKOP=f"{self.sys_clk_hz / 1e6:g}",
            a_ICP_CURRENT="12", a_LPF_RESISTOR="8", a_MFG_ENABLE_FILTEROPAMP="1",
            a_MFG_GMCREF_SEL="2",
            p_PLLRST_ENA="DISABLED", p_INTFB_WAKE="DISABLED", p_STDBY_ENABLE="DISABLED",
            p_DPHASE_SOURCE="DISABLED", p_OUTDIVIDER_MUXA="DIVA", p_OUTDIVIDER_MUXB="DIVB",
            p_OUTDIVIDER_MUXC="DIVC", p_OUTDIVIDER_MUXD="DIVD",
            p_CLKI_DIV=p["CLKI_DIV"], p_CLKOP_ENABLE="ENABLED", p_CLKOP_DIV=p["CLKOP_DIV"],
            p_CLKOP_CPHASE=p["CLKOP_CPHASE"], p_CLKOP_FPHASE=0, p_FEEDBK_PATH="CLKOP",
            p_CLKFB_DIV=p["CLKFB_DIV"],
            i_RST=0, i_STDBY=0, i_CLKI=clk25.i, o_CLKOP=pll_clk, i_CLKFB=pll_clk,
            i_PHASESEL0=0, i_PHASESEL1=0, i_PHASEDIR=1, i_PHASESTEP=1, i_PHASELOADREG=1,
            i_PLLWAKESYNC=0, i_ENCLKOP=0, o_LOCK=locked,
        )
        m.domains.sync = ClockDomain("sync")
        m.d.comb += ClockSignal("sync").eq(pll_clk)
        m.submodules.rst_sync = ResetSynchronizer(~locked, domain="sync")
        platform.add_clock_constraint(pll_clk, self.sys_clk_hz)

        m.submodules.core = core = SpiAccelerator(self.image, self.lanes)
        spi = platform.request("host_spi", 0)
        m.d.comb += [
            core.sclk.eq(spi.clk.i), core.cs_n.eq(spi.cs.i == 0), core.mosi.eq(spi.copi.i),
            spi.cipo.o.eq(core.miso), spi.cipo.oe.eq(core.miso_oe),
        ]
        heart = Signal(range(int(self.sys_clk_hz)))
        beat = Signal()
        with m.If(heart == int(self.sys_clk_hz) // 2 - 1):
            m.d.sync += [heart.eq(0), beat.eq(~beat)]
        with m.Else():
            m.d.sync += heart.eq(heart + 1)
        shows = {0: core.inflight, 1: core.done, 2: core.error, 3: core.status == Status.SLOW,
                 4: core.status == Status.STOP, 5: locked, 7: beat}
        for i, sig in shows.items():
            m.d.comb += platform.request("led", i).o.eq(sig)
        return m


__all__ = ["BOARD_CLK_HZ", "DEFAULT_SYS_CLK_HZ", "HOST_SPI_PINS", "LEDS", "BoardTop",
           "SpiAccelerator", "host_spi_resource", "pll_params"]
