"""Property wrappers around the real gateware, and the registered jobs.

Each wrapper instantiates an unmodified component of
:mod:`armreflex.rtl.gateware` in a tiny configuration (:func:`formal_image`),
drives its inputs from ``AnySeq`` (the solver picks any value in any cycle:
arbitrary valid/ready gaps, payloads and synchronous resets) and checks its
outputs with ``Assert``. The wrapper's own bookkeeping (beat counters, a
shadow copy of the geometry) lives in the same ``sync`` domain as the design,
so a reset clears both together, and every "previous cycle" comparison is
skipped across a reset edge.

The accelerator is checked in three pieces, each at the smallest boundary
that keeps the solver fast, and their contracts compose:

* :class:`EngineStreamSpec`: the MLP engine's ``obs``/``act`` streams;
* :class:`InterlockSpec`: the interlock's ``geo``/``result`` streams
  (``checks="stream"``) and its status and ``min_d2`` against the definition
  (``checks="status"``); :class:`SsmInterlockSpec` the same for the
  speed-and-separation interlock, whose status check states hw_model's SSM
  rule (the roots by their definition, ``r² ≤ x < (r + 1)²``);
* :class:`GateSpec`: the ``Accelerator`` top (its gate and ``act`` stream),
  with the engine and the interlock replaced by stubs that may do anything
  their proven contracts allow (assume-guarantee).

The stream checks abstract the arithmetic away (Yosys ``cutpoint`` on the LUT
output register and on the interlock's squarer): those values become free
in every cycle, which over-approximates the design, so a handshake property
that holds with them free holds for the real values. The status check keeps
the arithmetic and drops the stalls instead.

The wrappers see only ports, not the state inside the components, so every
check is a bounded model check (see the "Formal properties" section of
``docs/hardware.md`` for the depths and for what an unbounded proof would need).
"""

from __future__ import annotations

import dataclasses
from functools import reduce

from amaranth.asserts import AnySeq  # 0.5 keeps AnySeq/AnyConst here, not in amaranth.hdl
from amaranth.hdl import (
    Assert,
    Assume,
    Cat,
    ClockDomain,
    Cover,
    Elaboratable,
    Module,
    Mux,
    Signal,
    signed,
    unsigned,
)
from amaranth.lib import wiring
from armreflex.hw_model.codec import geometry_length, image_geometry_length, valid_words
from armreflex.hw_model.image import AcceleratorImage, random_image
from armreflex.hw_model.interlock import D2_BITS, D2_NONE, SLOW_FRAC, InterlockConfig, Status
from armreflex.rtl.formal.runner import FormalJob
from armreflex.rtl.gateware import schedule as sch
from armreflex.rtl.gateware.interlock import (
    Interlock,
    image_interlock_latency,
    interlock_latency,
    make_interlock,
)
from armreflex.rtl.gateware.isqrt import Isqrt, isqrt_latency
from armreflex.rtl.gateware.mlp import MlpEngine
from armreflex.rtl.gateware.top import Accelerator

__all__ = ["FORMAL_INTERLOCK", "FORMAL_LANES", "FORMAL_SSM", "JOBS", "EngineStreamSpec",
           "GateSpec", "InterlockSpec", "SsmInterlockSpec", "engine_response_bound",
           "formal_image", "interlock_response_bound", "ssm_response_bound"]

# the tiny configuration: a 2-3-2 actor on 2 lanes (layer 0 takes two passes), 1 sphere
# and 1 obstacle (a current and a predicted point), a 16-entry output LUT, every check on
FORMAL_INTERLOCK = InterlockConfig(stop_distance_m=0.12, slow_distance_m=0.20,
                                   pred_stop_distance_m=0.06, pred_slow_distance_m=0.10,
                                   n_spheres=1, n_obstacles=1)
FORMAL_LANES = 2
# the SSM check: 1 sphere and 1 obstacle, every term on (a speed floor, the retreat rule), its
# distances a few position units (at pos_frac 12: R = 7, M_s = 3, D_min = 5) so that every
# boundary of the rule lies inside the coordinate bound the status check assumes
FORMAL_SSM = InterlockConfig(mode="ssm", n_spheres=1, n_obstacles=1,
                             sphere_radii_m=(4 / 4096,), obstacle_radius_m=2 / 4096,
                             margin_m=1 / 4096, slow_margin_m=3 / 4096,
                             min_closing_speed_mps=0.02)
#: |coordinate and reach words| < this in the SSM status check (Boolector did not finish the
#: full int16 range in 10 minutes; the cosim covers the extreme words)
FORMAL_SSM_BOUND = 128

# the data that the stream checks leave free (Yosys selections, hierarchy names of the wrappers)
CUT_ENGINE_DATA = "top.dut.output/w:lut_q"
CUT_INTERLOCK_DATA = "top.dut/w:sq*"  # the three squarers and their sums
CUT_SSM_DATA = "top.dut/w:prod* top.dut/w:sum_xy top.dut/w:total"  # the multipliers, the sums


