"""The SPI slave in the Amaranth simulator: bytes in, bytes out, at the top SCLK and below."""

from __future__ import annotations

import pytest
from amaranth.sim import Simulator
from armreflex.rtl.gateware.spi import SCLK_DIVISOR, SYNC_CYCLES, SpiSlave, max_sclk_hz


async def spi_transfer(ctx, dut, data: bytes, half: int, skew: int = 0) -> bytes:
    """One mode-0 transaction as a master bit-banging ``dut``'s pins; returns MISO bytes.

    ``half`` is the SCLK half period in system clock cycles; ``skew`` shifts
    MOSI changes that many cycles after the SCLK fall.
    """
    ctx.set(dut.cs_n, 0)
    await ctx.tick().repeat(half)
    got = bytearray()
    for byte in data:
        v = 0
        for i in range(8):
            if skew:
                await ctx.tick().repeat(skew)
            ctx.set(dut.mosi, (byte >> (7 - i)) & 1)
            await ctx.tick().repeat(half - skew)
            ctx.set(dut.sclk, 1)
            v = (v << 1) | ctx.get(dut.miso)  # the master samples MISO on its rising edge
            await ctx.tick().repeat(half)
            ctx.set(dut.sclk, 0)
        got.append(v)
    await ctx.tick().repeat(half)
    ctx.set(dut.cs_n, 1)
    await ctx.tick().repeat(half)
    return bytes(got)


def run_echo(transactions: list[bytes], half: int) -> tuple[list[bytes], list[tuple[int, int]]]:
    """The slave with ``tx_data`` = last received byte + 1; MISO bytes and (byte, first) pairs."""
    dut = SpiSlave()
    seen: list[tuple[int, int]] = []
    replies: list[bytes] = []

    async def echo(ctx):
        async for _clk, _rst, rx_valid, data, first in ctx.tick().sample(dut.bytes.rx_valid,
                                                                          dut.bytes.rx_data,
                                                                          dut.bytes.rx_first):
            if rx_valid:
                seen.append((data, first))
                ctx.set(dut.bytes.tx_data, (data + 1) & 0xFF)

    async def master(ctx):
        await ctx.tick().repeat(4)
        for t in transactions:
            replies.append(await spi_transfer(ctx, dut, t, half))

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_process(echo)
    sim.add_testbench(master)
    sim.run_until(1e-8 * (200 + sum(len(t) for t in transactions) * 16 * half + 100))
    return replies, seen


@pytest.mark.parametrize("half", [SCLK_DIVISOR // 2, 7])
def test_bytes_both_ways(half):
    txs = [bytes([0x81, 0x00, 0x7F, 0xFF]), bytes([0xA5, 0x5A])]
    replies, seen = run_echo(txs, half)
    assert seen == [(0x81, 1), (0x00, 0), (0x7F, 0), (0xFF, 0), (0xA5, 1), (0x5A, 0)]
    # byte k+1 carries tx_data as set after byte k; the first byte of a transaction is 0x00
    assert replies == [bytes([0x00, 0x82, 0x01, 0x80]), bytes([0x00, 0xA6])]


def test_too_fast_sclk_corrupts_miso():
    """Below the documented half period (4 cycles) MISO is late: the limit is real."""
    replies, _ = run_echo([bytes([0x81, 0x00, 0x7F])], half=2)
    assert replies != [bytes([0x00, 0x82, 0x01])]


def test_documented_limits():
    dut = SpiSlave()
    Simulator(dut)  # elaborates it
    assert dut.latency == SYNC_CYCLES == 3
    assert max_sclk_hz(75e6) == 75e6 / 8
