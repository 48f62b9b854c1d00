"""Seeded closed-loop evaluation of any planner on any scene, over many episodes.

Episode ``i`` of an evaluation with seed ``K`` uses seed ``K + i``, for every
planner, so methods are compared on the same starts, goals and obstacle
motions. Each episode runs through :func:`armreflex.sw.episode.run_episode`;
metrics come from :mod:`armreflex.sim.metrics` only.

With several workers, the worker processes ignore SIGINT: a Ctrl-C reaches
the parent, which stops every worker before re-raising
:class:`KeyboardInterrupt` (the CLI turns it into exit status 130).

The decision rate is one setting of the loop (:mod:`armreflex.sim.rates`): the one asked
for (``decision_hz``), else the scene's ``[world] decision_hz``, else 25 Hz
(:func:`loop_decision_hz`). The world, the planner (through
:attr:`~armreflex.sw.planners.PlannerOptions.decision_period_s`) and, unless set apart,
the sensor run at it.
"""

from __future__ import annotations

import contextlib
import gc
import logging
import math
import os
import signal
import sys
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

from armreflex.common.files import MODELS_ENV
from armreflex.hw_model.interlock import INTERLOCK_CHOICES
from armreflex.sim.metrics import EpisodeMetrics, aggregate
from armreflex.sim.rates import (
    DEFAULT_DECISION_HZ,
    REFERENCE_PERIOD_S,
    check_decision_hz,
    decision_hz_of,
    decision_period_s,
)
from armreflex.sim.scene import Scene, load, load_scene
from armreflex.sim.sensor import SensorConfig
from armreflex.sim.world import World, WorldConfig
from armreflex.sw.episode import make_planner, run_episode
from armreflex.sw.planners import PlannerOptions
from tqdm import tqdm

logger = logging.getLogger(__name__)

METRIC_FIELDS = tuple(f.name for f in fields(EpisodeMetrics))
"""The per-episode row's metric columns; the rest are its seed and the planner's counters."""

RAY_CHUNK = 5
"""Consecutive seeds per Ray task: small enough to balance, large enough to amortise start-up."""
LOCAL_CHUNK = 5
"""Seeds per world and planner built by a local run (a worker's, or the serial loop's)."""


@contextlib.contextmanager
def models_override(folder: str | os.PathLike) -> Iterator[None]:
    """Make ``folder`` the models folder (``$ARMREFLEX_MODELS``) inside the block.

    :func:`armreflex.common.files.models_dir` reads it in this process and in
    every worker process started inside the block; the variable is restored after.
    """
    before = os.environ.get(MODELS_ENV)
    os.environ[MODELS_ENV] = str(Path(folder).resolve())
    try:
        yield
    finally:
        if before is None:
            os.environ.pop(MODELS_ENV, None)
        else:
            os.environ[MODELS_ENV] = before


def episode_metrics(row: dict[str, Any]) -> EpisodeMetrics:
    """An :class:`EpisodeMetrics` from one ``per_episode`` row (which also holds its seed)."""
    return EpisodeMetrics(**{k: row[k] for k in METRIC_FIELDS})


def loop_decision_hz(decision_hz: int | None, scene: Scene,
                     options: PlannerOptions | None = None) -> int:
    """The loop's decision rate, Hz: ``decision_hz``, else a period set in ``options``,
    else the scene's ``[world] decision_hz``, else :data:`~armreflex.sim.rates.DEFAULT_DECISION_HZ`.

    Raises
    ------
    RateError
        A rate the tools do not support (:func:`armreflex.sim.rates.check_decision_hz`).
    """
    if decision_hz is not None:
        return check_decision_hz(decision_hz, "decision_hz")
    if options is not None and options.decision_period_s != REFERENCE_PERIOD_S:
        return check_decision_hz(round(decision_hz_of(options.decision_period_s), 6),
                                 "PlannerOptions.decision_period_s")
    return scene.decision_hz or DEFAULT_DECISION_HZ