def formal_image(interlock: InterlockConfig = FORMAL_INTERLOCK) -> AcceleratorImage:
    """The tiny image the properties run on (2-3-2 actor, seed 0, 16-entry LUT).

    Parameters
    ----------
    interlock : InterlockConfig
        Interlock sizes and thresholds.

    Returns
    -------
    AcceleratorImage
    """
    return random_image(2, (3,), 0, act_dim=2, interlock=interlock, lut_bits=4)


def engine_response_bound(image: AcceleratorImage, lanes: int) -> int:
    """Unblocked cycles a decision waits between its last observation word and its last action word.

    The stall-free latency counts the ``D_0`` observation cycles and the last
    action word's cycle as well (both ends), so ``latency − D_0 − 1``; the
    bound is tight (one less fails).
    """
    return sch.latency_cycles(image, lanes) - image.obs_dim - 1


def interlock_response_bound(n_spheres: int, n_obstacles: int) -> int:
    """Unblocked cycles a geometry waits between its last word and its result.

    The compare loop takes one cycle per (sphere, point) pair, and four
    more cover the pipeline and the last compare: ``S·2M + 4``, which is the
    interlock latency less the geometry words and the result's own cycle. The
    bound is tight (one less fails).
    """
    return interlock_latency(n_spheres, n_obstacles) - geometry_length(n_spheres, n_obstacles) - 1


def ssm_response_bound(image: AcceleratorImage) -> int:
    """Unblocked cycles an SSM geometry waits between its last word and its result (tight)."""
    return image_interlock_latency(image) - image_geometry_length(image) - 1


def _check(kind):
    return Assert if kind == "assert" else Assume


def _hold_rules(m: Module, armed, name: str, valid, ready, payload, kind: str = "assert") -> None:
    """A source's rules: once ``valid`` is up it stays until ``ready``, the payload unchanged."""
    check = _check(kind)
    was_stalled = Signal(name=f"{name}_was_stalled")
    was_payload = Signal.like(payload, name=f"{name}_was_payload")
    m.d.sync += [was_stalled.eq(valid & ~ready), was_payload.eq(payload)]
    with m.If(armed & was_stalled):
        m.d.comb += [
            check(valid, f"{name}: valid dropped before ready"),
            check(payload == was_payload, f"{name}: payload changed while stalled"),
        ]


def _beat_counter(m: Module, name: str, beat, per_decision: int):
    """Beats of the current decision (0 .. n-1) and the strobe of a decision's last beat."""
    pos = Signal(range(max(per_decision, 2)), name=f"{name}_pos")
    last = Signal(name=f"{name}_last")
    m.d.comb += last.eq(beat & (pos == per_decision - 1))
    with m.If(beat):
        m.d.sync += pos.eq(Mux(pos == per_decision - 1, 0, pos + 1))
    return pos, last


def _armed(m: Module) -> Signal:
    """High when a previous cycle exists and was not a reset."""
    armed = Signal(name="armed")
    m.d.sync += armed.eq(1)
    return armed


def _response(m: Module, name: str, pending, blocked, done, bound: int) -> None:
    """Assert that ``pending`` ends (``done``) within ``bound`` cycles that were not ``blocked``."""
    wait = Signal(range(bound + 2), name=f"{name}_wait")
    with m.If(~pending | done):
        m.d.sync += wait.eq(0)
    with m.Elif(~blocked & (wait <= bound)):
        m.d.sync += wait.eq(wait + 1)
    m.d.comb += Assert(wait <= bound, f"{name}: answer later than {bound} unblocked cycles")


def _engine_contract(m: Module, armed, obs, act, busy, d_in: int, d_out: int,
                     kind: str = "assert"):
    """The engine's stream contract (asserted on the engine, assumed of its stub).

    Returns ``(ahead, obs_pos, act_done)``: decisions whose observation is in
    and whose last action word has not left (0 or 1), the observation beats of
    the current decision, and the strobe of a decision's last action word.
    """
    check = _check(kind)
    _hold_rules(m, armed, "engine_act", act.valid, act.ready, act.payload, kind)
    obs_pos, obs_done = _beat_counter(m, "engine_obs", obs.valid & obs.ready, d_in)
    _act_pos, act_done = _beat_counter(m, "engine_act", act.valid & act.ready, d_out)
    ahead = Signal(range(4), name="engine_ahead")
    m.d.sync += ahead.eq(ahead + obs_done - act_done)
    m.d.comb += [
        check(ahead <= 1, "engine: more than one decision held"),
        check(~act.valid | (ahead == 1), "engine: act valid without a full observation"),
        check(~obs.ready | (ahead == 0), "engine: obs ready while a decision is held"),
    ]
    if busy is not None:
        m.d.comb += check(busy == ((obs_pos != 0) | (ahead != 0)),
                          "engine: busy is not 'first observation word in, last action word out'")
    return ahead, obs_pos, act_done


