"""The result tables, rendered from a bench run's ``bench.json`` (never retyped).

:func:`headline` is the README's one table (the floor, the baselines and the learned
planners with 95 % Wilson intervals); :func:`results_document` is ``docs/results.md``,
every table of the bench with the command behind it; :func:`change` sets two bench runs
side by side. All of them read only :class:`~armreflex.app.report.bench_file.BenchFile`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from armreflex.app.bench_headroom import headroom_markdown
from armreflex.app.bench_rates import rate_markdown
from armreflex.app.bench_reflex import distill_markdown, loop_markdown
from armreflex.app.paper import (
    LABELS,
    PAPER_TABLE1,
    PAPER_TABLE2,
    PAPER_TABLE3,
    PAPER_TABLE4,
    PAPER_WELDING,
    rating,
)
from armreflex.app.report.bench_file import BenchFile, ReportError

HEADLINE_SCENES = ("static", "dynamic", "dynamic-fast", "goal-blocked", "cluttered",
                   "warehouse", "narrow")
"""Rows of the headline table."""
HEADLINE_COLUMNS = (("apf", "prior only (floor)"), ("hrl", "HRL-SAC-PPO"),
                    ("sac-only", "SAC only"), ("ddpg", "DDPG"), ("astar-apf", "A*+APF"),
                    ("ompl", "OMPL"), ("mpc", "MPC (LSTM)"), ("reflex", "reflex (distilled)"))
"""Columns of the headline table: the floor, the learned planners, the baselines, and the
look-ahead MPC (the teacher; its privileged oracle is in the headroom section only) and its
distilled student."""
CHANGE_ROWS = (("apf", "prior only (floor)"), ("hrl", "HRL-SAC-PPO"), ("sac-only", "SAC only"),
               ("hrl-nolstm", "no-LSTM"), ("hrl-fixed", "fixed weights"), ("ddpg", "DDPG"))
"""Rows of :func:`change`, per scene."""
COUNTERS = (("late_decisions", "late"), ("holds", "holds"), ("interlock_stops", "stops"),
            ("replans", "replans"), ("goal_handovers", "handovers"))
"""Per-episode counters summed in the scene tables (``<key>_total`` in bench.json)."""
BEGIN, END = "<!-- headline:begin -->", "<!-- headline:end -->"
"""The markers around the README's generated headline block."""


def _pct(x: float | None, digits: int = 1) -> str:
    """``12.5 %``; ``—`` for a missing or NaN value."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "—"
    return f"{100 * x:.{digits}f} %"


def _num(x: float | None, spec: str = "{:.2f}") -> str:
    """A number by ``spec``; ``—`` for a missing or NaN value."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "—"
    return spec.format(x)


def _ci(a: dict[str, Any], key: str) -> str:
    """``90.0 % [85.1, 93.4]``: a rate with its 95 % Wilson interval."""
    lo, hi = a.get(f"{key}_ci95") or (math.nan, math.nan)
    return f"{_pct(a.get(key))} [{100 * lo:.1f}, {100 * hi:.1f}]"


def _short(a: dict[str, Any]) -> str:
    """``90 / 6.5 %``: success and moving-arm collisions, trailing ``.0`` dropped."""
    def p(x: float) -> str:
        return f"{100 * x:.1f}".removesuffix(".0")
    return f"{p(a['success_rate'])} / {p(a['collision_moving_rate'])} %"


def _command(bench: BenchFile, table: str) -> str:
    """The line naming the command behind a table of the bench."""
    return (f"Command: `{bench.command()}`, its table `{table}` (`--only {table}` runs that "
            "table alone, into a bench.json of its own)")


def _label(planner: str) -> str:
    return LABELS.get(planner, planner)


def _headline_cell(a: dict[str, Any], n_row: int) -> str:
    """``89.0 [83.9, 92.6] / 8.0``, with ``(n = 20)`` where the cell's n is not the row's."""
    lo, hi = a["success_rate_ci95"]
    text = (f"{100 * a['success_rate']:.1f} [{100 * lo:.1f}, {100 * hi:.1f}] / "
            f"{100 * a['collision_moving_rate']:.1f}")
    return text + ("" if a["n_episodes"] == n_row else f" (n = {a['n_episodes']})")


