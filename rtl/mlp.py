"""The MLP engine: N parallel 16×16 MAC lanes running the quantised actor.

The schedule (row and split modes, memory layout) is in
:mod:`armreflex.rtl.schedule`; the arithmetic is
:mod:`armreflex.hw_model.mlp`, bit for bit.

Pipeline (every stage advances every cycle; only the issue stage stalls):

1. issue: weight-memory and activation-bank addresses (counters); in the
   first pass of layer 0 the operand is the observation word itself, which is
   also stored, so loading the input costs no extra cycles;
2. memory outputs (weight EBR, activation LUTRAM banks → N:1 select);
3. operand registers (weight, activation);
4. per-lane multiplier operands (the broadcast activation fans out here);
5. product register (one MULT18X18D per lane);
6. accumulator (40 bit; its start value is bias + rounding constant).

After the last pass of a layer the engine waits ``5 + G`` cycles for the
write-back (and the split-mode reduction), then starts the next layer.
After the last layer the G·D_out accumulators go through the LUT one per cycle
and out of the ``act`` stream (LUT read, output register, clip).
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

        # -- activation buffers: 2 × N banks; bank j row r holds activation r·N + j ----
        rows = -(-buf_depth // N)
        bank_depth = 1 << max(1, rows.bit_length())  # > rows: padded reads stay in range
        rports = [[None] * N for _ in range(2)]
        wports = [[None] * N for _ in range(2)]
        for bi in range(2):
            for j in range(N):
                mem = Memory(shape=ACT, depth=bank_depth, init=[])
                m.submodules[f"act{bi}_{j}"] = mem
                rports[bi][j], wports[bi][j] = mem.read_port(), mem.write_port()
        zreg = [Signal(ACT, name=f"z{o}") for o in range(d_out_last)]

        # -- issue stage ---------------------------------------------------
        lyr = Signal(range(max(L, 2)))
        ps = Signal(range(max(max(lp.passes for lp in plans), 2)))
        k = Signal(range(max(max(lp.issues for lp in plans), 2) + 1))
        sb = Signal(range(max(N, 2)))  # bank of this issue's first operand
        sr = Signal(range(bank_depth))  # and its row
        waddr = Signal(range(max(self._wwords.shape[1], 2)))
        gpass = Signal(range(max(self._bwords.shape[1], 2)))
        dcnt = Signal(range(max(lp.drain for lp in plans) + 1))
        running = Signal()
        count = Signal(32)
        in_load = Signal()  # layer 0, pass 0: operands come from the stream
        issue, first, last = Signal(), Signal(), Signal()
        m.d.comb += [in_load.eq((lyr == 0) & (ps == 0)), first.eq(k == 0)]

        for j in range(N):
            m.d.comb += [wrd[j].addr.eq(waddr), brd[j].addr.eq(gpass)]
        for b in range(N):
            for bi in range(2):
                m.d.comb += rports[bi][b].addr.eq(sr + (b < sb))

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
                            m.d.sync += [k.eq(0), sb.eq(0), sr.eq(0)]
                            with m.If(ps == lp.passes - 1):
                                m.d.sync += [ps.eq(0), dcnt.eq(lp.drain - 1)]
                                m.next = "DRAIN"
                            with m.Else():
                                m.d.sync += ps.eq(ps + 1)
                        with m.Elif(issue):
                            m.d.sync += k.eq(k + 1)
                            with m.If(sb >= N - lp.groups):
                                m.d.sync += [sb.eq(sb + lp.groups - N), sr.eq(sr + 1)]
                            with m.Else():
                                m.d.sync += sb.eq(sb + lp.groups)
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
                self._output_stage(m, zreg, lut_rd, count, running, lyr, waddr, gpass)

        # cycle counter: starts with the first accepted observation word
        with m.If(running):
            m.d.sync += count.eq(count + 1)
        with m.If(issue & in_load & first):
            m.d.sync += [running.eq(1), count.eq(1)]
        m.d.comb += self.busy.eq(running)

        # the observation is stored while it streams in (bank sb, row sr)
        for j in range(N):
            wp = wports[0][j]
            with m.If(in_load):
                m.d.comb += [wp.addr.eq(sr), wp.data.eq(self.obs.payload),
                             wp.en.eq(issue & (sb == j))]

        # -- stage 1: memory outputs ------------------------------------------
        v1, first1, last1, load1, par1 = Signal(), Signal(), Signal(), Signal(), Signal()
        lyr1, ps1 = Signal.like(lyr), Signal.like(ps)
        xl1 = Signal(ACT)
        sel1 = [Signal(range(max(N, 2)), name=f"sel1_{g}") for g in range(gmax)]
        m.d.sync += [v1.eq(issue), first1.eq(first), last1.eq(last), lyr1.eq(lyr), ps1.eq(ps),
                     load1.eq(in_load), par1.eq(lyr[0]), xl1.eq(self.obs.payload)]
        for g in range(gmax):
            t = sb + g
            m.d.sync += sel1[g].eq(Mux(t >= N, t - N, t))

        # -- stage 2: operand registers ----------------------------------------
        v2, first2, last2 = Signal(), Signal(), Signal()
        lyr2, ps2 = Signal.like(lyr), Signal.like(ps)
        x2 = [Signal(ACT, name=f"x2_{g}") for g in range(gmax)]
        w2 = [Signal(ACT, name=f"w2_{j}") for j in range(N)]
        bias2 = [Signal(signed(fmt.ACC_BITS), name=f"bias2_{j}") for j in range(N)]
        bank_out = Array(
            Mux(par1, rports[1][b].data, rports[0][b].data) for b in range(N)
        )
        m.d.sync += [v2.eq(v1), first2.eq(first1), last2.eq(last1), lyr2.eq(lyr1), ps2.eq(ps1)]
        m.d.sync += x2[0].eq(Mux(load1, xl1, bank_out[sel1[0]]))
        m.d.sync += [x2[g].eq(bank_out[sel1[g]]) for g in range(1, gmax)]
        m.d.sync += [w2[j].eq(wrd[j].data) for j in range(N)]
        m.d.sync += [bias2[j].eq(brd[j].data) for j in range(N)]

        # -- stage 3: per-lane multiplier operands (the broadcast x fans out here, so the
        #    multiplier sees a local register) ----------------------------------------
        va, firsta, lasta = Signal(), Signal(), Signal()
        lyra, psa = Signal.like(lyr), Signal.like(ps)
        xa = [Signal(ACT, name=f"xa{j}") for j in range(N)]
        wa = [Signal(ACT, name=f"wa{j}") for j in range(N)]
        biasa = [Signal(signed(fmt.ACC_BITS), name=f"biasa_{j}") for j in range(N)]
        m.d.sync += [va.eq(v2), firsta.eq(first2), lasta.eq(last2), lyra.eq(lyr2), psa.eq(ps2)]
        for j in range(N):
            xj = Signal(ACT, name=f"xsel{j}")
            m.d.comb += xj.eq(x2[0])
            for li, lp in enumerate(plans):
                if lp.groups > 1 and j // lp.d_out < lp.groups:
                    with m.If(lyr2 == li):
                        m.d.comb += xj.eq(x2[j // lp.d_out])
            m.d.sync += [xa[j].eq(xj), wa[j].eq(w2[j]), biasa[j].eq(bias2[j])]

        # -- stage 4: products ---------------------------------------------------
        v3, first3, last3 = Signal(), Signal(), Signal()
        lyr3, ps3 = Signal.like(lyr), Signal.like(ps)
        prod = [Signal(signed(2 * fmt.ACT_BITS), name=f"prod{j}") for j in range(N)]
        bias3 = [Signal(signed(fmt.ACC_BITS), name=f"bias3_{j}") for j in range(N)]
        m.d.sync += [v3.eq(va), first3.eq(firsta), last3.eq(lasta), lyr3.eq(lyra), ps3.eq(psa)]
        for j in range(N):
            m.d.sync += [prod[j].eq(wa[j] * xa[j]), bias3[j].eq(biasa[j])]

        # -- stage 5: accumulate, reduce (split mode), snapshot, write back --------
        acc = [Signal(signed(fmt.ACC_BITS), name=f"acc{j}") for j in range(N)]
        post, post_lyr, post_ps = Signal(), Signal.like(lyr), Signal.like(ps)
        post_cnt = Signal(range(gmax + 1))
        with m.If(v3):
            for j in range(N):
                m.d.sync += acc[j].eq(Mux(first3, bias3[j], acc[j]) + prod[j])
        with m.If(v3 & last3):
            m.d.sync += [post.eq(1), post_lyr.eq(lyr3), post_ps.eq(ps3)]
            for li, lp in enumerate(plans):
                with m.If(lyr3 == li):
                    m.d.sync += post_cnt.eq(lp.groups - 1)
        # the snapshot keeps the requantisers' inputs still while the next pass
        # accumulates, and cuts the accumulator -> buffer timing path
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
        for li, lp in enumerate(plans):
            hit = wb & (wb_lyr == li)
            if li == L - 1:
                for j in range(min(N, lp.d_out)):
                    for p in range(lp.passes):
                        if p * N + j < lp.d_out:
                            with m.If(hit & (wb_ps == p)):
                                m.d.sync += zreg[p * N + j].eq(requant[li][j])
                continue
            for j in range(min(N, lp.d_out)):
                wp = wports[(li + 1) % 2][j]
                with m.If(hit):
                    m.d.comb += [wp.addr.eq(wb_ps), wp.data.eq(requant[li][j]), wp.en.eq(1)]
        return m

    def _output_stage(self, m, zreg, lut_rd, count, running, lyr, waddr, gpass):
        """OUT state: z → LUT → clip, one word per cycle, then the ``act`` stream."""
        img = self.image
        d_out = len(zreg)
        rd = Signal(range(d_out + 1))
        rd_v = Signal()
        rd_i = Signal(range(max(d_out, 2)))
        filled = Signal(range(d_out + 1))
        sent = Signal(range(d_out + 1))
        outreg = [Signal(ACT, name=f"out{o}") for o in range(d_out)]
        zsel = Signal(ACT)
        bits = img.lut_bits
        m.d.comb += [
            zsel.eq(Array(zreg)[rd]),
            lut_rd.addr.eq(Cat(zsel[fmt.ACT_BITS - bits: fmt.ACT_BITS - 1],
                               ~zsel[fmt.ACT_BITS - 1])),
        ]
        m.d.sync += [rd_v.eq(rd < d_out), rd_i.eq(rd)]
        with m.If(rd < d_out):
            m.d.sync += rd.eq(rd + 1)
        # the EBR output is registered before the clip (its clock-to-out is ~5.6 ns)
        lut_q = Signal(ACT)
        rd_v2 = Signal()
        rd_i2 = Signal.like(rd_i)
        m.d.sync += [lut_q.eq(lut_rd.data), rd_v2.eq(rd_v), rd_i2.eq(rd_i)]
        lim = img.action_limit
        clipped = Signal(ACT)
        with m.If(lut_q > lim):
            m.d.comb += clipped.eq(lim)
        with m.Elif(lut_q < -lim):
            m.d.comb += clipped.eq(-lim)
        with m.Else():
            m.d.comb += clipped.eq(lut_q)
        with m.If(rd_v2):
            m.d.sync += filled.eq(rd_i2 + 1)
            for o in range(d_out):
                with m.If(rd_i2 == o):
                    m.d.sync += outreg[o].eq(clipped)
        m.d.comb += [
            self.act.valid.eq(sent < filled),
            self.act.payload.eq(Array(outreg)[sent]),
        ]
        with m.If(self.act.valid & self.act.ready):
            m.d.sync += sent.eq(sent + 1)
            with m.If(sent == d_out - 1):
                m.d.sync += [
                    rd.eq(0), rd_v.eq(0), rd_v2.eq(0), filled.eq(0), sent.eq(0),
                    lyr.eq(0), waddr.eq(0), gpass.eq(0),
                    self.cycles.eq(count + 1), running.eq(0),
                    self.decisions.eq(self.decisions + 1),
                ]
                m.next = "ISSUE"
