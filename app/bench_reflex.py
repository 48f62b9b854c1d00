"""The bench's tables of the distilled student and of the reflex loop (issues 33 and 34).

:func:`distill_table` sets the students (``reflex`` and each shipped ablation of
:data:`STUDENTS`) beside the floor, HRL, the MPC teacher and its oracle on every scene of
:data:`SCENES`, and checks issue 33's targets, each met or missed with its figure: the
share of each hard scene's headroom (the oracle's success minus the floor's) the student
wins, its moving-arm collisions against the floor's and the teacher's, ``reflex`` against
HRL pooled over the hard scenes, the LSTM student against the constant-velocity one, fixed
point against float, the accelerator's compute time and the distillation's wall time.

:func:`loop_table` runs ``reflex`` at 100 Hz under speed-and-separation monitoring (its
model for that rate, :meth:`armreflex.sw.controller.PlannerSpec.at_rate`) on
:data:`LOOP_SCENES`, and checks issue 34's targets against the same student at 25 Hz with
the fixed radii and against the MPC at 25 Hz, paired over the same seeds (the sign test of
:mod:`armreflex.app.report.paired`); the same student at 100 Hz with the fixed radii is
beside it. The host's decision time and the accelerator's SSM build come from their reports.

A student that is not shipped has no row, and its targets are missed with the command that
makes it. Every cell is the bench's own (:class:`~armreflex.app.bench_cells.CellCache`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

from armreflex.app.bench_cells import HEADLINE_SCENES, PREDICTION_SCENES, CellCache, shipped
from armreflex.app.bench_rates import rate_cache, runs_at
from armreflex.app.paper import LABELS
from armreflex.app.report.cells import by_seed
from armreflex.app.report.paired import paired
from armreflex.common.files import models_dir
from armreflex.sw.controller import SPECS

if TYPE_CHECKING:
    from armreflex.app.bench import Bench

HARD = ("dynamic-fast", "goal-blocked", "cluttered")
EASY = ("static", "dynamic", "warehouse", "narrow")
SCENES = (*HARD, *EASY)
"""Issue 33's scenes: the hard ones, where the student must win, then the others."""
TEACHERS = ("apf", "hrl", "mpc", "mpc-oracle")
"""The rows the students are measured against: the floor, HRL, the teacher, the oracle."""
STUDENTS = ("reflex", "reflex-oracle", "reflex-nolstm", "reflex-goal")
"""The shipped student and its ablations (issue 33, item 5), each where it is shipped."""
HEADROOM_SHARE = 0.7
"""The student must win this share of a hard scene's headroom over the floor."""
FIXED_FLOAT_POINTS = 1.0
HW_REPORT = Path("reports/hw/ssm/report.json")
"""The accelerator's build the targets read: the student's image under SSM (``armreflex hw
report --image models/reflex_image.npz --interlock ssm --seeds 1 2 3 --out reports/hw/ssm``)."""
COMPUTE_US = 5.0
HOST_REPORT = Path("reports/bench_decision.json")
"""The host's decision time, measured idle by :func:`_host_command`'s benchmark (its
``--json``)."""
HOST_MEAN_MS, HOST_P99_MS = 0.5, 1.0
LOOP_HZ = 100
LOOP_SCENES = ("dynamic-fast", "static", "dynamic")
LOOP_MOVING_MAX = 0.01
"""Issue 34: at most 1 % moving-arm collisions on dynamic-fast at 100 Hz with SSM."""


def _check(check: str, figure: str, met: bool) -> dict[str, Any]:
    return {"check": check, "figure": figure, "met": bool(met)}


def _pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def _wins(a: dict[str, Any], b: dict[str, Any], names: tuple[str, str]) -> tuple[bool, str]:
    """A beats B over their shared seeds at p < 0.05 (sign test), and the split's figure."""
    split = paired(by_seed(a["per_episode"]), by_seed(b["per_episode"]), names)
    return (split.only_a > split.only_b and split.p < 0.05,
            f"only {names[0]} {split.only_a}, only {names[1]} {split.only_b}, p = {split.p:.3g}")