def headline(bench: BenchFile) -> list[str]:
    """The headline table's Markdown lines: one row per scene of :data:`HEADLINE_SCENES`.

    Each cell is success % [95 % Wilson interval] / moving-arm collisions %; the HRL
    column adds Δ, its success minus the floor's in points. A scene without the floor's
    and HRL's cells is left out; a missing baseline cell is ``—``.
    """
    cells = bench.cells()
    rows = ["| scene | " + " | ".join(label for _, label in HEADLINE_COLUMNS) + " |",
            "|---|" + "---|" * len(HEADLINE_COLUMNS)]
    for scene in HEADLINE_SCENES:
        c = cells.get(scene, {})
        if "apf" not in c or "hrl" not in c:
            continue
        n_row = c["apf"]["n_episodes"]
        out = []
        for planner, _ in HEADLINE_COLUMNS:
            if planner not in c:
                out.append("—")
                continue
            text = _headline_cell(c[planner], n_row)
            if planner == "hrl":
                delta = 100 * (c["hrl"]["success_rate"] - c["apf"]["success_rate"])
                text += f" (Δ {delta:+.1f})"
            out.append(text)
        rows.append(f"| {scene} (n = {n_row}) | " + " | ".join(out) + " |")
    if len(rows) == 2:
        raise ReportError(f"{bench.path}: no scene has both the floor's (apf) and HRL's cells")
    return rows


def headline_block(bench: BenchFile, date: str, results_link: str) -> list[str]:
    """The README's generated block, markers included: a dated caption and the table."""
    return [
        BEGIN,
        f"Bench of **{date}**, fixed backend, the same seeds (from {bench.seed}) for every "
        "planner. Each cell: success % [95 % Wilson interval] / collisions with the arm "
        "moving %; Δ is HRL's success minus the floor's, in points. Rows: "
        f"`{bench.command()}`; table: `armreflex report results` (every table: "
        f"[{results_link}]({results_link})).",
        "",
        *headline(bench),
        END,
    ]


def replace_block(text: str, block: list[str], where: str) -> str:
    """``text`` with the lines from :data:`BEGIN` to :data:`END` replaced by ``block``."""
    lines = text.splitlines()
    try:
        start, stop = lines.index(BEGIN), lines.index(END)
    except ValueError:
        raise ReportError(f"{where}: no '{BEGIN}' … '{END}' lines to rewrite") from None
    if stop < start:
        raise ReportError(f"{where}: '{END}' comes before '{BEGIN}'")
    return "\n".join([*lines[:start], *block, *lines[stop + 1:]]) + "\n"


def change(old: BenchFile, new: BenchFile) -> list[str]:
    """Old against new success and moving-arm collisions, per scene and :data:`CHANGE_ROWS` row."""
    before, now = old.cells(), new.cells()
    rows = ["| scene | row | before: success / collisions (n) | now (n) | Δ success, points |",
            "|---|---|---|---|---|"]
    for scene in dict.fromkeys([*HEADLINE_SCENES, *now]):
        for planner, label in CHANGE_ROWS:
            a, b = before.get(scene, {}).get(planner), now.get(scene, {}).get(planner)
            if a is None or b is None:
                continue
            d = 100 * (b["success_rate"] - a["success_rate"])
            rows.append(f"| {scene} | {label} | {_short(a)} ({a['n_episodes']}) | "
                        f"{_short(b)} ({b['n_episodes']}) | {d:+.1f} |")
    return rows


# --- docs/results.md ------------------------------------------------------------------


def _scene_rows(rows: dict[str, dict[str, Any]]) -> list[str]:
    out = ["| method | n | success [95 % CI] | collisions, arm moving [95 % CI] | struck while "
           "stopped | timed out | path (m) | energy (J) | min clearance (m) | "
           + " | ".join(label for _, label in COUNTERS) + " |",
           "|---|---|---|---|---|---|---|---|---|" + "---|" * len(COUNTERS)]
    for m, a in rows.items():
        counters = " | ".join(_num(a.get(f"{k}_total"), "{:d}") for k, _ in COUNTERS)
        timed_out = max(0.0, 1.0 - a["success_rate"] - a["collision_rate"])
        out.append(f"| {_label(m)} | {a['n_episodes']} | {_ci(a, 'success_rate')} | "
                   f"{_ci(a, 'collision_moving_rate')} | "
                   f"{_pct(a.get('collision_stopped_rate'))} | {_pct(timed_out)} | "
                   f"{_num(a.get('path_length_m_mean_success'))} | "
                   f"{_num(a.get('energy_j_mean_success'), '{:.1f}')} | "
                   f"{_num(a.get('min_clearance_m_mean'), '{:.3f}')} | {counters} |")
    return out


