"""The bench's rate table: the loop at 25, 50 and 100 Hz, with the fixed radii and with SSM.

Issue 34 asks what a faster loop and a speed-and-separation interlock buy. For each scene
of :data:`RATE_SCENES`, each rate of :data:`RATES` and each interlock of
:data:`INTERLOCKS`, :func:`rate_table` evaluates the floor, the MPC and, at the rates they
have a model for (:func:`runs_at`), HRL and the distilled student, through a
:class:`~armreflex.app.bench_cells.CellCache` of that rate and interlock sharing the
bench's cache folder, so its cells are cached and pruned like every other. The
fixed-radii column at 25 Hz is the bench's own cell.

Its MPC decision time is the cells' own per-episode latency (this machine, under the
bench's load: an upper bound of an idle machine's; ``benchmarks/bench_decision.py --mpc``
measures it idle), set against each period: a rate the MPC could hold in real time has
its p99 below the period.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from armreflex.app.bench_cells import CellCache
from armreflex.app.paper import LABELS
from armreflex.common.files import models_dir
from armreflex.sim.rates import DEFAULT_DECISION_HZ
from armreflex.sw.controller import SPECS

if TYPE_CHECKING:
    from armreflex.app.bench import Bench

RATE_SCENES = ("dynamic-fast", "goal-blocked", "dynamic")
RATES = (25, 50, 100)
"""Decision rates, Hz."""
INTERLOCKS = ("radii", "ssm")
"""The shipped fixed radii (the images' own) and speed-and-separation monitoring."""
RATE_PLANNERS = ("apf", "hrl", "reflex", "mpc")
"""The floor, the learned planners (the SAC layer, the distilled student), the MPC teacher."""


def runs_at(planner: str, hz: int) -> bool:
    """True when ``planner`` runs at ``hz``: the floor and the MPC at every rate, a learned
    planner at the rates it has a shipped model for (25 Hz, or its ``<stem>_<hz>hz.npz``:
    :meth:`armreflex.sw.controller.PlannerSpec.at_rate`); it refuses any other."""
    spec = SPECS.get(planner)
    if spec is None or spec.prior_only:
        return True
    rated = spec.at_rate(hz)
    return (models_dir() / rated.actor).is_file() and (hz == DEFAULT_DECISION_HZ
                                                       or rated is not spec)


def rate_cache(bench: Bench, hz: int, interlock: str) -> CellCache:
    """The cells of one rate and interlock, in the bench's folder (25 Hz with the radii: the
    bench's own cache). Its blocks count as the bench's own for ``--prune``: the two share
    :attr:`~armreflex.app.bench_cells.CellCache.used`."""
    if hz == 25 and interlock == "radii":
        return bench
    cells = CellCache(bench.episodes, bench.seed, bench.workers, bench.out, fresh=bench.fresh,
                      ray=bench.ray, decision_hz=hz,
                      interlock=None if interlock == "radii" else interlock)
    cells.used = bench.used
    return cells


def _summary(cell: dict[str, Any]) -> dict[str, Any]:
    a = cell["aggregate"]
    rows = cell["per_episode"]
    done = [r["episode_time_s"] for r in rows if r["success"]]
    lat = [r["latency_mean_ms"] for r in rows]
    p99 = [r["latency_p99_ms"] for r in rows]
    return {"n": a["n_episodes"], "success": a["success_rate"],
            "success_ci95": a["success_rate_ci95"],
            "moving": a["collision_moving_rate"], "stopped": a.get("collision_stopped_rate"),
            "time_to_goal_s": float(np.mean(done)) if done else None,
            "stops": int(sum(r.get("interlock_stops", 0) for r in rows)),
            "latency_mean_ms": float(np.mean(lat)) if lat else None,
            "latency_p99_ms": float(np.max(p99)) if p99 else None}


def rate_table(bench: Bench) -> tuple[str, dict[str, Any]]:
    """The section's Markdown and its ``bench.json`` data (module docstring)."""
    data: dict[str, Any] = {}
    for scene in RATE_SCENES:
        for hz in RATES:
            for il in INTERLOCKS:
                cells = rate_cache(bench, hz, il)
                for planner in RATE_PLANNERS:
                    if not runs_at(planner, hz):
                        continue
                    cell = cells.cell(planner, scene, episodes=bench.episodes)
                    data.setdefault(scene, {}).setdefault(planner, {})[f"{hz}/{il}"] = \
                        _summary(cell)
    return "\n".join(rate_markdown(data)), data


def _cell(s: dict[str, Any] | None) -> str:
    if s is None:
        return "—"
    ttg = "—" if s["time_to_goal_s"] is None else f"{s['time_to_goal_s']:.2f} s"
    stopped = "—" if s["stopped"] is None else f"{100 * s['stopped']:.1f}"
    return (f"{100 * s['success']:.1f} / {100 * s['moving']:.1f} / {stopped}; {ttg}; "
            f"{s['stops']} stops")


def rate_markdown(data: dict[str, Any], command: str = "") -> list[str]:
    """The rate table as Markdown lines, from :func:`rate_table`'s data."""
    cols = [f"{hz} Hz, {il}" for hz in RATES for il in INTERLOCKS]
    lines = ["## The loop's rate and the interlock", ""]
    if command:
        lines += [f"Command: `{command}`.", ""]
    lines += ["Each cell: success % / moving-arm collisions % / struck while stopped %; mean "
              "time to the goal over successes; interlock stops summed over the episodes. "
              "`radii` is the shipped fixed-radius interlock, `ssm` speed-and-separation "
              "monitoring (`--interlock ssm`); a learned planner runs only at the rates it has a "
              "model for (HRL at 25 Hz; `reflex` at 25 Hz and at 100 Hz with "
              "its `reflex_100hz.npz`).",
              "", "| scene | planner | n | " + " | ".join(cols) + " |",
              "|---|---|---|" + "---|" * len(cols)]
    for scene, planners in data.items():
        for planner, by in planners.items():
            n = next(iter(by.values()))["n"]
            lines.append(f"| {scene} | {LABELS[planner]} | {n} | " + " | ".join(
                _cell(by.get(f"{hz}/{il}")) for hz in RATES for il in INTERLOCKS) + " |")
    lines += ["", "The MPC's decision time against each period (this machine, under the "
              "bench's load; the mean of the episodes' means and the largest p99):", "",
              "| scene | " + " | ".join(f"{hz} Hz ({1000 / hz:.0f} ms)" for hz in RATES) + " |",
              "|---|" + "---|" * len(RATES)]
    for scene, planners in data.items():
        by = planners.get("mpc", {})
        cells = []
        for hz in RATES:
            s = by.get(f"{hz}/radii")
            if s is None or s["latency_mean_ms"] is None:
                cells.append("—")
                continue
            ok = s["latency_p99_ms"] < 1000 / hz
            cells.append(f"{s['latency_mean_ms']:.1f} ms mean, {s['latency_p99_ms']:.1f} ms "
                         f"p99: {'holds' if ok else '**cannot hold**'} the period")
        lines.append(f"| {scene} | " + " | ".join(cells) + " |")
    return [*lines, ""]
