"""The MLP engine: N parallel 16×16 MAC lanes running the quantised actor.

The schedule (row and split modes, memory layout) is in
:mod:`armreflex.rtl.gateware.schedule`; the arithmetic is
:mod:`armreflex.hw_model.mlp`, bit for bit. The pipeline stages are the
components of :mod:`armreflex.rtl.gateware.mlp_stages`; this module owns the
memories and wires the stages to them:

1. issue (:class:`~.mlp_stages.IssueSequencer`): weight-memory and
   activation-bank addresses; in the first pass of layer 0 the operand is the
   observation word itself, which is also stored, so loading the input costs
   no extra cycles;
2. operands (:class:`~.mlp_stages.OperandStage`, 3 cycles): memory outputs,
   operand registers, per-lane multiplier operands;
3. MAC (:class:`~.mlp_stages.MacArray`, 2 cycles): product register (one
   MULT18X18D per lane), 40-bit accumulator whose start value is bias +
   rounding constant;
4. write-back (:class:`~.mlp_stages.WriteBack`, 1 cycle): snapshot, then
   ``G - 1`` cycles of split-mode reduction on the snapshot, requantisation,
   write into the next layer's bank.

A write-back lands ``5 + G`` cycles (the sum of those latencies, the drain)
after a pass's last issue. After the last pass of a layer the engine waits
the layer's gap (:attr:`~.schedule.LayerPlan.wait`): the whole drain before
the output phase, less or nothing after a hidden layer whose next layer reads
every pass's neurons late enough (:func:`~.schedule.overlap_gap`). After the last layer the output
stage (:class:`~.mlp_stages.OutputStage`) sends the ``D_L`` words through the
LUT and the clip out of the ``act`` stream.

For a residual image (``image.residual``) a :class:`~.mlp_stages.ResidualHint`
taps the observation stream beside the issue stage, and the output stage adds
its hint terms to the table output before the clip (one cycle more); an image
without the residual add elaborates exactly the engine it had before.
"""

from __future__ import annotations

from amaranth.hdl import Module, signed, unsigned
from amaranth.lib import stream, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out, connect, flipped
from armreflex.hw_model import formats as fmt
from armreflex.hw_model.image import AcceleratorImage
from armreflex.rtl.gateware import schedule as sch
from armreflex.rtl.gateware.mlp_stages import (
    IssueSequencer,
    MacArray,
    OperandStage,
    OutputStage,
    ResidualHint,
    WriteBack,
)

ACT = signed(fmt.ACT_BITS)


def config_signature(addr_bits: int) -> wiring.Signature:
    """Write port: ``en`` (1), ``addr`` (``addr_bits``), ``data`` (signed 40), all inputs."""
    return wiring.Signature({
        "en": Out(1),
        "addr": Out(unsigned(addr_bits)),
        "data": Out(signed(fmt.ACC_BITS)),
    })


def drain_cycles(groups: int) -> int:
    """Cycles from a layer's last issue to the first cycle after its write-back."""
    return OperandStage.latency + MacArray.latency + (groups - 1) + WriteBack.latency


