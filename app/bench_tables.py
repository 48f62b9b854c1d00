"""The bench's tables: Markdown sections and their ``bench.json`` data, from cached cells.

Each ``*_table`` function reads its cells through a
:class:`~armreflex.app.bench_cells.CellCache` (its ``agg``, ``cell`` and
``episodes_for``) and returns the section's Markdown and the data that
:class:`~armreflex.app.bench.Bench` stores under the table's key of
``bench.json``. Nothing here evaluates an episode by itself or writes a file;
the plots the sections embed are :mod:`armreflex.app.bench_plots`'.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from armreflex.app.bench_cells import (
    COUNTERS,
    GLOBAL_LAYER_SCENES,
    HEADLINE_METHODS,
    HEADLINE_SCENES,
    METHODS,
    PREDICTION_SCENES,
    PRIVILEGED,
    TARGET_COMPARISONS,
    CellCache,
)
from armreflex.app.paper import (
    LABELS,
    PAPER_TABLE1,
    PAPER_TABLE2,
    PAPER_TABLE3,
    PAPER_TABLE4,
    PAPER_WELDING,
    rating,
)

LEARNED = ("sac-only", "hrl")
LEARNED_BASELINES = ("ddpg",)
"""Baselines that learn (end to end): not hand-made."""
INDUSTRIAL_SCENES = ("assembly", "warehouse", "narrow")
ABLATIONS = ("hrl", "hrl-nolstm", "hrl-fixed", "sac-only", "hrl-nointerlock", "apf")
FLOOR = "apf"
BACKENDLESS = ("apf", "astar-apf", "ompl", "mpc", "mpc-cv", "mpc-oracle")
"""Planners without a learned actor: the accelerator backend does not apply."""
TARGET_GOALS = {"static": (0.995, 0.0), "dynamic": (0.99, 0.005), "warehouse": (0.95, None)}
"""HRL's success and moving-arm collision goals per scene (None: no collision goal); the
other headline scenes ask for the floor + 15 points at no more than the floor's collisions."""
HW_REPORT = Path("reports/hw/report.json")
"""The accelerator's synthesis report, quoted beside the latency table when present."""

Section = tuple[str, Any]
"""A table's Markdown and its ``bench.json`` data."""


def _pct(x: float | None) -> str:
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.1f} %"


def _num(x: float | None, spec: str = "{:.2f}") -> str:
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else spec.format(x)


def _rate_ci(agg: dict[str, Any], key: str) -> str:
    """``96.0 % [92.3, 98.1]``: a rate with its 95 % Wilson interval."""
    ci = agg.get(f"{key}_ci95")
    if not ci:
        return _pct(agg.get(key))
    return f"{_pct(agg.get(key))} [{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]"


def _le(a: float, b: float) -> bool:
    """``a <= b`` where both are measured (NaN, no successful episode, is never ≤)."""
    return math.isfinite(a) and math.isfinite(b) and a <= b


# -- scene tables -------------------------------------------------------------------------


def scene_table(cells: CellCache, scene: str, methods: tuple[str, ...] = METHODS,
                title: str = "") -> Section:
    """One scene: every method's success, collision classes, path, energy and counters.

    Returns
    -------
    tuple
        The Markdown and ``{method: aggregate}``.
    """
    rows = [
        f"### {title or scene} (seeds from {cells.seed}; n episodes per row)", "",
        "| method | n | success [95 % CI] | collisions, arm moving [95 % CI] | struck while "
        "stopped | timed out | path (m) | energy (J) | min clearance (m) | "
        + " | ".join(label for _, label in COUNTERS) + " |",
        "|---|---|---|---|---|---|---|---|---|" + "---|" * len(COUNTERS),
    ]
    out: dict[str, Any] = {}
    for m in methods:
        a = cells.agg(m, scene)
        counters = " | ".join("—" if a[f"{k}_total"] is None else str(a[f"{k}_total"])
                              for k, _ in COUNTERS)
        rows.append(
            f"| {LABELS[m]} | {a['n_episodes']} | {_rate_ci(a, 'success_rate')} | "
            f"{_rate_ci(a, 'collision_moving_rate')} | "
            f"{_pct(a.get('collision_stopped_rate'))} | "
            f"{_pct(max(0.0, 1.0 - a['success_rate'] - a['collision_rate']))} | "
            f"{_num(a['path_length_m_mean_success'])} | "
            f"{_num(a['energy_j_mean_success'], '{:.1f}')} | "
            f"{_num(a['min_clearance_m_mean'], '{:.3f}')} | {counters} |"
        )
        out[m] = a
    rows += ["", *verdict(scene, out), ""]
    return "\n".join(rows), out