def loop_options(options: PlannerOptions | None, decision_hz: int, interlock: str | None = None,
                 scene: Scene | None = None) -> PlannerOptions:
    """``options`` (default: the deployed planner's) at the loop's decision rate and interlock.

    ``interlock`` (``--interlock``; None: the options' own, by default the image's)
    and the scene's ``[interlock] min_closing_speed_mps`` (when above the options')
    are the loop's interlock settings.

    Raises
    ------
    ValueError
        An ``interlock`` not in :data:`~armreflex.hw_model.interlock.INTERLOCK_CHOICES`.
    """
    period = decision_period_s(decision_hz)
    options = options if options is not None else PlannerOptions()
    changes: dict[str, Any] = {}
    if options.decision_period_s != period:
        changes["decision_period_s"] = period
    if interlock is not None and interlock != options.interlock:
        changes["interlock"] = interlock
    floor = scene.min_closing_speed_mps if scene is not None else 0.0
    if floor > options.min_closing_speed_mps:
        changes["min_closing_speed_mps"] = floor
    choice = changes.get("interlock", options.interlock)
    if choice not in INTERLOCK_CHOICES:
        raise ValueError(f"interlock {choice!r}: choose one of {', '.join(INTERLOCK_CHOICES)}")
    return replace(options, **changes) if changes else options


def _ignore_sigint() -> None:
    """Worker initialiser: leave Ctrl-C to the parent, which stops the workers."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """Cancel queued chunks and terminate the running workers at once.

    ``shutdown(cancel_futures=True)`` alone lets running chunks finish (minutes);
    the executor has no public way to end its processes, hence ``_processes``,
    read before ``shutdown`` drops it.
    """
    procs = list((getattr(pool, "_processes", None) or {}).values())
    for proc in procs:
        proc.terminate()
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        proc.join(timeout=5)


def _run_chunk(planner_name: str, backend: str, scene_src: Scene | str,
               seeds: Sequence[int], realtime: bool = False,
               sensor: SensorConfig | None = None,
               options: PlannerOptions | None = None) -> list[dict]:
    import torch

    torch.set_num_threads(1)
    scene = load(scene_src)
    period = (options or PlannerOptions()).decision_period_s
    world = World(WorldConfig(decision_period_s=period, sensor=sensor))
    planner = make_planner(planner_name, backend, realtime=realtime, options=options)
    gc.collect()
    gc.freeze()  # keep a full collection of the loaded models out of a decision
    out = []
    try:
        for s in seeds:
            result = run_episode(world, planner, scene, int(s))
            out.append({"seed": int(s), **asdict(result.metrics), **result.stats})
    finally:
        world.close()
    return out


def evaluate(planner: str, scene: str, *, episodes: int, seed: int, backend: str = "float",
             workers: int = 1, progress: bool = True, ray_address: str | None = None,
             realtime: bool = False, sensor: SensorConfig | None = None,
             options: PlannerOptions | None = None, decision_hz: int | None = None,
             interlock: str | None = None) -> dict[str, Any]:
    """Evaluate one planner on one scene over seeded episodes.

    Parameters
    ----------
    planner : str
        Planner name, see :func:`make_planner`.
    scene : str
        Scene name or TOML path.
    episodes : int
        Number of episodes (seeds ``seed … seed + episodes − 1``).
    seed : int
        First episode seed.
    backend : str
        Accelerator backend for learned planners.
    workers : int
        Processes (never more than ``episodes``); episodes are dealt out in
        small seed chunks.
    progress : bool
        Show a progress bar (on stderr).
    ray_address : str, optional
        Run the episodes as Ray tasks instead of local processes: ``"local"``
        for a private Ray instance, else a cluster address
        (:mod:`armreflex.common.distributed`). The scene travels with each task.
    realtime : bool
        Hold decisions that miss their wall-clock deadline, as on a robot.
        Off (default), late decisions are counted in each row
        (``late_decisions``) but never held, so the rows do not depend on the
        machine's load.
    sensor : SensorConfig, optional
        The obstacle sensor planners see through (rate, noise, dropout;
        default: a noiseless sensor at the decision rate).
    options : PlannerOptions, optional
        The planner's settings beyond its name (:class:`armreflex.sw.planners.PlannerOptions`;
        default: the deployed planner's). They travel to the worker processes, so their
        hooks must be picklable.
    decision_hz : int, optional
        The loop's decision rate, Hz (default: :func:`loop_decision_hz`: the scene's,
        else 25). A learned planner refuses a rate it was not trained at.
    interlock : {"image", "radii", "ssm"}, optional
        The interlock the planner's image runs under (``--interlock``; default: the
        options', by default the image's own), with the scene's closing-speed floor
        (:func:`loop_options`).

    Returns
    -------
    dict
        ``aggregate`` metrics, the ``episodes`` list and run metadata.

    Raises
    ------
    ValueError
        ``episodes`` or ``workers`` below 1, an invalid scene or a planner
        that cannot be built (before any episode runs).
    KeyboardInterrupt
        On SIGINT, after the worker processes are stopped.
    """
    workers = _check_counts(episodes, workers)
    src = load_scene(scene)  # validate before forking workers
    hz = loop_decision_hz(decision_hz, src, options)
    options = loop_options(options, hz, interlock, src)
    _probe(planner, backend, options)
    job = _Job(planner, backend, src, realtime, sensor, options)
    t0 = time.perf_counter()
    results = _run(job, list(range(seed, seed + episodes)), workers, ray_address, progress)
    engine = "ray" if ray_address is not None else f"local x{workers}"
    return _summary(job, episodes, seed, engine, hz, time.perf_counter() - t0, results)


def _run(job: _Job, seeds: list[int], workers: int, ray_address: str | None,
         progress: bool) -> list[dict]:
    """Every seed's row, in seed order: on Ray, in this process, or in worker processes."""
    bar = tqdm(total=len(seeds), desc=f"{job.planner}@{job.scene.name}", disable=not progress,
               unit="ep", file=sys.stderr)
    try:
        if ray_address is not None:
            results = _run_ray(job, seeds, workers, ray_address, bar)
        elif workers <= 1:
            results = _run_serial(job, seeds, bar)
        else:
            results = _run_pool(job, seeds, workers, bar)
    finally:
        bar.close()
    results.sort(key=lambda m: m["seed"])  # workers finish out of order
    return results


