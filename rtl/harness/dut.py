"""cocotb side of the harness: DUT start-up and one decision through :class:`StreamDriver`.

Shared by the batch testbench (:mod:`armreflex.rtl.harness.batch_bench`) and
the in-the-loop server (:mod:`armreflex.rtl.harness.loop_bench`). Imported
only inside a cocotb simulation.
"""

from __future__ import annotations

from collections.abc import Iterable

import cocotb
from armreflex.hw_model.codec import Reply
from armreflex.hw_model.interlock import Status
from armreflex.rtl.harness.streams import StreamDriver, StreamTimeoutError
from cocotb.clock import Clock
from cocotb.handle import Immediate
from cocotb.triggers import ClockCycles, FallingEdge, First, RisingEdge
from cocotb.utils import get_sim_time

PERIOD_NS = 10
RESET_CYCLES = 3
PORTS = ("clk", "rst", "obs__valid", "obs__payload", "obs__ready", "geo__valid", "geo__payload",
         "geo__ready", "act__valid", "act__payload", "act__ready", "cfg__en", "cfg__addr",
         "cfg__data", "status", "min_d2", "cycles", "busy", "decisions")
INPUTS = ("obs__valid", "obs__payload", "geo__valid", "geo__payload", "act__ready", "cfg__en",
          "cfg__addr", "cfg__data")


class Dut:
    """Handles of the exported top, with write-if-changed input driving.

    Parameters
    ----------
    dut : cocotb handle
        The top level.
    """

    def __init__(self, dut) -> None:
        self.h = {name: getattr(dut, name) for name in PORTS}
        self._shadow: dict[str, int] = {}

    def put(self, name: str, value: int) -> None:
        """Drive an input now (handle writes dominate the per-cycle cost: skip unchanged)."""
        if self._shadow.get(name) != value:
            self.h[name].value = Immediate(value)
            self._shadow[name] = value

    def get(self, name: str) -> int:
        """An output, unsigned."""
        return int(self.h[name].value)

    async def start(self) -> None:
        """Drive every input from time 0, start the clock, reset for three cycles.

        Reset is released on a falling edge (Amaranth's Verilog starts with X
        under Icarus ``-g2012``).
        """
        for name in INPUTS:
            self.h[name].value = 0
            self._shadow[name] = 0
        self.h["rst"].value = 1
        cocotb.start_soon(Clock(self.h["clk"], PERIOD_NS, unit="ns", impl="gpi").start())
        for _ in range(RESET_CYCLES):
            await FallingEdge(self.h["clk"])
        self.h["rst"].value = 0
        self._shadow["rst"] = 0

    async def reset(self) -> None:
        """Assert reset for three cycles with every stream idle."""
        self.idle()
        self.put("rst", 1)
        for _ in range(RESET_CYCLES):
            await FallingEdge(self.h["clk"])
        self.put("rst", 0)

    def idle(self) -> None:
        """Sources not valid, sink not ready."""
        for name in ("obs__valid", "geo__valid", "act__ready"):
            self.put(name, 0)

    def reply(self, action: list[int]) -> Reply:
        """The registers after a decision's last beat, as a codec reply."""
        return Reply(action, Status(self.get("status")), self.get("min_d2"), self.get("cycles"))

    async def decision(self, driver: StreamDriver, reset_cycle: int = -1) -> bool:
        """Run one decision (``obs``, ``geo`` in, ``act`` out) under ``driver``.

        Parameters
        ----------
        driver : StreamDriver
            Sources ``obs`` and ``geo``, sink ``act``.
        reset_cycle : int
            Assert reset this many cycles after the start (-1: never).

        Returns
        -------
        bool
            False when the reset interrupted the decision.

        Raises
        ------
        StreamTimeoutError
            When the decision is not done within ``driver.timeout_cycles``.
        """
        clk, start = self.h["clk"], get_sim_time("ns")
        while not driver.done:
            await FallingEdge(clk)
            t = round((get_sim_time("ns") - start) / PERIOD_NS)
            if 0 <= reset_cycle <= t:
                await self.reset()
                return False
            act_valid = self.get("act__valid")
            if driver.inputs_done and not act_valid:
                # computing: skip ahead to the first action word, the reset point or the timeout
                self.idle()
                budget = driver.timeout_cycles - t
                if budget <= 0:
                    raise StreamTimeoutError(f"no action word {driver.timeout_cycles} cycles "
                                             "after the decision started (DUT deadlocked?)")
                wait = budget if reset_cycle < 0 else max(1, min(budget, reset_cycle - t))
                await First(RisingEdge(self.h["act__valid"]), ClockCycles(clk, wait))
                continue
            driver.cycles = t
            d = driver.step({"obs": self.get("obs__ready"), "geo": self.get("geo__ready")},
                            act_valid, lambda: self.h["act__payload"].value.to_signed())
            for name in ("obs", "geo"):
                self.put(f"{name}__valid", d.valid[name])
                if d.valid[name]:
                    self.put(f"{name}__payload", d.payload[name])
            self.put("act__ready", d.ready)
        await FallingEdge(clk)
        self.idle()
        return True

    async def write_config(self, writes: Iterable[tuple[int, int]]) -> None:
        """Load (address, value) pairs through the configuration port."""
        for addr, data in writes:
            await FallingEdge(self.h["clk"])
            self.put("cfg__en", 1)
            self.put("cfg__addr", int(addr))
            self.put("cfg__data", int(data))
        await FallingEdge(self.h["clk"])
        self.put("cfg__en", 0)


__all__ = ["PERIOD_NS", "Dut", "StreamTimeoutError"]
