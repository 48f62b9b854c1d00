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
``16e28ee``, the commit before issue 34's fast host decision; issue 8's
figures were against ``90b6381``, the commit before the per-decision
snapshot), so the ratio compares like with like on the same machine load. The watchdog deadline is
raised to 10 s so that no hold changes an episode between the two trees, and
the garbage collector's heap is frozen (``gc.freeze``) after set-up in both.
Usage::

    python benchmarks/bench_decision.py [--episodes 10] [--seed 0] [--backends fixed float]
                                        [--rates 25 100]
                                        [--baseline 16e28ee | --baseline-tree DIR | --no-baseline]
                                        [--tree DIR] [--torch-lstm] [--json out.json]

``--tree DIR`` measures the package in ``DIR`` (a copy of the repository) instead of
the installed checkout, and ``--baseline-tree DIR`` compares against one instead of a
commit's worktree: a change not yet committed against the tree before it, in one run.

``--rates`` gives the decision rates (Hz) of the breakdown, 25 and 100 by default:
at each, the world decides every ``1 / rate`` s with the joint-step bound scaled
(2.5 rad/s top joint speed) and the sensor at the decision rate, in both trees
(a tree before the decision-rate setting gets ``WorldConfig(decision_period_s,
max_dq_rad, sensor=SensorConfig(rate_hz))`` by hand). The shipped actor was
trained at 25 Hz; at another rate it is built through the controller's
constructor (``from_spec`` refuses it there), so the rows time the same host
decision in a faster loop, not a model trained for it, and the episodes of the
two trees differ at 100 Hz (the older one keeps the 25 Hz observer).

``--torch-lstm`` adds a row of this tree with the LSTM's torch engine (the
numpy engine is the default), to show that engine's share in the same run.