def verdict(scene: str, out: dict[str, Any]) -> list[str]:
    """Plain sentences on where the learned rows stand against the floor and baselines."""
    if FLOOR not in out:
        return []
    floor = out[FLOOR]
    lines = [f"Prior-only floor: {_pct(floor['success_rate'])} success, "
             f"{_pct(floor.get('collision_moving_rate'))} moving-arm collisions."]
    for m in LEARNED:
        if m not in out:
            continue
        d = 100 * (out[m]["success_rate"] - floor["success_rate"])
        word = "above" if d > 0 else ("level with" if d == 0 else "**below**")
        lines.append(f"{LABELS[m]} is {word} the floor ({d:+.1f} points).")
    best = max((m for m in out if m not in LEARNED and m not in PRIVILEGED),
               key=lambda m: out[m]["success_rate"])
    if "hrl" in out and out[best]["success_rate"] > out["hrl"]["success_rate"]:
        kind = "baseline" if best in LEARNED_BASELINES else "hand-made planner"
        b_lo, h_hi = out[best]["success_rate_ci95"][0], out["hrl"]["success_rate_ci95"][1]
        apart = "outside" if b_lo > h_hi else "within"
        lines.append(f"The best {kind} here is {LABELS[best]} "
                     f"({_pct(out[best]['success_rate'])}, n = {out[best]['n_episodes']}); "
                     f"the learned hierarchy **loses** to it on this scene ({apart} the "
                     f"95 % intervals; HRL n = {out['hrl']['n_episodes']}).")
    paper = PAPER_TABLE1 if scene == "static" else {}
    if paper:
        lines.append("Paper (Table 1, success / path / collisions / energy): " + "; ".join(
            f"{LABELS[m]} {_pct(p[0])} / {p[1]:.2f} m / {_pct(p[2])} / {p[3]:.2f} kJ"
            for m, p in paper.items()) + ".")
    lines.append("Path length and energy are means over successful episodes; energy is "
                 "mechanical work Σ|τ·q̇|·dt in joules (the paper's kJ cannot be the arm's "
                 "mechanical work for a ~2 m motion, see `armreflex.sim.metrics`).")
    return [" ".join(lines)]


# -- latency ---------------------------------------------------------------------------------


def latency_table(cells: CellCache, methods: tuple[str, ...],
                  backends: tuple[str, ...]) -> tuple[str, Any, dict[str, list[float]]]:
    """Table 2: decision latency per method and per backend.

    Returns
    -------
    tuple
        The Markdown, ``{"method/backend": latencies}`` and the histogram's series
        (per-episode mean latency, ms, per row) for ``latency_hist.png``.
    """
    rows = [
        "### Table 2 — decision latency, dynamic scene (n episodes per row)", "",
        "Host time of one full decision (prediction, encoding, actor, interlock; the "
        "global layer's replans included), measured with `time.perf_counter` around the "
        "planner call on this machine; the only columns of the bench that depend on "
        "the machine's load.", "",
        "| method | backend | n | mean (ms) | p99 (ms) | peak (ms) | paper mean / peak (ms) |",
        "|---|---|---|---|---|---|---|",
    ]
    hist: dict[str, list[float]] = {}
    out = {}
    for m in methods:
        for b in backends if m not in BACKENDLESS else ("—",):
            backend = "fixed" if b == "—" else b
            # a float row is a timing: --episodes of it, not the headline count
            res = cells.cell(m, "dynamic", backend,
                             None if backend == "fixed" else cells.episodes)
            agg = res["aggregate"]
            paper = PAPER_TABLE2.get(m)
            ptxt = f"{paper[0]} / {paper[1]:.0f}" if paper and b in ("—", "fixed") else "—"
            rows.append(
                f"| {LABELS[m]} | {b} | {res['episodes']} | "
                f"{_num(agg['latency_mean_ms_mean'], '{:.3f}')} | "
                f"{_num(agg['latency_p99_ms_all'], '{:.3f}')} | "
                f"{_num(agg['latency_max_ms_all'], '{:.3f}')} | {ptxt} |"
            )
            out[f"{m}/{b}"] = {k: agg[k] for k in
                               ("latency_mean_ms_mean", "latency_p99_ms_all",
                                "latency_max_ms_all")}
            hist[f"{LABELS[m]} ({b})"] = [e["latency_mean_ms"] for e in res["per_episode"]]
    hw = hw_latency()
    if hw:
        rows += ["", f"Accelerator (RTL, from `reports/hw/report.json`): {hw}"]
    rows += ["", "![latency histogram](latency_hist.png)", ""]
    return "\n".join(rows), out, hist


