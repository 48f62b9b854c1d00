"""The speed-and-separation interlock (ISO/TS 15066 S_p): hw_model's SSM rule, bit exact.

Bit-exact with :func:`armreflex.hw_model.interlock.ssm_interlock` (the rule,
its number formats and widths are in that module's docstring). Four
multipliers: three shared, one per axis, which take each (sphere, obstacle)
pair in three cycles (``E·E``, ``U_j·E``, ``W_i·E``), and a fourth for the
two products with the root, ``Q·L`` and ``(Q − M_s)·L``. One pipelined
integer square root (:class:`~.isqrt.Isqrt`) serves both ``L = isqrt(E·E)``
and ``K_i = isqrt(W_i·W_i)``; no division anywhere.

Schedule of a decision: load the geometry words
(:func:`~armreflex.hw_model.codec.image_geometry_length`), one cycle per
sphere for ``W_i·W_i`` (its ``A_i = R_i + K_i`` is written into a register
file the pairs read), three cycles per pair, then the pipeline drain:
:func:`ssm_latency`. The geometry stream's word order is
:mod:`armreflex.hw_model.codec`'s; the radii, margins and the floor reach are
elaboration constants from the image.
"""

from __future__ import annotations

from amaranth.hdl import Array, Cat, Module, Mux, Signal, signed, unsigned
from amaranth.lib import stream, wiring
from amaranth.lib.wiring import In, Out
from armreflex.hw_model import formats as fmt
from armreflex.hw_model.codec import image_geometry_length, valid_words
from armreflex.hw_model.image import AcceleratorImage
from armreflex.hw_model.interlock import D2_BITS, D2_NONE, SSM_PRODUCT_BITS, Status
from armreflex.rtl.gateware.interlock import ResultLayout
from armreflex.rtl.gateware.isqrt import Isqrt, isqrt_latency

AXES = 3
PAIR_CYCLES = 3  # E·E, U·E, W·E on the three shared multipliers
ROOT_BITS = 17
#: operand registers (A), operands (B), products (C), x+y (D), sum (E)
FRONT_STAGES = 5
#: after the root: A_i and its sums, Q and its flags, Q·L, then (Q − M_s)·L with the
#: verdict; the result beat follows the last accumulate
BACK_STAGES = 4

def ssm_latency(image: AcceleratorImage) -> int:
    """Cycles from the first geometry word to the result beat (no stalls, both ends counted)."""
    S, M = image.n_spheres, image.n_obstacles
    root = isqrt_latency(D2_BITS)
    return image_geometry_length(image) + S + PAIR_CYCLES * S * M + FRONT_STAGES + root \
        + BACK_STAGES


