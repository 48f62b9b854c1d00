"""The MLP engine's static schedule: lane assignment, memory contents and latency.

Every layer ``l`` (``D_in → D_out``) runs on N lanes, one 16×16 MAC per lane
per cycle:

* **row mode** (``D_out ≥ N``, and always for the first layer): ``P = ceil(D_out/N)``
  passes of ``D_in`` issue cycles; in pass ``p`` lane ``j`` computes neuron
  ``p·N + j``.
* **split mode** (``D_out < N``, later layers): ``G = N // D_out`` lane groups
  share the inputs, interleaved: group ``g`` takes inputs ``i ≡ g (mod G)``,
  so one pass takes ``ceil(D_in/G)`` cycles, followed by ``G - 1`` cycles that
  add the group accumulators into group 0. The sum is exact (40-bit, no
  wrap), so the split gives the same bits as the row order.

Each lane's weight memory holds its words in issue order, so its read address
is one counter that steps with every issue. Padding words are 0.

Between a layer's last issue and the next layer's first one the issue stage
waits :attr:`LayerPlan.gap` cycles. The full drain (``5 + G``) is only needed
before the output phase and after a split-mode layer; after a row-mode hidden
layer the next layer may start at once when its first read of a neuron of the
last pass comes after that pass's write-back (:func:`overlap_gap`): for the
shipped 69-64-64-6 actor at 24 lanes both hidden-layer drains vanish.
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
    """Schedule of one layer.

    Parameters
    ----------
    d_in, d_out : int
        Layer sizes.
    groups : int
        G (1 in row mode).
    passes : int
        P (1 in split mode).
    issues : int
        Issue cycles per pass.
    weight_base : int
        First weight word of this layer in every lane memory.
    pass_base : int
        First bias word of this layer.
    shift : int
        Requantisation shift.
    gap : int
        Idle issue cycles after the layer's last issue (set by :func:`plan`;
        -1: the full drain).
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

    @property
    def drain(self) -> int:
        """Cycles from the last issue to the first cycle after write-back (5 + G)."""
        return 5 + self.groups

    @property
    def wait(self) -> int:
        """Idle issue cycles after this layer's last issue (:attr:`gap`, else the drain)."""
        return self.drain if self.gap < 0 else self.gap


def overlap_gap(cur: LayerPlan, nxt: LayerPlan, lanes: int) -> int:
    """Idle cycles needed between row-mode layer ``cur``'s last issue and ``nxt``'s first.

    The last issue of pass ``p`` is at cycle ``-(P-1-p)·I`` (``I`` issues per
    pass, the layer's last issue at 0), and its neurons ``p·N …`` are written
    at the end of cycle ``drain - (P-1-p)·I``; a bank read issued in cycle
    ``c`` sees a write of the end of cycle ``c - 1`` or earlier. ``nxt`` issue
    ``k`` (at cycle ``gap + 1 + k``) first reads neuron ``p·N`` at
    ``k = p·N`` in row mode and ``k = p·N // G`` in split mode. The
    accumulators need no wait in row mode: the next token's first product
    lands one cycle after the snapshot, as between the passes of a layer.

    Parameters
    ----------
    cur, nxt : LayerPlan
        A row-mode layer (``cur.groups == 1``) and the layer after it.
    lanes : int
        N.

    Returns
    -------
    int
        The gap, ``0 .. cur.drain``.
    """
    if cur.groups != 1:
        raise ValueError("overlap_gap: only a row-mode layer can overlap the next one")
    need = 0
    for p in range(cur.passes):
        behind = (cur.passes - 1 - p) * cur.issues
        k0 = (p * lanes) // nxt.groups
        need = max(need, cur.drain - behind - k0)
    return need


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
    """
    if lanes < 1:
        raise ValueError(f"lanes must be >= 1, got {lanes}")
    sizes, shifts = image.layer_sizes, image.shifts
    out, wbase, pbase = [], 0, 0
    for i in range(image.n_layers):
        d_in, d_out = sizes[i], sizes[i + 1]
        if i > 0 and d_out < lanes and lanes // d_out >= 2:
            g = lanes // d_out
            p, c = 1, -(-d_in // g)
        else:
            g, p, c = 1, -(-d_out // lanes), d_in
        out.append(LayerPlan(d_in, d_out, g, p, c, wbase, pbase, shifts[i]))
        wbase += p * c
        pbase += p
    # the last layer drains fully before the output phase, and so does a split-mode layer
    # (its reduction uses the accumulators); a row-mode layer may overlap the next one
    for i in range(len(out) - 1):
        gap = overlap_gap(out[i], out[i + 1], lanes) if out[i].groups == 1 else out[i].drain
        out[i] = replace(out[i], gap=gap)
    out[-1] = replace(out[-1], gap=out[-1].drain)
    return out


def weight_words(image: AcceleratorImage, lanes: int) -> np.ndarray:
    """Weight memory contents, int64 array (lanes, words)."""
    plans = plan(image, lanes)
    total = sum(lp.passes * lp.issues for lp in plans)
    mem = np.zeros((lanes, max(total, 1)), dtype=np.int64)
    for lp, w in zip(plans, image.weights, strict=True):
        w = w.astype(np.int64)
        for j in range(lanes):
            for p in range(lp.passes):
                for k in range(lp.issues):
                    addr = lp.weight_base + p * lp.issues + k
                    if lp.groups == 1:
                        n, i = p * lanes + j, k
                    else:
                        g, n = divmod(j, lp.d_out)
                        i = k * lp.groups + g
                        if g >= lp.groups:
                            continue
                    if n < lp.d_out and i < lp.d_in:
                        mem[j, addr] = w[n, i]
    return mem


def bias_words(image: AcceleratorImage, lanes: int) -> np.ndarray:
    """Accumulator start values, int64 array (lanes, passes): bias + rounding constant."""
    plans = plan(image, lanes)
    total = sum(lp.passes for lp in plans)
    mem = np.zeros((lanes, max(total, 1)), dtype=np.int64)
    for lp, b in zip(plans, image.biases, strict=True):
        r = fmt.rounding_constant(lp.shift)
        for j in range(lanes):
            for p in range(lp.passes):
                if lp.groups == 1:
                    n = p * lanes + j
                else:
                    n = j if j < lp.d_out else lp.d_out  # only group 0 carries the bias
                if n < lp.d_out:
                    mem[j, lp.pass_base + p] = int(b[n]) + r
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