``--mpc`` adds the sampling MPC (:mod:`armreflex.sw.mpc`, issue 32): per scene
(``--mpc-scenes``, default dynamic-fast and cluttered, the latter with its
static shapes), ``mpc`` and the floor (``apf``) run the same seeds in the same
process, one after the other, and the table gives the MPC's mean and p99 per
decision, its breakdown (prediction, sampling, forward kinematics, the
roll-outs' feedback law, costs, and the rest: snapshot, observer, interlock,
watchdog) and the ratio to the floor's decision time. The breakdown is thread
CPU time (the MPC's own timer), so it does not depend on what else runs; the
mean and p99 are given on both clocks. numpy's BLAS is held to one thread
(``OPENBLAS_NUM_THREADS=1``, set before numpy loads), as torch is: one core.
``--mpc-only`` skips the HRL rows and the baseline::

    python benchmarks/bench_decision.py --mpc-only --mpc-episodes 5 --seed 1000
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
TARGET_MS = (0.5, 1.0)  # issues 8, 34: mean and p99 of the fixed backend on this 2-core CPU
BASELINE_COMMIT = "16e28eec34a1ee91e2a37a852e4aa9cfc4686daa"  # before issue 34's host decision
DEFAULT_RATE_HZ = 25  # the decision rate every shipped model was trained at
TOP_JOINT_SPEED_RPS = 2.5  # the joint-step bound per second (0.1 rad per 40 ms)
PHYSICS_HZ = 200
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


def _world_config(period_s: float):
    """The world's settings at decision period ``period_s`` (module docstring, ``--rates``)."""
    import dataclasses

    from armreflex.sim.world import WorldConfig

    if period_s == 1.0 / DEFAULT_RATE_HZ:
        return WorldConfig()
    if "max_dq_rad" in {f.name for f in dataclasses.fields(WorldConfig)}:
        # trees before the decision-rate setting: the bound and the sensor by hand
        from armreflex.sim.sensor import SensorConfig

        return WorldConfig(decision_period_s=period_s, max_dq_rad=TOP_JOINT_SPEED_RPS * period_s,
                           sensor=SensorConfig(rate_hz=1.0 / period_s))
    return WorldConfig(decision_period_s=period_s)


def _hrl_controller(backend: str, period_s: float):
    """The shipped HRL planner, built for ``period_s`` where the tree has that setting."""
    import inspect

    from armreflex.sw.controller import SPECS, HRLController

    ctl = HRLController.shipped("hrl", backend, deadline_s=10.0)
    if period_s == 1.0 / DEFAULT_RATE_HZ or \
            "decision_period_s" not in inspect.signature(HRLController).parameters:
        return ctl
    from armreflex.common.files import models_dir
    from armreflex.sw.policy_io import MLPPolicy

    # the actor was trained at 25 Hz: the constructor (not from_spec) builds it at this rate
    actor = MLPPolicy.load(models_dir() / SPECS["hrl"].actor)
    ctl.close()
    return HRLController(SPECS["hrl"], actor, ctl.image, backend, deadline_s=10.0,
                         decision_period_s=period_s)


def _rate_hz(text: str) -> int:
    """A ``--rates`` value: a whole number of physics steps per decision (25, 40, 50, 100)."""
    try:
        hz = int(text)
    except ValueError:
        hz = 0
    if hz <= 0 or PHYSICS_HZ % hz:
        raise argparse.ArgumentTypeError(f"{text!r} Hz is not a whole number of {PHYSICS_HZ} Hz "
                                         "physics steps per decision")
    return hz


def _rate_key(backend: str, rate_hz: int) -> str:
    """The results key of a backend at a decision rate (the default rate: the backend)."""
    return backend if rate_hz == DEFAULT_RATE_HZ else f"{backend} @{rate_hz} Hz"


def measure(backend: str, episodes: int, seed: int, lstm_engine: str | None = None,
            rate_hz: int = 25) -> dict[str, float]:
    """Per-decision host latency (ms) and its breakdown, shipped HRL planner, one backend.

    ``lstm_engine`` (``"numpy"`` or ``"torch"``) picks the LSTM predictor's
    engine in trees that have one (``None``: the tree's default). ``rate_hz``:
    the decision rate (module docstring, ``--rates``).
    """
    import numpy as np
    import torch
    from armreflex.sim.scene import load_scene
    from armreflex.sim.world import World

    try:
        from armreflex.sw.episode import run_episode
    except ImportError:  # trees before the application layer
        from armreflex.sw.evaluate import run_episode

    torch.set_num_threads(1)
    ctl = _hrl_controller(backend, 1.0 / rate_hz)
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
    world = World(_world_config(1.0 / rate_hz))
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
    out = _summary(wall, cpu)
    plans = layer.latency_s if layer is not None else ctl.global_latency_s
    out["global_plan_mean_ms"] = float(1e3 * np.mean(plans))
    return out


def _summary(wall: dict[str, list[float]], cpu: dict[str, list[float]]) -> dict[str, float]:
    """Mean, p99, max and the breakdown (ms per decision) of :func:`measure`'s timings."""
    import numpy as np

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
    return out


MPC_TARGET_MS = (10.0, 40.0)  # issue 32: the MPC's mean and p99 per decision, one core
MPC_PARTS = ("prediction", "sampling", "fk", "policy", "costs")


def _decision_times(planner, world, scene, seeds) -> tuple[list[float], list[float]]:
    """Wall and thread-CPU seconds of each ``act`` minus its global-layer check."""
    from armreflex.sw.episode import run_episode

    wall: dict[str, list[float]] = {"act": [], "global": []}
    cpu: dict[str, list[float]] = {"act": [], "global": []}

    def timed(name: str, fn):
        def wrapper(*args, **kwargs):
            t0, c0 = time.perf_counter(), time.thread_time()
            out = fn(*args, **kwargs)
            wall[name].append(time.perf_counter() - t0)
            cpu[name].append(time.thread_time() - c0)
            return out
        return wrapper

    planner.global_layer.check = timed("global", planner.global_layer.check)
    planner.act = timed("act", planner.act)
    gc.collect()
    gc.freeze()
    try:
        for s in seeds:
            run_episode(world, planner, scene, s)
    finally:
        gc.unfreeze()
    return ([a - g for a, g in zip(wall["act"], wall["global"], strict=True)],
            [a - g for a, g in zip(cpu["act"], cpu["global"], strict=True)])


def measure_mpc(scene_name: str, episodes: int, seed: int) -> dict[str, float]:
    """The MPC's decision time and breakdown, and the floor's on the same seeds (ms)."""
    import numpy as np
    import torch
    from armreflex.sim.scene import load_scene
    from armreflex.sim.world import World, WorldConfig
    from armreflex.sw.controller import HRLController
    from armreflex.sw.mpc import make_mpc_planner

    torch.set_num_threads(1)
    scene = load_scene(scene_name)
    seeds = range(seed, seed + episodes)
    out: dict[str, float] = {}
    world = World(WorldConfig())
    try:
        mpc = make_mpc_planner("mpc")
        wall, cpu = _decision_times(mpc, world, scene, seeds)
        floor = HRLController.shipped("apf", "fixed", deadline_s=10.0)
        floor_wall, floor_cpu = _decision_times(floor, world, scene, seeds)
    finally:
        world.close()
    hist = mpc.optimizer.timer.history
    for clock, t, ft in (("", wall, floor_wall), ("cpu_", cpu, floor_cpu)):
        lat, flat = 1e3 * np.asarray(t), 1e3 * np.asarray(ft)
        out.update({f"{clock}mean_ms": float(lat.mean()),
                    f"{clock}p99_ms": float(np.percentile(lat, 99)),
                    f"{clock}floor_mean_ms": float(flat.mean()),
                    f"{clock}ratio": float(lat.mean() / flat.mean())})
    n = len(cpu)
    parts = {k: 1e3 * sum(hist[k]) / n for k in MPC_PARTS}  # over every decision
    out.update({f"{k}_ms": v for k, v in parts.items()})
    out["rest_ms"] = out["cpu_mean_ms"] - sum(parts.values())
    out["decisions"] = n
    out["floor_decisions"] = len(floor_cpu)
    return out


def torch_step_compare(samples: int = 64, reps: int = 500) -> dict[str, float]:
    """One roll-out step's kinematics in numpy (the MPC's) and the same in torch, ms (CPU).

    Why :mod:`armreflex.sw.mpc` is numpy and not pytorch-mppi: the same batched DH
    chain and Jacobians of K configurations, and the damped pseudo-inverse, timed in
    one process on one thread.
    """
    import numpy as np
    import torch
    from armreflex.sw import mpc_body

    torch.set_num_threads(1)
    q = np.random.default_rng(0).uniform(-3.0, 3.0, (samples, 6))
    coef = torch.from_numpy(mpc_body._COEF)

    def fk_torch(qt: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        n = qt.shape[0]
        feats = torch.stack([torch.ones_like(qt.T), torch.cos(qt.T), torch.sin(qt.T)], dim=-1)
        A = torch.matmul(feats, coef).reshape(6, n, 4, 4)
        T = [torch.eye(4, dtype=qt.dtype).expand(n, 4, 4), A[0]]
        for i in range(1, 6):
            T.append(T[-1] @ A[i])
        frames = torch.stack(T)
        pe, z = frames[6, :, :3, 3], frames[:6, :, :3, 2]
        return frames, torch.linalg.cross(z, pe - frames[:6, :, :3, 3], dim=-1).permute(1, 2, 0)

    def pinv_torch(J: torch.Tensor, step: torch.Tensor) -> torch.Tensor:
        Jt = J.transpose(1, 2)
        M = J @ Jt + 0.05**2 * torch.eye(3, dtype=J.dtype)
        return (Jt @ torch.linalg.solve(M, step[..., None]))[..., 0]

    def cpu_ms(fn) -> float:
        fn()
        t0 = time.thread_time()
        for _ in range(reps):
            fn()
        return 1e3 * (time.thread_time() - t0) / reps

    qt, step = torch.from_numpy(q), np.full((samples, 3), 0.01)
    k = mpc_body.fk_batch(q)
    with torch.inference_mode():
        jt = fk_torch(qt)[1]
        out = {"fk_torch_ms": cpu_ms(lambda: fk_torch(qt)),
               "pinv_torch_ms": cpu_ms(lambda: pinv_torch(jt, torch.from_numpy(step)))}
    out["fk_numpy_ms"] = cpu_ms(lambda: mpc_body.fk_batch(q))
    out["pinv_numpy_ms"] = cpu_ms(lambda: mpc_body.damped_pinv_step(k.jacobian, step, 0.05))
    return out


def _print_mpc(rows: dict[str, dict[str, float]], episodes: int, seed: int) -> None:
    print(f"sampling MPC (mpc) against the floor (apf), {episodes} episodes per scene, seeds "
          f"{seed}..{seed + episodes - 1}, one thread, ms per decision")
    heads = ("mean", "p99", "cpu mean", "cpu p99", "floor cpu", "ratio cpu", "predict",
             "sampling", "fk", "policy", "costs", "rest")
    keys = ("mean_ms", "p99_ms", "cpu_mean_ms", "cpu_p99_ms", "cpu_floor_mean_ms", "cpu_ratio",
            "prediction_ms", "sampling_ms", "fk_ms", "policy_ms", "costs_ms", "rest_ms")
    print(f"{'scene':<14}{'decisions':>10}" + "".join(f"{h:>11}" for h in heads))
    for scene, r in rows.items():
        print(f"{scene:<14}{r['decisions']:>10d}" + "".join(f"{r[k]:>11.2f}" for k in keys))
    for scene, r in rows.items():
        for clock in ("", "cpu_"):
            m, p99 = r[clock + "mean_ms"], r[clock + "p99_ms"]
            ok = m <= MPC_TARGET_MS[0] and p99 <= MPC_TARGET_MS[1]
            print(f"target ({scene}, {clock or 'wall_'}clock): mean <= {MPC_TARGET_MS[0]} ms, "
                  f"p99 <= {MPC_TARGET_MS[1]} ms: {'met' if ok else 'NOT met'} "
                  f"({m:.2f} / {p99:.2f} ms)")


def _baseline_tree(commit: str) -> Path:
    """A read-only git worktree of ``commit`` under the temp folder (created once)."""
    tree = Path(tempfile.gettempdir()) / f"armreflex-base-{commit}"
    if not (tree / "sw").is_dir():
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", str(tree), commit],
                       check=True, capture_output=True)
    return tree


def _measure_baseline(tree: Path, backend: str, episodes: int, seed: int,
                      rate_hz: int = 25) -> dict[str, float]:
    """:func:`measure` in a subprocess that imports ``armreflex`` from ``tree``."""
    with tempfile.NamedTemporaryFile(suffix=".json") as out:
        cmd = [sys.executable, str(Path(__file__).resolve()), "--tree", str(tree), "--child",
               "--backends", backend, "--episodes", str(episodes), "--seed", str(seed),
               "--rates", str(rate_hz), "--no-baseline", "--json", out.name]
        # old trees find models/ relative to the working directory
        subprocess.run(cmd, check=True, cwd=tree, env={**os.environ, "PYTHONWARNINGS": "ignore"},
                       stdout=subprocess.DEVNULL)
        return json.loads(Path(out.name).read_text())["results"][_rate_key(backend, rate_hz)]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--backends", nargs="+", default=["fixed"])
    p.add_argument("--torch-lstm", action="store_true",
                   help="also run this tree with the LSTM's torch engine (fixed backend)")
    p.add_argument("--rates", nargs="+", type=_rate_hz, default=[25, 100],
                   help="decision rates of the breakdown, Hz")
    p.add_argument("--baseline", default=BASELINE_COMMIT, help="commit to compare against")
    p.add_argument("--no-baseline", action="store_true", help="skip the baseline run")
    p.add_argument("--baseline-tree", default=None,
                   help="compare against the package in this folder (a copy of the repository, "
                        "e.g. before an uncommitted change) instead of --baseline's commit")
    p.add_argument("--tree", default=None,
                   help="measure the package in this folder instead of the installed checkout")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)  # internal: JSON only
    p.add_argument("--json", default=None)
    p.add_argument("--mpc", action="store_true", help="add the sampling MPC's rows")
    p.add_argument("--mpc-only", action="store_true", help="only the MPC's rows")
    p.add_argument("--mpc-scenes", nargs="+", default=["dynamic-fast", "cluttered"])
    p.add_argument("--mpc-episodes", type=int, default=5)
    return p


