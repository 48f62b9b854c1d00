"""``armreflex bench``: the paper's experiments, rerun on our simulator.

Every cell runs ``--episodes`` seeded episodes with seeds ``seed … seed+N−1``,
the same seeds for every method, through :func:`armreflex.app.evaluate.evaluate`
(dynamic PyBullet physics, metrics from :mod:`armreflex.sim.metrics`).
Results go under ``--out`` (default ``reports/``) as ``bench.md``,
``bench.json`` and PNG plots. Each table prints the paper's figure beside ours;
where they differ, the report says so rather than hiding it.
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
from armreflex.common.files import write_atomic, write_json
from armreflex.sim.metrics import aggregate

logger = logging.getLogger(__name__)

# The paper's published figures, for side-by-side reporting only.
PAPER_TABLE1 = {  # static scene: success, path m, collision, energy kJ
    "astar-apf": (0.92, 2.67, 0.08, 1.48),
    "ddpg": (0.85, 2.81, 0.15, 1.62),
    "hrl": (1.00, 2.13, 0.00, 1.12),
}
PAPER_TABLE2 = {"astar-apf": (46.2, 127.0), "ddpg": (28.5, 65.0), "hrl": (11.3, 23.0)}
PAPER_TABLE3 = {  # dynamic scene: success, path m, collision
    "hrl": (0.98, 2.51, 0.01),
    "hrl-nolstm": (0.83, 2.87, 0.17),
    "hrl-fixed": (0.91, 2.73, 0.09),
    "sac-only": (0.76, 3.12, 0.24),
}
PAPER_TABLE4 = {
    "assembly": {"astar-apf": "●●○", "ddpg": "●●○", "hrl": "●●●"},
    "warehouse": {"astar-apf": "●○○", "ddpg": "●●○", "hrl": "●●●"},
    "narrow": {"astar-apf": "○○○", "ddpg": "●○○", "hrl": "●●●"},
}
PAPER_WELDING = {"success": 0.953, "path_m": 3.41, "path_std_m": 0.23, "max_acc": 0.87}

LABELS = {
    "astar-apf": "A*+APF",
    "ddpg": "DDPG (end-to-end)",
    "hrl": "HRL-SAC-PPO",
    "hrl-nolstm": "HRL, no LSTM prediction",
    "hrl-fixed": "HRL, fixed-weight reward",
    "sac-only": "SAC only (single layer)",
    "hrl-nointerlock": "HRL, no interlock",
    "astar-attract": "A* + attraction only",
}
TABLES = ("static", "dynamic", "latency", "ablation", "industrial", "welding", "prediction",
          "apf", "targets")


def rating(success_rate: float, collision_rate: float) -> str:
    """Map measured rates onto the paper's Table-4 marks.

    ●●● fully satisfied: success ≥ 95 % and collisions ≤ 2 %; ●●○ basic:
    success ≥ 80 %; ●○○ partial: success ≥ 50 %; ○○○ otherwise. The paper
    gives no definition; this one is ours.
    """
    if success_rate >= 0.95 and collision_rate <= 0.02:
        return "●●●"
    if success_rate >= 0.80:
        return "●●○"
    if success_rate >= 0.50:
        return "●○○"
    return "○○○"


def _pct(x: float) -> str:
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.1f}%"


def _num(x: float, spec: str = "{:.2f}") -> str:
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else spec.format(x)


class Bench:
    """Runs the cells, caches each (method, scene, backend) result, and writes the report.

    Parameters
    ----------
    episodes, seed, workers : int
        Episodes per cell, first seed, processes.
    out : Path
        Output folder.
    """

    def __init__(self, episodes: int, seed: int, workers: int, out: Path,
                 target_episodes: int = 0, fresh: bool = False) -> None:
        self.episodes, self.seed, self.workers, self.out = episodes, seed, workers, out
        self.target_episodes = max(target_episodes, episodes)
        self.fresh = fresh
        self.cells: dict[str, dict[str, Any]] = {}
        self.sections: list[str] = []
        self.data: dict[str, Any] = {"episodes": episodes, "seed": seed,
                                     "target_episodes": self.target_episodes}

    def cell(self, planner: str, scene: str, backend: str = "fixed",
             episodes: int | None = None) -> dict[str, Any]:
        """Evaluate one cell, or reuse it from this run or the cell cache.

        The cache (``<out>/cells/``) is keyed by planner, scene, backend,
        episodes, seed and the SHA-256 of the code and model files involved,
        so an interrupted bench resumes and a retrained model is re-measured.
        """
        n = episodes or self.episodes
        key = f"{planner}@{scene}/{backend}/{n}/{self.seed}/{_fingerprint(planner)}"
        if key in self.cells:
            return self.cells[key]
        path = self.out / "cells" / (hashlib.sha256(key.encode()).hexdigest()[:20] + ".json")
        if path.is_file() and not self.fresh:
            res = json.loads(path.read_text())
        else:
            res = evaluate(planner, scene, episodes=n, seed=self.seed, backend=backend,
                           workers=self.workers, progress=True)
            res["cell_key"] = key
            write_json(path, res)
        self.cells[key] = res
        return res

    def first(self, planner: str, scene: str, backend: str = "fixed") -> dict[str, Any]:
        """A cell's aggregate over its first ``episodes`` seeds (same seeds as every method)."""
        big = self.cell(planner, scene, backend, self.target_episodes
                        if planner == "hrl" and scene in ("static", "dynamic") else None)
        first = set(range(self.seed, self.seed + self.episodes))
        return aggregate([episode_metrics(e) for e in big["per_episode"] if e["seed"] in first])

    # -- tables ------------------------------------------------------------------

    def table_scene(self, scene: str, methods: tuple[str, ...]) -> None:
        """Table 1 (static) or its dynamic twin: success, path, collisions, energy."""
        rows = [
            f"### {'Table 1 — static scene' if scene == 'static' else 'Dynamic scene'} "
            f"({self.episodes} episodes per method)", "",
            "| method | success | path length (m) | collision rate | energy (J) "
            "| min clearance (m) | paper: success / path / collision / energy |",
            "|---|---|---|---|---|---|---|",
        ]
        out = {}
        for m in methods:
            agg = self.first(m, scene)
            paper = PAPER_TABLE1.get(m) if scene == "static" else None
            ptxt = (f"{_pct(paper[0])} / {paper[1]:.2f} m / {_pct(paper[2])} / {paper[3]:.2f} kJ"
                    if paper else "—")
            rows.append(
                f"| {LABELS[m]} | {_pct(agg['success_rate'])} | "
                f"{_num(agg['path_length_m_mean_success'])} | {_pct(agg['collision_rate'])} | "
                f"{_num(agg['energy_j_mean_success'], '{:.1f}')} | "
                f"{_num(agg['min_clearance_m_mean'], '{:.3f}')} | {ptxt} |"
            )
            out[m] = agg
        rows += ["", "Path length and energy are means over successful episodes. Energy is "
                 "mechanical work Σ|τ·q̇|·dt in joules; the paper's 1.12 kJ cannot be the arm's "
                 "mechanical work for a ~2 m motion (see `armreflex.sim.metrics`).", ""]
        self.sections.append("\n".join(rows))
        self.data[f"table_{scene}"] = out

    def table_latency(self, methods: tuple[str, ...], backends: tuple[str, ...]) -> None:
        """Table 2: decision latency per method and per backend, plus the histogram."""
        rows = [
            f"### Table 2 — decision latency, dynamic scene ({self.episodes} episodes per row, "
            f"{self.target_episodes} for HRL-SAC-PPO)",
            "",
            "Host time of one full decision (prediction, encoding, actor, interlock; A* "
            "replans included for A*+APF), measured with `time.perf_counter` around the "
            "planner call on this machine.", "",
            "| method | backend | mean (ms) | p99 (ms) | peak (ms) | paper mean / peak (ms) |",
            "|---|---|---|---|---|---|",
        ]
        hist: dict[str, list[float]] = {}
        out = {}
        for m in methods:
            for b in backends if m != "astar-apf" else ("—",):
                backend = "fixed" if b == "—" else b
                n = self.target_episodes if m == "hrl" else None
                res = self.cell(m, "dynamic", backend, n)
                agg = res["aggregate"]
                paper = PAPER_TABLE2.get(m)
                ptxt = f"{paper[0]} / {paper[1]:.0f}" if paper and b in ("—", "fixed") else "—"
                rows.append(
                    f"| {LABELS[m]} | {b} | {_num(agg['latency_mean_ms_mean'], '{:.3f}')} | "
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
        rows.append("")
        self.sections.append("\n".join(rows))
        self.data["table_latency"] = out
        _latency_histogram(self.out / "latency_hist.png", hist)

    def table_ablation(self) -> None:
        """Table 3: full system vs no LSTM, fixed weights, SAC only (dynamic scene)."""
        rows = [
            f"### Table 3 — ablation, dynamic scene ({self.episodes} episodes per row)", "",
            "| variant | success | path length (m) | collision rate | paper: success / path / "
            "collision |", "|---|---|---|---|---|",
        ]
        out = {}
        for m in ("hrl", "hrl-nolstm", "hrl-fixed", "sac-only", "hrl-nointerlock"):
            agg = self.first(m, "dynamic")
            p = PAPER_TABLE3.get(m, (float("nan"), float("nan"), float("nan")))
            rows.append(
                f"| {LABELS[m]} | {_pct(agg['success_rate'])} | "
                f"{_num(agg['path_length_m_mean_success'])} | {_pct(agg['collision_rate'])} | "
                + (f"{_pct(p[0])} / {p[1]:.2f} m / {_pct(p[2])} |" if m in PAPER_TABLE3
                   else "— (our interlock; not in the paper) |")
            )
            out[m] = agg
        rows.append("")
        self.sections.append("\n".join(rows))
        self.data["table_ablation"] = out

    def apf(self) -> None:
        """Safe distance with and without the potential field's repulsion (dynamic scene)."""
        with_rep = self.first("astar-apf", "dynamic")
        without = self.first("astar-attract", "dynamic")
        gain = with_rep["min_clearance_m_mean"] / without["min_clearance_m_mean"] - 1.0
        rows = [
            f"### Safe distance from the APF term (dynamic scene, {self.episodes} episodes)", "",
            "| tracker | success | collision rate | mean min clearance (m) | mean clearance (m) |",
            "|---|---|---|---|---|",
        ]
        for name, agg in (("A* + attraction only", without), ("A* + APF (repulsion)", with_rep)):
            rows.append(f"| {name} | {_pct(agg['success_rate'])} | "
                        f"{_pct(agg['collision_rate'])} | "
                        f"{_num(agg['min_clearance_m_mean'], '{:.3f}')} | "
                        f"{_num(agg['mean_clearance_m_mean'], '{:.3f}')} |")
        rows += ["", f"The repulsion term raises the mean minimum clearance by {100 * gain:+.0f} % "
                 "(paper: +35 % from the potential-field reward correction of its SAC layer). "
                 "This is measured on the tracker that computes the term (the same "
                 "`apf_step` the SAC layer sees as `dq_hint`); a SAC layer retrained without "
                 "eq. 8 was not part of this run.", ""]
        self.sections.append("\n".join(rows))
        self.data["apf"] = {"with_repulsion": with_rep, "attraction_only": without,
                            "min_clearance_gain": gain}

    def targets(self) -> None:
        """The project's targets, over ``target_episodes`` seeded episodes (fixed vs float)."""
        rows = [
            f"### Targets ({self.target_episodes} episodes per row)", "",
            "| scene | backend | success | collision rate | target |", "|---|---|---|---|---|",
        ]
        out: dict[str, Any] = {}
        goals = {"dynamic": "≥ 95 % success (issue 4), ≥ 98 % (issue 5), ≤ 1–2 % collisions",
                 "static": "≥ 99 % success, 0 collisions"}
        for scene in ("dynamic", "static"):
            for backend in ("fixed", "float"):
                agg = self.cell("hrl", scene, backend, self.target_episodes)["aggregate"]
                rows.append(f"| {scene} | {backend} | {_pct(agg['success_rate'])} | "
                            f"{_pct(agg['collision_rate'])} | {goals[scene]} |")
                out[f"{scene}/{backend}"] = {k: agg[k] for k in ("success_rate",
                                                                 "collision_rate")}
            diff = out[f"{scene}/fixed"]["success_rate"] - out[f"{scene}/float"]["success_rate"]
            out[f"{scene}/fixed_minus_float_pp"] = 100 * diff
        rows += ["", "Fixed point vs float (target: within 1 percentage point): "
                 + ", ".join(f"{s} {out[f'{s}/fixed_minus_float_pp']:+.1f} pp"
                             for s in ("dynamic", "static")), ""]
        self.sections.append("\n".join(rows))
        self.data["targets"] = out

    def table_industrial(self, methods: tuple[str, ...]) -> None:
        """Table 4: the three industrial scenes, with the paper's marks beside ours."""
        rows = [
            f"### Table 4 — industrial scenes ({self.episodes} episodes per cell)", "",
            "Each cell: success / collision rate, then our mark ("
            + " ".join(rating.__doc__.split("\n\n")[1].split()) + ") and the paper's.", "",
            "| scene | " + " | ".join(LABELS[m] for m in methods) + " |",
            "|---|" + "---|" * len(methods),
        ]
        out: dict[str, Any] = {}
        for scene in ("assembly", "warehouse", "narrow"):
            cells = []
            for m in methods:
                agg = self.first(m, scene)
                mark = rating(agg["success_rate"], agg["collision_rate"])
                cells.append(f"{_pct(agg['success_rate'])} / {_pct(agg['collision_rate'])} "
                             f"{mark} (paper {PAPER_TABLE4[scene][m]})")
                out.setdefault(scene, {})[m] = {"aggregate": agg, "mark": mark}
            rows.append(f"| {scene} | " + " | ".join(cells) + " |")
        rows.append("")
        self.sections.append("\n".join(rows))
        self.data["table_industrial"] = out

    def welding(self) -> None:
        """The welding cell: success, path length ± std, max joint acceleration, heat map."""
        res = self.cell("hrl", "welding")
        agg = res["aggregate"]
        ok = [e for e in res["per_episode"] if e["success"]]
        path_std = float(np.std([e["path_length_m"] for e in ok])) if ok else float("nan")
        rows = [
            f"### Welding cell ({self.episodes} episodes, HRL-SAC-PPO)", "",
            "| | ours | paper (real UR5) |", "|---|---|---|",
            f"| success | {_pct(agg['success_rate'])} | {_pct(PAPER_WELDING['success'])} |",
            f"| collision rate | {_pct(agg['collision_rate'])} | — |",
            f"| path length (m) | {_num(agg['path_length_m_mean_success'])} ± "
            f"{_num(path_std)} | {PAPER_WELDING['path_m']} ± {PAPER_WELDING['path_std_m']} |",
            f"| max joint acceleration (rad/s²) | "
            f"{_num(agg['max_joint_acc_radps2_mean'])} | {PAPER_WELDING['max_acc']} |",
            "", "Joint acceleration is the largest decision-to-decision change of joint "
            "velocity over 40 ms (`armreflex.sim.metrics`); a step-wise Δq controller shows "
            "tens of rad/s² by that definition, so the paper's 0.87 rad/s² is not comparable "
            "without its filter, which it does not describe.", "",
            "![welding heat map](welding_heatmap.png)", "",
        ]
        self.sections.append("\n".join(rows))
        self.data["welding"] = {"aggregate": agg, "path_length_m_std_success": path_std}
        _welding_heatmap(self.out / "welding_heatmap.png", self.seed, min(self.episodes, 10))

    def prediction(self) -> None:
        """LSTM vs constant-velocity prediction error on held-out trajectories."""
        from armreflex.sw.predictor import LSTMPredictor
        from armreflex.training.lstm import evaluate_heldout, load_config

        res = evaluate_heldout(LSTMPredictor.load(), load_config().data)
        rows = [
            "### Obstacle prediction (0.5 s horizon, held-out trajectories)", "",
            "| motion model | ADE LSTM (m) | ADE CV (m) | FDE LSTM (m) | FDE CV (m) "
            "| rel. error LSTM | rel. error CV |", "|---|---|---|---|---|---|---|",
        ]
        for kind, r in res.items():
            lstm, cv = r["lstm"], r["cv"]
            rows.append(f"| {kind} | {lstm['ade_m']:.4f} | {cv['ade_m']:.4f} | "
                        f"{lstm['fde_m']:.4f} | {cv['fde_m']:.4f} | "
                        f"{lstm['rel_error_pct']:.1f}% | {cv['rel_error_pct']:.1f}% |")
        rows += ["", "Relative error: 100·ΣFDE / Σ(true distance travelled over the horizon), "
                 "our reading of the paper's 4.2 % (its motion is not specified). "
                 "`reports/prediction.md` splits out the straight-line windows, where "
                 "constant velocity is exact.", ""]
        self.sections.append("\n".join(rows))
        self.data["prediction"] = res

    # -- plots and output --------------------------------------------------------------

    def trajectories(self, seed: int) -> None:
        """3-D trajectories of HRL and DDPG on the same dynamic-scene episode."""
        from armreflex.sim.render import plot_trajectory_png
        from armreflex.sim.scene import load_scene
        from armreflex.sim.world import World, WorldConfig
        from armreflex.sw.episode import make_planner, run_episode

        scene = load_scene("dynamic")
        world = World(WorldConfig())
        try:
            for m in ("hrl", "ddpg"):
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
            "![HRL](trajectory_hrl.png) ![DDPG](trajectory_ddpg.png)\n")

    def write(self, wall_s: float) -> None:
        """Write bench.md and bench.json atomically."""
        head = [
            "# armreflex bench: the paper's experiments on our simulator", "",
            f"{self.episodes} seeded episodes per cell, seeds {self.seed}…"
            f"{self.seed + self.episodes - 1}, the same for every method; dynamic PyBullet "
            f"physics at 200 Hz, decisions every 40 ms. Wall time {wall_s / 60:.1f} min.", "",
            f"Rerun: `armreflex bench --episodes {self.episodes} --target-episodes "
            f"{self.target_episodes} --seed {self.seed} --workers {self.workers}`", "",
        ]
        md = "\n".join(head + self.sections) + "\n"
        self.out.mkdir(parents=True, exist_ok=True)
        write_atomic(self.out / "bench.md", md)
        self.data["wall_time_s"] = round(wall_s, 1)
        write_json(self.out / "bench.json", self.data)


