"""The MLP engine's static schedule: lane assignment, memory contents and latency.

Every layer ``l`` (``D_in → D_out``) runs on N lanes, one 16×16 MAC per lane
per cycle, in passes. A pass computes ``W`` neurons with ``G`` lane groups of
``W`` lanes each (``G·W ≤ N``); group ``g`` takes inputs ``i ≡ g (mod G)``,
interleaved, so a pass takes ``ceil(D_in/G)`` issue cycles, and in pass ``p``
lane ``g·W + o`` works on neuron ``p·W + o``:

* **row mode** (``G = 1``, ``W = N``; always for the first layer, whose first
  pass takes the observation words as they stream in): ``P = ceil(D_out/N)``
  passes of ``D_in`` issue cycles;
* **split mode** (``G ≥ 2``, not the first layer's first pass): one pass
  with ``W = D_out`` and ``G = N // D_out`` when ``D_out < N``, otherwise
  ``P = ceil(D_out/W)`` passes with a ``W`` that divides ``N`` (a pass's
  neurons then share one bank row).

A layer is one segment (:class:`LayerPlan`) of one ``(G, W)``, or a row-mode
pass of ``N`` neurons and a split-mode rest (:func:`layer_segments`), whichever
takes the fewest issue cycles. For the shipped 69-64-64-6 actor on 24 lanes
each hidden layer is a row pass and 5 split passes of ``G = 3``, ``W = 8``:
69 + 5·23 = 184 and 64 + 5·22 = 174 issue cycles (3 row passes took 207 and
192), 374 in all with the output layer's 16, against the ideal 370.7.

The group accumulators of a pass are snapshotted when the pass ends and added
into group 0 in the write-back stage (``G - 1`` cycles), so the next pass
accumulates at once. The sum is exact (40-bit, no wrap), so the split gives
the same bits as the row order.

Each lane's weight memory holds its words in issue order, so its read address
is one counter that steps with every issue. Padding words are 0.

Between a layer's last issue and the next layer's first one the issue stage
waits :attr:`LayerPlan.gap` cycles. The full drain (``5 + G``) is only needed
before the output phase; a hidden layer may overlap the next one when the
next layer's first read of a neuron of each pass comes after that pass's
write-back (:func:`overlap_gap`): for the shipped 69-64-64-6 actor at 24
lanes both hidden-layer drains vanish.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from armreflex.hw_model import formats as fmt
from armreflex.hw_model.image import AcceleratorImage

DEFAULT_LANES = 24  # MAC lanes of the shipped build: the one default (export, cosim, rtl backend)
RESIDUAL_ADD_CYCLES = 1  # the output stage's register between the residual add and the clip


@dataclass(frozen=True)
class LayerPlan:
    """Schedule of one segment of a layer: a run of passes with one ``(G, W)``.

    A layer is one segment, or two: a row-mode pass and a split-mode rest
    (the first layer's first pass must be row mode, and the rest may use the
    lanes better split).

    Parameters
    ----------
    d_in, d_out : int
        Inputs of the layer, neurons of this segment.
    groups : int
        G (1 in row mode).
    passes : int
        P.
    issues : int
        Issue cycles per pass.
    weight_base : int
        First weight word of this segment in every lane memory.
    pass_base : int
        First bias word of this segment.
    shift : int
        Requantisation shift.
    gap : int
        Idle issue cycles after the segment's last issue (set by :func:`plan`;
        -1: the full drain).
    width : int
        W, neurons per pass (lanes per group; 0: N in row mode, ``d_out`` in split mode).
    layer : int
        The actor layer (its weights; bank parity ``layer % 2`` is read,
        ``(layer + 1) % 2`` written).
    n0 : int
        The layer's neuron that is this segment's neuron 0.
    """

    d_in: int
    d_out: int
    groups: int
    passes: int
    issues: int
    weight_base: int
    pass_base: int
    shift: int
    gap: int = -1
    width: int = 0
    layer: int = 0
    n0: int = 0

    def lanes_per_group(self, lanes: int) -> int:
        """W: neurons per pass, one lane of every group each."""
        if self.width:
            return self.width
        return lanes if self.groups == 1 else self.d_out

    @property
    def drain(self) -> int:
        """Cycles from the last issue to the first cycle after write-back (5 + G)."""
        return 5 + self.groups

    @property
    def wait(self) -> int:
        """Idle issue cycles after this segment's last issue (:attr:`gap`, else the drain)."""
        return self.drain if self.gap < 0 else self.gap