def _run_mpc(args: argparse.Namespace) -> dict[str, dict[str, float]]:
    """The MPC's rows (``--mpc``), printed; the JSON too with ``--mpc-only``."""
    mpc_rows = {sc: measure_mpc(sc, args.mpc_episodes, args.seed) for sc in args.mpc_scenes}
    _print_mpc(mpc_rows, args.mpc_episodes, args.seed)
    step = torch_step_compare()
    mpc_rows["one roll-out step, K=64"] = step
    print(f"one roll-out step, K = 64, CPU ms: forward kinematics + Jacobians numpy "
          f"{step['fk_numpy_ms']:.3f}, torch {step['fk_torch_ms']:.3f}; damped "
          f"pseudo-inverse numpy {step['pinv_numpy_ms']:.3f}, "
          f"torch {step['pinv_torch_ms']:.3f}")
    if args.mpc_only and args.json:
        Path(args.json).write_text(json.dumps(
            {"episodes": args.mpc_episodes, "seed": args.seed, "mpc": mpc_rows}, indent=2))
    return mpc_rows


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the table (and JSON with ``--json``)."""
    args = _parser().parse_args(argv)
    if args.episodes < 1:
        print("error: --episodes must be at least 1", file=sys.stderr)
        return 2
    if args.tree:
        _use_tree(Path(args.tree).resolve())
    mpc_rows: dict[str, dict[str, float]] = {}
    if args.mpc or args.mpc_only:
        if args.mpc_episodes < 1:
            print("error: --mpc-episodes must be at least 1", file=sys.stderr)
            return 2
        mpc_rows = _run_mpc(args)
        if args.mpc_only:
            return 0
    res = {_rate_key(b, hz): measure(b, args.episodes, args.seed, rate_hz=hz)
           for hz in args.rates for b in args.backends}
    if args.torch_lstm and not args.child:
        res["fixed, torch LSTM"] = measure("fixed", args.episodes, args.seed, "torch")
    base = {}
    base_name = args.baseline[:9]
    if not args.no_baseline and not args.child:
        if args.baseline_tree:
            base_tree = Path(args.baseline_tree).resolve()
            base_name = base_tree.name[:24]
        else:
            base_tree = _baseline_tree(args.baseline)
        base = {_rate_key(b, hz): _measure_baseline(base_tree, b, args.episodes, args.seed, hz)
                for hz in args.rates for b in args.backends}
    if args.json:
        Path(args.json).write_text(json.dumps(
            {"episodes": args.episodes, "seed": args.seed, "results": res,
             "baseline": {"commit": args.baseline, "tree": args.baseline_tree, "results": base},
             "mpc": mpc_rows}, indent=2))
    if args.child:
        return 0
    _print_table(args, res, base, base_name)
    _print_targets(res, args.rates)
    return 0


def _print_table(args: argparse.Namespace, res: dict[str, dict[str, float]],
                 base: dict[str, dict[str, float]], base_name: str) -> None:
    """The breakdown of this tree and the baseline, and their ratio, on both clocks."""
    print(f"host decision latency, HRL on the dynamic scene, {args.episodes} episodes, "
          f"seeds {args.seed}..{args.seed + args.episodes - 1}, 1 torch thread, ms per decision "
          f"(load average {os.getloadavg()[0]:.2f} at the end)")
    keys = ("mean_ms", "p99_ms", "max_ms", "prediction_ms", "perception_encoding_ms",
            "actor_interlock_ms", "other_ms")
    heads = ("mean", "p99", "max", "predict", "percept+enc", "actor+ilk", "other")
    for clock, title in (("", "wall clock (perf_counter)"),
                         ("cpu_", "CPU time of the thread (thread_time: robust to machine load)")):
        print(f"-- {title}")
        print(f"{'run':<32}{'decisions':>10}" + "".join(f"{h:>12}" for h in heads))
        rows = [(f"{b} (this tree)", r) for b, r in res.items()]
        rows += [(f"{b} ({base_name})", r) for b, r in base.items()]
        for name, r in rows:
            print(f"{name:<32}{r['decisions']:>10d}"
                  + "".join(f"{r[clock + c]:>12.3f}" for c in keys))
        for b in base:
            print(f"{b + ' ratio new/base':<32}{'':>10}" + "".join(
                f"{res[b][clock + c] / base[b][clock + c]:>12.2f}"
                if base[b][clock + c] > 0 else f"{'-':>12}" for c in keys))


def _print_targets(res: dict[str, dict[str, float]], rates: list[int]) -> None:
    """The fixed backend's rows against the target, at each rate, on both clocks."""
    fixed_rows = [(k, res[k]) for k in (_rate_key("fixed", hz) for hz in rates) if k in res]
    for key, fixed in fixed_rows:
        for clock in ("", "cpu_"):
            m, p99 = fixed[clock + "mean_ms"], fixed[clock + "p99_ms"]
            ok = m <= TARGET_MS[0] and p99 <= TARGET_MS[1]
            print(f"target ({key}, {clock or 'wall_'}clock): mean <= {TARGET_MS[0]} ms, "
                  f"p99 <= {TARGET_MS[1]} ms: {'met' if ok else 'NOT met'} "
                  f"({m:.3f} / {p99:.3f} ms)")
    if fixed_rows:
        print(f"paper: {PAPER_MS[0]} ms mean, {PAPER_MS[1]} ms peak")


if __name__ == "__main__":
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one core: before numpy loads
    sys.exit(main())