def hw_latency(path: Path = HW_REPORT) -> str:
    """The accelerator's latency per lane count from its synthesis report ("" without one)."""
    if not path.is_file():
        return ""
    try:
        rep = json.loads(path.read_text())
    except (OSError, ValueError):
        return ""
    parts = []
    for r in rep.get("results", []):
        if "latency_us" in r:
            parts.append(f"{r.get('lanes')} lanes: {r['latency_us']:.2f} µs/decision "
                         f"at {r.get('fmax_mhz', float('nan')):.1f} MHz")
    return "; ".join(parts)


# -- ablation, APF, industrial, welding ----------------------------------------------------


def ablation_table(cells: CellCache,
                   scenes: tuple[str, ...] = ("dynamic", "dynamic-fast")) -> tuple[list[str], Any]:
    """Table 3: the full system vs its ablations and the floor, one section per scene."""
    out: dict[str, Any] = {}
    sections = []
    for scene in scenes:
        rows = [
            f"### Table 3 — ablation, {scene} scene (n episodes per row)", "",
            "| variant | n | success [95 % CI] | path (m) | collisions, arm moving [95 % CI] "
            "| paper: success / path / collision |", "|---|---|---|---|---|---|",
        ]
        for m in ABLATIONS:
            a = cells.agg(m, scene)
            p = PAPER_TABLE3.get(m) if scene == "dynamic" else None
            rows.append(
                f"| {LABELS[m]} | {a['n_episodes']} | {_rate_ci(a, 'success_rate')} | "
                f"{_num(a['path_length_m_mean_success'])} | "
                f"{_rate_ci(a, 'collision_moving_rate')} | "
                + (f"{_pct(p[0])} / {p[1]:.2f} m / {_pct(p[2])} |" if p else "— |")
            )
            out.setdefault(scene, {})[m] = a
        rows.append("")
        sections.append("\n".join(rows))
    return sections, out


def apf_table(cells: CellCache) -> Section:
    """Safe distance with and without the potential field's repulsion (dynamic scene)."""
    with_rep = cells.agg("astar-apf", "dynamic")
    without = cells.agg("astar-attract", "dynamic")
    gain = with_rep["min_clearance_m_mean"] / without["min_clearance_m_mean"] - 1.0
    rows = [
        f"### Safe distance from the APF term (dynamic scene, "
        f"{cells.episodes_for('astar-apf', 'dynamic')} episodes)", "",
        "| tracker | success | collisions, arm moving | mean min clearance (m) "
        "| mean clearance (m) |", "|---|---|---|---|---|",
    ]
    for name, agg in (("A* + attraction only", without), ("A* + APF (repulsion)", with_rep)):
        rows.append(f"| {name} | {_rate_ci(agg, 'success_rate')} | "
                    f"{_rate_ci(agg, 'collision_moving_rate')} | "
                    f"{_num(agg['min_clearance_m_mean'], '{:.3f}')} | "
                    f"{_num(agg['mean_clearance_m_mean'], '{:.3f}')} |")
    rows += ["", f"The repulsion term raises the mean minimum clearance by {100 * gain:+.0f} % "
             "(paper: +35 % from the potential-field reward correction of its SAC layer). "
             "This is measured on the tracker that computes the term (the same "
             "`apf_step` the SAC layer sees as `dq_hint`).", ""]
    return "\n".join(rows), {"with_repulsion": with_rep, "attraction_only": without,
                             "min_clearance_gain": gain}