class SsmInterlock(wiring.Component):
    """The SSM interlock sized from an SSM :class:`AcceleratorImage`.

    Parameters
    ----------
    image : AcceleratorImage
        Supplies S, M and the :class:`~armreflex.hw_model.interlock.SsmFields`.

    Members
    -------
    geo : In(stream.Signature(signed(16)))
        Geometry words, :func:`~armreflex.hw_model.codec.image_geometry_length` per decision.
    result : Out(stream.Signature(ResultLayout))
        One beat per decision: ``status`` (0 ok, 1 slow, 2 stop) and ``min_d2``.
    """

    def __init__(self, image: AcceleratorImage):
        if image.ssm is None:
            raise ValueError("SsmInterlock: the image's interlock is not in SSM mode")
        self.image = image
        super().__init__({
            "geo": In(stream.Signature(signed(fmt.ACT_BITS))),
            "result": Out(stream.Signature(ResultLayout)),
        })

    @property
    def latency(self) -> int:
        """Cycles from the first geometry word to the result beat without stalls."""
        return ssm_latency(self.image)

    def elaborate(self, platform):
        m = Module()
        img = self.image
        S, M = img.n_spheres, img.n_obstacles
        nwords = image_geometry_length(img)
        P = [Signal(signed(16), name=f"p{i}") for i in range(3 * S)]
        W = [Signal(signed(16), name=f"w{i}") for i in range(3 * S)]
        OB = [Signal(signed(16), name=f"o{i}") for i in range(3 * M)]
        U = [Signal(signed(16), name=f"u{i}") for i in range(3 * M)]
        vwords = [Signal(16, name=f"vw{i}") for i in range(valid_words(M, "ssm"))]
        regs = P + W + OB + U + vwords
        st = _Issue(S, M)
        self._fsm(m, regs, nwords, st)
        front = self._front(m, P, W, OB, U, st)
        self._back(m, front, Cat(*vwords), st)
        return m

    # -- control ---------------------------------------------------------------------
    def _fsm(self, m: Module, regs: list, nwords: int, st: _Issue) -> None:
        S, M = self.image.n_spheres, self.image.n_obstacles
        widx = Signal(range(nwords + 1))
        with m.FSM(name="ssm"):
            with m.State("LOAD"):
                m.d.comb += self.geo.ready.eq(1)
                with m.If(self.geo.valid):
                    for i, r in enumerate(regs):
                        with m.If(widx == i):
                            m.d.sync += r.eq(self.geo.payload)
                    m.d.sync += widx.eq(widx + 1)
                    with m.If(widx == nwords - 1):
                        m.d.sync += [widx.eq(0), st.s.eq(0), st.j.eq(0), st.ph.eq(0)]
                        m.next = "SPHERES"
            with m.State("SPHERES"):
                m.d.comb += [st.issue.eq(1), st.sphere.eq(1)]
                m.d.sync += st.s.eq(Mux(st.s == S - 1, 0, st.s + 1))
                with m.If(st.s == S - 1):
                    m.next = "PAIRS"
            with m.State("PAIRS"):
                m.d.comb += st.issue.eq(1)
                last_ph = st.ph == PAIR_CYCLES - 1
                m.d.sync += st.ph.eq(Mux(last_ph, 0, st.ph + 1))
                with m.If(last_ph):
                    m.d.sync += st.s.eq(Mux(st.s == S - 1, 0, st.s + 1))
                    with m.If(st.s == S - 1):
                        m.d.sync += st.j.eq(st.j + 1)
                        with m.If(st.j == M - 1):
                            m.next = "WAIT"
                m.d.comb += st.last.eq(last_ph & (st.s == S - 1) & (st.j == M - 1))
            with m.State("WAIT"):
                with m.If(st.done):
                    m.next = "RESULT"
            with m.State("RESULT"):
                status = Mux(st.stop, Status.STOP, Mux(st.slow, Status.SLOW, Status.OK))
                m.d.comb += [self.result.valid.eq(1), self.result.payload.status.eq(status),
                             self.result.payload.min_d2.eq(st.min_d2)]
                with m.If(self.result.ready):
                    m.d.sync += [st.stop.eq(0), st.slow.eq(0), st.done.eq(0),
                                 st.min_d2.eq(D2_NONE)]
                    m.next = "LOAD"

    # -- the shared multipliers: A operands, B selects, C products, D, E sums -----------------
    def _front(self, m: Module, P, W, OB, U, st: _Issue) -> _Tags:
        S, M = self.image.n_spheres, self.image.n_obstacles
        # two-level arrays: no index multiplication (it would cost a DSP)
        p_arr = Array(Array(P[3 * i: 3 * i + 3]) for i in range(S))
        w_arr = Array(Array(W[3 * i: 3 * i + 3]) for i in range(S))
        o_arr = Array(Array(OB[3 * i: 3 * i + 3]) for i in range(M))
        u_arr = Array(Array(U[3 * i: 3 * i + 3]) for i in range(M))
        a = _Tags.stage(m, "a", st.issue, st.sphere, st.ph, st.s, st.j, st.last)
        pa, wa, oa, ua = ([Signal(signed(16), name=f"{n}a{x}") for x in range(AXES)]
                          for n in "pwou")
        for x in range(AXES):
            m.d.sync += [pa[x].eq(p_arr[st.s][x]), wa[x].eq(w_arr[st.s][x]),
                         oa[x].eq(o_arr[st.j][x]), ua[x].eq(u_arr[st.j][x])]
        b = a.next(m, "b")
        eb = [Signal(signed(17), name=f"eb{x}") for x in range(AXES)]
        xb = [Signal(signed(17), name=f"xb{x}") for x in range(AXES)]
        for x in range(AXES):
            diff = pa[x] - oa[x]
            m.d.sync += [eb[x].eq(Mux(a.sphere, wa[x], diff)),
                         xb[x].eq(Mux(a.sphere | (a.ph == 2), wa[x],
                                      Mux(a.ph == 0, diff, ua[x])))]
        c = b.next(m, "c")
        prod = [Signal(signed(34), name=f"prod{x}") for x in range(AXES)]
        m.d.sync += [prod[x].eq(eb[x] * xb[x]) for x in range(AXES)]
        d = c.next(m, "d")
        sum_xy = Signal(signed(SSM_PRODUCT_BITS))
        prod_z = Signal(signed(34))
        m.d.sync += [sum_xy.eq(prod[0] + prod[1]), prod_z.eq(prod[2])]
        e = d.next(m, "e")
        e.total = Signal(signed(SSM_PRODUCT_BITS), name="total")
        m.d.sync += e.total.eq(sum_xy + prod_z)
        return e

    # -- the root, Q, the two products with L, the verdict ---------------------------------
    def _back(self, m: Module, e: _Tags, vbits, st: _Issue) -> None:
        img, f = self.image, self.image.ssm
        m.submodules.root = root = Isqrt(D2_BITS)
        m.d.comb += root.x.eq(e.total[:D2_BITS])
        pair_d2 = e.valid & ~e.sphere & (e.ph == 0)
        with m.If(pair_d2 & vbits.bit_select(e.j, 1) & (e.total[:D2_BITS] < st.min_d2)):
            m.d.sync += st.min_d2.eq(e.total[:D2_BITS])
        # c (U·E) and g (W·E) follow d2 by one and two cycles: delay them to the root
        lat = root.latency
        hist = [Signal(signed(SSM_PRODUCT_BITS), name=f"hist{k}") for k in range(lat - 1)]
        m.d.sync += [hist[0].eq(e.total), *(hist[k].eq(hist[k - 1]) for k in range(1, lat - 1))]
        r = e.delay(m, "r", lat)  # the tags of the beat whose root is out now
        a_arr = self._sphere_reach(m, r, root.root)
        # stage k: L, and A_i with the sums the compares need (one add after the lookup)
        dmin = f.floor_reach(img.pos_frac)
        k_valid, k_pv = Signal(name="k_valid"), Signal(name="k_pv")
        k_L = Signal.like(root.root, name="k_L")
        k_c, k_g = Signal.like(hist[0], name="k_c"), Signal.like(hist[0], name="k_g")
        k_a = Signal(unsigned(ROOT_BITS), name="k_a")
        k_am, k_ad, k_amd = (Signal(unsigned(ROOT_BITS + 2), name=f"k_{n}")
                             for n in ("am", "ad", "amd"))
        a_sel = a_arr[r.s]
        m.d.sync += [k_valid.eq(r.valid & ~r.sphere & (r.ph == 0)), k_L.eq(root.root),
                     k_c.eq(hist[lat - 2]), k_g.eq(hist[lat - 3]),
                     k_pv.eq(vbits.bit_select(r.j, 1)), k_a.eq(a_sel),
                     k_am.eq(a_sel + f.slow_margin), k_ad.eq(a_sel + dmin),
                     k_amd.eq(a_sel + (f.slow_margin + dmin))]
        # stage q: Q = L − A_i, Q − M_s, and Q < D_min ⟺ L < A_i + D_min (and the slow one)
        q = _Pair(m, "q", valid=k_valid, L=k_L, q=k_L - k_a, qs=k_L - k_am, qlt=k_L < k_ad,
                  qslt=k_L < k_amd, c=k_c, g=k_g, pv=k_pv)
        h = q.next(m, "h")
        # one multiplier: Q·L in the cycle after q, (Q − M_s)·L in the next (pairs are 3 apart)
        prod = Signal(signed(2 * (ROOT_BITS + 1)), name="prod_ql")
        m.d.sync += prod.eq(Mux(h.valid, h.qs, q.q) * Mux(h.valid, h.L, q.L))
        s = h.next(m, "s")
        stop_s = Signal()
        m.d.sync += stop_s.eq(h.qlt | (prod < h.c))  # prod = Q·L of the pair in h
        # now prod = (Q − M_s)·L of the pair in s
        hold = stop_s & ~(s.g > 0) if f.retreat else stop_s
        with m.If(s.valid & s.pv):
            with m.If(hold):
                m.d.sync += st.stop.eq(1)
            with m.If(s.qslt | (prod < s.c)):
                m.d.sync += st.slow.eq(1)
        with m.If(e.delay(m, "end", lat + 2).last):
            m.d.sync += st.done.eq(1)

    def _sphere_reach(self, m: Module, r: _Tags, root) -> Array:
        """The register file of ``A_i = R_i + K_i``, written by the sphere beats."""
        S, radius = self.image.n_spheres, self.image.ssm.radius_sum()
        A = [Signal(unsigned(ROOT_BITS), name=f"A{i}") for i in range(S)]
        with m.If(r.valid & r.sphere):
            for i in range(S):
                with m.If(r.s == i):
                    m.d.sync += A[i].eq(root + radius[i])
        return Array(A)


