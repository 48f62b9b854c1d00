"""The APF step also repelling from the predicted closest approach: an experiment.

The shipped prior repels from the obstacles' current positions only, so the obstacle
predictor reaches the learned actor's observation (``pred_rel``) and nothing the floor
does. (Version 1 of the observation shifted the current closest points by the predicted
0.5 s displacement: the normal flipped whenever the predicted position lay beyond the arm,
and the hint follower's collisions doubled; ``armreflex.sw.observation``.) This tries the
geometric form instead: for each moving obstacle, the predicted position over the horizon
(+0.1 … +0.5 s) and the arm sphere that come closest; when that closest approach is nearer
than the obstacle is now, the APF step gets one more Khatib row at it (at the arm sphere's
point facing the predicted centre, pushing away from that centre, at the predicted surface
distance floored at ``MIN_DISTANCE_M``), so the arm is pushed off the obstacle's path
before the obstacle arrives. The rows are added in
the observer (:class:`PredictiveRows`, the planner option
:attr:`armreflex.sw.planners.PlannerOptions.apf_rows`), so the floor (``apf``) and the
actor's ``dq_hint`` both get them; the interlock is unchanged. ``apf-cv`` is the floor with
the constant-velocity predictor in place of the LSTM (a variant this script registers,
:func:`armreflex.sw.planners.register_spec`): the LSTM earns its place in the prior if
``apf`` beats it.

The result: on the bench's seeds the floor loses 7 and 8 points with it, its dodges ending
on the table; inside it the LSTM beats constant velocity on goal-blocked. With ``--level``
(no downward push) goal-blocked's collisions fall to 2.5 % and dynamic-fast loses 10.5
points. Not adopted. Compare the rows with the bench's ``apf@SCENE`` cells
(``armreflex report paired``).

    .venv/bin/python experiments/predictive_apf.py --planners apf apf-cv \
        --scenes dynamic-fast goal-blocked --episodes 200 --seed 1000 --workers 2 \
        --json-dir reports/learning/predictive_apf
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from armreflex.app.experiment import evaluate_cell
from armreflex.sw.controller import SPECS
from armreflex.sw.planners import PlannerOptions, register_spec

MIN_DISTANCE_M = 0.05
"""The predicted rows' distance floor, m (chosen on validation seeds; 0.01, the APF step's own
clamp, let a predicted overlap give the field its peak, a full-size step of every joint)."""


def closest_approach_rows(
    future: np.ndarray, state: Any, min_distance_m: float = MIN_DISTANCE_M,
    interior_only: bool = True, level: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """APF rows at each moving obstacle's predicted closest approach to the arm.

    Parameters
    ----------
    future : ndarray (M, H, 3)
        Predicted centres of the M moving obstacles over the horizon, m.
    state : WorldState
        The decision's snapshot (arm spheres, obstacle radii, clearances, dynamic mask).
    min_distance_m : float
        Floor of a row's distance, m.
    interior_only : bool
        Keep only approaches closest before the horizon's last step: the obstacle passes
        the arm within the horizon, and the normal at its closest approach is across its
        path (the sideways dodge). At the last step the obstacle is still coming, the
        normal lies along its path, and the arm is pushed to run ahead of it.
    level : bool
        Drop the rows' downward component (a row pushing straight down is dropped): the
        table's own field, 0.1 m deep, does not stop a dodge downward.

    Returns
    -------
    arm_points, obstacle_points : ndarray (K, 3)
        One row per obstacle whose predicted closest approach (surface distance, arm
        spheres against the obstacle sphere) is nearer than its clearance now; K ≤ M. The
        normal ``arm − obstacle`` points from the predicted centre to the arm sphere's, and
        its length is the predicted surface distance (at least ``min_distance_m``).
    """
    dyn = np.asarray(state.dynamic_mask, dtype=bool)
    fut = np.asarray(future, dtype=np.float64).reshape(int(dyn.sum()), -1, 3)
    if not len(fut):
        return np.zeros((0, 3)), np.zeros((0, 3))
    centres = np.asarray(state.spheres_m, dtype=np.float64)
    r_arm = np.asarray(state.sphere_radii_m, dtype=np.float64)
    r_obs = np.asarray(state.obstacle_radii, dtype=np.float64)[dyn]
    gap = fut[:, :, None, :] - centres[None, None, :, :]  # (M, H, S, 3)
    centre_d = np.sqrt(np.add.reduce(gap * gap, axis=3))
    surface = centre_d - r_arm[None, None, :] - r_obs[:, None, None]
    m = len(fut)
    flat = np.argmin(surface.reshape(m, -1), axis=1)
    k, s = np.unravel_index(flat, surface.shape[1:])
    rows = np.arange(m)
    keep = surface[rows, k, s] < np.asarray(state.clearance_m, dtype=np.float64)[dyn]
    if interior_only:
        keep &= k < fut.shape[1] - 1
    rows, k, s = rows[keep], k[keep], s[keep]
    u = gap[rows, k, s] / np.maximum(centre_d[rows, k, s], 1e-9)[:, None]
    arm = centres[s] + r_arm[s][:, None] * u
    dist = np.maximum(surface[rows, k, s], min_distance_m)
    if level:  # u points at the obstacle, the push along −u: it loses its downward part
        u[:, 2] = np.minimum(u[:, 2], 0.0)
        size = np.sqrt(np.add.reduce(u * u, axis=1))
        up = size > 1e-6
        arm, u, dist = arm[up], u[up] / size[up, None], dist[up]
    # the obstacle point on the arm's side of the predicted centre, even when the predicted
    # spheres overlap (a predicted surface point would then lie behind the arm's, and flip
    # the normal)
    return arm, arm + dist[:, None] * u


@dataclass(frozen=True)
class PredictiveRows:
    """The observer's extra APF rows at the predicted closest approaches (an ``APFRows`` hook).

    Attributes
    ----------
    min_distance_m, interior_only, level
        As :func:`closest_approach_rows`.
    """

    min_distance_m: float = MIN_DISTANCE_M
    interior_only: bool = True
    level: bool = False

    def __call__(self, state: Any, future: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The rows of one decision: ``state`` its snapshot, ``future`` the predicted centres."""
        return closest_approach_rows(future, state, self.min_distance_m, self.interior_only,
                                     self.level)