def _interlock_contract(m: Module, armed, geo, result, n_geo: int, kind: str = "assert"):
    """The interlock's stream contract (asserted on the interlock, assumed of its stub).

    Returns ``(pending, pos, geo_beat, res_beat)``: a full geometry is in and
    its result not yet taken; the geometry beats of the current decision; the
    beat strobes.
    """
    check = _check(kind)
    _hold_rules(m, armed, "result", result.valid, result.ready, result.payload.as_value(), kind)
    geo_beat = geo.valid & geo.ready
    res_beat = result.valid & result.ready
    pos, geo_done = _beat_counter(m, "interlock_geo", geo_beat, n_geo)
    pending = Signal(name="interlock_pending")
    with m.If(geo_done):
        m.d.sync += pending.eq(1)
    with m.Elif(res_beat):
        m.d.sync += pending.eq(0)
    m.d.comb += [
        check(~result.valid | pending, "interlock: result without a full geometry"),
        check(~geo.ready | ~pending, "interlock: geometry ready while a result is pending"),
        check(result.payload.status != 3, "interlock: status 3"),
    ]
    return pending, pos, geo_beat, res_beat


class _Wrapper(Elaboratable):
    """A property wrapper: the DUT in a ``sync`` domain whose clock and reset are its ports."""

    def __init__(self) -> None:
        self.domain = ClockDomain("sync")

    @property
    def ports(self) -> list:
        """Top-level ports: the clock and the synchronous reset (free unless assumed)."""
        return [self.domain.clk, self.domain.rst]

    def _module(self) -> Module:
        m = Module()
        m.domains.sync = self.domain
        return m


class EngineStreamSpec(_Wrapper):
    """The MLP engine's streams (:class:`~armreflex.rtl.gateware.mlp.MlpEngine`).

    Properties (any input sequence, resets included):

    1. ``act`` keeps ``valid`` and its payload until ``ready``;
    2. ``act`` is valid only while a decision's ``D_0`` observation words are
       in and its last action word has not left (no output without a request;
       ``D_L`` beats per request, so none duplicated);
    3. ``obs`` is never ready while such a decision is held (no input of the
       next decision overwrites this one: no beat lost);
    4. ``busy`` is high exactly from the first observation word to the last
       action word, and ``decisions`` counts the decisions;
    5. the last action word leaves within :func:`engine_response_bound`
       cycles after the last observation word that the sink did not block.

    Parameters
    ----------
    image : AcceleratorImage
        The actor.
    lanes : int
        MAC lanes.
    response_bound : int, optional
        Bound of property 5 (default :func:`engine_response_bound`).
    """

    def __init__(self, image: AcceleratorImage, lanes: int, response_bound: int | None = None):
        self.image = image
        self.dut = MlpEngine(image, lanes)
        super().__init__()
        self.response_bound = (engine_response_bound(image, lanes) if response_bound is None
                               else int(response_bound))


    def elaborate(self, platform):
        m = self._module()
        m.submodules.dut = eng = self.dut
        m.d.comb += [eng.obs.valid.eq(AnySeq(1)), eng.obs.payload.eq(AnySeq(signed(16))),
                     eng.act.ready.eq(AnySeq(1)),
                     eng.cfg.en.eq(0)]  # weight writes: out of scope
        armed = _armed(m)
        ahead, _, act_done = _engine_contract(m, armed, eng.obs, eng.act, eng.busy,
                                              self.image.obs_dim, self.image.act_dim)
        decisions = Signal(4)
        with m.If(act_done):
            m.d.sync += decisions.eq(decisions + 1)
        m.d.comb += Assert(eng.decisions[:4] == decisions, "engine: decisions miscounted")
        _response(m, "engine", ahead == 1, eng.act.valid & ~eng.act.ready, act_done,
                  self.response_bound)
        return m