def _section_scenes(bench: BenchFile) -> list[str]:
    out: list[str] = []
    for key, only in (("scenes", None), ("table_industrial", "industrial")):
        for scene, rows in (bench.data.get(key) or {}).items():
            plain = {m: r.get("aggregate", r) for m, r in rows.items()}
            table = only or ("hard" if scene not in ("static", "dynamic") else scene)
            out += [f"## Scene: {scene}", "", _command(bench, table), "",
                    *_scene_rows(plain), ""]
            if scene == "static":
                out += ["The paper's Table 1 (success / path / collisions / energy): " + "; ".join(
                    f"{_label(m)} {_pct(p[0])} / {p[1]:.2f} m / {_pct(p[2])} / {p[3]:.2f} kJ"
                    for m, p in PAPER_TABLE1.items()) + ".", ""]
    return out


def _section_latency(bench: BenchFile) -> list[str]:
    table = bench.data.get("table_latency") or {}
    if not table:
        return []
    out = ["## Decision latency (dynamic scene)", "",
           _command(bench, 'latency'), "",
           "Host time of one full decision on the machine that ran the bench (prediction, "
           "encoding, actor, interlock, the global layer's replans), the only columns that "
           "depend on its load; the accelerator's own time is in [hardware.md](hardware.md).",
           "", "| method | backend | mean (ms) | p99 (ms) | peak (ms) | paper mean / peak (ms) |",
           "|---|---|---|---|---|---|"]
    for key, a in table.items():
        m, _, backend = key.partition("/")
        paper = PAPER_TABLE2.get(m)
        ptxt = f"{paper[0]} / {paper[1]:.0f}" if paper and backend in ("—", "fixed") else "—"
        out.append(f"| {_label(m)} | {backend} | {_num(a.get('latency_mean_ms_mean'), '{:.3f}')}"
                   f" | {_num(a.get('latency_p99_ms_all'), '{:.3f}')} | "
                   f"{_num(a.get('latency_max_ms_all'), '{:.3f}')} | {ptxt} |")
    return [*out, ""]


def _section_ablation(bench: BenchFile) -> list[str]:
    out: list[str] = []
    for scene, rows in (bench.data.get("table_ablation") or {}).items():
        out += [f"## Ablations: {scene}", "", _command(bench, 'ablation'), "",
                "| variant | n | success [95 % CI] | path (m) | collisions, arm moving [95 % CI] "
                "| paper: success / path / collisions |", "|---|---|---|---|---|---|"]
        for m, a in rows.items():
            p = PAPER_TABLE3.get(m) if scene == "dynamic" else None
            out.append(f"| {_label(m)} | {a['n_episodes']} | {_ci(a, 'success_rate')} | "
                       f"{_num(a.get('path_length_m_mean_success'))} | "
                       f"{_ci(a, 'collision_moving_rate')} | "
                       + (f"{_pct(p[0])} / {p[1]:.2f} m / {_pct(p[2])} |" if p else "— |"))
        out.append("")
    return out


def _section_industrial(bench: BenchFile) -> list[str]:
    table = bench.data.get("table_industrial") or {}
    if not table:
        return []
    methods = list(dict.fromkeys(m for rows in table.values() for m in rows))
    out = ["## Industrial scenes: the paper's marks", "",
           _command(bench, 'industrial'), "",
           "Success / moving-arm collisions, then our mark ("
           + " ".join(rating.__doc__.split("\n\n")[1].split()) + ") and the paper's.", "",
           "| scene | " + " | ".join(_label(m) for m in methods) + " |",
           "|---|" + "---|" * len(methods)]
    for scene, rows in table.items():
        cells = []
        for m in methods:
            a = rows[m].get("aggregate", rows[m]) if m in rows else None
            if a is None:
                cells.append("—")
                continue
            mark = rating(a["success_rate"], a["collision_moving_rate"])
            paper = PAPER_TABLE4.get(scene, {}).get(m)
            cells.append(f"{_pct(a['success_rate'])} / {_pct(a['collision_moving_rate'])} {mark}"
                         + (f" (paper {paper})" if paper else ""))
        out.append(f"| {scene} | " + " | ".join(cells) + " |")
    return [*out, ""]


