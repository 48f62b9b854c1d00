"""The safety interlock: squared sphere–obstacle distances against two thresholds.

The fixed-radii rule (``mode = "radii"``), bit-exact with
:func:`armreflex.hw_model.interlock.interlock`; :func:`make_interlock` picks
this block or the speed-and-separation one (:mod:`~.ssm`) from the image. Three
multipliers (one MULT18X18D per axis) square a pair's (sphere, obstacle point)
three axis differences in the same cycle, so all pairs take ``S·2M`` cycles
after the geometry has loaded.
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

# cycles after a geometry's last RUN issue, with the result's own cycle: diff, square,
# partial sum, d2, compare
PIPELINE_CYCLES = 5
AXES = 3  # one squarer per axis

ResultLayout = data.StructLayout({"status": unsigned(2), "min_d2": unsigned(D2_BITS)})


def interlock_latency(n_spheres: int, n_obstacles: int) -> int:
    """Cycles of the fixed-radii interlock from the first geometry word to the result beat.

    No stalls, both ends counted (:func:`image_interlock_latency` for either mode).
    """
    return geometry_length(n_spheres, n_obstacles) + n_spheres * 2 * n_obstacles + PIPELINE_CYCLES


def image_interlock_latency(image: AcceleratorImage) -> int:
    """Cycles of ``image``'s interlock, either mode (radii: :func:`interlock_latency`)."""
    if image.ssm is not None:
        # deferred: breaks the cycle (ssm imports ResultLayout from this module)
        from armreflex.rtl.gateware.ssm import ssm_latency

        return ssm_latency(image)
    return interlock_latency(image.n_spheres, image.n_obstacles)


def make_interlock(image: AcceleratorImage) -> wiring.Component:
    """The interlock block of ``image``'s mode: :class:`Interlock` or :class:`~.ssm.SsmInterlock`.

    Both have the same ``geo``/``result`` signature and a ``latency``.
    """
    if image.ssm is not None:
        # deferred: breaks the cycle (ssm imports ResultLayout from this module)
        from armreflex.rtl.gateware.ssm import SsmInterlock

        return SsmInterlock(image)
    return Interlock(image)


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
        if image.ssm is not None:
            raise ValueError("Interlock: an SSM image takes SsmInterlock (make_interlock)")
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
        issue = Signal()
        # pipeline: diff (1) -> square (2) -> x² + y², z² (3) -> d2 (4) -> compare
        v1, v2, v3, v4 = Signal(), Signal(), Signal(), Signal()
        end1, end2, end3 = Signal(), Signal(), Signal()
        p1, p2, p3, p4 = (Signal.like(p, name=f"p{i}") for i in range(1, 5))
        diff = [Signal(signed(17), name=f"diff{a}") for a in range(AXES)]
        sq = [Signal(unsigned(34), name=f"sq{a}") for a in range(AXES)]
        sq_xy = Signal(unsigned(D2_BITS))
        sq_z = Signal(unsigned(D2_BITS))
        d2 = Signal(unsigned(D2_BITS))
        stop, slow = Signal(), Signal()
        min_d2 = Signal(unsigned(D2_BITS), init=D2_NONE)
        done = Signal()

        self._control(m, regs, widx, p, s, issue, done, (stop, slow, min_d2))

        # two-level arrays: no index multiplication (it would cost a DSP)
        sph_arr = Array(Array(sph[3 * i: 3 * i + 3]) for i in range(S))
        pts_arr = Array(Array(pts[3 * i: 3 * i + 3]) for i in range(P))
        m.d.sync += [
            v1.eq(issue), p1.eq(p),
            end1.eq(issue & (s == S - 1) & (p == P - 1)),
            *(diff[a].eq(pts_arr[p][a] - sph_arr[s][a]) for a in range(AXES)),
            v2.eq(v1), p2.eq(p1), end2.eq(end1),
            *(sq[a].eq(diff[a] * diff[a]) for a in range(AXES)),
            # the sum of three squares in two registered adds (one carry chain each)
            v3.eq(v2), p3.eq(p2), end3.eq(end2),
            sq_xy.eq(sq[0] + sq[1]), sq_z.eq(sq[2]),
            v4.eq(v3), p4.eq(p3),
            d2.eq(sq_xy + sq_z),
        ]
        with m.If(end3):
            m.d.sync += done.eq(1)  # the last compare happens in the same cycle as done
        valid_bits = Signal(16 * nvw)
        m.d.comb += valid_bits.eq(Cat(*vwords))
        pv = Signal()
        kind = Signal()
        m.d.comb += [pv.eq(valid_bits.bit_select(p4, 1)), kind.eq(p4 >= M)]
        stop_t = Mux(kind, img.stop_sq[1], img.stop_sq[0])
        slow_t = Mux(kind, img.slow_sq[1], img.slow_sq[0])
        with m.If(v4 & pv):
            with m.If(d2 < stop_t):
                m.d.sync += stop.eq(1)
            with m.If(d2 < slow_t):
                m.d.sync += slow.eq(1)
            with m.If(d2 < min_d2):
                m.d.sync += min_d2.eq(d2)
        return m

    def _control(self, m: Module, regs: list[Signal], widx: Signal, p: Signal, s: Signal,
                 issue: Signal, done: Signal, flags: tuple[Signal, Signal, Signal]) -> None:
        """The interlock's FSM: load the geometry words, issue every pair, send the result.

        ``LOAD`` shifts the words into ``regs``; ``RUN`` raises ``issue`` for each
        (obstacle point ``p``, sphere ``s``) pair; ``WAIT`` waits for the pipeline's
        ``done``; ``RESULT`` offers the status and ``min_d2`` and clears ``flags``
        (``stop``, ``slow``, ``min_d2``) once taken.
        """
        img = self.image
        S, P = img.n_spheres, 2 * img.n_obstacles
        nwords = geometry_length(img.n_spheres, img.n_obstacles)
        stop, slow, min_d2 = flags
        with m.FSM(name="il"):
            with m.State("LOAD"):
                m.d.comb += self.geo.ready.eq(1)
                with m.If(self.geo.valid):
                    for i, r in enumerate(regs):
                        with m.If(widx == i):
                            m.d.sync += r.eq(self.geo.payload)
                    m.d.sync += widx.eq(widx + 1)
                    with m.If(widx == nwords - 1):
                        m.d.sync += [widx.eq(0), p.eq(0), s.eq(0)]
                        m.next = "RUN"
            with m.State("RUN"):
                m.d.comb += issue.eq(1)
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