class _Pair:
    """One pair's values after its root: L, Q, Q − M_s, c, g, the floor flags, the valid bit."""

    def __init__(self, m: Module | None, name: str, **kw):
        q_w = signed(ROOT_BITS + 1)
        self.valid = Signal(name=f"{name}_valid")
        self.L = Signal(signed(ROOT_BITS + 1), name=f"{name}_L")  # signed: an 18×18 product
        self.q, self.qs = Signal(q_w, name=f"{name}_Q"), Signal(q_w, name=f"{name}_Qs")
        self.c = Signal(signed(SSM_PRODUCT_BITS), name=f"{name}_c")
        self.g = Signal(signed(SSM_PRODUCT_BITS), name=f"{name}_g")
        self.qlt, self.qslt = Signal(name=f"{name}_qlt"), Signal(name=f"{name}_qslt")
        self.pv = Signal(name=f"{name}_pv")
        if m is None:
            return
        m.d.sync += [getattr(self, k).eq(v) for k, v in kw.items()]

    def signals(self) -> tuple:
        return (self.valid, self.L, self.q, self.qs, self.c, self.g, self.qlt, self.qslt,
                self.pv)

    def next(self, m: Module, name: str) -> _Pair:
        """These values one cycle later."""
        t = _Pair(None, name)
        m.d.sync += [x.eq(y) for x, y in zip(t.signals(), self.signals(), strict=True)]
        return t


