"""Paired comparison of two evaluations on the same seeds: where their outcomes part.

Each side is an ``armreflex eval --json`` file or a bench cell named
``PLANNER@SCENE[/BACKEND]`` (its episodes gathered from ``reports/cells/``, the
blocks keyed to the current code and models, backend ``fixed`` unless given).
Over the seeds both hold, it prints how many episodes only A succeeded in, how
many only B, and the two-sided sign test's p of that split (exact binomial,
p = 1/2).

    .venv/bin/python scripts/paired_outcomes.py \
        out/lstm_targeted/eval/hrl_models_retrained_goal-blocked.json hrl@goal-blocked
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

CELLS = Path("reports/cells")


def records(side: str) -> dict[int, dict]:
    """``{seed: episode record}`` of an eval JSON or a bench cell ``PLANNER@SCENE[/BACKEND]``."""
    path = Path(side)
    if path.suffix == ".json":
        rows = json.loads(path.read_text())["per_episode"]
        return {int(e["seed"]): e for e in rows}
    from armreflex.app.bench import _fingerprint  # the key of the shipped models' cells

    planner, _, rest = side.partition("@")
    scene, _, backend = rest.partition("/")
    fp = _fingerprint(planner, scene)  # not the seed table's cells (other models)
    out: dict[int, dict] = {}
    for f in sorted(CELLS.glob("*.json")):
        d = json.loads(f.read_text())
        if (d["planner"], d["scene"], d["backend"]) == (planner, scene, backend or "fixed") \
                and d["cell_key"].endswith(f"/{fp}"):
            out.update({int(e["seed"]): e for e in d["per_episode"]})
    if not out:
        raise ValueError(f"{side}: no such JSON file or bench cell in {CELLS}")
    return out


def episodes(side: str) -> dict[int, bool]:
    """``{seed: success}`` of an eval JSON or a bench cell ``PLANNER@SCENE[/BACKEND]``."""
    return {seed: bool(e["success"]) for seed, e in records(side).items()}


def sign_test(a: int, b: int) -> float:
    """Two-sided exact sign test of ``a`` against ``b`` discordant pairs."""
    n = a + b
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(min(a, b) + 1)) / 2**n
    return min(1.0, 2 * tail)


def main() -> int:
    """Print the paired split of two evaluations."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("a", help="eval JSON or PLANNER@SCENE[/BACKEND]")
    p.add_argument("b", help="eval JSON or PLANNER@SCENE[/BACKEND]")
    args = p.parse_args()
    try:
        a, b = episodes(args.a), episodes(args.b)
    except (ValueError, OSError, KeyError, json.JSONDecodeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    seeds = sorted(set(a) & set(b))
    if not seeds:
        print(f"error: {args.a} and {args.b} share no seed", file=sys.stderr)
        return 2
    only_a = sum(a[s] and not b[s] for s in seeds)
    only_b = sum(b[s] and not a[s] for s in seeds)
    print(f"{len(seeds)} shared seeds ({seeds[0]}-{seeds[-1]}): A {sum(a[s] for s in seeds)} "
          f"successes, B {sum(b[s] for s in seeds)}; only A {only_a}, only B {only_b}, "
          f"sign test p = {sign_test(only_a, only_b):.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
