"""Paired outcomes of two evaluations on the same seeds, and the sign test of their split.

Each side is an ``armreflex eval --json`` file or a bench cell (see
:mod:`armreflex.app.report.cells`). Over the seeds both hold, the episodes only A
succeeded in and those only B did are the discordant pairs; the two-sided exact sign
test (binomial, p = 1/2) says how likely a split at least that uneven is by chance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from armreflex.app.report.bench_file import ReportError
from armreflex.app.report.cells import Rows


def sign_test(a: int, b: int) -> float:
    """Two-sided exact sign test of ``a`` against ``b`` discordant pairs (1.0 when none)."""
    n = a + b
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(min(a, b) + 1)) / 2**n
    return min(1.0, 2 * tail)


@dataclass(frozen=True)
class PairedSplit:
    """Two evaluations over their shared seeds.

    Attributes
    ----------
    seeds : tuple of int
        The shared seeds, sorted.
    successes_a, successes_b : int
        Successes of each side over those seeds.
    only_a, only_b : int
        Episodes only A (only B) succeeded in.
    """

    seeds: tuple[int, ...]
    successes_a: int
    successes_b: int
    only_a: int
    only_b: int

    @property
    def p(self) -> float:
        """The sign test's two-sided p of ``only_a`` against ``only_b``."""
        return sign_test(self.only_a, self.only_b)

    def line(self) -> str:
        """The one-line summary ``report paired`` prints."""
        return (f"{len(self.seeds)} shared seeds ({self.seeds[0]}-{self.seeds[-1]}): "
                f"A {self.successes_a} successes, B {self.successes_b}; only A {self.only_a}, "
                f"only B {self.only_b}, sign test p = {self.p:.3f}")


def paired(a: Rows, b: Rows, names: tuple[str, str] = ("A", "B")) -> PairedSplit:
    """The split of ``a`` and ``b`` over their shared seeds (none shared: :class:`ReportError`)."""
    seeds = tuple(sorted(set(a) & set(b)))
    if not seeds:
        raise ReportError(f"{names[0]} and {names[1]} share no seed")
    ok_a = {s: bool(a[s]["success"]) for s in seeds}
    ok_b = {s: bool(b[s]["success"]) for s in seeds}
    return PairedSplit(seeds, sum(ok_a.values()), sum(ok_b.values()),
                       sum(ok_a[s] and not ok_b[s] for s in seeds),
                       sum(ok_b[s] and not ok_a[s] for s in seeds))