class InterlockSpec(_Wrapper):
    """The interlock (:class:`~armreflex.rtl.gateware.interlock.Interlock`).

    ``checks="stream"`` (any input sequence, resets included):

    1. ``result`` keeps ``valid`` and its payload until ``ready``;
    2. a result only while a full geometry is in and not yet answered, one
       per geometry, and ``geo`` never ready while a result is pending;
    3. the result comes within :func:`interlock_response_bound` cycles
       after the last geometry word.

    ``checks="status"`` (geometry every cycle, result always taken, no reset;
    any int16 coordinates and valid bits): the wrapper keeps a shadow copy
    of the geometry and computes what hw_model's interlock says of it, for
    every valid (sphere, point) pair ``d² = Σ (o − s)²`` (17-bit differences):

    4. STOP iff some ``d² < stop_sq[kind]`` (in particular STOP whenever any
       valid squared distance is below its stop threshold), else SLOW iff
       some ``d² < slow_sq[kind]``, else OK;
    5. ``min_d2`` is the smallest valid ``d²`` (all ones if none is valid).

    Parameters
    ----------
    image : AcceleratorImage
        The specification: S, M and the thresholds the properties use.
    checks : str
        ``"stream"`` or ``"status"``.
    dut_image : AcceleratorImage, optional
        The image the checked ``Interlock`` is built from (default ``image``);
        another one gives a deliberately broken variant.
    response_bound : int, optional
        Bound of property 3 (default :func:`interlock_response_bound`).
    on_axis : bool
        Status check only: restrict the geometry to one valid current point on
        the x axis through the sphere (a smaller search, for the negative checks).
    """

    def __init__(self, image: AcceleratorImage, checks: str = "stream",
                 dut_image: AcceleratorImage | None = None, response_bound: int | None = None,
                 on_axis: bool = False):
        self.on_axis = on_axis
        if checks not in ("stream", "status"):
            raise ValueError(f"InterlockSpec: checks {checks!r} is not 'stream' or 'status'")
        self.image = image
        self.checks = checks
        self.dut = make_interlock(image if dut_image is None else dut_image)
        super().__init__()
        default = (ssm_response_bound(image) if image.ssm is not None
                   else interlock_response_bound(image.n_spheres, image.n_obstacles))
        self.response_bound = default if response_bound is None else int(response_bound)


    def expected(self, m: Module, words: list) -> tuple:
        """hw_model's ``(stop, slow, min_d2)`` of one decision's geometry words, combinationally."""
        img = self.image
        S, M = img.n_spheres, img.n_obstacles
        sph = [words[3 * i: 3 * i + 3] for i in range(S)]
        pts = [words[3 * S + 3 * p: 3 * S + 3 * p + 3] for p in range(2 * M)]
        vbits = Cat(*words[3 * S + 6 * M:])  # bit p: point p is valid
        stop, slow, best = [], [], None
        for p in range(2 * M):
            kind = int(p >= M)  # the first M points are current, the next M predicted
            for s in range(S):
                d2 = Signal(unsigned(D2_BITS), name=f"spec_d2_p{p}_s{s}")
                diffs = [pts[p][a] - sph[s][a] for a in range(3)]  # signed 17 bits
                m.d.comb += d2.eq(sum(x * x for x in diffs))
                ok = vbits[p]
                stop.append(ok & (d2 < img.stop_sq[kind]))
                slow.append(ok & (d2 < img.slow_sq[kind]))
                cand = Mux(ok, d2, D2_NONE)
                best = cand if best is None else Mux(cand < best, cand, best)
        min_d2 = Signal(unsigned(D2_BITS), name="spec_min_d2")
        m.d.comb += min_d2.eq(best)
        return reduce(lambda a, b: a | b, stop), reduce(lambda a, b: a | b, slow), min_d2

    def elaborate(self, platform):
        m = self._module()
        m.submodules.dut = il = self.dut
        S = self.image.n_spheres
        n_geo = image_geometry_length(self.image)
        m.d.comb += [il.geo.valid.eq(AnySeq(1)), il.geo.payload.eq(AnySeq(signed(16))),
                     il.result.ready.eq(AnySeq(1))]
        armed = _armed(m)
        pending, pos, geo_beat, res_beat = _interlock_contract(m, armed, il.geo, il.result, n_geo)
        res = il.result.payload

        if self.checks == "stream":
            _response(m, "interlock", pending, il.result.valid & ~il.result.ready, res_beat,
                      self.response_bound)
            return m

        # status: the arithmetic stays; stalls and resets go (they are the stream check's)
        m.d.comb += [Assume(il.geo.valid), Assume(il.result.ready), Assume(~self.domain.rst)]
        shadow = [Signal(signed(16), name=f"shadow{i}") for i in range(n_geo)]
        with m.If(geo_beat):
            for i, w in enumerate(shadow):
                with m.If(pos == i):
                    m.d.sync += w.eq(il.geo.payload)
        with m.If(geo_beat):
            if self.on_axis:
                self._on_axis(m, pos, il.geo.payload, S, n_geo)
            self._restrict(m, pos, il.geo.payload, n_geo)
        stop, slow, min_d2 = self.expected(m, shadow)
        with m.If(il.result.valid):
            m.d.comb += [
                Assert(~stop | (res.status == Status.STOP), "a pair below stop, status not STOP"),
                Assert((res.status != Status.STOP) | stop, "STOP with no pair below stop"),
                Assert((res.status == Status.SLOW) == (~stop & slow), "SLOW status wrong"),
                Assert((res.status == Status.OK) == ~(stop | slow), "OK status wrong"),
                Assert(res.min_d2 == min_d2, "min_d2 wrong"),
            ]
        return m


    def _restrict(self, m: Module, pos, word, n_geo: int) -> None:
        """The radii check takes any int16 word."""

    def _on_axis(self, m: Module, pos, word, n_spheres: int, n_geo: int) -> None:
        """Radii: one valid current point on the x axis through the sphere (word 3S free)."""
        with m.If((pos != 3 * n_spheres) & (pos < n_geo - 1)):
            m.d.comb += Assume(word == 0)
        with m.If(pos == n_geo - 1):
            m.d.comb += Assume(word == 1)


def _wide(m: Module, name: str, value, shape) -> Signal:
    """``value`` in a signal of ``shape`` (the gateware's width for that quantity)."""
    s = Signal(shape, name=name)
    m.d.comb += s.eq(value)
    return s


