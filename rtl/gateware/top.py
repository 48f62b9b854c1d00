"""The accelerator top: MLP engine + interlock + action gate.

The gate applies the interlock result of the same decision to every action
word: stop → 0, slow → ``floor((a·slow_factor + 2^14) / 2^15)``, ok → a
(:func:`armreflex.hw_model.interlock.gate`). An action word leaves only when
both the engine's word and the decision's interlock result are there.
"""

from __future__ import annotations

from amaranth.hdl import Module, Mux, Signal, signed, unsigned
from amaranth.lib import stream, wiring
from amaranth.lib.wiring import In, Out, connect, flipped
from armreflex.hw_model import formats as fmt
from armreflex.hw_model.image import AcceleratorImage
from armreflex.hw_model.interlock import D2_BITS, SLOW_FRAC, Status
from armreflex.rtl.gateware import schedule as sch
from armreflex.rtl.gateware.interlock import image_interlock_latency, make_interlock
from armreflex.rtl.gateware.mlp import MlpEngine, config_signature

ACT = signed(fmt.ACT_BITS)


def accelerator_latency(image: AcceleratorImage, lanes: int) -> int:
    """Cycles per decision with both input streams fed every cycle from the same start.

    The interlock runs beside the engine; the action leaves when both are
    done, so this is the larger of the engine's latency and the interlock's
    plus the action words.
    """
    il_lat = image_interlock_latency(image)
    return max(sch.latency_cycles(image, lanes), il_lat + image.act_dim)


class Accelerator(wiring.Component):
    """The decision accelerator, sized from an image.

    Parameters
    ----------
    image : AcceleratorImage
        Shapes, formats, LUT, interlock parameters and initial weights.
    lanes : int
        MAC lanes of the engine.
    init_weights : bool
        Initialise the weight memories from ``image``.

    Members
    -------
    obs : In(stream.Signature(signed(16)))
        Observation words (``D_0`` per decision).
    geo : In(stream.Signature(signed(16)))
        Geometry words (see :mod:`armreflex.hw_model.codec`; the interlock is the
        image's mode, :func:`~.interlock.make_interlock`).
    act : Out(stream.Signature(signed(16)))
        Gated action words (``D_L`` per decision).
    cfg : In(config_signature(...))
        Weight / bias write port (idle only).
    busy : Out(1)
        Engine busy.
    status : Out(2)
        Interlock status of the last completed decision.
    min_d2 : Out(34)
        Its smallest squared distance.
    cycles : Out(32)
        Engine cycles of the last decision.
    decisions : Out(32)
        Decisions since reset.
    """

    def __init__(self, image: AcceleratorImage, lanes: int, init_weights: bool = True):
        self.image = image
        self.lanes = lanes
        self.engine = MlpEngine(image, lanes, init_weights=init_weights)
        self.interlock = make_interlock(image)
        super().__init__({
            "obs": In(stream.Signature(ACT)),
            "geo": In(stream.Signature(ACT)),
            "act": Out(stream.Signature(ACT)),
            "cfg": In(config_signature(self.engine.cmap.addr_bits)),
            "busy": Out(1),
            "status": Out(2),
            "min_d2": Out(unsigned(D2_BITS)),
            "cycles": Out(32),
            "decisions": Out(32),
        })

    @property
    def latency(self) -> int:
        """Cycles per decision without stalls (see :func:`accelerator_latency`)."""
        return accelerator_latency(self.image, self.lanes)

    def elaborate(self, platform):
        m = Module()
        m.submodules.engine = eng = self.engine
        m.submodules.interlock = il = self.interlock
        connect(m, flipped(self.obs), eng.obs)
        connect(m, flipped(self.geo), il.geo)
        connect(m, flipped(self.cfg), eng.cfg)
        have = Signal()
        st = Signal(2)
        d2 = Signal(unsigned(D2_BITS))
        beat = Signal(range(max(self.image.act_dim, 2)))
        m.d.comb += il.result.ready.eq(~have)
        with m.If(il.result.valid & ~have):
            m.d.sync += [have.eq(1), st.eq(il.result.payload.status),
                         d2.eq(il.result.payload.min_d2)]
        a = eng.act.payload
        slowed = Signal(ACT)
        prod = Signal(signed(fmt.ACT_BITS + SLOW_FRAC + 2))
        m.d.comb += [
            prod.eq(a * int(self.image.slow_factor) + (1 << (SLOW_FRAC - 1))),
            slowed.eq(prod >> SLOW_FRAC),
            self.act.valid.eq(eng.act.valid & have),
            eng.act.ready.eq(self.act.ready & have),
            self.act.payload.eq(Mux(st == Status.STOP, 0, Mux(st == Status.SLOW, slowed, a))),
            self.busy.eq(eng.busy),
            self.cycles.eq(eng.cycles),
            self.decisions.eq(eng.decisions),
        ]
        with m.If(self.act.valid & self.act.ready):
            m.d.sync += beat.eq(beat + 1)
            with m.If(beat == self.image.act_dim - 1):
                m.d.sync += [beat.eq(0), have.eq(0), self.status.eq(st), self.min_d2.eq(d2)]
        return m
