"""The MLP engine: N parallel 16×16 MAC lanes running the quantised actor.

The schedule (row and split modes, memory layout) is in
:mod:`armreflex.rtl.schedule`; the arithmetic is
:mod:`armreflex.hw_model.mlp`, bit for bit.

Pipeline (every stage advances every cycle; only the issue stage stalls):

1. issue: weight-memory address (one counter), operand select; in the first
   pass of layer 0 the operand is the observation word itself, which is also
   stored, so loading the input costs no extra cycles;
2. operand registers (weight memory output, activation);
3. product register (one MULT18X18D per lane);
4. accumulator (40 bit; its start value is bias + rounding constant).

After the last pass of a layer the engine waits ``3 + G`` cycles for the
write-back (and the split-mode reduction), then starts the next layer.
After the last layer the G·D_out accumulators go through the LUT one per cycle
and out of the ``act`` stream.
"""

from __future__ import annotations

from amaranth.hdl import Array, Cat, Const, Module, Mux, Signal, signed, unsigned
from amaranth.lib import stream, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out
from armreflex.hw_model import formats as fmt
from armreflex.hw_model.image import AcceleratorImage
from armreflex.rtl import schedule as sch

ACT = signed(fmt.ACT_BITS)


def config_signature(addr_bits: int) -> wiring.Signature:
    """Write port: ``en`` (1), ``addr`` (``addr_bits``), ``data`` (signed 40), all inputs."""
    return wiring.Signature({
        "en": Out(1),
        "addr": Out(unsigned(addr_bits)),
        "data": Out(signed(fmt.ACC_BITS)),
    })