class MlpEngine(wiring.Component):
    """Quantised-actor engine sized from an :class:`AcceleratorImage`.

    Parameters
    ----------
    image : AcceleratorImage
        Shapes, formats and LUT (elaboration constants) and the initial
        weights and biases (memory init).
    lanes : int
        Number of parallel MAC lanes N.
    init_weights : bool
        Initialise the memories from ``image`` (otherwise zero; load them
        through ``cfg``).

    Members
    -------
    obs : In(stream.Signature(signed(16)))
        Observation words, ``D_0`` beats per decision, in order.
    act : Out(stream.Signature(signed(16)))
        Clipped action words, ``D_L`` beats per decision.
    cfg : In(config_signature(...))
        Weight / accumulator-start write port (see :func:`schedule.config_map`);
        write only while ``busy`` is low.
    busy : Out(1)
        High from the first accepted observation word to the last action word.
    cycles : Out(32)
        Cycles of the last decision, both ends counted.
    decisions : Out(32)
        Decisions completed since reset.
    """

    def __init__(self, image: AcceleratorImage, lanes: int, init_weights: bool = True):
        self.image = image
        self.lanes = lanes
        self.plans = sch.plan(image, lanes)
        self.cmap = sch.config_map(image, lanes)
        self._wwords = sch.weight_words(image, lanes)
        self._bwords = sch.bias_words(image, lanes)
        if not init_weights:
            self._wwords = self._wwords * 0
            self._bwords = self._bwords * 0
        super().__init__({
            "obs": In(stream.Signature(ACT)),
            "act": Out(stream.Signature(ACT)),
            "cfg": In(config_signature(self.cmap.addr_bits)),
            "busy": Out(1),
            "cycles": Out(32),
            "decisions": Out(32),
        })

    @property
    def latency(self) -> int:
        """Cycles per decision without stalls (equals ``cycles`` then)."""
        return sch.latency_cycles(self.image, self.lanes)

    @property
    def bank_depth(self) -> int:
        """Rows of an activation bank (bank ``j`` row ``r`` holds activation ``r·N + j``)."""
        rows = -(-max(self.image.layer_sizes[:-1]) // self.lanes)
        return 1 << max(1, rows.bit_length())  # > rows: padded reads stay in range

    def elaborate(self, platform):
        m = Module()
        N, plans, depth = self.lanes, self.plans, self.bank_depth
        m.submodules.seq = seq = IssueSequencer(plans, N, self._wwords.shape[1],
                                                self._bwords.shape[1], depth)
        m.submodules.operands = opd = OperandStage(plans, N, depth)
        m.submodules.mac = mac = MacArray(plans, N)
        m.submodules.writeback = wb = WriteBack(plans, N, depth)
        m.submodules.output = out = OutputStage(self.image)

        # issue -> operands -> MAC -> write-back -> output
        m.d.comb += [
            seq.obs_valid.eq(self.obs.valid), self.obs.ready.eq(seq.obs_ready),
            opd.token.eq(seq.token), opd.load.eq(seq.load), opd.obs.eq(self.obs.payload),
            opd.sb.eq(seq.sb), opd.sr.eq(seq.sr),
            mac.token.eq(opd.out),
            *(mac.x[j].eq(opd.x[j]) for j in range(N)),
            *(mac.w[j].eq(opd.w[j]) for j in range(N)),
            *(mac.b[j].eq(opd.b[j]) for j in range(N)),
            wb.done.eq(mac.done), wb.lyr.eq(mac.lyr), wb.ps.eq(mac.ps),
            *(wb.acc[j].eq(mac.acc[j]) for j in range(N)),
            out.en.eq(seq.out_phase), seq.finish.eq(out.finish),
            *(out.z[o].eq(wb.z[o]) for o in range(self.image.act_dim)),
            self.busy.eq(seq.busy), self.cycles.eq(seq.cycles),
            self.decisions.eq(seq.decisions),
        ]
        connect(m, out.act, flipped(self.act))
        if self.image.residual:
            # the hint terms are ready ResidualHint.latency cycles after their word, and the
            # output phase starts at least one drain (>= 6 cycles) after the last word
            assert ResidualHint.latency <= min(lp.drain for lp in plans)
            m.submodules.residual = rh = ResidualHint(self.image)
            m.d.comb += [rh.take.eq(seq.token.valid & seq.load), rh.first.eq(seq.token.first),
                         rh.word.eq(self.obs.payload),
                         *(out.h[o].eq(rh.h[o]) for o in range(self.image.act_dim))]

        # lane weight and bias memories, loaded through cfg while idle
        cm = self.cmap
        cfg_region = self.cfg.addr >> (cm.lane_bits + cm.word_bits)
        cfg_lane = (self.cfg.addr >> cm.word_bits)[: cm.lane_bits]
        cfg_word = self.cfg.addr[: cm.word_bits]
        for j in range(N):
            for region, (words, shape, rd_to, addr) in enumerate((
                    (self._wwords, ACT, opd.weight[j], seq.waddr),
                    (self._bwords, signed(fmt.ACC_BITS), opd.bias[j], seq.gpass))):
                mem = Memory(shape=shape, depth=words.shape[1], init=[int(v) for v in words[j]])
                m.submodules[f"{'wb'[region]}mem{j}"] = mem
                rd, wr = mem.read_port(), mem.write_port()
                m.d.comb += [
                    rd.addr.eq(addr), rd_to.eq(rd.data),
                    wr.addr.eq(cfg_word), wr.data.eq(self.cfg.data),
                    wr.en.eq(self.cfg.en & (cfg_lane == j) & (cfg_region == region)),
                ]

        # activation buffers: 2 × N banks; bank 0 also stores the observation as it streams in
        for bi in range(2):
            for j in range(N):
                mem = Memory(shape=ACT, depth=depth, init=[])
                m.submodules[f"act{bi}_{j}"] = mem
                rd, wr = mem.read_port(), mem.write_port()
                m.d.comb += [rd.addr.eq(opd.bank_addr[j]), opd.bank_data[bi][j].eq(rd.data)]
                if bi == 0:
                    with m.If(seq.load):
                        m.d.comb += [wr.addr.eq(seq.sr), wr.data.eq(self.obs.payload),
                                     wr.en.eq(seq.token.valid & (seq.sb == j))]
                with m.If(wb.bank_we[bi][j]):
                    m.d.comb += [wr.addr.eq(wb.bank_row[j]), wr.data.eq(wb.bank_wdata[j]),
                                 wr.en.eq(1)]
        return m
