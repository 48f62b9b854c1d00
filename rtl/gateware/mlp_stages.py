"""The MLP engine's pipeline stages, one component each (assembled by :mod:`.mlp`).

1. :class:`IssueSequencer`: the layer/pass/issue counters, the memory
   addresses and the decision's ``busy``/``cycles``/``decisions`` registers;
2. :class:`OperandStage`: memory outputs, operand registers and the
   per-lane multiplier operands (the broadcast activation fans out here);
3. :class:`MacArray`: one product register per lane (a MULT18X18D) and the
   40-bit accumulators;
4. :class:`WriteBack`: the snapshot of the accumulators, the split-mode
   reduction of the group sums on the snapshot, requantisation (saturate,
   ReLU) and the writes into the next layer's activation bank or the output
   pre-activations ``z``;
5. :class:`OutputStage`: ``z`` → LUT → (+ the residual hint) → clip → the
   ``act`` stream;
6. :class:`ResidualHint` (residual images only): captures the prior-step
   words of the observation as they stream in and puts them into the action
   format, ``h_j = round_shift(x[i+j]·mul, shift)``, for the output stage.

Every stage advances every cycle; only the issue stage stalls. A pipeline
token (``valid``, ``first``, ``last``, ``lyr``, ``ps``) travels with the data.
"""

from __future__ import annotations

from amaranth.hdl import Array, Cat, Const, Module, Mux, Signal, signed, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out
from armreflex.hw_model import formats as fmt
from armreflex.hw_model.image import AcceleratorImage
from armreflex.rtl.gateware.schedule import LayerPlan, output_cycles

ACT = signed(fmt.ACT_BITS)
ACC = signed(fmt.ACC_BITS)


def _r(n: int) -> range:
    """Counter shape for values ``0 .. n-1`` (at least one bit)."""
    return range(max(n, 2))


def token_layout(plans: list[LayerPlan]) -> data.StructLayout:
    """The control token that travels down the pipeline with every issue."""
    return data.StructLayout({
        "valid": 1, "first": 1, "last": 1,
        "lyr": unsigned(Signal(_r(len(plans))).shape().width),
        "ps": unsigned(Signal(_r(max(lp.passes for lp in plans))).shape().width),
    })


def saturate(m: Module, value, bits: int = fmt.ACT_BITS) -> Signal:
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