def _check_counts(episodes: int, workers: int) -> int:
    """The workers to use (never more than ``episodes``); ``ValueError`` below 1."""
    if episodes < 1 or workers < 1:
        raise ValueError(
            f"evaluate: need episodes >= 1 and workers >= 1, got {episodes}, {workers}"
        )
    if workers > episodes:
        logger.info("%d workers for %d episodes: using %d", workers, episodes, episodes)
    return min(workers, episodes)


def _probe(planner: str, backend: str, options: PlannerOptions) -> None:
    """Build the planner once before any episode: missing models or a refused rate fail fast."""
    probe = make_planner(planner, backend, options=options)
    close = getattr(probe, "close", None)
    if close is not None:
        close()


def _summary(job: _Job, episodes: int, seed: int, engine: str, hz: int, wall_s: float,
             results: list[dict]) -> dict[str, Any]:
    """:func:`evaluate`'s result: the run's metadata, its aggregate and its rows."""
    return {
        "planner": job.planner, "scene": job.scene.name, "backend": job.backend,
        "episodes": episodes, "seed": seed, "engine": engine, "realtime": job.realtime,
        "decision_hz": hz, "interlock": job.options.interlock,
        "sensor": asdict(WorldConfig(decision_period_s=job.options.decision_period_s,
                                     sensor=job.sensor).sensor_config),
        "wall_time_s": round(wall_s, 2),
        "aggregate": aggregate([episode_metrics(m) for m in results]),
        "per_episode": results,
    }


