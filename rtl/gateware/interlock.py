"""The safety interlock: squared sphere–obstacle distances against two thresholds.

Bit-exact with :func:`armreflex.hw_model.interlock.interlock`. One multiplier
squares one axis difference per cycle; a pair (sphere, obstacle point) takes
three cycles, all pairs ``3·S·2M`` cycles after the geometry has loaded.
The geometry stream's word order is :mod:`armreflex.hw_model.codec`'s; the
thresholds are the image's (its :class:`~armreflex.hw_model.interlock.InterlockConfig`).
"""

from __future__ import annotations

from amaranth.hdl import Array, Cat, Module, Mux, Signal, signed, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out
from armreflex.hw_model import formats as fmt
from armreflex.hw_model.codec import geometry_length, valid_words
from armreflex.hw_model.image import AcceleratorImage
from armreflex.hw_model.interlock import D2_BITS, D2_NONE, Status

ResultLayout = data.StructLayout({"status": unsigned(2), "min_d2": unsigned(D2_BITS)})


def interlock_latency(n_spheres: int, n_obstacles: int) -> int:
    """Cycles from the first geometry word to the result beat (no stalls, both ends counted)."""
    return geometry_length(n_spheres, n_obstacles) + 3 * n_spheres * 2 * n_obstacles + 4


class Interlock(wiring.Component):
    """Interlock sized from an :class:`AcceleratorImage` (S, M, thresholds).

    Parameters
    ----------
    image : AcceleratorImage
        Supplies ``n_spheres``, ``n_obstacles``, ``stop_sq`` and ``slow_sq``.

    Members
    -------
    geo : In(stream.Signature(signed(16)))
        Geometry words, :func:`~armreflex.hw_model.codec.geometry_length` beats per decision.
    result : Out(stream.Signature(ResultLayout))
        One beat per decision: ``status`` (0 ok, 1 slow, 2 stop) and ``min_d2``.
    """

    def __init__(self, image: AcceleratorImage):
        self.image = image
        super().__init__({
            "geo": In(stream.Signature(signed(fmt.ACT_BITS))),
            "result": Out(stream.Signature(ResultLayout)),
        })

    @property
    def latency(self) -> int:
        """Cycles from the first geometry word to the result beat without stalls."""
        return interlock_latency(self.image.n_spheres, self.image.n_obstacles)

    def elaborate(self, platform):
        m = Module()
        img = self.image
        S, M = img.n_spheres, img.n_obstacles
        P = 2 * M
        nvw = valid_words(M)
        nwords = geometry_length(S, M)
        sph = [Signal(signed(16), name=f"sph{i}") for i in range(3 * S)]
        pts = [Signal(signed(16), name=f"pt{i}") for i in range(3 * P)]
        vwords = [Signal(16, name=f"vw{i}") for i in range(nvw)]
        regs = sph + pts + vwords
        widx = Signal(range(nwords + 1))

        p = Signal(range(P + 1))
        s = Signal(range(S + 1))
        a = Signal(range(3))
        issue = Signal()
        # pipeline: diff (1) -> square (2) -> sum over axes (3) -> compare (4)
        v1, end1 = Signal(), Signal()
        p1 = Signal.like(p)
        diff = Signal(signed(17))
        a1 = Signal.like(a)
        v2, end2 = Signal(), Signal()
        p2 = Signal.like(p)
        a2 = Signal.like(a)
        sq = Signal(unsigned(34))
        d2 = Signal(unsigned(D2_BITS))
        v3 = Signal()
        p3 = Signal.like(p)
        stop, slow = Signal(), Signal()
        min_d2 = Signal(unsigned(D2_BITS), init=D2_NONE)
        done = Signal()

        with m.FSM(name="il"):
            with m.State("LOAD"):
                m.d.comb += self.geo.ready.eq(1)
                with m.If(self.geo.valid):
                    for i, r in enumerate(regs):
                        with m.If(widx == i):
                            m.d.sync += r.eq(self.geo.payload)
                    m.d.sync += widx.eq(widx + 1)
                    with m.If(widx == nwords - 1):
                        m.d.sync += [widx.eq(0), p.eq(0), s.eq(0), a.eq(0)]
                        m.next = "RUN"
            with m.State("RUN"):
                m.d.comb += issue.eq(1)
                m.d.sync += a.eq(Mux(a == 2, 0, a + 1))
                with m.If(a == 2):
                    m.d.sync += s.eq(Mux(s == S - 1, 0, s + 1))
                    with m.If(s == S - 1):
                        m.d.sync += p.eq(p + 1)
                        with m.If(p == P - 1):
                            m.next = "WAIT"
            with m.State("WAIT"):
                with m.If(done):
                    m.next = "RESULT"
            with m.State("RESULT"):
                status = Mux(stop, Status.STOP, Mux(slow, Status.SLOW, Status.OK))
                m.d.comb += [
                    self.result.valid.eq(1),
                    self.result.payload.status.eq(status),
                    self.result.payload.min_d2.eq(min_d2),
                ]
                with m.If(self.result.ready):
                    m.d.sync += [stop.eq(0), slow.eq(0), done.eq(0),
                                 min_d2.eq(D2_NONE)]
                    m.next = "LOAD"

        # two-level arrays: no index multiplication (it would cost a DSP)
        sph_arr = Array(Array(sph[3 * i: 3 * i + 3]) for i in range(S))
        pts_arr = Array(Array(pts[3 * i: 3 * i + 3]) for i in range(P))
        m.d.sync += [
            v1.eq(issue), p1.eq(p), a1.eq(a),
            end1.eq(issue & (a == 2) & (s == S - 1) & (p == P - 1)),
            diff.eq(pts_arr[p][a] - sph_arr[s][a]),
            v2.eq(v1), p2.eq(p1), a2.eq(a1), end2.eq(end1),
            sq.eq(diff * diff),
            v3.eq(v2 & (a2 == 2)), p3.eq(p2),
        ]
        with m.If(v2):
            m.d.sync += d2.eq(Mux(a2 == 0, sq, d2 + sq))
        with m.If(end2):
            m.d.sync += done.eq(1)  # the last compare happens in the same cycle as done
        valid_bits = Signal(16 * nvw)
        m.d.comb += valid_bits.eq(Cat(*vwords))
        pv = Signal()
        kind = Signal()
        m.d.comb += [pv.eq(valid_bits.bit_select(p3, 1)), kind.eq(p3 >= M)]
        stop_t = Mux(kind, img.stop_sq[1], img.stop_sq[0])
        slow_t = Mux(kind, img.slow_sq[1], img.slow_sq[0])
        with m.If(v3 & pv):
            with m.If(d2 < stop_t):
                m.d.sync += stop.eq(1)
            with m.If(d2 < slow_t):
                m.d.sync += slow.eq(1)
            with m.If(d2 < min_d2):
                m.d.sync += min_d2.eq(d2)
        return m