def _sat(m: Module, value, bits: int = fmt.ACT_BITS):
    """Saturate a signed value to ``bits`` bits (combinational)."""
    lo, hi = fmt.int_range(bits)
    out = Signal(signed(bits))
    with m.If(value > hi):
        m.d.comb += out.eq(hi)
    with m.Elif(value < lo):
        m.d.comb += out.eq(lo)
    with m.Else():
        m.d.comb += out.eq(value)
    return out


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

    def elaborate(self, platform):
        m = Module()
        img, N, plans = self.image, self.lanes, self.plans
        L, sizes = img.n_layers, img.layer_sizes
        d_out_last = sizes[-1]
        gmax = max(lp.groups for lp in plans)
        buf_depth = max(sizes[:-1])

        # -- memories -----------------------------------------------------
        wmems, bmems, wrd, brd = [], [], [], []
        cfg_region = self.cfg.addr >> (self.cmap.lane_bits + self.cmap.word_bits)
        cfg_lane = (self.cfg.addr >> self.cmap.word_bits)[: self.cmap.lane_bits]
        cfg_word = self.cfg.addr[: self.cmap.word_bits]
        for j in range(N):
            wm = Memory(shape=ACT, depth=self._wwords.shape[1],
                        init=[int(v) for v in self._wwords[j]])
            bm = Memory(shape=signed(fmt.ACC_BITS), depth=self._bwords.shape[1],
                        init=[int(v) for v in self._bwords[j]])
            m.submodules[f"wmem{j}"] = wm
            m.submodules[f"bmem{j}"] = bm
            wr, br = wm.read_port(), bm.read_port()
            ww, bw = wm.write_port(), bm.write_port()
            sel = self.cfg.en & (cfg_lane == j)
            m.d.comb += [
                ww.addr.eq(cfg_word), ww.data.eq(self.cfg.data), ww.en.eq(sel & (cfg_region == 0)),
                bw.addr.eq(cfg_word), bw.data.eq(self.cfg.data), bw.en.eq(sel & (cfg_region == 1)),
            ]
            wmems.append(wm)
            bmems.append(bm)
            wrd.append(wr)
            brd.append(br)
        lut = Memory(shape=ACT, depth=len(img.lut), init=[int(v) for v in img.lut])
        m.submodules.lut = lut
        lut_rd = lut.read_port()

        # -- activation buffers (registers: parallel write-back) -------------
        bufs = [[Signal(ACT, name=f"buf{b}_{i}") for i in range(buf_depth)] for b in range(2)]
        zreg = [Signal(ACT, name=f"z{o}") for o in range(d_out_last)]
        arrs = [Array(b) for b in bufs]

        # -- issue stage ---------------------------------------------------
        lyr = Signal(range(max(L, 2)))
        ps = Signal(range(max(max(lp.passes for lp in plans), 2)))
        k = Signal(range(max(max(lp.issues for lp in plans), 2) + 1))
        xbase = Signal(range(buf_depth + gmax + 1))
        waddr = Signal(range(max(self._wwords.shape[1], 2)))
        gpass = Signal(range(max(self._bwords.shape[1], 2)))
        dcnt = Signal(range(max(lp.drain for lp in plans) + 1))
        running = Signal()
        count = Signal(32)

        in_load = Signal()  # layer 0, pass 0: operands come from the stream
        issue = Signal()
        first = Signal()
        last = Signal()
        m.d.comb += [
            in_load.eq((lyr == 0) & (ps == 0)),
            first.eq(k == 0),
        ]

        # stage-1 registers
        v1, first1, last1 = Signal(), Signal(), Signal()
        lyr1 = Signal.like(lyr)
        ps1 = Signal.like(ps)
        x1 = [Signal(ACT, name=f"x1_{g}") for g in range(gmax)]
        # stage-2 registers
        v2, first2, last2 = Signal(), Signal(), Signal()
        lyr2 = Signal.like(lyr)
        ps2 = Signal.like(ps)
        prod = [Signal(signed(2 * fmt.ACT_BITS), name=f"prod{j}") for j in range(N)]
        bias2 = [Signal(signed(fmt.ACC_BITS), name=f"bias2_{j}") for j in range(N)]
        # accumulators and write-back control
        acc = [Signal(signed(fmt.ACC_BITS), name=f"acc{j}") for j in range(N)]
        post, post_lyr = Signal(), Signal.like(lyr)
        post_ps = Signal.like(ps)
        post_cnt = Signal(range(gmax + 1))

        for j in range(N):
            m.d.comb += [wrd[j].addr.eq(waddr), brd[j].addr.eq(gpass)]

        with m.FSM(name="seq"):
            with m.State("ISSUE"):
                with m.If(in_load):
                    m.d.comb += [self.obs.ready.eq(1), issue.eq(self.obs.valid)]
                with m.Else():
                    m.d.comb += issue.eq(1)
                for li, lp in enumerate(plans):
                    with m.If(lyr == li):
                        m.d.comb += last.eq(k == lp.issues - 1)
                        with m.If(issue & last):
                            m.d.sync += [k.eq(0), xbase.eq(0)]
                            with m.If(ps == lp.passes - 1):
                                m.d.sync += [ps.eq(0), dcnt.eq(lp.drain - 1)]
                                m.next = "DRAIN"
                            with m.Else():
                                m.d.sync += ps.eq(ps + 1)
                        with m.Elif(issue):
                            m.d.sync += [k.eq(k + 1), xbase.eq(xbase + lp.groups)]
                with m.If(issue):
                    m.d.sync += waddr.eq(waddr + 1)
                    with m.If(last):
                        m.d.sync += gpass.eq(gpass + 1)
            with m.State("DRAIN"):
                m.d.sync += dcnt.eq(dcnt - 1)
                with m.If(dcnt == 0):
                    with m.If(lyr == L - 1):
                        m.next = "OUT"
                    with m.Else():
                        m.d.sync += lyr.eq(lyr + 1)
                        m.next = "ISSUE"
            with m.State("OUT"):
                rd = Signal(range(d_out_last + 1))
                rd_v = Signal()
                rd_i = Signal(range(max(d_out_last, 2)))
                filled = Signal(range(d_out_last + 1))
                sent = Signal(range(d_out_last + 1))
                outreg = [Signal(ACT, name=f"out{o}") for o in range(d_out_last)]
                zsel = Signal(ACT)
                m.d.comb += zsel.eq(Array(zreg)[rd])
                bits = img.lut_bits
                m.d.comb += lut_rd.addr.eq(Cat(zsel[fmt.ACT_BITS - bits: fmt.ACT_BITS - 1],
                                               ~zsel[fmt.ACT_BITS - 1]))
                m.d.sync += [rd_v.eq(rd < d_out_last), rd_i.eq(rd)]
                with m.If(rd < d_out_last):
                    m.d.sync += rd.eq(rd + 1)
                lim = img.action_limit
                clipped = Signal(ACT)
                with m.If(lut_rd.data > lim):
                    m.d.comb += clipped.eq(lim)
                with m.Elif(lut_rd.data < -lim):
                    m.d.comb += clipped.eq(-lim)
                with m.Else():
                    m.d.comb += clipped.eq(lut_rd.data)
                with m.If(rd_v):
                    m.d.sync += filled.eq(rd_i + 1)
                    for o in range(d_out_last):
                        with m.If(rd_i == o):
                            m.d.sync += outreg[o].eq(clipped)
                m.d.comb += [
                    self.act.valid.eq(sent < filled),
                    self.act.payload.eq(Array(outreg)[sent]),
                ]
                with m.If(self.act.valid & self.act.ready):
                    m.d.sync += sent.eq(sent + 1)
                    with m.If(sent == d_out_last - 1):
                        m.d.sync += [
                            rd.eq(0), rd_v.eq(0), filled.eq(0), sent.eq(0),
                            lyr.eq(0), waddr.eq(0), gpass.eq(0),
                            self.cycles.eq(count + 1), running.eq(0),
                            self.decisions.eq(self.decisions + 1),
                        ]
                        m.next = "ISSUE"

        # cycle counter: starts with the first accepted observation word
        with m.If(running):
            m.d.sync += count.eq(count + 1)
        with m.If(issue & in_load & first):
            m.d.sync += [running.eq(1), count.eq(1)]
        m.d.comb += self.busy.eq(running)

        # -- operand select (stage 1) ----------------------------------------
        m.d.sync += [v1.eq(issue), first1.eq(first), last1.eq(last), lyr1.eq(lyr), ps1.eq(ps)]
        with m.If(in_load):
            m.d.sync += x1[0].eq(self.obs.payload)
        for li, lp in enumerate(plans):
            src = arrs[li % 2]
            with m.If(~in_load & (lyr == li)):
                for g in range(lp.groups):
                    m.d.sync += x1[g].eq(src[xbase + g])
        # the observation is stored while it streams in
        for i in range(sizes[0]):
            with m.If(issue & in_load & (xbase == i)):
                m.d.sync += bufs[0][i].eq(self.obs.payload)

        # -- product (stage 2) -----------------------------------------------
        m.d.sync += [v2.eq(v1), first2.eq(first1), last2.eq(last1), lyr2.eq(lyr1), ps2.eq(ps1)]
        for j in range(N):
            xj = Signal(ACT, name=f"xsel{j}")
            m.d.comb += xj.eq(x1[0])
            for li, lp in enumerate(plans):
                if lp.groups > 1 and j // lp.d_out < lp.groups:
                    with m.If(lyr1 == li):
                        m.d.comb += xj.eq(x1[j // lp.d_out])
            m.d.sync += [prod[j].eq(wrd[j].data * xj), bias2[j].eq(brd[j].data)]

        # -- accumulate / reduce / write back (stage 3) -----------------------
        with m.If(v2):
            for j in range(N):
                m.d.sync += acc[j].eq(Mux(first2, bias2[j], acc[j]) + prod[j])
        with m.If(v2 & last2):
            m.d.sync += [post.eq(1), post_lyr.eq(lyr2), post_ps.eq(ps2)]
            for li, lp in enumerate(plans):
                with m.If(lyr2 == li):
                    m.d.sync += post_cnt.eq(lp.groups - 1)
        # write-back goes through a snapshot register: it shortens the timing path and keeps
        # the requantisers' inputs still while the next pass accumulates
        wide = max(min(N, lp.d_out) for lp in plans)
        snap = [Signal(signed(fmt.ACC_BITS), name=f"snap{j}") for j in range(wide)]
        wb, wb_lyr, wb_ps = Signal(), Signal.like(lyr), Signal.like(ps)
        requant = []
        for li, lp in enumerate(plans):
            row = []
            for j in range(min(N, lp.d_out)):
                q = _sat(m, snap[j] >> lp.shift)
                if li < L - 1:
                    r = Signal(ACT, name=f"relu{li}_{j}")
                    m.d.comb += r.eq(Mux(q[-1], 0, q))
                    q = r
                row.append(q)
            requant.append(row)
        m.d.sync += wb.eq(0)
        with m.If(post):
            with m.If(post_cnt != 0):
                m.d.sync += post_cnt.eq(post_cnt - 1)
                for li, lp in enumerate(plans):
                    if lp.groups == 1:
                        continue
                    do, g = lp.d_out, lp.groups
                    with m.If(post_lyr == li):
                        for o in range(do):
                            m.d.sync += acc[o].eq(acc[o] + acc[do + o])
                            for gg in range(1, g):
                                nxt = acc[(gg + 1) * do + o] if gg + 1 < g else Const(0)
                                m.d.sync += acc[gg * do + o].eq(nxt)
            with m.Else():
                m.d.sync += [post.eq(0), wb.eq(1), wb_lyr.eq(post_lyr), wb_ps.eq(post_ps)]
                m.d.sync += [snap[j].eq(acc[j]) for j in range(wide)]
        with m.If(wb):
            for li, lp in enumerate(plans):
                dst = zreg if li == L - 1 else bufs[(li + 1) % 2]
                with m.If(wb_lyr == li):
                    for j in range(min(N, lp.d_out)):
                        for p in range(lp.passes):
                            n = p * N + j
                            if n < lp.d_out:
                                with m.If(wb_ps == p):
                                    m.d.sync += dst[n].eq(requant[li][j])
        return m