def industrial_table(cells: CellCache, methods: tuple[str, ...] = METHODS) -> Section:
    """Table 4: the three industrial scenes, with the paper's marks beside ours."""
    rows = [
        f"### Table 4 — industrial scenes ({cells.episodes} episodes per cell; "
        f"{cells.target_episodes} for the headline cells: "
        + ", ".join(f"{LABELS[m]} on {sc}" for m in methods for sc in INDUSTRIAL_SCENES
                    if cells.episodes_for(m, sc) > cells.episodes) + ")", "",
        "Each cell: success / moving-arm collision rate, then our mark ("
        + " ".join(rating.__doc__.split("\n\n")[1].split()) + ") and the paper's.", "",
        "| scene | " + " | ".join(LABELS[m] for m in methods) + " |",
        "|---|" + "---|" * len(methods),
    ]
    out: dict[str, Any] = {}
    for scene in INDUSTRIAL_SCENES:
        row = []
        for m in methods:
            agg = cells.agg(m, scene)
            mark = rating(agg["success_rate"], agg["collision_moving_rate"])
            paper = PAPER_TABLE4[scene].get(m)
            row.append(f"{_pct(agg['success_rate'])} / "
                       f"{_pct(agg['collision_moving_rate'])} {mark}"
                       + (f" (paper {paper})" if paper else ""))
            out.setdefault(scene, {})[m] = {"aggregate": agg, "mark": mark}
        rows.append(f"| {scene} | " + " | ".join(row) + " |")
    rows.append("")
    return "\n".join(rows), out


def welding_table(cells: CellCache) -> Section:
    """The welding cell: success, path length ± std, max joint acceleration (and its heat map)."""
    res = cells.cell("hrl", "welding")
    agg = res["aggregate"]
    floor = cells.agg(FLOOR, "welding")
    ok = [e for e in res["per_episode"] if e["success"]]
    path_std = float(np.std([e["path_length_m"] for e in ok])) if ok else float("nan")
    rows = [
        f"### Welding cell ({cells.episodes} episodes)", "",
        "| | HRL-SAC-PPO | prior only | paper (real UR5) |", "|---|---|---|---|",
        f"| success | {_pct(agg['success_rate'])} | {_pct(floor['success_rate'])} | "
        f"{_pct(PAPER_WELDING['success'])} |",
        f"| collision rate | {_pct(agg['collision_rate'])} | "
        f"{_pct(floor['collision_rate'])} | — |",
        f"| path length (m) | {_num(agg['path_length_m_mean_success'])} ± "
        f"{_num(path_std)} | {_num(floor['path_length_m_mean_success'])} | "
        f"{PAPER_WELDING['path_m']} ± {PAPER_WELDING['path_std_m']} |",
        f"| max joint acceleration (rad/s²) | "
        f"{_num(agg['max_joint_acc_radps2_mean'])} | "
        f"{_num(floor['max_joint_acc_radps2_mean'])} | {PAPER_WELDING['max_acc']} |",
        "", "Joint acceleration is the largest decision-to-decision change of joint "
        "velocity over 40 ms (`armreflex.sim.metrics`); a step-wise Δq controller shows "
        "tens of rad/s² by that definition, so the paper's 0.87 rad/s² is not comparable "
        "without its filter, which it does not describe.", "",
        "![welding heat map](welding_heatmap.png)", "",
    ]
    return "\n".join(rows), {"aggregate": agg, "floor": floor,
                             "path_length_m_std_success": path_std}


# -- targets -------------------------------------------------------------------------------


def _learning_cell(a: dict[str, Any], floor: dict[str, Any] | None) -> str:
    """``93.5 % [89.2, 96.2] / 1.0 %; 1.42 m, 96 J; Δ +2.5`` (n when not the headline)."""
    text = (f"{_rate_ci(a, 'success_rate')} / {_pct(a['collision_moving_rate'])}; "
            f"{_num(a['path_length_m_mean_success'])} m, "
            f"{_num(a['energy_j_mean_success'], '{:.0f}')} J")
    if floor is not None:
        text += f"; Δ {100 * (a['success_rate'] - floor['success_rate']):+.1f}"
    return text + f" (n {a['n_episodes']})"


