"""The bench's headroom table: the floor, HRL, the MPC and its oracle on the hard scenes.

Issue 32 asks how much of the hard scenes' failures a planner that looks ahead avoids, and
how much the same planner avoids given the true future (``mpc-oracle``, a privileged
measuring instrument). :func:`headroom_table` reads the cells of :data:`ROWS` on each
hard scene, splits pairs of them over the same seeds (the sign test of
:mod:`armreflex.app.report.paired`), classifies the oracle's failures by replaying them
(:mod:`armreflex.app.headroom`), and checks the issue's targets. :func:`headroom_markdown`
renders that data, for the bench's report and for ``docs/results.md`` alike.
"""

from __future__ import annotations

from typing import Any

from armreflex.app.bench_cells import CellCache
from armreflex.app.headroom import CLASSES, headroom
from armreflex.app.paper import LABELS
from armreflex.app.report.cells import by_seed
from armreflex.app.report.paired import paired

ROWS = ("apf", "hrl", "mpc-cv", "mpc", "mpc-oracle")
"""The table's rows: the floor, the shipped learned planner, the MPC without and with the
LSTM, and the oracle."""
PAIRS = (("mpc", "apf"), ("mpc", "hrl"), ("mpc", "mpc-cv"), ("mpc-oracle", "mpc"),
         ("mpc-oracle", "apf"))
"""The paired splits reported per scene (A against B over their shared seeds)."""
EASY_SCENES = ("static", "dynamic", "warehouse", "narrow")
"""Scenes where the MPC must only match the floor, and the oracle reach :data:`EASY_ORACLE`."""
EASY_ROWS = ("apf", "mpc", "mpc-oracle")
EASY_ORACLE = 0.99
ORACLE_GOALS = {"dynamic-fast": 0.98, "goal-blocked": 0.95, "cluttered": 0.95}
"""The oracle's success goals (issue 32), met too when every failure is unavoidable."""
LEAD_POINTS = 5.0
"""``mpc`` must beat the floor by this many points (p < 0.05) on the prediction scenes."""
UNAVOIDABLE = CLASSES[:2]


def _scene(cells: CellCache, scene: str) -> dict[str, Any]:
    """One scene's aggregates, paired splits and the oracle's classified failures."""
    got = {m: cells.cell(m, scene) for m in ROWS}
    out: dict[str, Any] = {"rows": {m: c["aggregate"] for m, c in got.items()}, "paired": {}}
    for a, b in PAIRS:
        split = paired(*(by_seed(got[m]["per_episode"]) for m in (a, b)), (a, b))
        out["paired"][f"{a} vs {b}"] = {"n": len(split.seeds), "only_a": split.only_a,
                                        "only_b": split.only_b, "p": split.p}
    oracle = headroom("mpc-oracle", scene, len(got["mpc-oracle"]["per_episode"]), cells.seed,
                      cells.decision_hz, rows=got["mpc-oracle"]["per_episode"])
    out["oracle_failures"] = oracle["by_class"]
    out["oracle_cases"] = oracle["cases"]
    return out