class _Issue:
    """The issue counters and the result flags of one decision."""

    def __init__(self, n_spheres: int, n_obstacles: int):
        self.s = Signal(range(max(n_spheres, 2)), name="is_s")
        self.j = Signal(range(max(n_obstacles, 2)), name="is_j")
        self.ph = Signal(range(PAIR_CYCLES), name="is_ph")
        self.issue, self.sphere, self.last = Signal(), Signal(), Signal()
        self.stop, self.slow, self.done = Signal(), Signal(), Signal()
        self.min_d2 = Signal(unsigned(D2_BITS), init=D2_NONE)


class _Tags:
    """A beat's tags in one pipeline stage: valid, sphere pass, phase, sphere, obstacle, last."""

    def __init__(self, name: str, like: _Issue | _Tags):
        self.name = name
        self.valid = Signal(name=f"{name}_valid")
        self.sphere = Signal(name=f"{name}_sphere")
        self.ph = Signal.like(like.ph, name=f"{name}_ph")
        self.s = Signal.like(like.s, name=f"{name}_s")
        self.j = Signal.like(like.j, name=f"{name}_j")
        self.last = Signal(name=f"{name}_last")

    def signals(self) -> tuple:
        return (self.valid, self.sphere, self.ph, self.s, self.j, self.last)

    @classmethod
    def stage(cls, m: Module, name: str, valid, sphere, ph, s, j, last) -> _Tags:
        """The first stage, registered from the issue counters."""
        t = cls(name, _Proxy(ph, s, j))
        m.d.sync += [x.eq(y) for x, y in zip(t.signals(), (valid, sphere, ph, s, j, last),
                                             strict=True)]
        return t

    def next(self, m: Module, name: str) -> _Tags:
        """The next stage: these tags one cycle later."""
        t = _Tags(name, self)
        m.d.sync += [x.eq(y) for x, y in zip(t.signals(), self.signals(), strict=True)]
        return t

    def delay(self, m: Module, name: str, cycles: int) -> _Tags:
        """These tags ``cycles`` later."""
        t = self
        for k in range(cycles):
            t = t.next(m, f"{name}{k}")
        return t


class _Proxy:
    """Shapes for the first stage's tags."""

    def __init__(self, ph, s, j):
        self.ph, self.s, self.j = ph, s, j
