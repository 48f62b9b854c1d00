"""The HRL controller: waypoints, the eq.-1 trigger, the global fallback, replanning, backends."""

from __future__ import annotations

import copy
import shutil
from pathlib import Path

import numpy as np
import pytest
from armreflex.hw_model.image import image_from_float, random_float_actor
from armreflex.sim import kinematics as kin
from armreflex.sim.scene import load_scene
from armreflex.sim.world import World, WorldConfig
from armreflex.sw.controller import GLOBAL_POLICY, HRLController, PlannerSpec
from armreflex.sw.episode import run_episode
from armreflex.sw.global_plan import global_obs_dim
from armreflex.sw.observation import OBS_DIM, OBS_LAYOUT_VERSION
from armreflex.sw.policy_io import MLPPolicy

REPO_MODELS = Path(__file__).resolve().parents[1] / "models"


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    d = tmp_path_factory.mktemp("models")
    shutil.copy(REPO_MODELS / "lstm.pt", d / "lstm.pt")
    w, b = random_float_actor((global_obs_dim(5), 16, 6), seed=1)
    MLPPolicy(w, b, head="argmax").save(d / GLOBAL_POLICY)
    return d


@pytest.fixture(scope="module")
def actor():
    w, b = random_float_actor((OBS_DIM, 16, 16, 6), seed=2)
    return MLPPolicy([x * 0.1 for x in w], b, head="tanh", action_scale=0.1)


def _image(actor):
    return image_from_float(actor.weights, actor.biases, OBS_LAYOUT_VERSION,
                            n_spheres=kin.N_SPHERES, n_obstacles=5)


@pytest.fixture()
def world():
    w = World(WorldConfig(kinematic=True, time_limit_s=1.0))
    yield w
    w.close()


def test_waypoints_end_at_the_goal_and_advance_on_eq1(models, actor, world):
    spec = PlannerSpec("unused.npz", "lstm", "fuzzy", hierarchical=True)
    ctl = HRLController(spec, actor, _image(actor), "fixed", models=models)
    world.reset("static", seed=0)
    ctl.reset(world)
    np.testing.assert_array_equal(ctl.waypoints[-1], world.goal_pos)
    # the random global policy does not reach the goal: A* takes over, and says so
    assert ctl.global_layer.fallbacks == 1
    steps = np.linalg.norm(np.diff(ctl.waypoints, axis=0), axis=1)
    assert steps.max() < 0.25
    # put the end effector on the first waypoint: eq. 1 moves on to the second
    ctl.task.set_waypoints(np.vstack([world.ee_pos, ctl.waypoints]), world.time_s)
    ctl.act(world)
    assert ctl.index == 1
    ctl.close()


def test_static_map_change_triggers_a_replan(models, actor, world, monkeypatch):
    spec = PlannerSpec("unused.npz", "cv", "fuzzy", hierarchical=True)
    ctl = HRLController(spec, actor, _image(actor), "fixed", models=models, global_period_s=0.04)
    world.reset("static", seed=1)
    ctl.reset(world)
    ctl.act(world)
    ctl.act(world)
    plans = ctl.global_layer.plans
    original = world.static_occupancy
    monkeypatch.setattr(world, "static_occupancy",
                        lambda res, *a, **k: copy.copy(original(res, *a, **k)))
    world.step(np.zeros(6))
    ctl.act(world)
    assert ctl.global_layer.plans == plans + 1
    ctl.close()


def test_fixed_and_float_decisions_agree_over_an_episode(models, actor):
    """Shadow run: every decision of a fixed-backend episode is also made in float."""
    from armreflex.sw.backends import FloatBackend

    spec = PlannerSpec("unused.npz", "none", "fixed", hierarchical=False)
    image = _image(actor)
    w = World(WorldConfig(kinematic=True, time_limit_s=0.6))
    ctl = HRLController(spec, actor, image, "fixed", models=models)
    flt = FloatBackend(image, actor)
    errs = []
    r = run_episode(w, ctl, load_scene("dynamic"), 4)
    assert len(ctl.local_latency_s) == r.metrics.n_decisions
    w.reset("dynamic", 4)
    ctl.reset(w)
    while not w.done:
        dq = ctl.act(w)
        obs = ctl.last_obs
        safety = ctl.last_safety
        errs.append(np.max(np.abs(flt.decide(obs, safety).dq_rad - dq)))
        w.step(dq)
    ctl.close()
    w.close()
    # the documented float-vs-fixed tolerance of the actor (hw_model's error report)
    assert len(errs) > 5 and max(errs) < 1e-3


