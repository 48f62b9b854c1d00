"""The SPI-linked accelerator in the Amaranth simulator, and the ULX3S top's pins and PLL."""

from __future__ import annotations

import os

import numpy as np
import pytest
from amaranth.sim import Simulator
from armreflex.hw_model import codec
from armreflex.rtl.flow.synth import DRIFT_LANES, drift_image
from armreflex.rtl.gateware.board_top import (
    DEFAULT_SYS_CLK_HZ,
    HOST_SPI_PINS,
    BoardTop,
    SpiAccelerator,
    pll_params,
)
from armreflex.rtl.gateware.host_link import (
    Command,
    Flag,
    parse_result,
    request_frame,
    response_bytes,
)
from armreflex.rtl.gateware.top import accelerator_latency
from armreflex.rtl.harness import vectors

from tests.gateware.test_spi import spi_transfer

BOARD_BUILD_ENV = "ARMREFLEX_TEST_BOARD_BUILD"
HALF = 4  # SCLK half period in system clock cycles: the documented maximum SCLK


def run_link(image, lanes, vec):
    """Every vector through WRITE_REQUEST, a status poll and READ_RESULT over SPI."""
    dut = SpiAccelerator(image, lanes)
    geo = codec.encode_geometry(image, vec["spheres"], vec["obstacles"], vec["valid"])
    n_res = response_bytes(Command.READ_RESULT, image.act_dim)
    results, polls = [], []

    async def tb(ctx):
        ctx.set(dut.cs_n, 1)
        await ctx.tick().repeat(4)
        for b in range(len(vec["obs"])):
            await spi_transfer(ctx, dut, request_frame(vec["obs"][b], geo[b]), HALF)
            for _ in range(20):
                st = await spi_transfer(ctx, dut, bytes([Command.READ_STATUS, 0, 0, 0, 0, 0]),
                                        HALF)
                polls.append(st[1])
                if st[1] & Flag.DONE:
                    break
            assert st[1] & Flag.DONE, f"decision {b}: not done after 20 status polls"
            assert int.from_bytes(st[2:], "big") == b + 1, f"decision {b}: decisions counter"
            r = await spi_transfer(ctx, dut, bytes([Command.READ_RESULT] + [0] * n_res), HALF)
            results.append(parse_result(r[1:], image.act_dim))

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(tb)
    sim.run()
    return results, polls, dut.latency


def test_decisions_over_spi_match_model():
    img = drift_image()
    vec = vectors.random_vectors(img, 3, seed=5)
    want = vectors.expected(img, vec)
    results, polls, lat = run_link(img, DRIFT_LANES, vec)
    np.testing.assert_array_equal(np.array([r["action"] for r in results]), want["action"])
    np.testing.assert_array_equal([r["status"] for r in results], want["status"])
    np.testing.assert_array_equal([r["min_d2"] for r in results], want["min_d2"])
    assert lat == accelerator_latency(img, DRIFT_LANES)
    assert {r["cycles"] for r in results} == {lat}
    assert all(not (r["flags"] & (Flag.ERROR | Flag.INFLIGHT)) for r in results)
    assert all(r["flags"] & Flag.DONE for r in results)
    assert not any(p & Flag.ERROR for p in polls)


def test_pll_params():
    assert pll_params(25e6, 75e6) == {"CLKI_DIV": 1, "CLKFB_DIV": 3, "CLKOP_DIV": 8,
                                      "CLKOP_CPHASE": 4}  # yowasp-ecppll -i 25 -o 75
    # the default clock: 25 MHz / 4 · 13 = 81.25 MHz, VCO 568.75 MHz (yowasp-ecppll -i 25
    # -o 81.25 gives these dividers)
    assert pll_params(25e6, DEFAULT_SYS_CLK_HZ) == {"CLKI_DIV": 4, "CLKFB_DIV": 13,
                                                    "CLKOP_DIV": 7, "CLKOP_CPHASE": 3}
    # the 87.5 MHz of the interlock-bound build before: 25 MHz / 2 · 7
    assert pll_params(25e6, 87.5e6) == {"CLKI_DIV": 2, "CLKFB_DIV": 7, "CLKOP_DIV": 7,
                                        "CLKOP_CPHASE": 3}
    p = pll_params(25e6, 50e6)
    assert 25e6 / p["CLKI_DIV"] * p["CLKFB_DIV"] == 50e6
    assert 400e6 <= 50e6 * p["CLKOP_DIV"] <= 800e6
    with pytest.raises(ValueError, match="sys_clk_hz"):
        pll_params(25e6, 1e9)


