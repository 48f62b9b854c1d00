"""The host-link protocol (command decoder, FIFOs, flags) over SPI, in the Amaranth simulator."""

from __future__ import annotations

import numpy as np
import pytest
from amaranth.sim import Simulator
from armreflex.hw_model import codec
from armreflex.rtl.flow.synth import DRIFT_LANES, drift_image
from armreflex.rtl.gateware.board_top import SpiAccelerator
from armreflex.rtl.gateware.host_link import (
    Command,
    Flag,
    HostLink,
    parse_result,
    request_frame,
    response_bytes,
)
from armreflex.rtl.gateware.top import accelerator_latency
from armreflex.rtl.harness import vectors

from tests.gateware.test_spi import spi_transfer

HALF = 4


def words(cmd: Command, ws) -> bytes:
    return bytes([cmd]) + b"".join(int(w).to_bytes(2, "big", signed=True) for w in ws)


def run(script):
    """Run ``script(ctx, xfer)`` against the SPI-linked drift image; ``xfer(bytes) -> bytes``."""
    img = drift_image()
    dut = SpiAccelerator(img, DRIFT_LANES)

    async def tb(ctx):
        ctx.set(dut.cs_n, 1)
        await ctx.tick().repeat(4)

        async def xfer(data: bytes) -> bytes:
            return await spi_transfer(ctx, dut, data, HALF)

        await script(ctx, xfer)

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(tb)
    sim.run()
    return img


def status_cmd() -> bytes:
    return bytes([Command.READ_STATUS] + [0] * response_bytes(Command.READ_STATUS, 1))


def test_errors_are_flagged_and_cleared_by_read_status():
    seen = []

    async def script(ctx, xfer):
        seen.append((await xfer(status_cmd()))[1])          # after reset: nothing set
        await xfer(bytes([Command.START]))                   # no request buffered
        seen.append((await xfer(status_cmd()))[1])
        seen.append((await xfer(status_cmd()))[1])           # cleared by the read before
        await xfer(bytes([0x55]))                            # unknown command
        seen.append((await xfer(status_cmd()))[1])

    run(script)
    assert seen[0] == 0
    assert seen[1] & Flag.ERROR and not seen[1] & Flag.INFLIGHT
    assert seen[2] == 0
    assert seen[3] & Flag.ERROR


def test_separate_writes_rewrite_and_start():
    """WRITE_OBS twice (the second replaces the first), WRITE_GEO, START, READ_ACTION."""
    img = drift_image()
    vec = vectors.random_vectors(img, 1, seed=9)
    geo = codec.encode_geometry(img, vec["spheres"], vec["obstacles"], vec["valid"])[0]
    want = vectors.expected(img, vec)
    got = {}

    async def script(ctx, xfer):
        await xfer(words(Command.WRITE_OBS, [1234] * img.obs_dim))
        await xfer(words(Command.WRITE_OBS, vec["obs"][0]))
        await xfer(words(Command.WRITE_GEO, geo))
        await xfer(bytes([Command.START]))
        await ctx.tick().repeat(4 * accelerator_latency(img, DRIFT_LANES))
        st = await xfer(status_cmd())
        act = await xfer(bytes([Command.READ_ACTION] + [0] * 2 * img.act_dim))
        cyc = await xfer(bytes([Command.READ_CYCLES, 0, 0, 0, 0]))
        d2 = await xfer(bytes([Command.READ_MIN_D2] + [0] * 5))
        await xfer(words(Command.WRITE_OBS, vec["obs"][0]))   # allowed again when done
        st2 = await xfer(status_cmd())
        got.update(st=st, act=act, cyc=cyc, d2=d2, st2=st2)

    run(script)
    st = got["st"][1]
    assert st & Flag.DONE and not st & (Flag.ERROR | Flag.INFLIGHT)
    assert (st >> 3) & 3 == want["status"][0]
    assert int.from_bytes(got["st"][2:], "big") == 1
    action = [int.from_bytes(got["act"][1 + 2 * i:3 + 2 * i], "big", signed=True)
              for i in range(img.act_dim)]
    np.testing.assert_array_equal(action, want["action"][0])
    assert int.from_bytes(got["cyc"][1:], "big") == accelerator_latency(img, DRIFT_LANES)
    assert int.from_bytes(got["d2"][1:], "big") == want["min_d2"][0]
    assert not got["st2"][1] & Flag.ERROR


def test_host_side_framing():
    frame = request_frame([1, -2], [32767])
    assert frame == bytes([Command.WRITE_REQUEST, 0, 1, 0xFF, 0xFE, 0x7F, 0xFF])
    with pytest.raises(ValueError, match="40000"):
        request_frame([40000], [])
    n = response_bytes(Command.READ_RESULT, 2)
    assert n == 1 + 4 + 5 + 4
    r = parse_result(bytes([0x12, 0xFF, 0xFF, 0, 7, 0, 0, 0, 1, 2, 0, 0, 0, 66]), 2)
    assert r == {"flags": 0x12, "status": 2, "action": [-1, 7], "min_d2": 258, "cycles": 66}
    with pytest.raises(ValueError, match="13 bytes"):
        parse_result(bytes(13), 2)
    with pytest.raises(ValueError, match="obs_words"):
        HostLink(0, 1, 1)
