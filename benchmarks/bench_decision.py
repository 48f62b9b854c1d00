"""Host decision latency of the HRL controller: breakdown, targets, ratio to a baseline commit.

One "full host decision" is what :meth:`armreflex.sw.controller.HRLController.act`
does every 40 ms: the waypoint advance, the world snapshot (flange pose, arm
spheres, clearance), LSTM prediction of every moving obstacle, the fuzzy
weights, the APF prior, the observation encoding, the actor and the interlock
(through the watchdog). The global layer's periodic map check is timed
separately. The breakdown is

* **prediction**: the obstacle tracker (history resampling and the LSTM);
* **perception + encoding**: the world snapshot (flange pose, kinematics,
  clearance) and the rest of ``observer.observe`` (fuzzy weights, APF prior,
  encoding, interlock input);
* **actor + interlock**: the watchdog-guarded backend call;
* **other**: the rest of ``act`` (waypoint advance, bookkeeping; before the
  snapshot it also packed the interlock input here).

The same seeded dynamic-scene episodes run in this tree and, in a subprocess
of the same run, in a git worktree of the baseline commit (default
``90b6381``, the commit before the per-decision snapshot), so the ratio
compares like with like on the same machine load. The watchdog deadline is
raised to 10 s so that no hold changes an episode between the two trees, and
the garbage collector's heap is frozen (``gc.freeze``) after set-up in both.
Usage::

    python benchmarks/bench_decision.py [--episodes 10] [--seed 0] [--backends fixed float]
                                        [--baseline 90b6381 | --no-baseline] [--torch-lstm]
                                        [--json out.json]

``--torch-lstm`` adds a row of this tree with the LSTM's torch engine (the
numpy engine is the default), to show that engine's share in the same run.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PAPER_MS = (11.3, 23.0)  # the paper's HRL-SAC-PPO mean and peak decision delay
TARGET_MS = (0.5, 1.0)  # issue 8: mean and p99 of the fixed backend on this 2-core CPU
PACKAGES = ("sim", "sw", "hw_model", "rtl", "training", "app", "common", "models")
REPO = Path(__file__).resolve().parents[1]


def _use_tree(tree: Path) -> None:
    """Import ``armreflex.*`` from ``tree`` instead of the installed (editable) checkout.

    Builds a folder ``armreflex/<pkg>`` of symlinks to the tree's package folders,
    puts it first on ``sys.path`` and drops setuptools' editable finder, which
    would otherwise map ``armreflex.*`` to the checkout.
    """
    shim = Path(tempfile.mkdtemp(prefix="armreflex-tree-"))
    (shim / "armreflex").mkdir()
    for pkg in PACKAGES:
        if (tree / pkg).is_dir():
            (shim / "armreflex" / pkg).symlink_to(tree / pkg)
    sys.meta_path[:] = [f for f in sys.meta_path if "editable" not in repr(f).lower()]
    sys.path[:] = [p for p in sys.path if "__editable__" not in p]
    sys.path.insert(0, str(shim))


def measure(backend: str, episodes: int, seed: int, lstm_engine: str | None = None
            ) -> dict[str, float]:
    """Per-decision host latency (ms) and its breakdown, shipped HRL planner, one backend.

    ``lstm_engine`` (``"numpy"`` or ``"torch"``) picks the LSTM predictor's
    engine in trees that have one (``None``: the tree's default).
    """
    import numpy as np
    import torch
    from armreflex.sim.scene import load_scene
    from armreflex.sim.world import World, WorldConfig
    from armreflex.sw.controller import HRLController

    try:
        from armreflex.sw.episode import run_episode
    except ImportError:  # trees before the application layer
        from armreflex.sw.evaluate import run_episode

    torch.set_num_threads(1)
    ctl = HRLController.shipped("hrl", backend, deadline_s=10.0)
    names = ("act", "global", "observe", "snapshot", "prediction", "backend")
    wall: dict[str, list[float]] = {k: [] for k in names}
    cpu: dict[str, list[float]] = {k: [] for k in names}

    def timed(name: str, fn):
        def wrapper(*args, **kwargs):
            t0, c0 = time.perf_counter(), time.thread_time()
            out = fn(*args, **kwargs)
            wall[name].append(time.perf_counter() - t0)
            cpu[name].append(time.thread_time() - c0)
            return out
        return wrapper

    tracker = ctl.observer._tracker
    if lstm_engine is not None and hasattr(getattr(tracker, "predictor", None), "engine"):
        tracker.predictor.engine = lstm_engine
    if tracker is not None:
        for meth in ("update", "predicted_displacement"):
            setattr(tracker, meth, timed("prediction", getattr(tracker, meth)))
    ctl.observer.observe = timed("observe", ctl.observer.observe)
    ctl.watchdog.decide = timed("backend", ctl.watchdog.decide)
    layer = getattr(ctl, "global_layer", None)  # older trees: the controller's own method
    if layer is not None:
        layer.check = timed("global", layer.check)
    else:
        ctl._global_check = timed("global", ctl._global_check)
    ctl.act = timed("act", ctl.act)
    scene = load_scene("dynamic")
    world = World(WorldConfig())
    # what a real-time host loop does after set-up: move everything loaded so far
    # (torch, the models) out of the collector's reach. Without it the first full
    # collection lands in one decision (about 130 ms CPU here, in either tree).
    gc.collect()
    gc.freeze()
    if hasattr(world, "snapshot"):  # built by act() before the observer reads it
        world.snapshot = timed("snapshot", world.snapshot)
    try:
        for k in range(episodes):
            run_episode(world, ctl, scene, seed + k)
    finally:
        world.close()
        ctl.close()
        gc.unfreeze()
    out: dict[str, float] = {}
    for clock, t in (("", wall), ("cpu_", cpu)):
        # one decision: act() without the global layer's periodic check
        lat = 1e3 * (np.asarray(t["act"]) - np.asarray(t["global"]))
        n = lat.size
        per = {k: 1e3 * sum(v) / n for k, v in t.items()}  # component means per decision
        out.update({
            f"{clock}mean_ms": float(lat.mean()),
            f"{clock}p99_ms": float(np.percentile(lat, 99)),
            f"{clock}max_ms": float(lat.max()),
            f"{clock}prediction_ms": per["prediction"],
            f"{clock}perception_encoding_ms": per["observe"] + per["snapshot"]
            - per["prediction"],
            f"{clock}actor_interlock_ms": per["backend"],
            f"{clock}other_ms": float(lat.mean()) - per["observe"] - per["snapshot"]
            - per["backend"],
        })
    out["decisions"] = len(wall["act"])
    plans = layer.latency_s if layer is not None else ctl.global_latency_s
    out["global_plan_mean_ms"] = float(1e3 * np.mean(plans))
    return out


def _baseline_tree(commit: str) -> Path:
    """A read-only git worktree of ``commit`` under the temp folder (created once)."""
    tree = Path(tempfile.gettempdir()) / f"armreflex-base-{commit}"
    if not (tree / "sw").is_dir():
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", str(tree), commit],
                       check=True, capture_output=True)
    return tree


def _measure_baseline(commit: str, backend: str, episodes: int, seed: int) -> dict[str, float]:
    tree = _baseline_tree(commit)
    with tempfile.NamedTemporaryFile(suffix=".json") as out:
        cmd = [sys.executable, str(Path(__file__).resolve()), "--tree", str(tree),
               "--backends", backend, "--episodes", str(episodes), "--seed", str(seed),
               "--no-baseline", "--json", out.name]
        # old trees find models/ relative to the working directory
        subprocess.run(cmd, check=True, cwd=tree, env={**os.environ, "PYTHONWARNINGS": "ignore"},
                       stdout=subprocess.DEVNULL)
        return json.loads(Path(out.name).read_text())["results"][backend]


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the table (and JSON with ``--json``)."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--backends", nargs="+", default=["fixed"])
    p.add_argument("--torch-lstm", action="store_true",
                   help="also run this tree with the LSTM's torch engine (fixed backend)")
    p.add_argument("--baseline", default="90b6381", help="commit to compare against")
    p.add_argument("--no-baseline", action="store_true", help="skip the baseline run")
    p.add_argument("--tree", default=None, help=argparse.SUPPRESS)  # internal: import from here
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    if args.episodes < 1:
        print("error: --episodes must be at least 1", file=sys.stderr)
        return 2
    if args.tree:
        _use_tree(Path(args.tree))
    res = {b: measure(b, args.episodes, args.seed) for b in args.backends}
    if args.torch_lstm and not args.tree:
        res["fixed, torch LSTM"] = measure("fixed", args.episodes, args.seed, "torch")
    base = {}
    if not args.no_baseline and not args.tree:
        base = {b: _measure_baseline(args.baseline, b, args.episodes, args.seed)
                for b in args.backends}
    if args.json:
        Path(args.json).write_text(json.dumps(
            {"episodes": args.episodes, "seed": args.seed, "results": res,
             "baseline": {"commit": args.baseline, "results": base}}, indent=2))
    if args.tree:
        return 0
    print(f"host decision latency, HRL on the dynamic scene, {args.episodes} episodes, "
          f"seeds {args.seed}..{args.seed + args.episodes - 1}, 1 torch thread, ms per decision")
    keys = ("mean_ms", "p99_ms", "max_ms", "prediction_ms", "perception_encoding_ms",
            "actor_interlock_ms", "other_ms")
    heads = ("mean", "p99", "max", "predict", "percept+enc", "actor+ilk", "other")
    for clock, title in (("", "wall clock (perf_counter)"),
                         ("cpu_", "CPU time of the thread (thread_time: robust to machine load)")):
        print(f"-- {title}")
        print(f"{'run':<32}{'decisions':>10}" + "".join(f"{h:>12}" for h in heads))
        rows = [(f"{b} (this tree)", r) for b, r in res.items()]
        rows += [(f"{b} ({args.baseline})", r) for b, r in base.items()]
        for name, r in rows:
            print(f"{name:<32}{r['decisions']:>10d}"
                  + "".join(f"{r[clock + c]:>12.3f}" for c in keys))
        for b in base:
            print(f"{b + ' ratio new/base':<32}{'':>10}" + "".join(
                f"{res[b][clock + c] / base[b][clock + c]:>12.2f}"
                if base[b][clock + c] > 0 else f"{'-':>12}" for c in keys))
    fixed = res.get("fixed")
    if fixed:
        for clock in ("", "cpu_"):
            m, p99 = fixed[clock + "mean_ms"], fixed[clock + "p99_ms"]
            ok = m <= TARGET_MS[0] and p99 <= TARGET_MS[1]
            print(f"target (fixed backend, {clock or 'wall_'}clock): mean <= {TARGET_MS[0]} ms, "
                  f"p99 <= {TARGET_MS[1]} ms: {'met' if ok else 'NOT met'} "
                  f"({m:.3f} / {p99:.3f} ms)")
        print(f"paper: {PAPER_MS[0]} ms mean, {PAPER_MS[1]} ms peak")
    return 0


if __name__ == "__main__":
    sys.exit(main())