def _scene_checks(scene: str, r: dict[str, Any], cells: dict[str, Any]) -> list[dict[str, Any]]:
    """Issue 33's targets on one scene, from its aggregates ``r`` and cells."""
    f, s = r["apf"], r["reflex"]
    if scene in EASY:
        return [_check(f"{scene}: reflex ≥ the floor's success, ≤ its moving-arm collisions",
                       f"{_pct(s['success_rate'])} / {_pct(s['collision_moving_rate'])} against "
                       f"{_pct(f['success_rate'])} / {_pct(f['collision_moving_rate'])}",
                       s["success_rate"] >= f["success_rate"]
                       and s["collision_moving_rate"] <= f["collision_moving_rate"])]
    o, m = r["mpc-oracle"], r["mpc"]
    need = f["success_rate"] + HEADROOM_SHARE * (o["success_rate"] - f["success_rate"])
    above, split = _wins(cells["reflex"], cells["apf"], ("reflex", "floor"))
    cap = min(f["collision_moving_rate"] / 2, m["collision_moving_rate"] + 0.01)
    return [
        _check(f"{scene}: reflex ≥ floor + {HEADROOM_SHARE:g} × headroom, above the floor at "
               "p < 0.05 paired",
               f"{_pct(s['success_rate'])} against {_pct(need)} (floor "
               f"{_pct(f['success_rate'])}, oracle {_pct(o['success_rate'])}); {split}",
               s["success_rate"] >= need - 1e-9 and above),
        _check(f"{scene}: reflex's moving-arm collisions ≤ half the floor's and ≤ mpc's + 1 "
               "point",
               f"{_pct(s['collision_moving_rate'])} against {_pct(cap)} (floor "
               f"{_pct(f['collision_moving_rate'])}, mpc {_pct(m['collision_moving_rate'])})",
               s["collision_moving_rate"] <= cap + 1e-9)]


def _pooled(cells: CellCache, a: str, b: str) -> tuple[bool, str]:
    """A beats B over the hard scenes pooled (seeds keyed by scene), p < 0.05 paired."""
    rows_a: dict[int, dict[str, Any]] = {}
    rows_b: dict[int, dict[str, Any]] = {}
    for i, scene in enumerate(HARD):
        key = (i + 1) * 10**8
        for rows, name in ((rows_a, a), (rows_b, b)):
            got = by_seed(cells.cell(name, scene)["per_episode"])
            rows.update({key + seed: row for seed, row in got.items()})
    split = paired(rows_a, rows_b, (a, b))
    return (split.only_a > split.only_b and split.p < 0.05,
            f"{split.successes_a} against {split.successes_b} of {len(split.seeds)}; only {a} "
            f"{split.only_a}, only {b} {split.only_b}, p = {split.p:.3g}")


def _missing(planner: str) -> str:
    return f"{planner} is not shipped (make it with {SPECS[planner].trained_by})"


def _hw_check(what: str, path: Path, needs: str) -> dict[str, Any]:
    """The accelerator's compute time from a ``hw report`` whose image note has ``needs``."""
    check = f"accelerator ({what}): ≤ {COMPUTE_US:g} µs at the bitstream's clock, the median " \
            "of three placer seeds"
    try:
        rep = json.loads(path.read_text())
    except (OSError, ValueError):
        return _check(check, f"no {path} (armreflex hw report --out {path.parent})", False)
    if needs not in str(rep.get("image", "")):
        return _check(check, f"{path} is a build of {rep.get('image')}, not of {needs}", False)
    lat, seeds = rep["latency"], rep.get("seeds", [])
    us = float(lat["compute_us_at_sys_clk"])
    return _check(check, f"{us:.2f} µs ({lat['compute_cycles']} cycles at "
                         f"{lat['sys_clk_mhz']:g} MHz); median Fmax "
                         f"{rep['fmax_mhz_median']:.1f} MHz over seeds {seeds} ({path})",
                  us <= COMPUTE_US and len(seeds) >= 3 and bool(rep["median_timing_met"]))


def _host_check(path: Path) -> dict[str, Any]:
    """The host's full decision on the fixed backend against 0.5 ms mean and 1 ms p99."""
    check = (f"host decision, fixed backend, idle: mean ≤ {HOST_MEAN_MS:g} ms, p99 ≤ "
             f"{HOST_P99_MS:g} ms")
    try:
        results = json.loads(path.read_text())["results"]
    except (OSError, ValueError, KeyError):
        return _check(check, f"not measured idle: no {path.name} (made by {_host_command()})",
                      False)
    rows = [(k, r) for k, r in results.items() if k.startswith("fixed")]
    figure = "; ".join(f"{k}: {r['mean_ms']:.2f} ms mean, {r['p99_ms']:.2f} ms p99"
                       for k, r in rows)
    return _check(check, f"{figure} ({path})", bool(rows) and all(
        r["mean_ms"] <= HOST_MEAN_MS and r["p99_ms"] <= HOST_P99_MS for _, r in rows))


def _host_command() -> str:
    """The benchmark that writes :data:`HOST_REPORT` (its path left out: a report cites only
    the files it has)."""
    return ("python benchmarks/bench_decision.py --episodes 5 --backends fixed --no-baseline "
            f"--json {HOST_REPORT.parent}/<that file>")