def _easy_checks(easy: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """The targets off the hard scenes: mpc at least the floor, the oracle ≥ 99 %."""
    checks = []
    for scene, r in easy.items():
        f, m, o = r["apf"], r["mpc"], r["mpc-oracle"]
        checks.append({"check": f"{scene}: mpc ≥ the floor's success, ≤ its moving-arm "
                                "collisions",
                       "figure": f"{100 * m['success_rate']:.1f} / "
                                 f"{100 * m['collision_moving_rate']:.1f} % against "
                                 f"{100 * f['success_rate']:.1f} / "
                                 f"{100 * f['collision_moving_rate']:.1f} %",
                       "met": m["success_rate"] >= f["success_rate"]
                       and m["collision_moving_rate"] <= f["collision_moving_rate"]})
        checks.append({"check": f"{scene}: oracle ≥ {100 * EASY_ORACLE:g} %",
                       "figure": f"{100 * o['success_rate']:.1f} % (n {o['n_episodes']})",
                       "met": o["success_rate"] >= EASY_ORACLE})
    return checks


def _checks(data: dict[str, Any], prediction_scenes: tuple[str, ...]) -> list[dict[str, Any]]:
    """The issue's targets, each met or missed with its figure."""
    checks = []
    for scene, d in data.items():
        r, pr = d["rows"], d["paired"]
        lead = 100 * (r["mpc"]["success_rate"] - r["apf"]["success_rate"])
        if scene in prediction_scenes:
            p = pr["mpc vs apf"]["p"]
            checks.append({"check": f"{scene}: mpc ≥ floor + {LEAD_POINTS:g} points, p < 0.05",
                           "figure": f"{lead:+.1f} points, p = {p:.3g}",
                           "met": lead >= LEAD_POINTS and p < 0.05})
            half = r["apf"]["collision_moving_rate"] / 2
            checks.append({"check": f"{scene}: mpc's moving-arm collisions ≤ half the floor's",
                           "figure": f"{100 * r['mpc']['collision_moving_rate']:.1f} % against "
                                     f"{100 * half:.1f} %",
                           "met": r["mpc"]["collision_moving_rate"] <= half})
        else:
            checks.append({"check": f"{scene}: mpc ≥ the floor's success",
                           "figure": f"{lead:+.1f} points", "met": lead >= 0})
        goal = ORACLE_GOALS.get(scene)
        if goal is not None:
            avoidable = sum(v for k, v in d["oracle_failures"].items() if k not in UNAVOIDABLE)
            s = r["mpc-oracle"]["success_rate"]
            checks.append({"check": f"{scene}: oracle ≥ {100 * goal:g} %, or every failure "
                                    "unavoidable",
                           "figure": f"{100 * s:.1f} %, {avoidable} avoidable failures",
                           "met": s >= goal or avoidable == 0})
    lstm = [(sc, data[sc]["paired"]["mpc vs mpc-cv"]) for sc in prediction_scenes if sc in data]
    if lstm:
        won = [sc for sc, p in lstm if p["only_a"] > p["only_b"] and p["p"] < 0.05]
        checks.append({"check": "the LSTM pays: mpc beats mpc-cv, p < 0.05 paired, on "
                                + " or ".join(sc for sc, _ in lstm),
                       "figure": "; ".join(f"{sc}: only mpc {p['only_a']}, only mpc-cv "
                                           f"{p['only_b']}, p = {p['p']:.3g}"
                                           for sc, p in lstm),
                       "met": bool(won)})
    return checks


def headroom_table(cells: CellCache, scenes: tuple[str, ...],
                   prediction_scenes: tuple[str, ...]) -> tuple[str, dict[str, Any]]:
    """The section's Markdown and its ``bench.json`` data (module docstring)."""
    data = {scene: _scene(cells, scene) for scene in scenes}
    n = cells.target_episodes
    easy = {scene: {m: cells.cell(m, scene, episodes=n)["aggregate"] for m in EASY_ROWS}
            for scene in EASY_SCENES}
    out = {"scenes": data, "easy": easy,
           "checks": _checks(data, prediction_scenes) + _easy_checks(easy)}
    return "\n".join(headroom_markdown(out)), out


def _cell(a: dict[str, Any]) -> str:
    lo, hi = a["success_rate_ci95"]
    return (f"{100 * a['success_rate']:.1f} [{100 * lo:.1f}, {100 * hi:.1f}] / "
            f"{100 * a['collision_moving_rate']:.1f} (n {a['n_episodes']})")


def headroom_markdown(out: dict[str, Any], command: str = "") -> list[str]:
    """The headroom section as Markdown lines, from :func:`headroom_table`'s data."""
    data = out["scenes"]
    lines = ["## Headroom: the MPC teacher and its oracle on the hard scenes", ""]
    if command:
        lines += [f"Command: `{command}`; each oracle failure is replayed and classified by "
                  "`armreflex headroom --scene S --episodes N` (`armreflex.app.headroom`).", ""]
    lines += ["Each cell: success % [95 % CI] / moving-arm collisions %. `mpc-oracle` sees "
              "the obstacles' true future: a ceiling, never a planner a robot could run.", "",
              "| scene | " + " | ".join(LABELS[m] for m in ROWS)
              + " | oracle failures: " + ", ".join(CLASSES) + " |",
              "|---|" + "---|" * (len(ROWS) + 1)]
    for scene, d in data.items():
        fails = " / ".join(str(d["oracle_failures"][c]) for c in CLASSES)
        lines.append(f"| {scene} | " + " | ".join(_cell(d["rows"][m]) for m in ROWS)
                     + f" | {fails} |")
    lines += ["", "Paired over the same seeds (only A succeeded / only B; two-sided sign test):",
              "", "| scene | " + " | ".join(f"{a} vs {b}" for a, b in PAIRS) + " |",
              "|---|" + "---|" * len(PAIRS)]
    for scene, d in data.items():
        lines.append(f"| {scene} | " + " | ".join(
            f"{p['only_a']} / {p['only_b']}, p = {p['p']:.3g}" for p in d["paired"].values())
            + " |")
    easy = out.get("easy", {})
    if easy:
        lines += ["", "The other scenes, where the MPC must match the floor:", "",
                  "| scene | " + " | ".join(LABELS[m] for m in EASY_ROWS) + " |",
                  "|---|" + "---|" * len(EASY_ROWS)]
        lines += [f"| {scene} | " + " | ".join(_cell(r[m]) for m in EASY_ROWS) + " |"
                  for scene, r in easy.items()]
    cases = [(scene, c) for scene, d in data.items() for c in d["oracle_cases"]]
    if cases:
        lines += ["", "The oracle's failures:", "", "| scene | seed | outcome | class | why |",
                  "|---|---|---|---|---|"]
        lines += [f"| {scene} | {c['seed']} | {c['outcome']} | {c['kind']} | {c['detail']} |"
                  for scene, c in cases]
    lines += ["", "| target (issue 32) | figure | met |", "|---|---|---|"]
    lines += [f"| {c['check']} | {c['figure']} | {'met' if c['met'] else '**missed**'} |"
              for c in out["checks"]]
    return [*lines, ""]