def _section_welding(bench: BenchFile) -> list[str]:
    w = bench.data.get("welding")
    if not w:
        return []
    a, f = w["aggregate"], w["floor"]
    return [
        f"## Welding cell ({a['n_episodes']} episodes)", "",
        _command(bench, 'welding'), "",
        "| | HRL-SAC-PPO | prior only | paper (real UR5) |", "|---|---|---|---|",
        f"| success | {_pct(a['success_rate'])} | {_pct(f['success_rate'])} | "
        f"{_pct(PAPER_WELDING['success'])} |",
        f"| collision rate | {_pct(a['collision_rate'])} | {_pct(f['collision_rate'])} | — |",
        f"| path length (m) | {_num(a.get('path_length_m_mean_success'))} ± "
        f"{_num(w.get('path_length_m_std_success'))} | "
        f"{_num(f.get('path_length_m_mean_success'))} | "
        f"{PAPER_WELDING['path_m']} ± {PAPER_WELDING['path_std_m']} |",
        f"| max joint acceleration (rad/s²) | {_num(a.get('max_joint_acc_radps2_mean'))} | "
        f"{_num(f.get('max_joint_acc_radps2_mean'))} | {PAPER_WELDING['max_acc']} |", "",
        "Joint acceleration is the largest change of joint velocity over one 40 ms decision "
        "(`armreflex.sim.metrics`); a step-wise Δq controller shows tens of rad/s² by that "
        "definition, so the paper's 0.87 rad/s² is not comparable without its filter, which it "
        "does not describe.", ""]


def _prediction_rows(title: str, table: dict[str, Any]) -> list[str]:
    out = [f"| {title} | ADE LSTM (m) | ADE CV (m) | FDE LSTM (m) | FDE CV (m) | rel. error LSTM "
           "| rel. error CV |", "|---|---|---|---|---|---|---|"]
    for name, r in table.items():
        lstm, cv = r["lstm"], r["cv"]
        out.append(f"| {name} | {lstm['ade_m']:.4f} | {cv['ade_m']:.4f} | {lstm['fde_m']:.4f} | "
                   f"{cv['fde_m']:.4f} | {lstm['rel_error_pct']:.1f} % | "
                   f"{cv['rel_error_pct']:.1f} % |")
    return out


def _section_prediction(bench: BenchFile) -> list[str]:
    held, scenes = bench.data.get("prediction"), bench.data.get("prediction_scenes")
    if not held:
        return []
    out = ["## Obstacle prediction (0.5 s horizon)", "",
           _command(bench, 'prediction'), "",
           "Held-out trajectories of each motion model (LSTM against constant velocity, CV). "
           "Relative error: 100·ΣFDE / Σ(distance travelled over the horizon), our reading of "
           "the paper's undefined 4.2 %.", "", *_prediction_rows("motion model", held), ""]
    if scenes:
        out += ["On each scene's own moving obstacles (`armreflex.training.lstm.evaluate_scenes`: "
                "40 sampled tasks per scene, the targeted motions aimed at an end effector going "
                "from start to goal; no physics, no sensor):", "",
                *_prediction_rows("scene", scenes), ""]
    return out


def _section_apf(bench: BenchFile) -> list[str]:
    apf = bench.data.get("apf")
    if not apf:
        return []
    out = ["## Safe distance from the APF term (dynamic scene)", "",
           _command(bench, 'apf'), "",
           "| tracker | success | collisions, arm moving | mean min clearance (m) | "
           "mean clearance (m) |", "|---|---|---|---|---|"]
    for name, key in (("A* + attraction only", "attraction_only"),
                      ("A* + APF (repulsion)", "with_repulsion")):
        a = apf[key]
        out.append(f"| {name} | {_ci(a, 'success_rate')} | {_ci(a, 'collision_moving_rate')} | "
                   f"{_num(a.get('min_clearance_m_mean'), '{:.3f}')} | "
                   f"{_num(a.get('mean_clearance_m_mean'), '{:.3f}')} |")
    gain = apf.get("min_clearance_gain")
    gain_text = "—" if gain is None else f"{100 * gain:+.0f} %"
    out += ["", f"The repulsion raises the mean minimum clearance by {gain_text} (the paper: "
            "+35 % from the potential-field reward correction of its SAC layer).", ""]
    return out


