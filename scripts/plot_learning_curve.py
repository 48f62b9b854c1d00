"""Plot residual runs' validation curves against the prior's level (their first row).

Each ``validation.csv`` (written by the learner every ``[eval] validate_every``
learning steps) starts with the warm-started policy, which for a residual run
*is* the prior-only floor: the dashed line. Run::

    .venv/bin/python scripts/plot_learning_curve.py \\
        reports/learning/local_sac_cap3_validation.csv \\
        reports/learning/local_sac_alpha1_validation.csv \\
        reports/learning/local_sac_gamma99_validation.csv --out reports/learning/learning_curve.png

``--prior CSV`` adds the floor behind a later prior (``scripts/prior_validation.py`` rows:
each a black dash-dot line from its ``learning_steps`` to the next row's), for runs whose
stage 2 goes on behind another APF step than their warm start's.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path


def main() -> int:
    """Read the curves, draw success and collisions per run, write the PNG atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from armreflex.common.files import write_atomic

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("curves", nargs="+", type=Path, help="validation.csv files")
    ap.add_argument("--out", type=Path, default=Path("reports/learning/learning_curve.png"))
    ap.add_argument("--prior", type=Path, default=None,
                    help="rows of scripts/prior_validation.py: the floor from their step on")
    args = ap.parse_args()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for path in args.curves:
        if not path.is_file():
            raise SystemExit(f"error: {path}: no such validation file")
        with path.open() as fh:
            rows = list(csv.DictReader(fh))
        if not rows:
            raise SystemExit(f"error: {path}: no validation rows")
        steps = [int(r["learning_steps"]) / 1000 for r in rows]
        name = (path.parent.name.removesuffix(".ckpt") if path.parent.suffix == ".ckpt"
                else path.stem.removesuffix("_validation"))
        for ax, key in zip(axes, ("success_rate", "collision_rate"), strict=True):
            values = [100 * float(r[key]) for r in rows]
            line, = ax.plot(steps, values, marker="o", label=name)
            ax.axhline(values[0], color=line.get_color(), linestyle="--", linewidth=0.8)
    if args.prior is not None:
        if not args.prior.is_file():
            raise SystemExit(f"error: {args.prior}: no such prior file")
        with args.prior.open() as fh:
            priors = sorted(csv.DictReader(fh), key=lambda r: int(r["learning_steps"]))
        for i, r in enumerate(priors):  # each holds until the next one's step
            at = int(r["learning_steps"]) / 1000
            for ax, key in zip(axes, ("success_rate", "collision_rate"), strict=True):
                until = (int(priors[i + 1]["learning_steps"]) / 1000 if i + 1 < len(priors)
                         else ax.get_xlim()[1])
                ax.hlines(100 * float(r[key]), at, until, color="black",
                          linestyle="-.", linewidth=1.6, label=f"the prior from {at:g}k")
    for ax, title in zip(axes, ("validation success %", "validation collisions %"),
                         strict=True):
        ax.set_title(title + " (dashed: the prior, step 0)")
        ax.set_xlabel("learning steps (thousands)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    write_atomic(args.out, lambda tmp: fig.savefig(tmp, dpi=110))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
