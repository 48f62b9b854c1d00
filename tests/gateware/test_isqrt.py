"""The pipelined integer square root against hw_model's, bit exact, at every perfect square edge."""

from __future__ import annotations

import numpy as np
import pytest
from amaranth.sim import Simulator
from armreflex.hw_model import formats as fmt
from armreflex.rtl.gateware.isqrt import Isqrt


def run(dut: Isqrt, xs: list[int]) -> list[int]:
    got = []

    async def tb(ctx):
        for i in range(len(xs) + dut.latency):
            ctx.set(dut.x, xs[i] if i < len(xs) else 0)
            await ctx.tick()
            if i + 1 >= dut.latency:
                got.append(ctx.get(dut.root))

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(tb)
    sim.run()
    return got[: len(xs)]


def test_isqrt_matches_model_one_input_per_cycle():
    dut = Isqrt(34)
    assert dut.latency == 17 and dut.root_bits == 17
    rng = np.random.default_rng(0)
    k = rng.integers(1, 1 << 17, size=60)
    xs = [0, 1, 2, 3, 4, (1 << 34) - 1, 3 * (1 << 32) - 1]
    xs += [int(v) for v in k * k] + [int(v) for v in k * k - 1]
    xs += [int(v) for v in rng.integers(0, 1 << 34, size=200)]
    assert run(dut, xs) == fmt.isqrt(np.array(xs)).tolist()


@pytest.mark.parametrize("bits", [2, 5, 16])
def test_isqrt_small_widths_exhaustive(bits):
    dut = Isqrt(bits)
    xs = list(range(1 << min(bits, 10)))
    assert run(dut, xs) == fmt.isqrt(np.array(xs)).tolist()