def _learning_cell(a: dict[str, Any], floor: dict[str, Any] | None) -> str:
    text = (f"{_ci(a, 'success_rate')} / {_pct(a['collision_moving_rate'])}; "
            f"{_num(a.get('path_length_m_mean_success'))} m, "
            f"{_num(a.get('energy_j_mean_success'), '{:.0f}')} J")
    if floor is not None:
        text += f"; Δ {100 * (a['success_rate'] - floor['success_rate']):+.1f}"
    return text + f" (n {a['n_episodes']})"


def _section_headroom(bench: BenchFile) -> list[str]:
    h = bench.data.get("headroom")
    if not h:
        return []
    return headroom_markdown(h, f"{bench.command()} --only headroom")


def _section_rates(bench: BenchFile) -> list[str]:
    r = bench.data.get("rates")
    if not r:
        return []
    return rate_markdown(r, f"{bench.command()} --only rates")


def _section_distill(bench: BenchFile) -> list[str]:
    d = bench.data.get("distill")
    return distill_markdown(d, f"{bench.command()} --only distill") if d else []


def _section_loop(bench: BenchFile) -> list[str]:
    d = bench.data.get("loop")
    return loop_markdown(d, f"{bench.command()} --only loop") if d else []


def _section_targets(bench: BenchFile) -> list[str]:
    t = bench.data.get("targets")
    if not t:
        return []
    out = ["## Does the learning win? The targets", "",
           _command(bench, 'targets'), "",
           "The targets: HRL at ≥ 99.5 % with no moving-arm collision on static, ≥ 99 % with "
           "≤ 0.5 % on dynamic, ≥ 95 % on warehouse, and at least the floor + 15 points with at "
           "most its collisions on each hard scene. Each cell: success [95 % CI] / moving-arm "
           "collisions; path and energy over successes; Δ against the floor.", "",
           "| scene | prior only (floor) | SAC only | HRL-SAC-PPO | HRL's target met |",
           "|---|---|---|---|---|"]
    for scene, row in t.items():
        if not isinstance(row, dict) or "met" not in row:
            continue
        floor = row["apf"]
        cells = [_learning_cell(row[m], None if m == "apf" else floor)
                 for m in ("apf", "sac-only", "hrl") if m in row]
        out.append(f"| {scene} | " + " | ".join(cells)
                   + f" | {'met' if row['met'] else '**missed**'} |")
    out += ["", "| check | met |", "|---|---|"]
    out += [f"| {c['check']} | {'met' if c['met'] else '**missed**'} |"
            for c in t.get("checks", [])]
    return [*out, ""]


def _seed_interval(v: list[float | None]) -> str:
    mean, lo, hi = v
    if lo is None or hi is None:
        return f"{_pct(mean)} (one seed)"
    return f"{100 * mean:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]"


def _section_seeds(bench: BenchFile) -> list[str]:
    table = bench.data.get("seeds")
    if not table:
        return []
    seeds = sorted({int(s) for rows in table.values() for r in rows.values()
                    for s in r["per_seed"]})
    n = next(a["n_episodes"] for rows in table.values() for r in rows.values()
             for a in r["per_seed"].values())
    out = [f"## Training seeds ({n} episodes per seed and scene)", "",
           _command(bench, 'seeds'), "",
           "Each seed: success / moving-arm collisions (fixed backend). Seed 0 is the shipped "
           "model; seed K the same training run with `--seed K` (`models/seeds/`). The mean "
           "over seeds carries the 95 % Student-t interval across them.", "",
           "| planner | scene | " + " | ".join(f"seed {s}" for s in seeds)
           + " | success, mean [95 % CI] | collisions, mean [95 % CI] | prior only, same seeds |",
           "|---|---|" + "---|" * len(seeds) + "---|---|---|"]
    for planner, rows in table.items():
        for scene, r in rows.items():
            per = {int(s): a for s, a in r["per_seed"].items()}
            cells = [f"{100 * per[s]['success_rate']:.1f} / "
                     f"{100 * per[s]['collision_moving_rate']:.1f} %" if s in per
                     else "not trained" for s in seeds]
            f = r["floor"]
            out.append(f"| {_label(planner)} | {scene} | " + " | ".join(cells)
                       + f" | {_seed_interval(r['success'])} | "
                       f"{_seed_interval(r['collision_moving'])} | "
                       f"{100 * f['success_rate']:.1f} / "
                       f"{100 * f['collision_moving_rate']:.1f} % |")
    return [*out, ""]