def _dot(m: Module, name: str, a: list, b: list) -> Signal:
    """``a·b`` of three 17-bit terms as the gateware sums it: ``(a0·b0 + a1·b1) + a2·b2``."""
    xy = _wide(m, f"{name}_xy", a[0] * b[0] + a[1] * b[1], signed(35))
    return _wide(m, name, xy + _wide(m, f"{name}_z", a[2] * b[2], signed(34)), signed(35))


def _spec_root(m: Module, name: str, x) -> Signal:
    """The integer root of ``x`` by the :class:`Isqrt` block that ``isqrt_root`` proves.

    The wrapper feeds it the shadow's radicand every cycle; the shadow is
    stable for more than the block's latency before a result, so at the
    result its output is the root of the current geometry's value.
    """
    root = Isqrt(D2_BITS)
    m.submodules[name] = root
    m.d.comb += root.x.eq(x)
    return root.root


class SsmInterlockSpec(InterlockSpec):
    """The speed-and-separation interlock (:class:`~armreflex.rtl.gateware.ssm.SsmInterlock`).

    The same stream properties as :class:`InterlockSpec`, and for
    ``checks="status"`` hw_model's SSM rule
    (:func:`armreflex.hw_model.interlock.ssm_interlock`) of the shadow
    geometry: for every valid (sphere, obstacle) pair, with ``E = P − O``,
    ``L`` and ``K`` the integer roots of ``E·E`` and ``W·W`` (computed by
    :class:`~armreflex.rtl.gateware.isqrt.Isqrt` blocks of the wrapper's own,
    which :class:`IsqrtSpec` proves to give ``r² ≤ x < (r + 1)²``: assume-guarantee,
    as for the gate), ``A = R + K``, ``Q = L − A``:

    4. STOP iff some pair has ``(Q < D_min or Q·L < U·E)`` and not
       (retreat and ``W·E > 0``); else SLOW iff some pair has
       ``(Q − M_s < D_min or (Q − M_s)·L < U·E)``; else OK;
    5. ``min_d2`` is the smallest valid ``E·E`` (all ones if none is valid).

    ``on_axis`` restricts the geometry to the x axis (y and z words 0) and
    the obstacle valid, for the negative check; ``bound`` restricts every
    coordinate and reach word to ``(-bound, bound)`` (the valid word stays free).
    """

    def __init__(self, image: AcceleratorImage, checks: str = "stream",
                 dut_image: AcceleratorImage | None = None, response_bound: int | None = None,
                 on_axis: bool = False, bound: int | None = None):
        super().__init__(image, checks, dut_image, response_bound, on_axis)
        self.bound = bound

    def _restrict(self, m: Module, pos, word, n_geo: int) -> None:
        if self.bound is not None:
            with m.If(pos < n_geo - valid_words(self.image.n_obstacles, "ssm")):
                m.d.comb += Assume((word > -self.bound) & (word < self.bound))

    def expected(self, m: Module, words: list) -> tuple:
        """hw_model's SSM ``(stop, slow, min_d2)`` of one decision's words, combinationally.

        The products and sums are written with the gateware's operand widths
        (17-bit operands, 35-bit sums, 18-bit ``Q`` and ``L``: the widths the
        rule's docstring gives), so the solver meets the same multiplications
        and need not prove two multipliers equal.
        """
        img, f = self.image, self.image.ssm
        S, M = img.n_spheres, img.n_obstacles
        blk = [words[k * 3 * S: (k + 1) * 3 * S] for k in range(2)]
        obs = [words[6 * S + k * 3 * M: 6 * S + (k + 1) * 3 * M] for k in range(2)]
        vbits = Cat(*words[6 * S + 6 * M:])
        dmin = f.floor_reach(img.pos_frac)
        stop, slow, best = [], [], None
        for i in range(S):
            w = [_wide(m, f"spec_w{i}_{x}", blk[1][3 * i + x], signed(17)) for x in range(3)]
            ww = _dot(m, f"spec_ww{i}", w, w)
            a = _wide(m, f"spec_A{i}", _spec_root(m, f"spec_K{i}", ww[:D2_BITS])
                      + f.radius_sum()[i], unsigned(17))
            a_m = _wide(m, f"spec_Am{i}", a + f.slow_margin, unsigned(19))
            for j in range(M):
                n = f"{j}_{i}"
                e = [_wide(m, f"spec_e{n}_{x}", blk[0][3 * i + x] - obs[0][3 * j + x],
                           signed(17)) for x in range(3)]
                u = [_wide(m, f"spec_u{n}_{x}", obs[1][3 * j + x], signed(17)) for x in range(3)]
                d2 = _wide(m, f"spec_d2_{n}", _dot(m, f"spec_ee{n}", e, e)[:D2_BITS],
                           unsigned(D2_BITS))
                c, g = _dot(m, f"spec_c{n}", e, u), _dot(m, f"spec_g{n}", e, w)
                L = _spec_root(m, f"spec_L_{n}", d2)
                L18 = _wide(m, f"spec_L18_{n}", L, signed(18))
                q = _wide(m, f"spec_Q_{n}", L - a, signed(18))  # Q = L − A_i
                qs = _wide(m, f"spec_Qs_{n}", L - a_m, signed(18))  # Q − M_s
                hit = (q < dmin) | (q * L18 < c)
                if f.retreat:
                    hit = hit & ~(g > 0)
                ok = vbits[j]
                stop.append(ok & hit)
                slow.append(ok & ((qs < dmin) | (qs * L18 < c)))
                cand = Mux(ok, d2, D2_NONE)
                best = cand if best is None else Mux(cand < best, cand, best)
        min_d2 = Signal(unsigned(D2_BITS), name="spec_min_d2")
        m.d.comb += min_d2.eq(best)
        return reduce(lambda a, b: a | b, stop), reduce(lambda a, b: a | b, slow), min_d2

    def _on_axis(self, m: Module, pos, word, n_spheres: int, n_geo: int) -> None:
        """The y and z words 0 and the obstacle valid: every point and reach on the x axis."""
        with m.If((pos < n_geo - 1) & (pos % 3 != 0)):
            m.d.comb += Assume(word == 0)
        with m.If(pos == n_geo - 1):
            m.d.comb += Assume(word == 1)