def test_board_plan_has_pins_and_clock():
    pytest.importorskip("amaranth_boards")
    from armreflex.rtl.flow.board import board_platform

    platform = board_platform("ulx3s-25f")
    plan = platform.build(BoardTop(drift_image(), DRIFT_LANES), name="t", do_build=False)
    lpf = plan.files["t.lpf"]
    sites = {"cs_n": "B11", "clk": "A10", "copi": "A9", "cipo": "B9"}  # ULX3S GP0..GP3
    assert set(HOST_SPI_PINS) == set(sites)
    for sig, site in sites.items():
        port = "cs" if sig == "cs_n" else sig
        assert f'LOCATE COMP "host_spi_0__{port}__io" SITE "{site}"' in lpf, sig
    assert f'FREQUENCY NET "pll_clk" {DEFAULT_SYS_CLK_HZ} HZ' in lpf
    assert 'SITE "G2"' in lpf  # the 25 MHz oscillator
    assert "EHXPLLL" in plan.files["t.il"]
    with pytest.raises(ValueError, match="--board"):
        board_platform("nosuch")


def test_latency_report_counts_the_link():
    from armreflex.rtl.flow.board import latency_report, request_bytes, result_bytes

    img = drift_image()
    geo = codec.geometry_length(img.n_spheres, img.n_obstacles)
    assert request_bytes(img) == 1 + 2 * (img.obs_dim + geo)
    assert result_bytes(img) == 1 + 1 + 2 * img.act_dim + 5 + 4
    lat = latency_report(img, DRIFT_LANES, 50e6, fmax_mhz=100.0)
    cycles = accelerator_latency(img, DRIFT_LANES)
    assert lat["compute_cycles"] == cycles
    assert lat["compute_us_at_sys_clk"] == cycles / 50.0
    assert lat["compute_us_at_median_fmax"] == cycles / 100.0
    assert lat["sclk_mhz"] == 50 / 8
    bits = 8 * (request_bytes(img) + result_bytes(img))
    assert lat["link_us"] == pytest.approx(bits / 6.25 + lat["link_overhead_cycles"] / 50.0)
    assert lat["end_to_end_us"] == lat["link_us"] + lat["compute_us_at_sys_clk"]
    slow = latency_report(img, DRIFT_LANES, 50e6, sclk_hz=1e6)
    assert slow["link_us"] > lat["link_us"]
    with pytest.raises(ValueError, match="sclk_hz"):
        latency_report(img, DRIFT_LANES, 50e6, sclk_hz=7e6)


@pytest.mark.slow
@pytest.mark.skipif(os.environ.get(BOARD_BUILD_ENV) != "1",
                    reason=f"a board build takes 3-12 minutes: set {BOARD_BUILD_ENV}=1")
def test_small_board_build_writes_bitstream_and_reports(tmp_path):
    """The whole flow on the small drift image, one seed: bitstream, utilisation, Fmax."""
    pytest.importorskip("amaranth_boards")
    import json

    from armreflex.rtl.flow import synth
    from armreflex.rtl.flow.board import NAME, build_board

    if not synth.tools_available() or synth.tool("yowasp-ecppack") is None:
        pytest.skip("yowasp tools not installed")
    rep = build_board("ulx3s-25f", tmp_path, drift_image(), DRIFT_LANES, seeds=[1],
                      sys_clk_hz=50e6)
    bit = (tmp_path / f"{NAME}.bit").read_bytes()
    assert len(bit) > 10_000 and bit[:2] == b"\xff\x00"
    assert json.loads((tmp_path / "board_report.json").read_text()) == json.loads(
        json.dumps(rep))
    assert rep["fmax_mhz_min"] == rep["fmax_mhz_median"] == rep["fmax_mhz"]["1"] > 0
    assert rep["resources"]["MULT18X18D"] >= DRIFT_LANES and rep["fits"]
    assert rep["latency"]["sys_clk_mhz"] == 50.0
    assert "Fmax" in (tmp_path / "board_report.md").read_text()
