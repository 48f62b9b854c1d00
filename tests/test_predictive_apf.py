"""experiments/predictive_apf.py: APF rows at the predicted closest approach, an experiment."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from test_experiments import load_experiment


@pytest.fixture
def pa():
    return load_experiment("predictive_apf")


def _state(clearance: list[float]) -> SimpleNamespace:
    """One arm sphere (r 0.1 m) at the origin, two moving obstacles (r 0.05 m) and a box."""
    return SimpleNamespace(
        spheres_m=np.zeros((1, 3)), sphere_radii_m=np.array([0.1]),
        obstacle_radii=np.array([0.05, 0.05, 0.3]),
        dynamic_mask=np.array([True, True, False]), clearance_m=np.array(clearance))


def test_a_passing_obstacle_gets_one_row_across_its_path(pa):
    t = np.arange(1, 6)[:, None]
    passing = np.hstack([-0.6 + 0.2 * t, np.full((5, 1), 0.3), np.zeros((5, 1))])  # x = 0 at k 2
    receding = np.hstack([np.full((5, 1), 0.5 + 0.1 * t), np.zeros((5, 2))])
    st = _state([0.55, 0.35, 1.0])
    arm, obst = pa.closest_approach_rows(np.stack([passing, receding]), st)
    assert arm.shape == obst.shape == (1, 3)  # the receding one is nearest now: no row
    np.testing.assert_allclose(arm[0], [0.0, 0.1, 0.0], atol=1e-12)
    away = arm[0] - obst[0]
    np.testing.assert_allclose(away / np.linalg.norm(away), [0.0, -1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(away), 0.3 - 0.15, atol=1e-12)


def test_an_approach_still_closing_at_the_horizon_is_kept_only_on_request(pa):
    z = 1.2 - 0.1 * np.arange(1, 6)[:, None]
    coming = np.hstack([np.full((5, 1), 0.1), np.zeros((5, 1)), z])
    fut = np.stack([coming, coming + 5.0])
    st = _state([1.0, 1.0, 1.0])  # the second one stays beyond its clearance now
    assert len(pa.closest_approach_rows(fut, st)[0]) == 0
    arm, obst = pa.closest_approach_rows(fut, st, interior_only=False)
    assert len(arm) == 1 and arm[0][2] > 0.0 and (arm - obst)[0][2] < 0.0  # along its path


def test_a_predicted_overlap_keeps_the_normal_and_the_distance_floor(pa):
    through = np.tile([0.08, 0.0, 0.0], (5, 1))
    through[0] = [0.3, 0.0, 0.0]
    through[4] = [0.3, 0.0, 0.0]
    fut = np.stack([through, through + 5.0])
    arm, obst = pa.closest_approach_rows(fut, _state([0.2, 9.0, 1.0]), min_distance_m=0.05)
    away = arm[0] - obst[0]
    np.testing.assert_allclose(away, [-0.05, 0.0, 0.0], atol=1e-12)  # away from it, 5 cm


def test_level_rows_never_push_down(pa):
    t = np.arange(1, 6)[:, None]
    above = np.hstack([-0.6 + 0.2 * t, np.zeros((5, 1)), np.full((5, 1), 0.25)])  # overhead
    beside = np.hstack([-0.6 + 0.2 * t, np.full((5, 1), 0.2), np.full((5, 1), 0.2)])
    st = _state([0.55, 0.55, 1.0])
    arm, obst = pa.closest_approach_rows(np.stack([above, beside]), st)
    assert len(arm) == 2 and np.all((arm - obst)[:, 2] < 0.0)  # both push down
    arm, obst = pa.closest_approach_rows(np.stack([above, beside]), st, level=True)
    assert len(arm) == 1  # straight overhead: nothing is left of the push
    away = arm[0] - obst[0]
    assert away[2] == 0.0 and away[1] < 0.0  # sideways only, at the same distance
    np.testing.assert_allclose(np.linalg.norm(away), np.hypot(0.2, 0.2) - 0.15, atol=1e-12)


def test_the_rows_reach_the_planners_only_through_their_options(pa):
    from armreflex.sw import local_obs
    from armreflex.sw.planners import PlannerOptions, make_planner, unregister_planner

    observe, step = local_obs.LocalObserver.observe, local_obs.apf_step
    rows = pa.PredictiveRows(0.05, True, True)
    pa.register_cv_floor()
    try:
        cv = make_planner("apf-cv", "fixed", options=PlannerOptions(apf_rows=rows))
        deployed = make_planner("apf", "fixed")
        try:
            assert cv.spec.predictor == "cv" and cv.spec.prior_only and cv.name == "apf-cv"
            assert cv.observer.apf_rows == rows and deployed.observer.apf_rows is None
        finally:
            cv.close()
            deployed.close()
    finally:
        unregister_planner("apf-cv")
    # the library is as it was: nothing was swapped
    assert local_obs.LocalObserver.observe is observe and local_obs.apf_step is step


def test_the_hook_calls_the_rows_with_the_predicted_centres(pa):
    state = _state([0.55, 0.35, 1.0])
    t = np.arange(1, 6)[:, None]
    passing = np.hstack([-0.6 + 0.2 * t, np.full((5, 1), 0.3), np.zeros((5, 1))])
    receding = np.hstack([np.full((5, 1), 0.5 + 0.1 * t), np.zeros((5, 2))])
    fut = np.stack([passing, receding])
    got = pa.PredictiveRows()(state, fut)
    want = pa.closest_approach_rows(fut, state)
    for a, b in zip(got, want, strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("argv, field", [(["--episodes", "0"], "--episodes 0"),
                                         (["--min-distance", "0"], "--min-distance 0"),
                                         (["--planners", "nope"], "--planners 'nope'")])
def test_bad_arguments_fail_in_one_line(pa, capsys, argv, field):
    assert pa.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: {field}")
