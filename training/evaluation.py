"""Seeded evaluation of a trained policy, as its manifest entry and validation record it.

:func:`evaluate_model` is a run's final evaluation (``[eval] episodes`` per
scene from ``[eval] seed``); :func:`validate_policy` the periodic validation
of ``[eval] validate_every``. Episode ``i`` of every scene uses world seed
``seed + i``, so every method sees the same episodes. Metrics come from
:mod:`armreflex.sim.metrics` (the world's episode recorder).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from armreflex.sim.metrics import aggregate
from armreflex.sw.global_plan import plan_with_policy
from armreflex.training.building import make_env

DEFAULT_EVAL_SEED = 100000
"""``[eval] seed`` when a config gives none (training seeds lie far above it)."""


def validate_policy(model: Any, cfg: dict[str, Any]) -> dict[str, float]:
    """Success and collision rate over the ``[eval]`` validation episodes, and their score."""
    ev = cfg["eval"]
    vcfg = {**cfg, "eval": {**ev, "scenes": list(ev.get("validate_scenes", ev.get(
        "scenes", cfg["env"].get("scenes", ["static"]))))}}
    res = evaluate_local(model, vcfg, int(ev["validate_episodes"]),
                         int(ev.get("seed", DEFAULT_EVAL_SEED)))
    sr = float(np.mean([r["success_rate"] for r in res.values()]))
    cr = float(np.mean([r["collision_rate"] for r in res.values()]))
    return {"success_rate": sr, "collision_rate": cr, "score": sr - cr}


def _local_episode(env: Any, model: Any, scene: str, seed: int) -> Any:
    """One deterministic episode of ``model`` on ``scene``; its record."""
    obs, _ = env.reset(seed=seed, options={"scene": scene, "episode_seed": seed})
    done, info, steps, path_m, min_clear = False, {}, 0, 0.0, math.inf
    ee_prev = np.asarray(env.world.ee_pos, dtype=np.float64)
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        obs, _, term, trunc, info = env.step(action)
        done = term or trunc
        steps += 1
        ee = np.asarray(env.world.ee_pos, dtype=np.float64)
        path_m += float(np.linalg.norm(ee - ee_prev))
        ee_prev = ee
        min_clear = min(min_clear, float(info["clearance_m"]))
    return _episode_record(env, info, steps, path_m, min_clear)


def evaluate_local(model: Any, cfg: dict[str, Any], episodes: int, seed: int) -> dict[str, Any]:
    """Seeded evaluation of a local / end-to-end policy, per scene (deterministic actor).

    Episode ``i`` of scene ``s`` uses world seed ``seed + i`` on every scene,
    so every method sees the same episodes. Metrics come from
    ``armreflex.sim.metrics`` (the world's episode recorder) where available.
    """
    env = make_env(cfg, evaluation=True)
    results: dict[str, Any] = {}
    try:
        for scene in env.config.scenes:
            records = [_local_episode(env, model, scene, seed + i) for i in range(episodes)]
            results[scene] = _aggregate(records)
    finally:
        env.close()
    return results


def _episode_record(env: Any, info: dict[str, Any], steps: int, path_m: float,
                    min_clear: float) -> Any:
    """The episode's ``armreflex.sim.metrics.EpisodeMetrics`` (or a plain dict fallback)."""
    metrics = getattr(env.world, "episode_metrics", None)
    if callable(metrics):
        return metrics()
    return {"success": bool(info["is_success"]), "collision": bool(info["collision"]),
            "steps": steps, "path_length_m": path_m,
            "min_clearance_m": min_clear if math.isfinite(min_clear) else None}


def _aggregate(records: list[Any]) -> dict[str, Any]:
    """:func:`armreflex.sim.metrics.aggregate` (non-finite values as None), or the fallback's."""
    if records and not isinstance(records[0], dict):
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in aggregate(records).items()}
    n = len(records)
    succ = [r for r in records if r["success"]]
    out = {
        "n_episodes": n,
        "success_rate": sum(r["success"] for r in records) / n,
        "collision_rate": sum(r["collision"] for r in records) / n,
        "mean_steps": float(np.mean([r["steps"] for r in records])),
        "mean_path_length_m_success": (float(np.mean([r["path_length_m"] for r in succ]))
                                       if succ else None),
    }
    clear = [r["min_clearance_m"] for r in records if r["min_clearance_m"] is not None]
    out["mean_min_clearance_m"] = float(np.mean(clear)) if clear else None
    return out