def overlap_gap(done: list[LayerPlan], nxt: LayerPlan, lanes: int) -> int:
    """Idle cycles needed between the last issue of ``done[-1]`` and ``nxt``'s first.

    With ``done[-1]``'s last issue at cycle 0, the last issue of pass ``p`` of
    a segment is ``behind`` cycles earlier, and its neurons ``n0 + p·W …``
    are written at the end of cycle ``drain - behind``; a bank read issued in
    cycle ``c`` sees a write of the end of cycle ``c - 1`` or earlier. ``nxt``
    issue ``k`` (at cycle ``gap + 1 + k``) first reads neuron ``n`` at
    ``k = n // G_nxt``. Every segment of the previous layer counts, not only
    the last. The accumulators need no wait: the next token's first product
    lands one cycle after the snapshot, as between the passes of a layer; but
    the last reduction (``G - 1`` cycles on the snapshot) must end before
    ``nxt``'s first pass snapshots, so ``gap ≥ G - I_nxt``. A next segment of
    the same layer reads nothing that this layer writes.

    Parameters
    ----------
    done : list of LayerPlan
        The segments so far, in order, with their gaps set (the last one's aside).
    nxt : LayerPlan
        The segment after them.
    lanes : int
        N.

    Returns
    -------
    int
        The gap, ``>= 0``.
    """
    cur = done[-1]
    need = max(0, cur.groups - nxt.issues)
    if nxt.layer == cur.layer:
        return need
    end = 0  # the walked segment's last issue, relative to cur's
    for i in range(len(done) - 1, -1, -1):
        seg = done[i]
        if seg.layer != cur.layer:
            break
        if i < len(done) - 1:
            after = done[i + 1]
            end -= after.passes * after.issues + seg.wait
        width = seg.lanes_per_group(lanes)
        for p in range(seg.passes):
            behind = (seg.passes - 1 - p) * seg.issues - end
            k0 = (seg.n0 + p * width) // nxt.groups
            need = max(need, seg.drain - behind - k0)
    return need