@dataclass(frozen=True)
class _Job:
    """What every chunk of one evaluation shares (the arguments of :func:`_run_chunk`)."""

    planner: str
    backend: str
    scene: Scene
    realtime: bool
    sensor: SensorConfig | None
    options: PlannerOptions


def _run_ray(job: _Job, seeds: list[int], workers: int, address: str, bar: Any) -> list[dict]:
    """The seeds as Ray tasks of :data:`RAY_CHUNK` seeds; the scene travels with each."""
    # deferred: Ray (optional) is imported only for a Ray run
    from armreflex.common.distributed import ray_map

    chunks = [seeds[j : j + RAY_CHUNK] for j in range(0, len(seeds), RAY_CHUNK)]
    argsets = [(job.planner, job.backend, job.scene, c, job.realtime, job.sensor, job.options)
               for c in chunks]
    results: list[dict] = []
    for part in ray_map(_run_chunk, argsets, address, num_cpus=workers if workers > 1 else None,
                        on_result=lambda part: bar.update(len(part))):
        results.extend(part)
    return results


def _run_serial(job: _Job, seeds: list[int], bar: Any) -> list[dict]:
    """The seeds in this process, one world and planner per chunk, as in a worker."""
    results: list[dict] = []
    for j in range(0, len(seeds), LOCAL_CHUNK):
        part = _run_chunk(job.planner, job.backend, job.scene.source, seeds[j : j + LOCAL_CHUNK],
                          job.realtime, job.sensor, job.options)
        results.extend(part)
        bar.update(len(part))
    return results


def _run_pool(job: _Job, seeds: list[int], workers: int, bar: Any) -> list[dict]:
    """The seeds dealt out to ``workers`` processes in chunks of :data:`LOCAL_CHUNK`."""
    chunks = [seeds[i::workers] for i in range(workers) if seeds[i::workers]]
    # many small chunks keep the bar moving and the workers balanced
    small = [c[j : j + LOCAL_CHUNK] for c in chunks for j in range(0, len(c), LOCAL_CHUNK)]
    pool = ProcessPoolExecutor(max_workers=workers, initializer=_ignore_sigint)
    results: list[dict] = []
    try:
        futures = [pool.submit(_run_chunk, job.planner, job.backend, job.scene.source, c,
                               job.realtime, job.sensor, job.options)
                   for c in small]
        for fut in futures:
            part = fut.result()
            results.extend(part)
            bar.update(len(part))
    except BaseException:
        _stop_workers(pool)
        raise
    pool.shutdown()
    return results


_TABLE_COLUMNS = (
    ("success_rate", "success", "{:.1%}"),
    ("collision_rate", "collision", "{:.1%}"),
    ("path_length_m_mean", "path m", "{:.2f}"),
    ("energy_j_mean", "energy J", "{:.1f}"),
    ("min_clearance_m_mean", "min clr m", "{:.3f}"),
    ("max_joint_acc_radps2_mean", "max acc rad/s²", "{:.2f}"),
    ("latency_mean_ms_mean", "lat ms", "{:.3f}"),
    ("latency_p99_ms_mean", "p99 ms", "{:.3f}"),
    ("episode_time_s_mean", "time s", "{:.2f}"),
)


def _fmt(value: Any, spec: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "—"
    return spec.format(value)


def format_table(summaries: dict[str, dict[str, Any]], title: str = "") -> str:
    """Render aggregate metrics of one or more runs as a Markdown table."""
    header = ["method", "n", *(c[1] for c in _TABLE_COLUMNS)]
    rows = [f"**{title}**", ""] if title else []
    rows += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for name, summary in summaries.items():
        agg = summary["aggregate"]
        cells = [name, str(summary["episodes"])]
        cells += [_fmt(agg.get(key), spec) for key, _, spec in _TABLE_COLUMNS]
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows)