class IssueSequencer(wiring.Component):
    """Issue counters and addresses: one MAC issue per cycle, the layer gaps, then output.

    Parameters
    ----------
    plans : list of LayerPlan
        The schedule.
    lanes : int
        N.
    weight_depth, bias_depth, bank_depth : int
        Depths of the weight, bias and activation-bank memories.

    Members
    -------
    obs_valid : In(1)
        The observation stream's ``valid``.
    obs_ready : Out(1)
        Its ``ready`` (high in the load pass).
    finish : In(1)
        The last action word transfers this cycle.
    token : Out(token_layout)
        This cycle's issue: ``valid`` (an issue happens), ``first``/``last``
        (of a pass), layer and pass.
    load : Out(1)
        Layer 0, pass 0: operands come from the observation stream.
    sb, sr : Out
        Bank and row of this issue's first operand.
    waddr, gpass : Out
        Weight-memory and bias-memory addresses.
    out_phase : Out(1)
        The output stage runs.
    busy, cycles, decisions : Out(1), Out(32), Out(32)
        As :class:`~armreflex.rtl.gateware.mlp.MlpEngine`.
    """

    def __init__(self, plans: list[LayerPlan], lanes: int, weight_depth: int, bias_depth: int,
                 bank_depth: int) -> None:
        self.plans, self.lanes = plans, lanes
        super().__init__({
            "obs_valid": In(1), "obs_ready": Out(1), "finish": In(1),
            "token": Out(token_layout(plans)), "load": Out(1),
            "sb": Out(_r(lanes)), "sr": Out(range(bank_depth)),
            "waddr": Out(_r(weight_depth)), "gpass": Out(_r(bias_depth)),
            "out_phase": Out(1), "busy": Out(1), "cycles": Out(32), "decisions": Out(32),
        })

    def elaborate(self, platform):
        m = Module()
        plans, N, L = self.plans, self.lanes, len(self.plans)
        k = Signal(range(max(max(lp.issues for lp in plans), 2) + 1))
        dcnt = Signal(range(max(lp.wait for lp in plans) + 1))
        running = Signal()
        count = Signal(32)
        sb, sr = self.sb, self.sr
        # internal signals, not the token port itself: the token is one vector, and
        # reading back parts of it while driving others makes a false comb loop
        lyr = Signal(_r(L), name="lyr")  # register
        ps = Signal(_r(max(lp.passes for lp in plans)), name="ps")
        issue, first, last, load = Signal(), Signal(), Signal(), Signal()
        m.d.comb += [load.eq((lyr == 0) & (ps == 0)), first.eq(k == 0)]
        m.d.comb += [self.token.valid.eq(issue), self.token.first.eq(first),
                     self.token.last.eq(last), self.token.lyr.eq(lyr), self.token.ps.eq(ps),
                     self.load.eq(load)]

        with m.FSM(name="seq"):
            with m.State("ISSUE"):
                with m.If(load):
                    m.d.comb += [self.obs_ready.eq(1), issue.eq(self.obs_valid)]
                with m.Else():
                    m.d.comb += issue.eq(1)
                for li, lp in enumerate(plans):
                    with m.If(lyr == li):
                        m.d.comb += last.eq(k == lp.issues - 1)
                        with m.If(issue & last):
                            m.d.sync += [k.eq(0), sb.eq(0), sr.eq(0)]
                            with m.If(ps == lp.passes - 1):
                                m.d.sync += ps.eq(0)
                                if lp.wait == 0:  # the next layer's reads come late enough
                                    m.d.sync += lyr.eq(lyr + 1)
                                else:
                                    m.d.sync += dcnt.eq(lp.wait - 1)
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
                    m.d.sync += self.waddr.eq(self.waddr + 1)
                    with m.If(last):
                        m.d.sync += self.gpass.eq(self.gpass + 1)
            with m.State("DRAIN"):
                m.d.sync += dcnt.eq(dcnt - 1)
                with m.If(dcnt == 0):
                    with m.If(lyr == L - 1):
                        m.next = "OUT"
                    with m.Else():
                        m.d.sync += lyr.eq(lyr + 1)
                        m.next = "ISSUE"
            with m.State("OUT"):
                m.d.comb += self.out_phase.eq(1)
                with m.If(self.finish):
                    m.d.sync += [
                        lyr.eq(0), self.waddr.eq(0), self.gpass.eq(0),
                        self.cycles.eq(count + 1), running.eq(0),
                        self.decisions.eq(self.decisions + 1),
                    ]
                    m.next = "ISSUE"

        # cycle counter: starts with the first accepted observation word
        with m.If(running):
            m.d.sync += count.eq(count + 1)
        with m.If(issue & load & first):
            m.d.sync += [running.eq(1), count.eq(1)]
        m.d.comb += self.busy.eq(running)
        return m