def layer_options(d_in: int, d_out: int, lanes: int, first: bool) -> list[tuple[int, int]]:
    """The ``(G, W)`` a segment may run with: row mode, and for a later one every split.

    A split with more than one pass needs ``W`` to divide ``N`` and at least
    ``G`` issues per pass (the snapshot's reduction takes ``G - 1`` cycles).
    """
    out = [(1, lanes)]
    if first:
        return out
    for g in range(2, lanes + 1):
        if d_out <= lanes // g:
            w = d_out
            if lanes // d_out != g:
                continue  # one pass: the most groups that fit
        else:
            w = lanes // g
            if lanes % w or -(-d_in // g) < g:
                continue
        out.append((g, w))
    return out


def _cost(d_in: int, d_out: int, gw: tuple[int, int]) -> tuple[int, int]:
    """Issue cycles, then the reduction (the drain grows with G); fewer groups on a tie."""
    g, w = gw
    return (-(-d_out // w) * -(-d_in // g) + g, g)


def layer_segments(d_in: int, d_out: int, lanes: int, first: bool, last: bool = False
                   ) -> list[tuple[int, int, int, int]]:
    """A layer's segments ``(G, W, n0, neurons)``: one, or a row-mode pass and a split rest.

    The first layer's first pass takes the observation as it streams in, so
    it is row mode; the rest of that layer, and any later layer, takes the
    split with the fewest issue cycles (:func:`layer_options`). The last
    layer is one segment (the output stage reads one pass set).
    """
    best = min(layer_options(d_in, d_out, lanes, first), key=lambda gw: _cost(d_in, d_out, gw))
    single = [(*best, 0, d_out)]
    if d_out <= lanes or last:
        return single
    rest = d_out - lanes
    tail = min(layer_options(d_in, rest, lanes, False), key=lambda gw: _cost(d_in, rest, gw))
    mixed = d_in + 1 + _cost(d_in, rest, tail)[0]
    if tail[0] == 1 or mixed >= _cost(d_in, d_out, best)[0]:
        return single
    return [(1, lanes, 0, lanes), (*tail, lanes, rest)]


def plan(image: AcceleratorImage, lanes: int) -> list[LayerPlan]:
    """Schedule every layer of ``image`` on ``lanes`` MAC lanes.

    Parameters
    ----------
    image : AcceleratorImage
        The actor (sizes and shifts).
    lanes : int
        N ≥ 1.

    Returns
    -------
    list of LayerPlan
        The segments in issue order (one or two per layer; the last layer has one).
    """
    if lanes < 1:
        raise ValueError(f"lanes must be >= 1, got {lanes}")
    sizes, shifts = image.layer_sizes, image.shifts
    out, wbase, pbase = [], 0, 0
    for i in range(image.n_layers):
        d_in, d_out = sizes[i], sizes[i + 1]
        segs = layer_segments(d_in, d_out, lanes, i == 0, i == image.n_layers - 1)
        for g, w, n0, count in segs:
            p, c = -(-count // w), -(-d_in // g)
            out.append(LayerPlan(d_in, count, g, p, c, wbase, pbase, shifts[i], width=w,
                                 layer=i, n0=n0))
            wbase += p * c
            pbase += p
    # the last segment drains fully before the output phase; any other may overlap the next
    for i in range(len(out) - 1):
        out[i] = replace(out[i], gap=overlap_gap(out[: i + 1], out[i + 1], lanes))
    out[-1] = replace(out[-1], gap=out[-1].drain)
    return out


def weight_words(image: AcceleratorImage, lanes: int) -> np.ndarray:
    """Weight memory contents, int64 array (lanes, words)."""
    plans = plan(image, lanes)
    total = sum(lp.passes * lp.issues for lp in plans)
    mem = np.zeros((lanes, max(total, 1)), dtype=np.int64)
    for lp in plans:
        w = image.weights[lp.layer].astype(np.int64)
        width = lp.lanes_per_group(lanes)
        for j in range(lanes):
            g, o = divmod(j, width)
            for p in range(lp.passes):
                n = p * width + o
                for k in range(lp.issues):
                    i = k * lp.groups + g
                    if g < lp.groups and n < lp.d_out and i < lp.d_in:
                        mem[j, lp.weight_base + p * lp.issues + k] = w[lp.n0 + n, i]
    return mem


def bias_words(image: AcceleratorImage, lanes: int) -> np.ndarray:
    """Accumulator start values, int64 array (lanes, passes): bias + rounding constant."""
    plans = plan(image, lanes)
    total = sum(lp.passes for lp in plans)
    mem = np.zeros((lanes, max(total, 1)), dtype=np.int64)
    for lp in plans:
        b = image.biases[lp.layer]
        r = fmt.rounding_constant(lp.shift)
        w = lp.lanes_per_group(lanes)
        for j in range(w):  # only group 0 carries the bias
            for p in range(lp.passes):
                n = p * w + j
                if n < lp.d_out:
                    mem[j, lp.pass_base + p] = int(b[lp.n0 + n]) + r
    return mem


def output_cycles(image: AcceleratorImage) -> int:
    """Cycles of the output phase with an always-ready sink: ``3 + D_L``, one more with
    the residual add (:data:`RESIDUAL_ADD_CYCLES`)."""
    return 3 + image.act_dim + (RESIDUAL_ADD_CYCLES if image.residual else 0)


def latency_cycles(image: AcceleratorImage, lanes: int) -> int:
    """Cycles per decision without stalls, first observation word to last action word.

    Both ends are counted: a stream fed every cycle and an always-ready sink
    see exactly this many cycles (the engine's ``cycles`` register).
    """
    plans = plan(image, lanes)
    issue = sum(lp.passes * lp.issues for lp in plans)
    waits = sum(lp.wait for lp in plans)
    return issue + waits + output_cycles(image)


def ideal_cycles(image: AcceleratorImage, lanes: int) -> float:
    """Total MACs divided by lanes."""
    return image.total_macs / lanes


@dataclass(frozen=True)
class ConfigMap:
    """Address map of the configuration write port.

    ``addr = region << (lane_bits + word_bits) | lane << word_bits | word``;
    region 0 holds the weights, region 1 the accumulator start values.
    """

    lanes: int
    lane_bits: int
    word_bits: int

    @property
    def addr_bits(self) -> int:
        """Width of the address."""
        return 1 + self.lane_bits + self.word_bits

    def address(self, region: int, lane: int, word: int) -> int:
        """Address of one word."""
        return (region << (self.lane_bits + self.word_bits)) | (lane << self.word_bits) | word


def config_map(image: AcceleratorImage, lanes: int) -> ConfigMap:
    """The write-port address map for ``image`` on ``lanes`` lanes."""
    w = weight_words(image, lanes).shape[1]
    b = bias_words(image, lanes).shape[1]
    return ConfigMap(lanes, max(1, (lanes - 1).bit_length()), max(1, (max(w, b) - 1).bit_length()))


def config_writes(image: AcceleratorImage, lanes: int) -> list[tuple[int, int]]:
    """(address, value) pairs that load ``image`` through the write port."""
    cmap = config_map(image, lanes)
    out = []
    for region, mem in ((0, weight_words(image, lanes)), (1, bias_words(image, lanes))):
        for j in range(lanes):
            for k in range(mem.shape[1]):
                out.append((cmap.address(region, j, k), int(mem[j, k])))
    return out


def reload_compatible(a: AcceleratorImage, b: AcceleratorImage) -> bool:
    """Whether ``b`` can be loaded through the write port into hardware built for ``a``.

    Shapes, number formats, the LUT, the residual add and the interlock
    parameters are elaboration-time constants; only weights and biases are
    run-time data.
    """
    same = (
        a.layer_sizes == b.layer_sizes
        and a.shifts == b.shifts
        and np.array_equal(a.lut, b.lut)
        and a.action_limit == b.action_limit
        and (a.residual_index, a.residual_mul, a.residual_shift)
        == (b.residual_index, b.residual_mul, b.residual_shift)
        and (a.n_spheres, a.n_obstacles, a.stop_sq, a.slow_sq, a.slow_factor)
        == (b.n_spheres, b.n_obstacles, b.stop_sq, b.slow_sq, b.slow_factor)
    )
    return bool(same)
