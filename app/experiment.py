"""What the experiments in ``experiments/`` share: one cell evaluated, summarised, kept.

An experiment evaluates a planner on a scene under some setting (a
:class:`~armreflex.sw.planners.PlannerOptions`, a registered variant, another models
folder) and prints the cell's success and moving-arm collisions in one line:
:func:`summary` is that line's text and :func:`evaluate_cell` the loop body they share.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from armreflex.app.evaluate import evaluate
from armreflex.common.files import write_json


def summary(agg: dict[str, Any]) -> str:
    """``success X %, moving-arm collisions Y % (n = N)`` of an evaluation's aggregate."""
    return (f"success {100 * agg['success_rate']:.1f} %, moving-arm collisions "
            f"{100 * agg['collision_moving_rate']:.1f} % (n = {agg['n_episodes']})")


def evaluate_cell(planner: str, scene: str, label: str, json_path: str | Path | None = None,
                  **kwargs: Any) -> dict[str, Any]:
    """Evaluate ``planner`` on ``scene``, print ``label: summary``, write the JSON if asked.

    Parameters
    ----------
    planner, scene : str
        As :func:`armreflex.app.evaluate.evaluate`.
    label : str
        The printed line's head.
    json_path : str or Path, optional
        Where to write the whole evaluation (per-episode rows included).
    **kwargs
        :func:`~armreflex.app.evaluate.evaluate`'s keyword arguments (``options`` among
        them).

    Returns
    -------
    dict
        The evaluation.
    """
    res = evaluate(planner, scene, **kwargs)
    print(f"{label}: {summary(res['aggregate'])}", flush=True)
    if json_path is not None:
        write_json(json_path, res)
    return res