SECTIONS: tuple[Callable[[BenchFile], list[str]], ...] = (
    _section_scenes, _section_headroom, _section_rates, _section_distill, _section_loop,
    _section_targets, _section_seeds,
    _section_ablation, _section_industrial, _section_latency, _section_welding,
    _section_prediction, _section_apf)
"""The sections of ``docs/results.md`` after the headline, in order."""


PLOTS = (("latency_hist.png", "decision latency"), ("welding_heatmap.png", "welding heat map"),
         ("trajectory_hrl.png", "HRL-SAC-PPO, dynamic scene"),
         ("trajectory_apf.png", "the floor, dynamic scene"),
         ("trajectory_ddpg.png", "DDPG, dynamic scene"))
"""The bench's plots (beside its bench.json), linked from the results page when present."""


def _section_plots(bench: BenchFile, plots: str | None) -> list[str]:
    """Links to the bench's plots, ``plots`` being their folder relative to the page."""
    found = [(name, alt) for name, alt in PLOTS if (bench.path.parent / name).is_file()]
    if plots is None or not found:
        return []
    return ["## Plots", "", f"Written by `{bench.command()}` beside its bench.json.", "",
            *(f"![{alt}]({plots}/{name})" for name, alt in found), ""]


def results_document(bench: BenchFile, date: str, plots: str | None = None) -> str:
    """``docs/results.md``: the headline and every table of ``bench``, each with its command.

    Parameters
    ----------
    bench : BenchFile
        The bench run.
    date : str
        Its date, ``YYYY-MM-DD``.
    plots : str, optional
        The bench's folder relative to the page, to link its plots (none when None).
    """
    head = [
        "# Results", "",
        "<!-- generated by `armreflex report results` from reports/bench.json: "
        "do not edit by hand -->", "",
        f"Bench of **{date}**: `{bench.command()}` "
        "then `armreflex report results` for this page and the README's headline table.", "",
        f"Every cell runs seeded episodes from seed {bench.seed}, the same seeds for every "
        f"planner: the headline cells {bench.target_episodes} episodes, every other cell "
        f"{bench.episodes} (its interval is then about ±20 points). Rates carry 95 % Wilson "
        "intervals; collisions are split into *arm moving* (the planner's fault) and *struck "
        "while stopped*; *timed out* is neither reached nor collided. Path and energy are "
        "means over successful episodes; energy is mechanical work Σ|τ·q̇|·dt in joules "
        "(`armreflex.sim.metrics`). Evaluation is deterministic: no decision is held for wall "
        "time, so only the latency columns depend on the machine. `armreflex report paired "
        "A B` compares two cells episode by episode; the dated experiments behind these "
        "figures are in [experiments/](experiments/README.md).", "",
        "The bench caches its episodes in blocks of 20 seeds under `reports/cells/`, keyed by "
        "the SHA-256 of the code (`common/`, `hw_model/`, `sim/`, `sw/`), the cell's scene "
        "file and the models the planner uses: with the cache current the command above "
        "rewrites `bench.json` in about a minute; a changed source file re-measures every "
        "cell, an edited scene its own cells, a retrained "
        "model the cells of the planners that use it; `--fresh` re-measures everything and "
        "`--prune` deletes the blocks a full run did not use. This run took "
        f"{bench.data.get('wall_time_s', 0) / 60:.0f} minutes of wall time (`wall_time_s`).", "",
        "## Headline", "", f"Command: `{bench.command()}`", "",
        "Success % [95 % CI] / moving-arm collisions %; Δ is HRL's success minus the floor's, "
        "in points.", "",
        *headline(bench), "",
    ]
    body = [line for section in SECTIONS for line in section(bench)]
    body += _section_plots(bench, plots)
    return "\n".join([*head, *body]).rstrip("\n") + "\n"