def test_interlock_is_off_only_where_the_spec_says(models, actor, world):
    image = _image(actor)
    world.reset("dynamic", seed=0)
    for interlock in (True, False):
        spec = PlannerSpec("unused.npz", "cv", "fuzzy", False, interlock=interlock)
        ctl = HRLController(spec, actor, image, "fixed", models=models)
        ctl.reset(world)
        ctl.act(world)
        state, safety = ctl.last_state, ctl.last_safety
        assert safety.valid.any() == (interlock and state.dyn.any())
        ctl.close()


def test_the_prior_only_planner_steps_by_the_observation_hint(world):
    """``apf`` is the HRL controller with the APF step as the action (gated by the interlock)."""
    from armreflex.sw.observation import FIELDS
    from armreflex.sw.prior import PriorBackend

    ctl = HRLController.shipped("apf", "fixed", models=REPO_MODELS)
    try:
        assert isinstance(ctl.watchdog.backend, PriorBackend)
        world.reset(load_scene("static"), 3)
        ctl.reset(world)
        for _ in range(10):
            before = ctl.status_counts.copy()
            dq = ctl.act(world)
            status = int(np.argmax(ctl.status_counts - before))
            hint = np.asarray(ctl.last_obs, dtype=np.float64)[FIELDS["dq_hint"].slice] * 0.1
            np.testing.assert_array_equal(dq, (hint, hint * 0.5, np.zeros(6))[status])
            world.step(dq)
        assert ctl.episode_stats()["holds"] == 0
    finally:
        ctl.close()


def test_a_stall_at_the_goal_is_handed_to_the_prior(models, actor, world):
    """On the last waypoint, within goal_handover_m and without 1 mm of progress for
    handover_hold_s, the APF step acts for the rest of the episode (and only then)."""
    from armreflex.sw.prior import PriorBackend

    spec = PlannerSpec("unused.npz", "cv", "fuzzy", hierarchical=False)  # the goal only
    ctl = HRLController(spec, actor, _image(actor), "fixed", models=models)
    try:
        world.reset("static", seed=0)
        ctl.reset(world)
        assert len(ctl.waypoints) == 1
        assert not ctl.handover.check(ctl.task, 0.060, 0.0)  # outside the radius: never
        assert not ctl.handover.check(ctl.task, 0.060, 1.75)
        assert not ctl.handover.check(ctl.task, 0.040, 2.0)  # progress: the clock starts again
        assert not ctl.handover.check(ctl.task, 0.0395, 2.75)  # under 1 mm better is no progress
        assert ctl.handover.check(ctl.task, 0.0395, 2.875)
        assert ctl.handover.check(ctl.task, 0.030, 3.0)  # ... for the rest of the episode
        dq = ctl.act(world)
        expected = PriorBackend(ctl.image).decide(ctl.last_obs, ctl.last_safety).dq_rad
        np.testing.assert_array_equal(dq, expected)
        assert ctl.episode_stats()["goal_handovers"] == 1
        ctl.reset(world)
        assert ctl.episode_stats()["goal_handovers"] == 0
        h = ctl.handover
        assert not h.check(ctl.task, 0.040, 0.0) and not h.check(ctl.task, 0.040, 0.7)
    finally:
        ctl.close()


def test_the_handover_waits_for_the_last_waypoint_and_can_be_off(models, actor, world):
    spec = PlannerSpec("unused.npz", "cv", "fuzzy", hierarchical=True)
    world.reset("static", seed=0)
    for radius in (0.05, None):
        ctl = HRLController(spec, actor, _image(actor), "fixed", models=models,
                            goal_handover_m=radius)
        ctl.reset(world)
        assert ctl.index < len(ctl.waypoints) - 1  # an intermediate waypoint
        h = ctl.handover
        assert not h.check(ctl.task, 0.04, 0.0) and not h.check(ctl.task, 0.04, 5.0)
        ctl.task.set_waypoints(ctl.waypoints[-1:], world.time_s)
        assert not ctl.handover.check(ctl.task, 0.04, 5.0)
        assert ctl.handover.check(ctl.task, 0.04, 6.0) is (radius is not None)
        ctl.close()
    with pytest.raises(ValueError, match="goal_handover_m=0"):
        HRLController(spec, actor, _image(actor), "fixed", models=models, goal_handover_m=0.0)
    floor = HRLController(PlannerSpec("unused.npz", "cv", "fuzzy", True, prior_only=True),
                          actor, _image(actor), "fixed", models=models)
    assert floor.goal_handover_m is None  # the floor is the prior already
    floor.close()


def test_cli_planner_list_is_the_factory_list():
    from armreflex.app.cli import PLANNERS as CLI_PLANNERS
    from armreflex.sw.episode import PLANNERS

    assert set(CLI_PLANNERS) == set(PLANNERS)