def _headline_targets(cells: CellCache, rows: list[str], out: dict[str, Any]
                      ) -> list[tuple[str, bool]]:
    """The headline scenes' rows (appended to ``rows``, cells to ``out``) and their checks."""
    checks: list[tuple[str, bool]] = []
    for scene in HEADLINE_SCENES:
        agg = {m: cells.agg(m, scene) for m in (FLOOR, *LEARNED)}
        h, f = agg["hrl"], agg[FLOOR]
        if scene in TARGET_GOALS:
            s_goal, c_goal = TARGET_GOALS[scene]
            text = f"≥ {_pct(s_goal)}" + ("" if c_goal is None else
                                          f", ≤ {_pct(c_goal)} collisions")
        else:
            s_goal = f["success_rate"] + 0.15
            c_goal = f["collision_moving_rate"]
            text = "≥ floor + 15 points, ≤ floor's collisions"
        met = h["success_rate"] >= s_goal and (
            c_goal is None or h["collision_moving_rate"] <= c_goal)
        rows.append(f"| {scene} | " + " | ".join(
            _learning_cell(agg[m], None if m == FLOOR else f)
            for m in (FLOOR, *LEARNED)) + f" | {text} | {'met' if met else '**missed**'} |")
        checks += [
            (f"{scene}: HRL success ≥ the floor's and moving-arm collisions ≤ its",
             h["success_rate"] >= f["success_rate"]
             and h["collision_moving_rate"] <= f["collision_moving_rate"]),
            (f"{scene}: HRL mean path and energy over successes ≤ the floor's",
             _le(h["path_length_m_mean_success"], f["path_length_m_mean_success"])
             and _le(h["energy_j_mean_success"], f["energy_j_mean_success"])),
        ]
        out[scene] = {**agg, "met": met}
    return checks


def _comparison_checks(cells: CellCache, out: dict[str, Any]) -> list[tuple[str, bool]]:
    """HRL against SAC only, the no-LSTM variant and its own float backend."""
    checks: list[tuple[str, bool]] = []
    for scene in GLOBAL_LAYER_SCENES:
        hrl, single = cells.agg("hrl", scene), cells.agg("sac-only", scene)
        checks.append((f"{scene}: HRL success ({_pct(hrl['success_rate'])}) > SAC only's "
                       f"({_pct(single['success_rate'])}, n = {single['n_episodes']})",
                       hrl["success_rate"] > single["success_rate"]))
    for scene in PREDICTION_SCENES:
        nolstm = cells.agg("hrl-nolstm", scene)
        checks.append((f"{scene}: HRL success > no-LSTM's "
                       f"({_pct(nolstm['success_rate'])}, n = {nolstm['n_episodes']})",
                       out[scene]["hrl"]["success_rate"] > nolstm["success_rate"]))
    for scene in HEADLINE_SCENES:
        # every headline cell against float on its own seeds (the headline count)
        fl = cells.agg("hrl", scene, "float", cells.target_episodes)
        fx = out[scene]["hrl"]  # the headline cell above: fixed, the same seeds
        pp = round(100 * (fx["success_rate"] - fl["success_rate"]), 9)  # 1.0, not 1.0000001
        out[f"{scene}/fixed_minus_float_pp"] = pp
        checks.append((f"{scene}: fixed point within 1 point of float ({pp:+.1f} points, "
                       f"n = {fl['n_episodes']})", abs(pp) <= 1.0))
    return checks


def targets_table(cells: CellCache) -> Section:
    """The learning issue's targets: the learned rows against the floor, fixed vs float."""
    rows = [
        "### Does the learning win? Targets on the headline scenes (fixed backend)", "",
        "Success [95 % CI] / collisions with the arm moving; path (m) and energy (J) over "
        "successful episodes; Δ = success minus the prior-only floor's, in points.", "",
        "| scene | prior only (floor) | SAC only | HRL-SAC-PPO | HRL target | met |",
        "|---|---|---|---|---|---|",
    ]
    out: dict[str, Any] = {}
    checks = _headline_targets(cells, rows, out)
    checks += _comparison_checks(cells, out)
    rows += ["", "| check | met |", "|---|---|"]
    rows += [f"| {text} | {'met' if ok else '**missed**'} |" for text, ok in checks]
    rows.append("")
    out["checks"] = [{"check": text, "met": ok} for text, ok in checks]
    return "\n".join(rows), out