CV_FLOOR = "apf-cv"
"""The floor with the constant-velocity predictor: registered by :func:`register_cv_floor`."""


def register_cv_floor() -> None:
    """Register :data:`CV_FLOOR` (before any worker process is forked)."""
    register_spec(CV_FLOOR, dataclasses.replace(SPECS["apf"], predictor="cv"), replace=True)


def main(argv: list[str] | None = None) -> int:
    """Evaluate each planner on each scene with the predictive APF rows."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--planners", nargs="+", default=["apf", "apf-cv"],
                   help="apf (the floor, LSTM), apf-cv (constant velocity) or any learned "
                        "planner with a predictor (default apf apf-cv)")
    p.add_argument("--scenes", nargs="+", default=["dynamic-fast", "goal-blocked"])
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument("--backend", choices=("fixed", "float"), default="fixed")
    p.add_argument("--min-distance", type=float, default=MIN_DISTANCE_M,
                   help=f"the predicted rows' distance floor, m (default {MIN_DISTANCE_M})")
    p.add_argument("--all-approaches", action="store_true",
                   help="also repel from approaches closest at the horizon's last step")
    p.add_argument("--level", action="store_true",
                   help="drop the predicted rows' downward push (the table)")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--json-dir", default=None,
                   help="write each cell's eval JSON here (<planner>_predictive_<scene>.json)")
    args = p.parse_args(argv)
    if args.episodes < 1:
        print(f"error: --episodes {args.episodes}: must be at least 1", file=sys.stderr)
        return 2
    if not args.min_distance > 0.0:
        print(f"error: --min-distance {args.min_distance}: must be positive", file=sys.stderr)
        return 2
    known = {*SPECS, CV_FLOOR}
    for name in args.planners:
        if name not in known:
            print(f"error: --planners {name!r}: expected one of {sorted(known)}", file=sys.stderr)
            return 2
    register_cv_floor()
    options = PlannerOptions(apf_rows=PredictiveRows(args.min_distance, not args.all_approaches,
                                                     args.level))
    try:
        for scene in args.scenes:
            for planner in args.planners:
                out = (Path(args.json_dir) / f"{planner}_predictive_{scene}.json"
                       if args.json_dir else None)
                evaluate_cell(planner, scene, f"{scene} {planner} {args.backend}, "
                              "predictive APF", out, episodes=args.episodes,
                              seed=args.seed, backend=args.backend, workers=args.workers,
                              progress=False, options=options)
    except (ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