def _global_episode(env: Any, model: Any, seed: int, res: dict[str, list]) -> None:
    """One global-layer episode, greedy and no-revisit; counts added to ``res``."""
    obs, info = env.reset(seed=seed)
    optimum = max(info["geodesic_cells"], 1.0)
    grid, start, goal, limit = env.grid, env._cell.copy(), env._goal.copy(), env._max_steps
    done, moves, term = False, 0, False
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        obs, _, term, trunc, step_info = env.step(int(action))
        done = term or trunc
        moves += 1
        res["greedy"][2] += bool(step_info["blocked"])
    if term:
        res["greedy"][0] += 1
        res["greedy"][1].append(moves / optimum)
    path = plan_with_policy(model, grid, grid.centre_of(start), grid.centre_of(goal),
                            crop=env.config.crop, max_steps=limit)
    if path and np.array_equal(grid.cell_of(path[-1]), goal):
        res["no_revisit"][0] += 1
        res["no_revisit"][1].append(len(path) / optimum)


def evaluate_global(model: Any, cfg: dict[str, Any], episodes: int, seed: int) -> dict[str, Any]:
    """Seeded evaluation of the global policy on the env's episodes.

    ``greedy``: the env rolled out with the argmax action (refused moves
    count). ``no_revisit``: the same start/goal/map planned with
    :func:`armreflex.sw.global_plan.plan_with_policy` (no-revisit decoding),
    with the same move limit. Both report the success rate (goal cell
    reached) and the moves over the BFS optimum for successes.
    """
    env = make_env(cfg, evaluation=True)
    res: dict[str, list] = {"greedy": [0, [], 0], "no_revisit": [0, [], 0]}
    for i in range(episodes):
        _global_episode(env, model, seed + i, res)
    out = {}
    for name, (succ, ratio, blocked) in res.items():
        out[name] = {"n_episodes": episodes, "success_rate": succ / episodes,
                     "mean_moves_over_optimum": float(np.mean(ratio)) if ratio else None}
        if name == "greedy":
            out[name]["blocked_moves_per_episode"] = blocked / episodes
    return out


def evaluate_model(model: Any, cfg: dict[str, Any],
                   episodes: int | None = None) -> dict[str, Any]:
    """A trained model's seeded evaluation, as its manifest entry records it.

    Parameters
    ----------
    model : stable_baselines3 BaseAlgorithm
    cfg : dict
        The run's config: ``[eval] episodes`` (per scene) and ``seed``;
        :func:`evaluate_global` for a global run, else :func:`evaluate_local`.
    episodes : int, optional
        Episodes per scene instead of the config's (0: no evaluation).

    Returns
    -------
    dict
        ``eval_wall_s``, ``eval_episodes_per_scene``, ``eval_seed`` and
        ``evaluation`` (per scene).
    """
    ev = cfg["eval"]
    n = int(ev.get("episodes", 50) if episodes is None else episodes)
    seed = int(ev.get("seed", DEFAULT_EVAL_SEED))
    t0 = time.monotonic()
    fn = evaluate_global if cfg["run"]["env"] == "global" else evaluate_local
    evaluation = fn(model, cfg, n, seed) if n > 0 else {}
    return {"eval_wall_s": round(time.monotonic() - t0, 1), "eval_episodes_per_scene": n,
            "eval_seed": seed, "evaluation": evaluation}