# -- prediction and the report's head --------------------------------------------------------


def _prediction_row(label: str, r: dict[str, dict[str, float]]) -> str:
    """One row of the prediction table: ADE, FDE and relative error, LSTM beside CV."""
    lstm, cv = r["lstm"], r["cv"]
    return (f"| {label} | {lstm['ade_m']:.4f} | {cv['ade_m']:.4f} | {lstm['fde_m']:.4f} | "
            f"{cv['fde_m']:.4f} | {lstm['rel_error_pct']:.1f} % | {cv['rel_error_pct']:.1f} % |")


def prediction_table(heldout: dict[str, Any], scenes: dict[str, Any]) -> str:
    """LSTM vs constant-velocity prediction error: held-out trajectories, the scenes' own.

    Parameters
    ----------
    heldout, scenes : dict
        :func:`armreflex.training.lstm.evaluate_heldout` per motion model and
        :func:`armreflex.training.lstm.evaluate_scenes` per scene.
    """
    head = ("| ADE LSTM (m) | ADE CV (m) | FDE LSTM (m) | FDE CV (m) "
            "| rel. error LSTM | rel. error CV |")
    rows = ["### Obstacle prediction (0.5 s horizon, held-out trajectories)", "",
            f"| motion model {head}", "|---|---|---|---|---|---|---|"]
    rows += [_prediction_row(kind, r) for kind, r in heldout.items()]
    rows += ["", "Relative error: 100·ΣFDE / Σ(true distance travelled over the horizon), "
             "our reading of the paper's 4.2 % (its motion is not specified). "
             "`reports/prediction.md` splits out the straight-line windows, where "
             "constant velocity is exact.", "",
             "On the scenes' own moving obstacles (40 sampled tasks per scene, the "
             "targeted `reach` and `dwell` aimed at an end effector going from start to "
             "goal at 0.1 m/s; no physics, no sensor: "
             "`armreflex.training.lstm.evaluate_scenes`):", "",
             f"| scene {head}", "|---|---|---|---|---|---|---|"]
    rows += [_prediction_row(name, r) for name, r in scenes.items()]
    return "\n".join([*rows, ""])


def _training_seed_floor() -> str:
    try:
        # deferred: the application imports training only where a command needs it
        from armreflex.training.envs import TRAIN_SEED_BASE
    except ImportError:  # training extras missing: say what is known
        return "the training range"
    return f"{TRAIN_SEED_BASE:,}"


def report_head(cells: CellCache, n_cells: int, cells_s: float, wall_s: float) -> list[str]:
    """The lines above the tables of ``bench.md``: seeds, counts, wall time, the command."""
    return [
        "# armreflex bench: the paper's experiments on our simulator", "",
        f"Headline cells ({', '.join(LABELS[m] for m in HEADLINE_METHODS)} on "
        f"{', '.join(HEADLINE_SCENES)}; the target comparisons: "
        + "; ".join(f"{LABELS[m]} on " + ", ".join(sc for mm, sc in TARGET_COMPARISONS
                                                    if mm == m)
                    for m in dict.fromkeys(m for m, _ in TARGET_COMPARISONS))
        + f"): {cells.target_episodes} seeded episodes, seeds "
        f"{cells.seed}–{cells.seed + cells.target_episodes - 1}; other cells "
        f"{cells.episodes} (seeds from {cells.seed}); each row gives its n. The same "
        "seeds for every method. Training never uses these seeds (every training "
        "episode draws its seed at or above "
        f"{_training_seed_floor()}). Dynamic PyBullet physics at 200 Hz, decisions every "
        f"40 ms. Evaluation wall time {cells_s / 60:.1f} min over {n_cells} cells "
        f"(this run: {wall_s / 60:.1f} min; cells reused from `cells/` keep their own "
        "time).", "",
        f"Rerun: `armreflex bench --episodes {cells.episodes} --target-episodes "
        f"{cells.target_episodes} --seed {cells.seed} --workers {cells.workers}`", "",
    ]