class IsqrtSpec(_Wrapper):
    """The integer root block (:class:`~armreflex.rtl.gateware.isqrt.Isqrt`).

    Any radicand in any cycle (resets included): :attr:`~Isqrt.latency`
    cycles after ``x`` went in, ``root² ≤ x < (root + 1)²``, which only
    ``floor(sqrt(x))`` satisfies.

    Parameters
    ----------
    x_bits : int
        Radicand width (34, the interlock's).
    off_by : int
        Add this to the root the property checks (a deliberately broken variant).
    """

    def __init__(self, x_bits: int = D2_BITS, off_by: int = 0):
        self.dut = Isqrt(x_bits)
        self.off_by = int(off_by)
        super().__init__()

    def elaborate(self, platform):
        m = self._module()
        m.submodules.dut = dut = self.dut
        x = Signal(unsigned(dut.x_bits))
        m.d.comb += [x.eq(AnySeq(dut.x_bits)), dut.x.eq(x)]
        hist, filled = x, Signal(range(dut.latency + 1))
        for k in range(dut.latency):
            nxt = Signal.like(x, name=f"x_d{k + 1}")
            m.d.sync += nxt.eq(hist)
            hist = nxt
        with m.If(filled < dut.latency):
            m.d.sync += filled.eq(filled + 1)
        r = Signal(unsigned(dut.root_bits + 1))
        m.d.comb += r.eq(dut.root + self.off_by)
        with m.If(filled == dut.latency):
            m.d.comb += [Assert(r * r <= hist, "root squared above x"),
                         Assert((r + 1) * (r + 1) > hist, "(root + 1) squared not above x")]
        return m


class _EngineStub(wiring.Component):
    """Stands in for the engine: any behaviour its proven stream contract allows."""

    def __init__(self, engine: MlpEngine):
        self.image = engine.image
        self.cmap = engine.cmap
        super().__init__(engine.signature)

    def elaborate(self, platform):
        m = Module()
        m.d.comb += [self.obs.ready.eq(AnySeq(1)), self.act.valid.eq(AnySeq(1)),
                     self.act.payload.eq(AnySeq(signed(16))), self.busy.eq(AnySeq(1)),
                     self.cycles.eq(AnySeq(32)), self.decisions.eq(AnySeq(32))]
        _engine_contract(m, _armed(m), self.obs, self.act, None, self.image.obs_dim,
                         self.image.act_dim, kind="assume")
        return m


class _InterlockStub(wiring.Component):
    """Stands in for the interlock: any behaviour its proven stream contract allows."""

    def __init__(self, interlock: Interlock):
        self.image = interlock.image
        super().__init__(interlock.signature)

    def elaborate(self, platform):
        m = Module()
        m.d.comb += [self.geo.ready.eq(AnySeq(1)), self.result.valid.eq(AnySeq(1)),
                     self.result.payload.eq(AnySeq(self.result.payload.shape()))]
        n_geo = image_geometry_length(self.image)
        _interlock_contract(m, _armed(m), self.geo, self.result, n_geo, kind="assume")
        return m


