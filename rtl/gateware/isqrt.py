"""A pipelined integer square root: ``floor(sqrt(x))``, one input per cycle.

The digit-by-digit method, one result bit per stage: with ``one = 4^k``
(k from ``root_bits − 1`` down to 0), ``t = res + one``; if ``op ≥ t`` then
``op −= t`` and ``res = res/2 + one``, else ``res = res/2``. After the last
stage ``res`` is the root. Each stage is one compare-subtract and two muxes,
registered, so the root of a 34-bit ``x`` takes 17 cycles and needs no
multiplier. Bit-exact with :func:`armreflex.hw_model.formats.isqrt`.
"""

from __future__ import annotations

from amaranth.hdl import Module, Mux, Signal, unsigned
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out


def isqrt_latency(x_bits: int) -> int:
    """Cycles of an :class:`Isqrt` of ``x_bits``: one stage per root bit, ``ceil(x_bits / 2)``."""
    return -(-int(x_bits) // 2)


class Isqrt(wiring.Component):
    """``root = floor(sqrt(x))``, fully pipelined (a new ``x`` every cycle).

    Parameters
    ----------
    x_bits : int
        Width of the radicand (34 for three squared 17-bit differences).

    Members
    -------
    x : In(unsigned(x_bits))
        Radicand, taken every cycle.
    root : Out(unsigned(ceil(x_bits / 2)))
        Root of the ``x`` of :attr:`latency` cycles ago (a register).
    """

    def __init__(self, x_bits: int = 34):
        if not 2 <= x_bits <= 64:
            raise ValueError(f"Isqrt: x_bits {x_bits} is outside [2, 64]")
        self.x_bits = int(x_bits)
        self.root_bits = isqrt_latency(self.x_bits)
        super().__init__({"x": In(unsigned(self.x_bits)), "root": Out(unsigned(self.root_bits))})

    @property
    def latency(self) -> int:
        """Cycles from ``x`` to its ``root``: one stage per root bit."""
        return self.root_bits

    def elaborate(self, platform):
        m = Module()
        op_w = self.x_bits
        res_w = 2 * self.root_bits  # res and t stay below 4^root_bits
        op, res = self.x, Signal(unsigned(res_w), init=0)
        m_res = None
        for k in range(self.root_bits - 1, -1, -1):
            one = 1 << (2 * k)
            t = Signal(unsigned(res_w + 1), name=f"t{k}")
            take = Signal(name=f"take{k}")
            op_n = Signal(unsigned(op_w), name=f"op{k}")
            res_n = Signal(unsigned(res_w), name=f"res{k}")
            m.d.comb += [t.eq(res + one), take.eq(op >= t)]
            m.d.sync += [op_n.eq(Mux(take, op - t, op)),
                         res_n.eq(Mux(take, (res >> 1) + one, res >> 1))]
            op, res, m_res = op_n, res_n, res_n
        m.d.comb += self.root.eq(m_res)
        return m