def _distill_wall(path: Path) -> dict[str, Any]:
    """The shipped student's labels and training against the 2-hour budget."""
    check = "labels and training of the shipped student ≤ 2 hours on this 2-core machine"
    try:
        rep = json.loads(path.read_text())
    except (OSError, ValueError):
        return _check(check, f"no {path}", False)
    rounds = rep["rounds"]
    wall = sum(float(r["wall_s"]) for r in rounds)
    labels = int(rounds[-1]["labels_total"])
    rate = labels / max(1e-9, sum(float(r["label_s"]) for r in rounds))
    return _check(check, f"{wall / 60:.0f} min, {labels} labels at {rate:.0f} labels/s "
                         f"({path.name})", wall <= 7200)


def distill_table(bench: Bench) -> tuple[str, dict[str, Any]]:
    """The section's Markdown and its ``bench.json`` data (module docstring)."""
    students = [m for m in STUDENTS if shipped(m)]
    n = bench.target_episodes
    data: dict[str, Any] = {}
    cells_by: dict[str, dict[str, Any]] = {}
    for scene in SCENES:
        cells = {m: bench.cell(m, scene, episodes=n)
                 for m in (*TEACHERS, *students)}
        if scene in HEADLINE_SCENES and "reflex" in students:
            cells["reflex/float"] = bench.cell("reflex", scene, "float", n)
        cells_by[scene] = cells
        data[scene] = {"rows": {m: c["aggregate"] for m, c in cells.items()}}
    checks: list[dict[str, Any]] = []
    if "reflex" not in students:
        checks.append(_check("every target", _missing("reflex"), False))
    else:
        for scene in SCENES:
            checks += _scene_checks(scene, data[scene]["rows"], cells_by[scene])
        won, figure = _pooled(bench, "reflex", "hrl")
        checks.append(_check("reflex beats hrl on the hard scenes pooled, p < 0.05 paired",
                             figure, won))
        if "reflex-nolstm" in students:
            wins = [(sc, *_wins(cells_by[sc]["reflex"], cells_by[sc]["reflex-nolstm"],
                                ("reflex", "no-LSTM"))) for sc in PREDICTION_SCENES]
            checks.append(_check("the LSTM pays: reflex beats reflex-nolstm, p < 0.05 paired, "
                                 "on " + " or ".join(PREDICTION_SCENES),
                                 "; ".join(f"{sc}: {fig}" for sc, _, fig in wins),
                                 any(w for _, w, _ in wins)))
        else:
            checks.append(_check("the LSTM pays: reflex beats reflex-nolstm",
                                 _missing("reflex-nolstm"), False))
        gaps = {sc: round(100 * (data[sc]["rows"]["reflex"]["success_rate"]
                                 - data[sc]["rows"]["reflex/float"]["success_rate"]), 9)
                for sc in HEADLINE_SCENES}  # rounded: 100 × (0.795 − 0.805) is not −1.0
        checks.append(_check(f"fixed point within {FIXED_FLOAT_POINTS:g} point of float on "
                             "every headline cell",
                             ", ".join(f"{sc} {pp:+.1f}" for sc, pp in gaps.items()),
                             all(abs(pp) <= FIXED_FLOAT_POINTS for pp in gaps.values())))
        checks.append(_hw_check("the student's image", HW_REPORT, "reflex_image.npz"))
        checks.append(_distill_wall(models_dir() / "reflex_distill.json"))
        seeds = sorted(p.name for p in (models_dir() / "seeds").glob("reflex_seed*.npz"))
        checks.append(_check("three training seeds of the shipped student",
                             f"seed 0 and {seeds}" if seeds else "seed 0 only (DISTILL=all "
                             "scripts/train_all.sh distill trains seeds 1 and 2)",
                             len(seeds) >= 2))
    out = {"students": students, "scenes": data, "checks": checks}
    return "\n".join(distill_markdown(out)), out