class GateSpec(_Wrapper):
    """The ``Accelerator`` top: its gate, its ``act`` stream and its status registers.

    The top's ``engine`` and ``interlock`` are replaced by stubs that may do
    anything the contracts proven by :class:`EngineStreamSpec` and
    :class:`InterlockSpec` allow; the top's own logic is the real one.
    Properties (any input sequence, resets included):

    1. ``act`` keeps ``valid`` and its payload until ``ready``;
    2. ``act`` is valid only while a decision's full observation and full
       geometry are in and its last action word has not left; ``obs`` is
       not taken while such a decision is held, ``geo`` at most one decision
       ahead;
    3. each decision's words are gated by that decision's interlock result:
       the k-th result the top takes applies to the k-th decision, one result
       per decision, and each word is hw_model's ``gate`` of the engine's word
       (STOP → 0, SLOW → ``floor((a·f + 2^14) / 2^15)``, OK → a);
    4. after a decision's last word, ``status`` and ``min_d2`` hold its result.

    Parameters
    ----------
    image : AcceleratorImage
        The actor and interlock configuration.
    lanes : int
        MAC lanes.
    slow_factor : int, optional
        The slow factor the specification expects (default the image's); another
        value gives a deliberately broken variant.
    """

    def __init__(self, image: AcceleratorImage, lanes: int, slow_factor: int | None = None):
        self.image = image
        self.dut = Accelerator(image, lanes)
        for replaced in (self.dut.engine, self.dut.interlock):
            replaced._MustUse__silence = True  # no "created but never used" warning
        self.dut.engine = _EngineStub(self.dut.engine)
        self.dut.interlock = _InterlockStub(self.dut.interlock)
        super().__init__()
        self.slow_factor = int(image.slow_factor if slow_factor is None else slow_factor)


    def elaborate(self, platform):
        m = self._module()
        m.submodules.dut = acc = self.dut
        eng, il = acc.engine, acc.interlock
        img = self.image
        n_geo = geometry_length(img.n_spheres, img.n_obstacles)
        m.d.comb += [
            acc.obs.valid.eq(AnySeq(1)), acc.obs.payload.eq(AnySeq(signed(16))),
            acc.geo.valid.eq(AnySeq(1)), acc.geo.payload.eq(AnySeq(signed(16))),
            acc.act.ready.eq(AnySeq(1)), acc.cfg.en.eq(0),
        ]
        armed = _armed(m)
        _hold_rules(m, armed, "act", acc.act.valid, acc.act.ready, acc.act.payload)

        obs_beat = acc.obs.valid & acc.obs.ready
        geo_beat = acc.geo.valid & acc.geo.ready
        act_beat = acc.act.valid & acc.act.ready
        _, obs_done = _beat_counter(m, "obs", obs_beat, img.obs_dim)
        _, geo_done = _beat_counter(m, "geo", geo_beat, n_geo)
        _, act_done = _beat_counter(m, "act", act_beat, img.act_dim)
        obs_ahead = Signal(range(4))
        geo_ahead = Signal(range(4))
        m.d.sync += [obs_ahead.eq(obs_ahead + obs_done - act_done),
                     geo_ahead.eq(geo_ahead + geo_done - act_done)]
        m.d.comb += [
            Assert(~acc.act.valid | (obs_ahead >= 1), "act valid without a full observation"),
            Assert(~acc.act.valid | (geo_ahead >= 1), "act valid without a full geometry"),
            Assert(~obs_beat | (obs_ahead == 0), "obs accepted while a decision is held"),
            Assert(~geo_beat | (geo_ahead <= 1), "geo accepted two decisions ahead"),
        ]

        # the result the top took for the decision now being sent
        res_beat = il.result.valid & il.result.ready
        taken = Signal()
        t_status = Signal(2)
        t_min_d2 = Signal(unsigned(D2_BITS))
        with m.If(res_beat):
            m.d.sync += [taken.eq(1), t_status.eq(il.result.payload.status),
                         t_min_d2.eq(il.result.payload.min_d2)]
        with m.If(act_done):
            m.d.sync += taken.eq(0)
        m.d.comb += [
            Assert(~(res_beat & taken), "a second result taken for one decision"),
            Assert(~acc.act.valid | taken, "act valid before the decision's result"),
        ]
        a = eng.act.payload
        slowed = (a * self.slow_factor + (1 << (SLOW_FRAC - 1))) >> SLOW_FRAC
        want = Mux(t_status == Status.STOP, 0, Mux(t_status == Status.SLOW, slowed, a))
        with m.If(acc.act.valid):
            m.d.comb += Assert(acc.act.payload == want[:16].as_signed(),
                               "act word is not gate(status, engine word)")
        # status registers: after a decision's last word they hold its result
        done_status = Signal(2)
        done_min_d2 = Signal(unsigned(D2_BITS), init=0)
        done_any = Signal()
        with m.If(act_done):
            m.d.sync += [done_any.eq(1), done_status.eq(t_status), done_min_d2.eq(t_min_d2)]
        with m.If(done_any):
            m.d.comb += [Assert(acc.status == done_status, "status is not the last decision's"),
                         Assert(acc.min_d2 == done_min_d2, "min_d2 is not the last decision's")]

        # reachability (cover mode): the stubs' assumptions leave room for real traffic
        answered = Signal(range(3))
        stalled = Signal()
        with m.If(act_done & (answered < 2)):
            m.d.sync += answered.eq(answered + 1)
        with m.If(acc.act.valid & ~acc.act.ready):
            m.d.sync += stalled.eq(1)
        m.d.comb += Cover((answered == 2) & stalled & (t_status == Status.SLOW),
                          "two decisions, one stalled, the last slowed")
        return m


def _engine_stream(**kw) -> tuple:
    spec = EngineStreamSpec(formal_image(), FORMAL_LANES, **kw)
    return spec, spec.ports


