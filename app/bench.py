"""``armreflex bench``: the paper's experiments on our simulator, with a floor and fair baselines.

Every cell runs seeded episodes with seeds ``seed … seed+N−1``, the same seeds
for every method, through :func:`armreflex.app.evaluate.evaluate` (dynamic
PyBullet physics, metrics from :mod:`armreflex.sim.metrics`). Every scene
table carries:

* the **prior-only floor** (``apf``: the HRL controller with the APF step as
  the action, same waypoints, stall rule and interlock), which every learned
  layer must beat;
* each **baseline at its documented best**: A*+APF with the shared Task
  (waypoint advance and stall rule) and swept repulsion gains, OMPL
  RRT-Connect, DDPG with the interlock;
* the learned rows (SAC only, the full HRL);
* 95 % Wilson intervals on every rate, collisions split into *arm moving*
  (the planner's fault, the headline safety figure) and *arm stopped, struck*,
  and the rest of the failures, *timed out* (neither reached nor collided);
* the spread over training seeds of the headline learned planners
  (:mod:`armreflex.app.seeds`).

The headline cells (the floor and the full HRL on static, dynamic, the three
hard scenes and warehouse, and the cells the targets compare HRL with:
:data:`TARGET_COMPARISONS`) run ``--target-episodes`` episodes (at least
``--episodes``), and so does HRL on the float backend on each headline scene, for the
fixed-against-float check; every other cell runs ``--episodes``. Cells are evaluated and
cached in blocks of :data:`BLOCK` consecutive seeds (``<out>/cells/``), keyed by
the code and models involved, so a longer run reuses a shorter one's episodes and
an interrupted bench resumes at its last block (``--prune`` deletes the blocks a
full run did not use). Results go under ``--out`` (default ``reports/``) as
``bench.md``, ``bench.json`` and PNG plots, embedded in the Markdown. Each
table prints the paper's figure beside ours where the paper has one; where
the learned layers lose, the report says so.

Evaluation is a measurement, not a race: no decision is held because of wall
time (the watchdog counts late decisions instead, outside ``--realtime``), so
the same command gives the same rows on a busy machine as on an idle one;
only the latency columns are timings of this machine.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
from armreflex.app.evaluate import episode_metrics, evaluate
from armreflex.app.paper import (
    LABELS,
    PAPER_TABLE1,
    PAPER_TABLE2,
    PAPER_TABLE3,
    PAPER_TABLE4,
    PAPER_WELDING,
    rating,
)
from armreflex.app.seeds import table_seeds
from armreflex.common.files import models_dir, write_atomic, write_json
from armreflex.sim.metrics import aggregate

logger = logging.getLogger(__name__)

METHODS = ("apf", "astar-apf", "ompl", "ddpg", "sac-only", "hrl")
"""Rows of every scene table: the floor, the baselines, then the learned planners."""
HEADLINE_SCENES = ("static", "dynamic", "dynamic-fast", "goal-blocked", "cluttered",
                   "warehouse")
HEADLINE_METHODS = ("apf", "hrl")
"""The rows of the headline cells: the prior-only floor and the full HRL."""
GLOBAL_LAYER_SCENES = ("cluttered", "warehouse", "narrow")
"""Scenes where the global layer must earn its place: HRL beats SAC only there."""
PREDICTION_SCENES = ("dynamic-fast", "goal-blocked")
"""Scenes where the LSTM must earn its place: full HRL beats the no-LSTM variant there."""
TARGET_COMPARISONS = (*(("sac-only", sc) for sc in GLOBAL_LAYER_SCENES), ("hrl", "narrow"),
                      ("apf", "narrow"), ("sac-only", "dynamic-fast"),
                      *(("hrl-nolstm", sc) for sc in PREDICTION_SCENES),
                      *(("ddpg", sc) for sc in ("dynamic-fast", "goal-blocked", "cluttered",
                                                "warehouse")))
"""Cells the targets compare HRL with (it beats SAC only where the global layer should
count, the no-LSTM variant where prediction should), HRL's own and the floor's cells where
that scene is not a headline one, SAC only on dynamic-fast (where a 20-episode cell put
it far above HRL), and DDPG, the end-to-end baseline that scores highest on the validation
seeds, on the hard scenes and warehouse: headline counts too."""
BLOCK = 20
"""Consecutive seeds per cached block of a cell."""
LEARNED = ("sac-only", "hrl")
LEARNED_BASELINES = ("ddpg",)
"""Baselines that learn (end to end): not hand-made."""
HARD_SCENES = ("dynamic-fast", "goal-blocked", "cluttered")
INDUSTRIAL_SCENES = ("assembly", "warehouse", "narrow")
ABLATIONS = ("hrl", "hrl-nolstm", "hrl-fixed", "sac-only", "hrl-nointerlock", "apf")
TABLES = ("static", "dynamic", "hard", "latency", "ablation", "industrial", "welding",
          "prediction", "apf", "targets", "seeds")
FLOOR = "apf"
BACKENDLESS = ("apf", "astar-apf", "ompl")
"""Planners without a learned actor: the accelerator backend does not apply."""
COUNTERS = (("late_decisions", "late"), ("holds", "holds"), ("interlock_stops", "stops"),
            ("replans", "replans"), ("goal_handovers", "handovers"))
"""Per-episode counters summed in the tables (key in the row, column label)."""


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


class Bench:
    """Runs the cells, caches each (method, scene, backend) result, and writes the report.

    Parameters
    ----------
    episodes, seed, workers : int
        Episodes per cell, first seed, processes.
    out : Path
        Output folder.
    target_episodes : int
        Episodes of every headline cell (:data:`HEADLINE_METHODS` on
        :data:`HEADLINE_SCENES`); at least ``episodes``.
    fresh : bool
        Ignore the cell cache.
    ray : str, optional
        Run the cells' episodes as Ray tasks (see :mod:`armreflex.common.distributed`).
    """

    def __init__(self, episodes: int, seed: int, workers: int, out: Path,
                 target_episodes: int = 0, fresh: bool = False,
                 ray: str | None = None) -> None:
        self.episodes, self.seed, self.workers, self.out = episodes, seed, workers, out
        self.ray = ray
        self.target_episodes = max(target_episodes, episodes)
        self.fresh = fresh
        self.cells: dict[str, dict[str, Any]] = {}
        self.used: set[Path] = set()  # block files read or written by this run
        self.sections: list[str] = []
        self.data: dict[str, Any] = {"episodes": episodes, "seed": seed,
                                     "target_episodes": self.target_episodes}

    def episodes_for(self, planner: str, scene: str) -> int:
        """Episodes of the cell ``planner`` × ``scene``: the headline count for headline cells."""
        headline = ((planner in HEADLINE_METHODS and scene in HEADLINE_SCENES)
                    or (planner, scene) in TARGET_COMPARISONS)
        return self.target_episodes if headline else self.episodes

    def cell(self, planner: str, scene: str, backend: str = "fixed",
             episodes: int | None = None) -> dict[str, Any]:
        """Evaluate one cell, or reuse it from this run or the cell cache.

        The cell's seeds are evaluated in blocks of :data:`BLOCK`; each block is
        cached (``<out>/cells/``) under a key of planner, scene, backend, its
        seeds and the SHA-256 of the code, the scene file and the model files
        involved, so a longer run reuses a shorter one's episodes, an
        interrupted bench resumes, and a retrained model or an edited scene is
        re-measured.
        """
        n = episodes or self.episodes_for(planner, scene)
        key = f"{planner}@{scene}/{backend}/{n}/{self.seed}/{models_dir()}"
        if key in self.cells:
            return self.cells[key]
        fp = _fingerprint(planner, scene)
        blocks = [self._block(planner, scene, backend, start,
                              min(BLOCK, self.seed + n - start), fp)
                  for start in range(self.seed, self.seed + n, BLOCK)]
        rows = [e for b in blocks for e in b["per_episode"]]
        res = {**{k: blocks[0][k] for k in ("planner", "scene", "backend", "realtime",
                                            "sensor")},
               "episodes": n, "seed": self.seed,
               "wall_time_s": round(sum(float(b["wall_time_s"]) for b in blocks), 2),
               "aggregate": aggregate([episode_metrics(e) for e in rows]),
               "blocks": [b["cell_key"] for b in blocks], "per_episode": rows}
        self.cells[key] = res
        return res

    def _block(self, planner: str, scene: str, backend: str, start: int, n: int,
               fp: str) -> dict[str, Any]:
        """Seeds ``start … start+n−1`` of a cell, from the cache or evaluated and cached."""
        key = f"{planner}@{scene}/{backend}/{start}+{n}/{fp}"
        path = self.out / "cells" / (hashlib.sha256(key.encode()).hexdigest()[:20] + ".json")
        self.used.add(path)
        if path.is_file() and not self.fresh:
            return json.loads(path.read_text())
        res = evaluate(planner, scene, episodes=n, seed=start, backend=backend,
                       workers=self.workers, progress=True, ray_address=self.ray)
        res["cell_key"] = key
        write_json(path, res)
        return res

    def agg(self, planner: str, scene: str, backend: str = "fixed",
            episodes: int | None = None) -> dict[str, Any]:
        """A cell's aggregate, plus the per-episode counters summed over its episodes."""
        res = self.cell(planner, scene, backend, episodes)
        out = dict(aggregate([episode_metrics(e) for e in res["per_episode"]]))
        for key, _ in COUNTERS:
            vals = [e[key] for e in res["per_episode"] if key in e]
            out[f"{key}_total"] = int(sum(vals)) if vals else None
        return out

    # -- tables ------------------------------------------------------------------

    def table_scene(self, scene: str, methods: tuple[str, ...] = METHODS,
                    title: str = "") -> dict[str, Any]:
        """One scene: every method's success, collision classes, path, energy and counters."""
        rows = [
            f"### {title or scene} (seeds from {self.seed}; n episodes per row)", "",
            "| method | n | success [95 % CI] | collisions, arm moving [95 % CI] | struck while "
            "stopped | timed out | path (m) | energy (J) | min clearance (m) | "
            + " | ".join(label for _, label in COUNTERS) + " |",
            "|---|---|---|---|---|---|---|---|---|" + "---|" * len(COUNTERS),
        ]
        out: dict[str, Any] = {}
        for m in methods:
            a = self.agg(m, scene)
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
        rows += ["", *self._verdict(scene, out), ""]
        self.sections.append("\n".join(rows))
        self.data.setdefault("scenes", {})[scene] = out
        return out

    def _verdict(self, scene: str, out: dict[str, Any]) -> list[str]:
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
        best = max((m for m in out if m not in LEARNED),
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

    def table_latency(self, methods: tuple[str, ...], backends: tuple[str, ...]) -> None:
        """Table 2: decision latency per method and per backend, plus the histogram."""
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
                res = self.cell(m, "dynamic", backend,
                                None if backend == "fixed" else self.episodes)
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
        hw = _hw_latency()
        if hw:
            rows += ["", f"Accelerator (RTL, from `reports/hw/report.json`): {hw}"]
        rows += ["", "![latency histogram](latency_hist.png)", ""]
        self.sections.append("\n".join(rows))
        self.data["table_latency"] = out
        _latency_histogram(self.out / "latency_hist.png", hist)

    def table_ablation(self, scenes: tuple[str, ...] = ("dynamic", "dynamic-fast")) -> None:
        """Table 3: the full system vs its ablations and the floor, per dynamic scene."""
        out: dict[str, Any] = {}
        for scene in scenes:
            rows = [
                f"### Table 3 — ablation, {scene} scene (n episodes per row)", "",
                "| variant | n | success [95 % CI] | path (m) | collisions, arm moving [95 % CI] "
                "| paper: success / path / collision |", "|---|---|---|---|---|---|",
            ]
            for m in ABLATIONS:
                a = self.agg(m, scene)
                p = PAPER_TABLE3.get(m) if scene == "dynamic" else None
                rows.append(
                    f"| {LABELS[m]} | {a['n_episodes']} | {_rate_ci(a, 'success_rate')} | "
                    f"{_num(a['path_length_m_mean_success'])} | "
                    f"{_rate_ci(a, 'collision_moving_rate')} | "
                    + (f"{_pct(p[0])} / {p[1]:.2f} m / {_pct(p[2])} |" if p else "— |")
                )
                out.setdefault(scene, {})[m] = a
            rows.append("")
            self.sections.append("\n".join(rows))
        self.data["table_ablation"] = out

    def apf(self) -> None:
        """Safe distance with and without the potential field's repulsion (dynamic scene)."""
        with_rep = self.agg("astar-apf", "dynamic")
        without = self.agg("astar-attract", "dynamic")
        gain = with_rep["min_clearance_m_mean"] / without["min_clearance_m_mean"] - 1.0
        rows = [
            f"### Safe distance from the APF term (dynamic scene, "
            f"{self.episodes_for('astar-apf', 'dynamic')} episodes)", "",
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
        self.sections.append("\n".join(rows))
        self.data["apf"] = {"with_repulsion": with_rep, "attraction_only": without,
                            "min_clearance_gain": gain}

    def targets(self) -> None:
        """The learning issue's targets: the learned rows against the floor, fixed vs float."""
        rows = [
            "### Does the learning win? Targets on the headline scenes (fixed backend)", "",
            "Success [95 % CI] / collisions with the arm moving; path (m) and energy (J) over "
            "successful episodes; Δ = success minus the prior-only floor's, in points.", "",
            "| scene | prior only (floor) | SAC only | HRL-SAC-PPO | HRL target | met |",
            "|---|---|---|---|---|---|",
        ]
        goals = {"static": (0.995, 0.0), "dynamic": (0.99, 0.005), "warehouse": (0.95, None)}
        out: dict[str, Any] = {}
        checks: list[tuple[str, bool]] = []
        for scene in HEADLINE_SCENES:
            cells = {m: self.agg(m, scene) for m in (FLOOR, *LEARNED)}
            h, f = cells["hrl"], cells[FLOOR]
            if scene in goals:
                s_goal, c_goal = goals[scene]
                text = f"≥ {_pct(s_goal)}" + ("" if c_goal is None else
                                              f", ≤ {_pct(c_goal)} collisions")
            else:
                s_goal = f["success_rate"] + 0.15
                c_goal = f["collision_moving_rate"]
                text = "≥ floor + 15 points, ≤ floor's collisions"
            met = h["success_rate"] >= s_goal and (
                c_goal is None or h["collision_moving_rate"] <= c_goal)
            rows.append(f"| {scene} | " + " | ".join(
                self._learning_cell(cells[m], None if m == FLOOR else f)
                for m in (FLOOR, *LEARNED)) + f" | {text} | {'met' if met else '**missed**'} |")
            checks += [
                (f"{scene}: HRL success ≥ the floor's and moving-arm collisions ≤ its",
                 h["success_rate"] >= f["success_rate"]
                 and h["collision_moving_rate"] <= f["collision_moving_rate"]),
                (f"{scene}: HRL mean path and energy over successes ≤ the floor's",
                 _le(h["path_length_m_mean_success"], f["path_length_m_mean_success"])
                 and _le(h["energy_j_mean_success"], f["energy_j_mean_success"])),
            ]
            out[scene] = {**cells, "met": met}
        for scene in GLOBAL_LAYER_SCENES:
            hrl, single = self.agg("hrl", scene), self.agg("sac-only", scene)
            checks.append((f"{scene}: HRL success ({_pct(hrl['success_rate'])}) > SAC only's "
                           f"({_pct(single['success_rate'])}, n = {single['n_episodes']})",
                           hrl["success_rate"] > single["success_rate"]))
        for scene in PREDICTION_SCENES:
            nolstm = self.agg("hrl-nolstm", scene)
            checks.append((f"{scene}: HRL success > no-LSTM's "
                           f"({_pct(nolstm['success_rate'])}, n = {nolstm['n_episodes']})",
                           out[scene]["hrl"]["success_rate"] > nolstm["success_rate"]))
        for scene in HEADLINE_SCENES:
            # every headline cell against float on its own seeds (the headline count)
            fl = self.agg("hrl", scene, "float", self.target_episodes)
            fx = out[scene]["hrl"]  # the headline cell above: fixed, the same seeds
            pp = 100 * (fx["success_rate"] - fl["success_rate"])
            out[f"{scene}/fixed_minus_float_pp"] = pp
            checks.append((f"{scene}: fixed point within 1 point of float ({pp:+.1f} points, "
                           f"n = {fl['n_episodes']})", abs(pp) <= 1.0))
        rows += ["", "| check | met |", "|---|---|"]
        rows += [f"| {text} | {'met' if ok else '**missed**'} |" for text, ok in checks]
        rows.append("")
        self.sections.append("\n".join(rows))
        out["checks"] = [{"check": text, "met": ok} for text, ok in checks]
        self.data["targets"] = out

    @staticmethod
    def _learning_cell(a: dict[str, Any], floor: dict[str, Any] | None) -> str:
        """``93.5 % [89.2, 96.2] / 1.0 %; 1.42 m, 96 J; Δ +2.5`` (n when not the headline)."""
        text = (f"{_rate_ci(a, 'success_rate')} / {_pct(a['collision_moving_rate'])}; "
                f"{_num(a['path_length_m_mean_success'])} m, "
                f"{_num(a['energy_j_mean_success'], '{:.0f}')} J")
        if floor is not None:
            text += f"; Δ {100 * (a['success_rate'] - floor['success_rate']):+.1f}"
        return text + f" (n {a['n_episodes']})"

    def table_industrial(self, methods: tuple[str, ...] = METHODS) -> None:
        """Table 4: the three industrial scenes, with the paper's marks beside ours."""
        rows = [
            f"### Table 4 — industrial scenes ({self.episodes} episodes per cell; "
            f"{self.target_episodes} for the headline cells: "
            + ", ".join(f"{LABELS[m]} on {sc}" for m in methods for sc in INDUSTRIAL_SCENES
                        if self.episodes_for(m, sc) > self.episodes) + ")", "",
            "Each cell: success / moving-arm collision rate, then our mark ("
            + " ".join(rating.__doc__.split("\n\n")[1].split()) + ") and the paper's.", "",
            "| scene | " + " | ".join(LABELS[m] for m in methods) + " |",
            "|---|" + "---|" * len(methods),
        ]
        out: dict[str, Any] = {}
        for scene in INDUSTRIAL_SCENES:
            cells = []
            for m in methods:
                agg = self.agg(m, scene)
                mark = rating(agg["success_rate"], agg["collision_moving_rate"])
                paper = PAPER_TABLE4[scene].get(m)
                cells.append(f"{_pct(agg['success_rate'])} / "
                             f"{_pct(agg['collision_moving_rate'])} {mark}"
                             + (f" (paper {paper})" if paper else ""))
                out.setdefault(scene, {})[m] = {"aggregate": agg, "mark": mark}
            rows.append(f"| {scene} | " + " | ".join(cells) + " |")
        rows.append("")
        self.sections.append("\n".join(rows))
        self.data["table_industrial"] = out

    def welding(self) -> None:
        """The welding cell: success, path length ± std, max joint acceleration, heat map."""
        res = self.cell("hrl", "welding")
        agg = res["aggregate"]
        floor = self.agg(FLOOR, "welding")
        ok = [e for e in res["per_episode"] if e["success"]]
        path_std = float(np.std([e["path_length_m"] for e in ok])) if ok else float("nan")
        rows = [
            f"### Welding cell ({self.episodes} episodes)", "",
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
        self.sections.append("\n".join(rows))
        self.data["welding"] = {"aggregate": agg, "floor": floor,
                                "path_length_m_std_success": path_std}
        _welding_heatmap(self.out / "welding_heatmap.png", self.seed, min(self.episodes, 10))

    def prediction(self) -> None:
        """LSTM vs constant-velocity prediction error: held-out trajectories, the scenes' own."""
        from armreflex.sw.predictor import LSTMPredictor
        from armreflex.training.lstm import evaluate_heldout, evaluate_scenes, load_config

        lstm_model = LSTMPredictor.load()
        res = evaluate_heldout(lstm_model, load_config().data)
        scenes = evaluate_scenes(lstm_model)
        head = ("| ADE LSTM (m) | ADE CV (m) | FDE LSTM (m) | FDE CV (m) "
                "| rel. error LSTM | rel. error CV |")
        rows = ["### Obstacle prediction (0.5 s horizon, held-out trajectories)", "",
                f"| motion model {head}", "|---|---|---|---|---|---|---|"]
        rows += [_prediction_row(kind, r) for kind, r in res.items()]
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
        self.sections.append("\n".join([*rows, ""]))
        self.data["prediction"] = res
        self.data["prediction_scenes"] = scenes

    # -- plots and output --------------------------------------------------------------

    def trajectories(self, seed: int, methods: tuple[str, ...] = ("hrl", "apf", "ddpg")) -> None:
        """3-D trajectories of several planners on the same dynamic-scene episode."""
        from armreflex.sim.render import plot_trajectory_png
        from armreflex.sim.scene import load_scene
        from armreflex.sim.world import World, WorldConfig
        from armreflex.sw.episode import make_planner, run_episode
        from tqdm import tqdm

        scene = load_scene("dynamic")
        world = World(WorldConfig())
        try:
            for m in tqdm(methods, desc="trajectory plots", unit="plot"):
                r = run_episode(world, make_planner(m, "fixed"), scene, seed)
                outcome = "success" if r.metrics.success else (
                    "collision" if r.metrics.collision else "timeout")
                plot_trajectory_png(
                    self.out / f"trajectory_{m}.png", r.ee_path, r.obstacle_paths, r.goal_pos,
                    r.start_pos, scene, title=f"{LABELS[m]}, dynamic scene, seed {seed}: "
                    f"{outcome}", dynamic_mask=world.dynamic_mask.copy())
        finally:
            world.close()
        self.sections.append(
            f"### 3-D trajectories (dynamic scene, seed {seed})\n\n"
            + " ".join(f"![{LABELS[m]}](trajectory_{m}.png)" for m in methods) + "\n")

    def prune(self) -> int:
        """Delete the cached blocks this run did not use (old code or models); their count."""
        stale = [p for p in (self.out / "cells").glob("*.json") if p not in self.used]
        for p in stale:
            p.unlink()
        return len(stale)

    def write(self, wall_s: float) -> None:
        """Write bench.md and bench.json atomically."""
        cells_s = sum(float(c.get("wall_time_s", 0.0)) for c in self.cells.values())
        head = [
            "# armreflex bench: the paper's experiments on our simulator", "",
            f"Headline cells ({', '.join(LABELS[m] for m in HEADLINE_METHODS)} on "
            f"{', '.join(HEADLINE_SCENES)}; the target comparisons: "
            + "; ".join(f"{LABELS[m]} on " + ", ".join(sc for mm, sc in TARGET_COMPARISONS
                                                        if mm == m)
                        for m in dict.fromkeys(m for m, _ in TARGET_COMPARISONS))
            + f"): {self.target_episodes} seeded episodes, seeds "
            f"{self.seed}–{self.seed + self.target_episodes - 1}; other cells "
            f"{self.episodes} (seeds from {self.seed}); each row gives its n. The same "
            "seeds for every method. Training never uses these seeds (every training "
            "episode draws its seed at or above "
            f"{_training_seed_floor()}). Dynamic PyBullet physics at 200 Hz, decisions every "
            f"40 ms. Evaluation wall time {cells_s / 60:.1f} min over {len(self.cells)} cells "
            f"(this run: {wall_s / 60:.1f} min; cells reused from `cells/` keep their own "
            "time).", "",
            f"Rerun: `armreflex bench --episodes {self.episodes} --target-episodes "
            f"{self.target_episodes} --seed {self.seed} --workers {self.workers}`", "",
        ]
        md = "\n".join(head + self.sections) + "\n"
        self.out.mkdir(parents=True, exist_ok=True)
        write_atomic(self.out / "bench.md", md)
        self.data["wall_time_s"] = round(wall_s, 1)
        write_json(self.out / "bench.json", self.data)


def _le(a: float, b: float) -> bool:
    """``a <= b`` where both are measured (NaN, no successful episode, is never ≤)."""
    return math.isfinite(a) and math.isfinite(b) and a <= b


def _training_seed_floor() -> str:
    try:
        from armreflex.training.envs import TRAIN_SEED_BASE
    except ImportError:  # training extras missing: say what is known
        return "the training range"
    return f"{TRAIN_SEED_BASE:,}"


def _fingerprint(planner: str, scene: str) -> str:
    """SHA-256 over the packages' source, the scene's TOML and the model files a planner uses.

    Only the cell's own scene file counts, so editing one scene re-measures
    that scene's cells and no other.
    """
    from armreflex.sim.scene import resolve_scene_path

    h = hashlib.sha256()
    root = Path(__file__).resolve().parent.parent
    files = []
    for package in ("common", "hw_model", "sim", "sw"):
        files += sorted((root / package).rglob("*.py"))
    for f in files:
        h.update(f.read_bytes())
    h.update(resolve_scene_path(scene).read_bytes())
    from armreflex.sw.controller import GLOBAL_POLICY, SPECS

    spec = SPECS.get(planner)
    if spec is not None:
        prior_only = bool(spec.prior_only and spec.actor)
        names = [GLOBAL_POLICY, "lstm.pt"]
        names += [spec.actor, spec.image] if spec.actor and not prior_only else []
        for name in names:
            f = models_dir() / name
            h.update(f.read_bytes() if f.is_file() else b"missing")
        if prior_only:
            h.update(_prior_image_key(models_dir() / spec.image))
    return h.hexdigest()[:16]


PRIOR_IMAGE_FIELDS = ("obs_layout_version", "n_spheres", "n_obstacles", "pos_frac", "stop_sq",
                      "slow_sq", "slow_factor", "action_max_rad")
"""What the prior-only floor reads of its image (:class:`armreflex.sw.prior.PriorBackend`:
the interlock, its slots and the slow gate; the actor's weights are unused)."""


def _prior_image_key(path: Path) -> bytes:
    """The image fields the floor uses, as bytes: retraining the actor keeps its cells."""
    from armreflex.hw_model.image import load_image

    if not path.is_file():
        return b"missing"
    image = load_image(path)
    return repr([(f, getattr(image, f)) for f in PRIOR_IMAGE_FIELDS]).encode()


def _prediction_row(label: str, r: dict[str, dict[str, float]]) -> str:
    """One row of the prediction table: ADE, FDE and relative error, LSTM beside CV."""
    lstm, cv = r["lstm"], r["cv"]
    return (f"| {label} | {lstm['ade_m']:.4f} | {cv['ade_m']:.4f} | {lstm['fde_m']:.4f} | "
            f"{cv['fde_m']:.4f} | {lstm['rel_error_pct']:.1f} % | {cv['rel_error_pct']:.1f} % |")


def _hw_latency() -> str:
    path = Path("reports/hw/report.json")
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


def _latency_histogram(path: Path, series: dict[str, list[float]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for name, vals in series.items():
        v = np.asarray(vals, dtype=float)
        v = v[np.isfinite(v) & (v > 0)]
        if v.size:
            ax.hist(v, bins=30, alpha=0.5, label=name)
    ax.set_xlabel("mean decision latency per episode (ms)")
    ax.set_ylabel("episodes")
    ax.set_xscale("log")
    ax.set_title("decision latency, dynamic scene")
    ax.legend(fontsize=7)
    fig.tight_layout()
    try:
        write_atomic(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    finally:
        plt.close(fig)


def _welding_heatmap(path: Path, seed: int, episodes: int) -> None:
    from armreflex.sim.render import plot_heatmap_png
    from armreflex.sim.scene import load_scene
    from armreflex.sim.world import World, WorldConfig
    from armreflex.sw.episode import make_planner, run_episode
    from tqdm import tqdm

    scene = load_scene("welding")
    world = World(WorldConfig())
    planner = make_planner("hrl", "fixed")
    pts = []
    try:
        for s in tqdm(range(seed, seed + episodes), desc="welding heat map", unit="ep"):
            pts.append(run_episode(world, planner, scene, s).ee_path)
    finally:
        world.close()
    plot_heatmap_png(path, np.vstack(pts), scene=scene,
                     title=f"welding cell: EE positions, HRL, {episodes} episodes")


def main(args: argparse.Namespace) -> int:
    """Entry point of ``armreflex bench``."""
    only = set(TABLES if not args.only else args.only.split(","))
    unknown = only - set(TABLES)
    if unknown:
        raise ValueError(f"--only: unknown table(s) {sorted(unknown)}; choose from {TABLES}")
    prune = bool(getattr(args, "prune", False))
    if prune and args.only:
        raise ValueError("--prune: needs every table (no --only), since it deletes the cached "
                         "blocks this run did not use")
    bench = Bench(args.episodes, args.seed, args.workers, Path(args.out),
                  target_episodes=args.target_episodes, fresh=args.fresh,
                  ray=getattr(args, "ray", None))
    t0 = time.perf_counter()
    if "static" in only:
        bench.table_scene("static", title="Table 1 — static scene")
    if "dynamic" in only:
        bench.table_scene("dynamic", title="Dynamic scene")
        bench.trajectories(args.seed)
    if "hard" in only:
        for scene in HARD_SCENES:
            bench.table_scene(scene, title=f"Hard scene: {scene}")
    if "latency" in only:
        bench.table_latency(("apf", "astar-apf", "ompl", "ddpg", "hrl"), ("fixed", "float"))
    if "ablation" in only:
        bench.table_ablation()
    if "industrial" in only:
        bench.table_industrial()
    if "welding" in only:
        bench.welding()
    if "prediction" in only:
        bench.prediction()
    if "apf" in only:
        bench.apf()
    if "targets" in only:
        bench.targets()
    if "seeds" in only:
        table_seeds(bench)
    bench.write(time.perf_counter() - t0)
    if prune:
        print(f"removed {bench.prune()} cached blocks this run did not use")
    print(f"wrote {bench.out / 'bench.md'} and {bench.out / 'bench.json'}")
    return 0