class OperandStage(wiring.Component):
    """Memory outputs → operand registers → per-lane multiplier operands (3 cycles).

    Parameters
    ----------
    plans : list of LayerPlan
        The schedule (split-mode groups choose each lane's activation).
    lanes : int
        N.
    bank_depth : int
        Rows of an activation bank.

    Members
    -------
    token : In(token_layout)
        The issue token.
    load : In(1)
        The operand is the observation word ``obs`` (layer 0, pass 0).
    obs : In(signed(16))
        The observation word of this issue.
    sb, sr : In
        Bank and row of the first operand; the stage drives the bank read addresses.
    bank_addr : Out(range(bank_depth)).array(N)
        Read address of bank ``b`` (both parities).
    bank_data : In(signed(16)).array(2, N)
        Read data of every bank (parity, lane).
    weight, bias : In(signed(16)).array(N), In(signed(40)).array(N)
        Read data of the lane weight and bias memories.
    out : Out(token_layout)
        The token, 3 cycles later.
    x, w, b : Out(signed(16)).array(N), Out(signed(16)).array(N), Out(signed(40)).array(N)
        Each lane's multiplier operands and accumulator start value.
    """

    latency = 3

    def __init__(self, plans: list[LayerPlan], lanes: int, bank_depth: int) -> None:
        self.plans, self.lanes = plans, lanes
        N = lanes
        super().__init__({
            "token": In(token_layout(plans)), "load": In(1), "obs": In(ACT),
            "sb": In(_r(N)), "sr": In(range(bank_depth)),
            "bank_addr": Out(range(bank_depth)).array(N),
            "bank_data": In(ACT).array(2, N),
            "weight": In(ACT).array(N), "bias": In(ACC).array(N),
            "out": Out(token_layout(plans)),
            "x": Out(ACT).array(N), "w": Out(ACT).array(N), "b": Out(ACC).array(N),
        })

    def elaborate(self, platform):
        m = Module()
        plans, N = self.plans, self.lanes
        gmax = max(lp.groups for lp in plans)
        layout = token_layout(plans)
        for b in range(N):
            m.d.comb += self.bank_addr[b].eq(self.sr + (b < self.sb))

        # stage 1: memory outputs (the token waits beside them)
        t1 = Signal(layout)
        load1, par1, xl1 = Signal(), Signal(), Signal(ACT)
        sel1 = [Signal(_r(N), name=f"sel1_{g}") for g in range(gmax)]
        # the bank parity a segment reads: its layer's
        par_of = Array(Const(lp.layer % 2, 1) for lp in plans)
        m.d.sync += [t1.eq(self.token), load1.eq(self.load), par1.eq(par_of[self.token.lyr]),
                     xl1.eq(self.obs)]
        for g in range(gmax):
            t = self.sb + g
            m.d.sync += sel1[g].eq(Mux(t >= N, t - N, t))

        # stage 2: operand registers
        t2 = Signal(layout)
        x2 = [Signal(ACT, name=f"x2_{g}") for g in range(gmax)]
        w2 = [Signal(ACT, name=f"w2_{j}") for j in range(N)]
        bias2 = [Signal(ACC, name=f"bias2_{j}") for j in range(N)]
        bank_out = Array(Mux(par1, self.bank_data[1][b], self.bank_data[0][b]) for b in range(N))
        m.d.sync += t2.eq(t1)
        m.d.sync += x2[0].eq(Mux(load1, xl1, bank_out[sel1[0]]))
        m.d.sync += [x2[g].eq(bank_out[sel1[g]]) for g in range(1, gmax)]
        m.d.sync += [w2[j].eq(self.weight[j]) for j in range(N)]
        m.d.sync += [bias2[j].eq(self.bias[j]) for j in range(N)]

        # stage 3: per-lane operands (the broadcast x fans out here, so the multiplier
        # sees a local register)
        m.d.sync += self.out.eq(t2)
        for j in range(N):
            xj = Signal(ACT, name=f"xsel{j}")
            m.d.comb += xj.eq(x2[0])
            for li, lp in enumerate(plans):
                w = lp.lanes_per_group(N)
                if lp.groups > 1 and j // w < lp.groups:
                    with m.If(t2.lyr == li):
                        m.d.comb += xj.eq(x2[j // w])
            m.d.sync += [self.x[j].eq(xj), self.w[j].eq(w2[j]), self.b[j].eq(bias2[j])]
        return m


class MacArray(wiring.Component):
    """N multiply-accumulate lanes.

    Parameters
    ----------
    plans : list of LayerPlan
        The schedule.
    lanes : int
        N.

    Members
    -------
    token : In(token_layout)
        The operands' token.
    x, w, b : In arrays
        Operands and accumulator start values (:class:`OperandStage`).
    acc : Out(signed(40)).array(N)
        The accumulators.
    done : Out(1)
        A pass's sums (per lane; the group sums of a split-mode pass) are in ``acc``.
    lyr, ps : Out
        Layer and pass of the finished sums.
    """

    latency = 2  # product register, accumulator

    def __init__(self, plans: list[LayerPlan], lanes: int) -> None:
        self.plans, self.lanes = plans, lanes
        lay = token_layout(plans)
        super().__init__({
            "token": In(lay),
            "x": In(ACT).array(lanes), "w": In(ACT).array(lanes), "b": In(ACC).array(lanes),
            "acc": Out(ACC).array(lanes), "done": Out(1),
            "lyr": Out(lay["lyr"].shape), "ps": Out(lay["ps"].shape),
        })

    def elaborate(self, platform):
        m = Module()
        plans, N = self.plans, self.lanes
        acc = self.acc

        # products: one MULT18X18D per lane
        t3 = Signal(token_layout(plans))
        prod = [Signal(signed(2 * fmt.ACT_BITS), name=f"prod{j}") for j in range(N)]
        bias3 = [Signal(ACC, name=f"bias3_{j}") for j in range(N)]
        m.d.sync += t3.eq(self.token)
        for j in range(N):
            m.d.sync += [prod[j].eq(self.w[j] * self.x[j]), bias3[j].eq(self.b[j])]

        # accumulate; the pass's last product makes its sums done one cycle later
        with m.If(t3.valid):
            for j in range(N):
                m.d.sync += acc[j].eq(Mux(t3.first, bias3[j], acc[j]) + prod[j])
        m.d.sync += self.done.eq(t3.valid & t3.last)
        with m.If(t3.valid & t3.last):
            m.d.sync += [self.lyr.eq(t3.lyr), self.ps.eq(t3.ps)]
        return m


class WriteBack(wiring.Component):
    """Snapshot, reduce (split mode), requantise (saturate, ReLU) and write a pass's outputs.

    The snapshot takes all the accumulators when a pass is done, so the next
    pass accumulates at once. In split mode it then adds the ``G`` group sums
    into group 0 (``G - 1`` cycles, one two-input add per neuron and cycle);
    the plan leaves at least that many cycles between two snapshots. A
    segment of hidden layer ``l`` writes neuron ``n = n0 + p·W + o`` of pass
    ``p`` into row ``n // N`` of bank ``n % N`` of parity ``(l + 1) % 2``; the
    output layer fills ``z``.

    Parameters
    ----------
    plans : list of LayerPlan
        The schedule (shifts, sizes, groups).
    lanes : int
        N.
    bank_depth : int
        Rows of an activation bank.

    Members
    -------
    done, lyr, ps, acc : In
        From :class:`MacArray`.
    bank_we : Out(1).array(2, N)
        Write enable of every bank (parity, lane).
    bank_row : Out(range(bank_depth)).array(N)
        The row written in every bank.
    bank_wdata : Out(signed(16)).array(N)
        The value written into lane ``j``'s bank.
    z : Out(signed(16)).array(D_L)
        The output layer's saturated pre-activations.
    """

    latency = 1  # the snapshot (row mode); the write happens at the next edge

    def __init__(self, plans: list[LayerPlan], lanes: int, bank_depth: int) -> None:
        self.plans, self.lanes = plans, lanes
        lay = token_layout(plans)
        super().__init__({
            "done": In(1), "lyr": In(lay["lyr"].shape), "ps": In(lay["ps"].shape),
            "acc": In(ACC).array(lanes),
            "bank_we": Out(1).array(2, lanes), "bank_row": Out(range(bank_depth)).array(lanes),
            "bank_wdata": Out(ACT).array(lanes), "z": Out(ACT).array(plans[-1].d_out),
        })

    def elaborate(self, platform):
        m = Module()
        plans, N = self.plans, self.lanes
        out_layer = plans[-1].layer
        widths = [lp.lanes_per_group(N) for lp in plans]
        # the snapshot keeps the requantisers' inputs still while the next pass
        # accumulates, holds the group sums while they are reduced, and cuts the
        # accumulator -> buffer timing path
        wide = max(min(N, lp.d_out) if lp.groups == 1 else lp.groups * w
                   for lp, w in zip(plans, widths, strict=True))
        snap = [Signal(ACC, name=f"snap{j}") for j in range(wide)]
        gmax = max(lp.groups for lp in plans)
        pending, cnt = Signal(), Signal(range(gmax))
        wb_lyr, wb_ps = Signal.like(self.lyr), Signal.like(self.ps)
        fire = Signal()
        m.d.comb += fire.eq(pending & (cnt == 0))
        with m.If(self.done):
            m.d.sync += [pending.eq(1), wb_lyr.eq(self.lyr), wb_ps.eq(self.ps)]
            m.d.sync += [snap[j].eq(self.acc[j]) for j in range(wide)]
            for li, lp in enumerate(plans):
                with m.If(self.lyr == li):
                    m.d.sync += cnt.eq(lp.groups - 1)
        with m.Elif(pending & (cnt != 0)):
            m.d.sync += cnt.eq(cnt - 1)
            for li, lp in enumerate(plans):
                if lp.groups == 1:
                    continue
                w, g = widths[li], lp.groups
                with m.If(wb_lyr == li):
                    for o in range(w):
                        m.d.sync += snap[o].eq(snap[o] + snap[w + o])
                        for gg in range(1, g):
                            nxt = snap[(gg + 1) * w + o] if gg + 1 < g else Const(0)
                            m.d.sync += snap[gg * w + o].eq(nxt)
        with m.Elif(fire):
            m.d.sync += pending.eq(0)
        for li, lp in enumerate(plans):
            hit = fire & (wb_lyr == li)
            w = widths[li]
            outs = min(w, lp.d_out)
            q = [saturate(m, snap[o] >> lp.shift) for o in range(outs)]
            if lp.layer < out_layer:
                r = [Signal(ACT, name=f"relu{li}_{o}") for o in range(outs)]
                m.d.comb += [r[o].eq(Mux(q[o][-1], 0, q[o])) for o in range(outs)]
                # bank b takes neuron o = b mod W of every pass (W divides N when P > 1)
                data_of, rows = {}, {}
                for p in range(lp.passes):
                    for o in range(outs):
                        n = lp.n0 + p * w + o
                        if n < lp.n0 + lp.d_out:
                            assert data_of.setdefault(n % N, o) == o
                            rows.setdefault(p, []).append((n % N, n // N))
                with m.If(hit):
                    m.d.comb += [self.bank_wdata[b].eq(r[o]) for b, o in data_of.items()]
                for p, banks in rows.items():
                    with m.If(hit & (wb_ps == p)):
                        for b, row in banks:
                            m.d.comb += [self.bank_we[(lp.layer + 1) % 2][b].eq(1),
                                         self.bank_row[b].eq(row)]
                continue
            for p in range(lp.passes):
                for o in range(outs):
                    if p * w + o < lp.d_out:
                        with m.If(hit & (wb_ps == p)):
                            m.d.sync += self.z[lp.n0 + p * w + o].eq(q[o])
        return m


class ResidualHint(wiring.Component):
    """The residual add's hint terms, captured from the observation stream.

    The observation words ``i .. i+D_L-1`` (``i`` = ``residual_index``) are
    registered as they are accepted, multiplied by the constant
    ``residual_mul`` (one multiplier, shared by the ``D_L`` words, which arrive
    one per cycle; none when ``residual_mul`` is a power of two, the
    quantiser's choice being 1) and rounded, ``(x·mul + 2^(s-1)) >> s``. The
    result fits int16 (``mul <= 2**s``, checked by the image). The terms are
    written :attr:`latency` cycles after their word, long before the output
    phase reads them (a layer's drain alone is longer), and stay until the
    next decision's words overwrite them.

    Parameters
    ----------
    image : AcceleratorImage
        A residual image: ``residual_index``, ``residual_mul``, ``residual_shift``.

    Members
    -------
    take : In(1)
        An observation word is accepted this cycle.
    first : In(1)
        It is the decision's first word.
    word : In(signed(16))
        Its value.
    h : Out(signed(16)).array(D_L)
        The hint terms ``h_j`` in the action format.
    """

    latency = 3  # word register, product register, h register

    def __init__(self, image: AcceleratorImage) -> None:
        if not image.residual:
            raise ValueError("ResidualHint needs an image with the residual add")
        self.image = image
        super().__init__({"take": In(1), "first": In(1), "word": In(ACT),
                          "h": Out(ACT).array(image.act_dim)})

    def elaborate(self, platform):
        m = Module()
        img = self.image
        i0, A, D = img.residual_index, img.act_dim, img.obs_dim
        mul, shift = int(img.residual_mul), int(img.residual_shift)
        cnt = Signal(range(D + 1))
        widx = Signal(range(D + 1))
        m.d.comb += widx.eq(Mux(self.first, 0, cnt))
        with m.If(self.take):
            m.d.sync += cnt.eq(widx + 1)
        # stage 1: the word and which hint term it is
        v1, x1, s1 = Signal(), Signal(ACT), Signal(_r(A))
        m.d.sync += [v1.eq(self.take & (widx >= i0) & (widx < i0 + A)), x1.eq(self.word),
                     s1.eq(widx - i0)]
        # stage 2: the product (a power of two is a wire shift, no multiplier)
        if mul & (mul - 1) == 0:
            product = x1 << (mul.bit_length() - 1)
        else:
            product = x1 * mul
        prod = Signal(signed(fmt.ACT_BITS + mul.bit_length() + 1))
        v2, s2 = Signal(), Signal.like(s1)
        m.d.sync += [prod.eq(product), v2.eq(v1), s2.eq(s1)]
        # stage 3: round half up and keep the term (it fits int16, so no saturation)
        rounded = (prod + fmt.rounding_constant(shift)) >> shift if shift else prod
        with m.If(v2):
            for j in range(A):
                with m.If(s2 == j):
                    m.d.sync += self.h[j].eq(rounded)
        return m


class OutputStage(wiring.Component):
    """``z`` → LUT → clip → ``act``, one word per cycle, while ``en`` is high.

    With the residual add (a residual image) the table output and the hint
    term ``h_j`` are added into a 17-bit register before the clip: one cycle
    more (:data:`~armreflex.rtl.gateware.schedule.RESIDUAL_ADD_CYCLES`), and the
    clip path stays a register, a comparator and a multiplexer.

    Parameters
    ----------
    image : AcceleratorImage
        The LUT (an EBR, initialised here), ``action_limit`` and whether the
        residual add is built.

    Members
    -------
    en : In(1)
        The output phase.
    z : In(signed(16)).array(D_L)
        The output pre-activations.
    h : In(signed(16)).array(D_L)
        The residual hint terms (residual images only; :class:`ResidualHint`).
    act : Out(stream.Signature(signed(16)))
        Clipped action words.
    finish : Out(1)
        The last word transfers this cycle.
    """

    def __init__(self, image: AcceleratorImage) -> None:
        self.image = image
        members = {"en": In(1), "z": In(ACT).array(image.act_dim),
                   "act": Out(stream.Signature(ACT)), "finish": Out(1)}
        if image.residual:
            members["h"] = In(ACT).array(image.act_dim)
        super().__init__(members)

    @property
    def latency(self) -> int:
        """Cycles from entering the output phase to the last word (always-ready sink)."""
        return output_cycles(self.image)

    def elaborate(self, platform):
        m = Module()
        img = self.image
        d_out = img.act_dim
        m.submodules.lut = lut = Memory(shape=ACT, depth=len(img.lut),
                                        init=[int(v) for v in img.lut])
        lut_rd = lut.read_port()
        rd = Signal(range(d_out + 1))
        rd_v = Signal()
        rd_i = Signal(_r(d_out))
        filled = Signal(range(d_out + 1))
        sent = Signal(range(d_out + 1))
        outreg = [Signal(ACT, name=f"out{o}") for o in range(d_out)]
        zsel = Signal(ACT)
        lut_q = Signal(ACT)
        rd_v2 = Signal()
        rd_i2 = Signal.like(rd_i)
        clipped = Signal(ACT)
        bits = img.lut_bits
        lim = img.action_limit
        with m.If(self.en):
            m.d.comb += [
                zsel.eq(Array(self.z)[rd]),
                lut_rd.addr.eq(Cat(zsel[fmt.ACT_BITS - bits: fmt.ACT_BITS - 1],
                                   ~zsel[fmt.ACT_BITS - 1])),
            ]
            m.d.sync += [rd_v.eq(rd < d_out), rd_i.eq(rd)]
            with m.If(rd < d_out):
                m.d.sync += rd.eq(rd + 1)
            # the EBR output is registered before the clip (its clock-to-out is ~5.6 ns)
            m.d.sync += [lut_q.eq(lut_rd.data), rd_v2.eq(rd_v), rd_i2.eq(rd_i)]
            pre, pre_v, pre_i = lut_q, rd_v2, rd_i2
            if img.residual:
                # the residual add: its own register, so the clip path is as without it
                h_q = Signal(ACT)
                total = Signal(signed(fmt.ACT_BITS + 1))
                rd_v3, rd_i3 = Signal(), Signal.like(rd_i)
                m.d.sync += [h_q.eq(Array(self.h)[rd_i]),
                             total.eq(lut_q + h_q), rd_v3.eq(rd_v2), rd_i3.eq(rd_i2)]
                pre, pre_v, pre_i = total, rd_v3, rd_i3
            with m.If(pre > lim):
                m.d.comb += clipped.eq(lim)
            with m.Elif(pre < -lim):
                m.d.comb += clipped.eq(-lim)
            with m.Else():
                m.d.comb += clipped.eq(pre)
            with m.If(pre_v):
                m.d.sync += filled.eq(pre_i + 1)
                for o in range(d_out):
                    with m.If(pre_i == o):
                        m.d.sync += outreg[o].eq(clipped)
            m.d.comb += [
                self.act.valid.eq(sent < filled),
                self.act.payload.eq(Array(outreg)[sent]),
            ]
            with m.If(self.act.valid & self.act.ready):
                m.d.sync += sent.eq(sent + 1)
                with m.If(sent == d_out - 1):
                    m.d.comb += self.finish.eq(1)
                    m.d.sync += [rd.eq(0), rd_v.eq(0), rd_v2.eq(0), filled.eq(0), sent.eq(0)]
                    if img.residual:
                        m.d.sync += rd_v3.eq(0)
        return m