def _interlock(checks: str, broken: bool = False, **kw) -> tuple:
    img = formal_image()
    dut = None
    if broken:  # the current stop threshold one LSB² too high: d² ≤ t instead of d² < t
        dut = dataclasses.replace(img, stop_sq=(img.stop_sq[0] + 1, img.stop_sq[1]))
    spec = InterlockSpec(img, checks, dut_image=dut, on_axis=broken, **kw)
    return spec, spec.ports


def _gate(**kw) -> tuple:
    spec = GateSpec(formal_image(), FORMAL_LANES, **kw)
    return spec, spec.ports


def _ssm(checks: str, broken: bool = False, **kw) -> tuple:
    img = formal_image(FORMAL_SSM)
    dut = None
    if broken:  # the checked block's margin one LSB wider: it stops where the rule does not
        dut = dataclasses.replace(img, ssm=dataclasses.replace(img.ssm,
                                                               margin=img.ssm.margin + 1))
    bound = FORMAL_SSM_BOUND if checks == "status" else None
    spec = SsmInterlockSpec(img, checks, dut_image=dut, on_axis=broken, bound=bound, **kw)
    return spec, spec.ports


def _isqrt(**kw) -> tuple:
    spec = IsqrtSpec(**kw)
    return spec, spec.ports


def _ssm_jobs() -> tuple[FormalJob, ...]:
    img = formal_image(FORMAL_SSM)
    lat = image_interlock_latency(img)
    root_lat = isqrt_latency(D2_BITS)
    cut = (f"cutpoint {CUT_SSM_DATA}", "flatten", "opt_clean")
    return (
        FormalJob("isqrt_root", _isqrt, "bmc", root_lat + 2,
                  what="integer root block: root² ≤ x < (root + 1)², any 34-bit x"),
        FormalJob("isqrt_root_off_by_one", lambda: _isqrt(off_by=1), "bmc", root_lat + 2,
                  expect="fail", fails_at="root squared above x",
                  what="negative: the root one too large"),
        FormalJob("ssm_stream", lambda: _ssm("stream"), "bmc", 2 * lat + 4, script=cut,
                  what="SSM interlock geo/result handshake, one result per geometry, response"),
        FormalJob("ssm_status", lambda: _ssm("status"), "bmc", 2 * lat,
                  what="SSM interlock STOP/SLOW/OK and min_d2 against hw_model's rule, "
                       "two decisions"),
        FormalJob("ssm_status_broken_margin", lambda: _ssm("status", broken=True), "bmc",
                  lat, expect="fail", fails_at="STOP with no pair below stop",
                  what="negative: the SSM margin C one LSB wider than the rule's"),
    )


def _jobs() -> dict[str, FormalJob]:
    img = formal_image()
    lat = sch.latency_cycles(img, FORMAL_LANES)
    il_lat = interlock_latency(img.n_spheres, img.n_obstacles)
    cut_engine = (f"cutpoint {CUT_ENGINE_DATA}", "flatten", "opt_clean")
    cut_interlock = (f"cutpoint {CUT_INTERLOCK_DATA}", "flatten", "opt_clean")
    jobs = (
        # two stall-free decisions and a little: 2·latency + 2
        FormalJob("engine_stream", _engine_stream, "bmc", 2 * lat + 2, script=cut_engine,
                  what="MLP engine obs/act handshake, beat counts, busy, decisions, response"),
        FormalJob("interlock_stream", lambda: _interlock("stream"), "bmc", 2 * il_lat + 4,
                  script=cut_interlock,
                  what="interlock geo/result handshake, one result per geometry, response"),
        FormalJob("interlock_status", lambda: _interlock("status"), "bmc", 2 * il_lat,
                  what="interlock STOP/SLOW/OK and min_d2 against the definition, two decisions"),
        FormalJob("gate", _gate, "bmc", 32, script=("flatten", "opt_clean"),
                  what="Accelerator top: act handshake, result pairing, gate, status registers"),
        FormalJob("gate_cover", _gate, "cover", 32, script=("flatten", "opt_clean"),
                  what="cover: two decisions through the stubs, one stalled, one slowed"),
        # deliberately broken variants: the check must fail
        FormalJob("interlock_status_broken_threshold", lambda: _interlock("status", broken=True),
                  "bmc", il_lat, expect="fail", fails_at="STOP with no pair below stop",
                  what="negative: stop threshold one LSB² too high (≤ instead of <)"),
        FormalJob("interlock_stream_tight_bound",
                  lambda: _interlock("stream", response_bound=interlock_response_bound(
                      img.n_spheres, img.n_obstacles) - 1),
                  "bmc", il_lat + 2, script=cut_interlock, expect="fail",
                  fails_at="answer later than",
                  what="negative: response bound one cycle too tight"),
        FormalJob("gate_wrong_slow_factor", lambda: _gate(slow_factor=img.slow_factor + 1),
                  "bmc", 16, script=("flatten", "opt_clean"), expect="fail",
                  fails_at="act word is not gate(status, engine word)",
                  what="negative: the specification's slow factor one LSB off"),
        *_ssm_jobs(),
    )
    return {job.name: job for job in jobs}


JOBS: dict[str, FormalJob] = _jobs()