def _fingerprint(planner: str) -> str:
    """SHA-256 over the source of the packages and the model files a planner uses."""
    h = hashlib.sha256()
    root = Path(__file__).resolve().parent.parent
    files = sorted((root / "sim").rglob("*.toml"))
    for package in ("common", "hw_model", "sim", "sw"):
        files += sorted((root / package).rglob("*.py"))
    learned = not planner.startswith("astar-")
    for f in files:
        h.update(f.read_bytes())
    if learned:
        from armreflex.common.files import models_dir
        from armreflex.sw.controller import GLOBAL_POLICY, SPECS

        spec = SPECS[planner]
        for name in (spec.actor, spec.image, GLOBAL_POLICY, "lstm.pt"):
            f = models_dir() / name
            h.update(f.read_bytes() if f.is_file() else b"missing")
    return h.hexdigest()[:16]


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
        v = v[np.isfinite(v)]
        if v.size:
            ax.hist(v, bins=30, alpha=0.5, label=name)
    ax.set_xlabel("mean decision latency per episode (ms)")
    ax.set_ylabel("episodes")
    ax.set_xscale("log")
    ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _welding_heatmap(path: Path, seed: int, episodes: int) -> None:
    from armreflex.sim.render import plot_heatmap_png
    from armreflex.sim.scene import load_scene
    from armreflex.sim.world import World, WorldConfig
    from armreflex.sw.episode import make_planner, run_episode

    scene = load_scene("welding")
    world = World(WorldConfig())
    planner = make_planner("hrl", "fixed")
    pts = []
    try:
        for s in range(seed, seed + episodes):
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
    bench = Bench(args.episodes, args.seed, args.workers, Path(args.out),
                  target_episodes=args.target_episodes, fresh=args.fresh)
    t0 = time.perf_counter()
    if "static" in only:
        bench.table_scene("static", ("astar-apf", "ddpg", "hrl"))
    if "dynamic" in only:
        bench.table_scene("dynamic", ("astar-apf", "ddpg", "hrl"))
        bench.trajectories(args.seed)
    if "latency" in only:
        bench.table_latency(("astar-apf", "ddpg", "hrl"), ("fixed", "float"))
    if "ablation" in only:
        bench.table_ablation()
    if "industrial" in only:
        bench.table_industrial(("astar-apf", "ddpg", "hrl"))
    if "welding" in only:
        bench.welding()
    if "prediction" in only:
        bench.prediction()
    if "apf" in only:
        bench.apf()
    if "targets" in only:
        bench.targets()
    bench.write(time.perf_counter() - t0)
    print(f"wrote {bench.out / 'bench.md'} and {bench.out / 'bench.json'}")
    return 0