def loop_table(bench: Bench) -> tuple[str, dict[str, Any]]:
    """The section's Markdown and its ``bench.json`` data (module docstring)."""
    checks: list[dict[str, Any]] = []
    rows: dict[str, Any] = {}
    if not runs_at("reflex", LOOP_HZ):
        checks.append(_check(f"reflex at {LOOP_HZ} Hz", f"no model for {LOOP_HZ} Hz (make it "
                             "with armreflex train distill --config "
                             "training/configs/distill_100hz.toml)", False))
    else:
        n = bench.target_episodes
        for scene in LOOP_SCENES:
            at25 = bench.cell("reflex", scene, episodes=n)
            fast_cells = {il: rate_cache(bench, LOOP_HZ, il).cell("reflex", scene, episodes=n)
                          for il in ("ssm", "radii")}
            at100 = fast_cells["ssm"]
            rows[scene] = {"reflex 25 Hz radii": at25["aggregate"],
                           **{f"reflex {LOOP_HZ} Hz {il}": c["aggregate"]
                              for il, c in fast_cells.items()}}
            a25, a100 = at25["aggregate"], at100["aggregate"]
            fig = (f"{_pct(a100['success_rate'])} / {_pct(a100['collision_moving_rate'])} "
                   f"against {_pct(a25['success_rate'])} / {_pct(a25['collision_moving_rate'])}")
            if scene != "dynamic-fast":
                checks.append(_check(
                    f"{scene}: reflex at {LOOP_HZ} Hz with SSM no worse than at 25 Hz with the "
                    "radii (success and moving-arm collisions)", fig,
                    a100["success_rate"] >= a25["success_rate"]
                    and a100["collision_moving_rate"] <= a25["collision_moving_rate"]))
                continue
            mpc = bench.cell("mpc", scene, episodes=n)
            rows[scene]["mpc 25 Hz radii"] = mpc["aggregate"]
            checks.append(_check(
                f"{scene}: reflex at {LOOP_HZ} Hz with SSM: moving-arm collisions ≤ "
                f"{_pct(LOOP_MOVING_MAX)}, success ≥ its own at 25 Hz with the radii", fig,
                a100["collision_moving_rate"] <= LOOP_MOVING_MAX
                and a100["success_rate"] >= a25["success_rate"]))
            for il, cell in fast_cells.items():
                won, split = _wins(cell, mpc, (f"reflex {LOOP_HZ} Hz {il}", "mpc 25 Hz"))
                checks.append(_check(
                    f"{scene}: reflex at {LOOP_HZ} Hz ({il}) beats mpc at 25 Hz, p < 0.05 "
                    "paired", f"{_pct(cell['aggregate']['success_rate'])} against "
                              f"{_pct(mpc['aggregate']['success_rate'])}; {split}", won))
    checks.append(_host_check(HOST_REPORT))
    checks.append(_hw_check("SSM", HW_REPORT, "under SSM"))
    out = {"rows": rows, "checks": checks}
    return "\n".join(loop_markdown(out)), out


def _cell(a: dict[str, Any] | None) -> str:
    if a is None:
        return "—"
    lo, hi = a["success_rate_ci95"]
    return (f"{100 * a['success_rate']:.1f} [{100 * lo:.1f}, {100 * hi:.1f}] / "
            f"{100 * a['collision_moving_rate']:.1f} (n {a['n_episodes']})")


def _checks_md(checks: list[dict[str, Any]], issue: int) -> list[str]:
    return [f"| target (issue {issue}) | figure | met |", "|---|---|---|",
            *(f"| {c['check']} | {c['figure']} | {'met' if c['met'] else '**missed**'} |"
              for c in checks)]


def distill_markdown(out: dict[str, Any], command: str = "") -> list[str]:
    """The distillation section as Markdown lines, from :func:`distill_table`'s data."""
    cols = [*TEACHERS, *out["students"]]
    if "reflex" in out["students"]:
        cols.append("reflex/float")
    lines = ["## The distilled student: reflex against its teacher and the floor", ""]
    if command:
        lines += [f"Command: `{command}`.", ""]
    lines += ["Each cell: success % [95 % CI] / moving-arm collisions %, fixed backend "
              "(`reflex/float`: the same student on the float backend). `reflex` is the local "
              "layer distilled from `mpc` by DAgger (docs/training.md); `mpc-oracle` sees the "
              "true future, a ceiling.", "",
              "| scene | " + " | ".join(LABELS.get(m, m) for m in cols) + " |",
              "|---|" + "---|" * len(cols)]
    for scene, d in out["scenes"].items():
        lines.append(f"| {scene} | " + " | ".join(_cell(d["rows"].get(m)) for m in cols) + " |")
    return [*lines, "", *_checks_md(out["checks"], 33), ""]


def loop_markdown(out: dict[str, Any], command: str = "") -> list[str]:
    """The reflex loop's section as Markdown lines, from :func:`loop_table`'s data."""
    lines = [f"## The reflex loop: the student at {LOOP_HZ} Hz with SSM", ""]
    if command:
        lines += [f"Command: `{command}`.", ""]
    if out["rows"]:
        cols = list(next(iter(out["rows"].values())))
        lines += ["Each cell: success % [95 % CI] / moving-arm collisions %, fixed backend, "
                  "the same seeds in every column.", "",
                  "| scene | " + " | ".join(cols) + " |", "|---|" + "---|" * len(cols)]
        lines += [f"| {scene} | " + " | ".join(_cell(r.get(c)) for c in cols) + " |"
                  for scene, r in out["rows"].items()]
        lines.append("")
    return [*lines, *_checks_md(out["checks"], 34), ""]
