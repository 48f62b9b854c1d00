"""sw/planners.py: planners by name, registered variants, and the options they take."""

from __future__ import annotations

import dataclasses
import pickle
from pathlib import Path

import numpy as np
import pytest
from armreflex.app import cli
from armreflex.sim.rates import decision_period_s
from armreflex.sim.scene import load_scene
from armreflex.sim.world import World, WorldConfig
from armreflex.sw.apf import APFGains, apf_step, gains_at_period
from armreflex.sw.astar_apf import TUNED_GAINS
from armreflex.sw.backends import WrapFloatActor
from armreflex.sw.controller import SPECS, HRLController, TrainedRateError, check_trained_rate
from armreflex.sw.episode import run_episode
from armreflex.sw.local_obs import LocalObserver
from armreflex.sw.planners import (
    PLANNERS,
    PlannerOptions,
    make_planner,
    planner_names,
    register_planner,
    register_spec,
    unregister_planner,
)
from armreflex.sw.policy_io import MLPPolicy, PolicyFileError

REPO_MODELS = Path(__file__).resolve().parents[1] / "models"
SHIPPED = ("apf", "astar-apf", "ompl", "hrl", "sac-only", "ddpg", "hrl-nointerlock",
           "hrl-nolstm", "hrl-fixed", "astar-attract", "reflex", "reflex-oracle",
           "reflex-nolstm", "reflex-goal", "mpc", "mpc-cv", "mpc-oracle")


def _negate(actor):  # module level: picklable, as a hook must be
    return lambda x: -actor(x)


def test_the_shipped_planners_are_registered_in_the_cli_order():
    assert PLANNERS == SHIPPED and planner_names()[: len(SHIPPED)] == SHIPPED
    assert set(SPECS) <= set(PLANNERS)
    assert set(cli.PLANNERS) == set(PLANNERS)  # --planner's choices, kept without an import
    with pytest.raises(ValueError, match=r"unknown planner 'nope'.*'hrl'"):
        make_planner("nope")


def test_a_variant_is_registered_built_and_removed():
    spec = dataclasses.replace(SPECS["apf"], predictor="cv")
    with pytest.raises(ValueError, match="shipped planner"):
        register_spec("apf", spec)
    register_spec("test-apf-cv", spec)
    try:
        assert "test-apf-cv" in planner_names() and "test-apf-cv" not in PLANNERS
        with pytest.raises(ValueError, match="already registered"):
            register_spec("test-apf-cv", spec)
        ctl = make_planner("test-apf-cv", "fixed")
        assert isinstance(ctl, HRLController) and ctl.name == "test-apf-cv"
        assert ctl.observer.predictor_kind == "cv" and ctl.backend_name == "prior"
        ctl.close()
        register_planner("test-apf-cv", lambda backend, realtime, options: (backend, options),
                         replace=True)
        assert make_planner("test-apf-cv", "rtl") == ("rtl", PlannerOptions())
    finally:
        unregister_planner("test-apf-cv")
    assert "test-apf-cv" not in planner_names()
    with pytest.raises(ValueError, match="stays registered"):
        unregister_planner("hrl")


def test_options_default_to_the_deployed_planner_and_name_what_changed():
    assert PlannerOptions().changed() == ()
    opts = PlannerOptions(where_needed=False, goal_handover_m=None)
    assert opts.changed() == ("where_needed", "goal_handover_m")
    with pytest.raises(dataclasses.FrozenInstanceError):
        opts.where_needed = True  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        APFGains().d0_m = 0.4  # type: ignore[misc]
    hooked = PlannerOptions(wrap_backend=WrapFloatActor(_negate))
    assert pickle.loads(pickle.dumps(hooked)) == hooked  # reaches worker processes


def test_the_classical_planners_take_gains_and_refuse_the_controllers_options():
    assert make_planner("astar-apf").gains is TUNED_GAINS
    assert make_planner("astar-attract").gains.rep_scale == 0.0
    gains = APFGains(goal_fade_m=0.2)
    assert make_planner("astar-apf", options=PlannerOptions(apf_gains=gains)).gains is gains
    for name in ("astar-apf", "astar-attract", "ompl"):
        with pytest.raises(ValueError, match=f"'{name}' takes no option where_needed"):
            make_planner(name, options=PlannerOptions(where_needed=False))


def test_the_controller_takes_every_option():
    gains = APFGains(d0_m=0.4)
    ctl = make_planner("hrl", "fixed", options=PlannerOptions(
        apf_gains=gains, where_needed=False, goal_handover_m=0.1, handover_hold_s=1.5))
    deployed = make_planner("hrl", "fixed")
    try:
        assert ctl.observer.gains is gains and not ctl.global_layer.where_needed
        assert (ctl.goal_handover_m, ctl.handover_hold_s) == (0.1, 1.5)
        assert deployed.observer.gains is None and deployed.global_layer.where_needed
        assert deployed.goal_handover_m == PlannerOptions().goal_handover_m
    finally:
        ctl.close()
        deployed.close()
    off = make_planner("hrl", "fixed", options=PlannerOptions(goal_handover_m=None))
    assert off.goal_handover_m is None
    off.close()


class _Rows:
    """An APF-rows hook that records its calls and adds ``rows`` pairs."""

    def __init__(self, rows: tuple[np.ndarray, np.ndarray]) -> None:
        self.rows, self.calls = rows, []

    def __call__(self, state, future):
        self.calls.append(np.asarray(future).shape)
        return self.rows


def test_extra_apf_rows_change_the_hint_only_and_none_change_nothing():
    from armreflex.sw.observation import FIELDS

    hint = FIELDS["dq_hint"].slice
    world = World(WorldConfig())
    empty = _Rows((np.zeros((0, 3)), np.zeros((0, 3))))
    try:
        world.reset(load_scene("dynamic"), 1000)
        goal = world.goal_pos
        ee = world.ee_pos
        push = _Rows((ee[None], ee[None] + [[0.0, 0.0, -0.05]]))  # a row 5 cm under the tool
        outs = []
        for hook in (None, empty, push):
            obs, _, safety = LocalObserver("cv", "fuzzy", apf_rows=hook).observe(world, goal)
            outs.append((obs, safety))
        none_obs = LocalObserver("none", "fuzzy", apf_rows=push).observe(world, goal)[0]
    finally:
        world.close()
    (base, s0), (same, _), (pushed, s2) = outs
    np.testing.assert_array_equal(base, same)  # no rows: bit for bit the deployed prior
    assert empty.calls and empty.calls[0][1:] == (5, 3)  # (M, 5, 3) predicted centres
    assert not np.array_equal(base[hint], pushed[hint])
    rest = np.ones(len(base), dtype=bool)
    rest[hint] = False
    np.testing.assert_array_equal(base[rest], pushed[rest])  # the obstacle rows are unchanged
    np.testing.assert_array_equal(s0.obstacles_m, s2.obstacles_m)  # and the interlock input
    assert len(push.calls) == 1  # asked by the cv observer, never without a predictor
    assert none_obs.shape == base.shape


def test_evaluate_takes_the_options_to_its_workers():
    from armreflex.app.evaluate import evaluate

    opts = PlannerOptions(apf_gains=APFGains(k_att=0.25))
    serial = evaluate("apf", "static", episodes=2, seed=1000, backend="fixed", workers=1,
                      progress=False, options=opts)
    forked = evaluate("apf", "static", episodes=2, seed=1000, backend="fixed", workers=2,
                      progress=False, options=opts)
    deployed = evaluate("apf", "static", episodes=2, seed=1000, backend="fixed", workers=1,
                        progress=False)

    def rows(res):
        return [(e["seed"], e["n_decisions"], e["path_length_m"]) for e in res["per_episode"]]

    assert rows(serial) == rows(forked) != rows(deployed)


# --- the decision rate: one setting of the whole loop (issue 34, item 1) ---------------


def _at(hz: int) -> PlannerOptions:
    return PlannerOptions(decision_period_s=decision_period_s(hz))


@pytest.mark.parametrize("name", ["hrl", "sac-only", "ddpg", "hrl-nolstm", "hrl-nointerlock"])
def test_a_learned_planner_refuses_a_rate_it_was_not_trained_at_with_one_line(name):
    with pytest.raises(TrainedRateError) as exc:
        make_planner(name, "fixed", options=_at(100))
    assert str(exc.value) == (f"{name} was trained at 25 Hz; --decision-hz 100 needs a model "
                              "trained for it")


def test_a_model_records_its_rate_and_runs_at_it_alone(tmp_path):
    actor = MLPPolicy.load(REPO_MODELS / SPECS["hrl"].actor)
    assert "decision_hz" not in actor.meta and actor.decision_hz == 25.0  # shipped: 25 Hz
    check_trained_rate("hrl", actor, decision_period_s(25))
    fast = MLPPolicy(actor.weights, actor.biases, actor.head, 0.025,
                     {**actor.meta, "decision_hz": 100}, actor.residual_gain,
                     actor.residual_index)
    fast.save(tmp_path / "fast.npz")
    assert MLPPolicy.load(tmp_path / "fast.npz").decision_hz == 100.0
    check_trained_rate("fast", fast, decision_period_s(100))
    with pytest.raises(TrainedRateError, match="fast was trained at 100 Hz; --decision-hz 25"):
        check_trained_rate("fast", fast, decision_period_s(25))
    bad = MLPPolicy(actor.weights, actor.biases, "tanh", 0.1, {"decision_hz": "fast"})
    bad.save(tmp_path / "bad.npz")
    with pytest.raises(PolicyFileError, match=r"bad\.npz: policy meta\.decision_hz='fast'"):
        MLPPolicy.load(tmp_path / "bad.npz")


def test_a_planner_takes_its_model_for_the_rate_where_one_is_shipped(tmp_path):
    models = tmp_path / "models"
    models.mkdir()
    for f in REPO_MODELS.iterdir():
        if f.is_file() and not f.name.startswith("reflex_100hz"):  # a shipped one, or not
            (models / f.name).symlink_to(f)
    spec = SPECS["reflex"]
    assert spec.at_rate(25, models) is spec and spec.at_rate(100, models) is spec
    with pytest.raises(TrainedRateError, match="reflex was trained at 25 Hz; --decision-hz 100"):
        HRLController.from_spec(spec, "reflex", models=models,
                                decision_period_s=decision_period_s(100))
    actor = MLPPolicy.load(models / spec.actor)
    fast = MLPPolicy(actor.weights, actor.biases, actor.head, 0.025,
                     {**actor.meta, "decision_hz": 100}, actor.residual_gain,
                     actor.residual_index)
    fast.save(models / "reflex_100hz.npz")
    (models / "reflex_100hz_image.npz").symlink_to(REPO_MODELS / spec.image)
    assert spec.at_rate(100, models).actor == "reflex_100hz.npz"
    assert spec.at_rate(50, models) is spec and SPECS["apf"].at_rate(100, models) is SPECS["apf"]
    ctl = HRLController.from_spec(spec, "reflex", models=models,
                                  decision_period_s=decision_period_s(100))
    assert ctl.spec.actor == "reflex_100hz.npz" and ctl.decision_period_s == 0.01
    with pytest.raises(TrainedRateError):  # the 100 Hz file is not taken at 50 Hz
        HRLController.from_spec(spec, "reflex", models=models,
                                decision_period_s=decision_period_s(50))


@pytest.mark.parametrize("hz, bound", [(25, 0.1), (50, 0.05), (100, 0.025)])
def test_the_floor_runs_at_every_rate_with_the_loops_bound_and_deadline(hz, bound):
    ctl = make_planner("apf", "fixed", options=_at(hz))
    try:
        period = decision_period_s(hz)
        assert ctl.decision_period_s == period and ctl.watchdog.deadline_s == period
        assert ctl.max_dq_rad == pytest.approx(bound, abs=1e-15)
        assert ctl.observer.max_dq_rad == ctl.max_dq_rad == ctl._prior.max_dq_rad
        assert ctl.global_layer.period_s == 0.4  # the global layer keeps 2.5 Hz
        if hz == 25:  # today's planner, exactly
            assert ctl.max_dq_rad == 0.1 and ctl.observer.gains is None
        else:
            assert ctl.observer.gains == APFGains().at_period(period)
    finally:
        ctl.close()


def test_the_floor_runs_an_episode_at_100_hz_and_refuses_a_world_at_another_rate():
    scene = load_scene("dynamic-fast")
    ctl = make_planner("apf", "fixed", options=_at(100))
    world = World(WorldConfig(decision_period_s=decision_period_s(100), kinematic=True,
                              time_limit_s=0.5))
    slow = World(WorldConfig(kinematic=True))
    try:
        qs: list[np.ndarray] = []
        result = run_episode(world, ctl, scene, 1000, on_step=lambda w: qs.append(w.q))
        m = result.metrics
        assert m.success and m.episode_time_s == pytest.approx(0.01 * m.n_decisions)
        steps = np.abs(np.diff(np.array(qs), axis=0))
        assert steps.max() <= 0.025 + 1e-9 and steps.max() > 0.02  # the bound, and used
        slow.reset(scene, 1000)
        with pytest.raises(ValueError, match="built for 100 Hz decisions, but the world decides "
                                             "at 25 Hz"):
            ctl.reset(slow)
    finally:
        ctl.close()
        world.close()
        slow.close()


def test_the_rule_based_planners_take_the_rate_and_step_the_same_velocity_field():
    for name in ("astar-apf", "astar-attract", "ompl"):
        make_planner(name, options=_at(100))  # the loop's setting is never refused
    assert PlannerOptions(decision_period_s=0.01).changed() == ("decision_period_s",)
    gains = APFGains()
    assert gains.at_period(0.04) is gains and gains_at_period(None, 0.04) is None
    fast = gains.at_period(0.01)
    assert (fast.k_att, fast.max_step_m, fast.rep_scale) == pytest.approx(
        (0.125, 0.01, 5e-6))
    world = World(WorldConfig(kinematic=True))
    try:
        world.reset(load_scene("dynamic-fast"), 1001)
        st = world.snapshot()
        args = (st.q, st.ee_pos, st.goal_pos, st.goal_pos, st.arm_points_m, st.obstacle_points_m)
        table = (st.table_arm_point_m, st.table_point_m)
        slow = apf_step(*args, gains, 0.1, table=table)
        quick = apf_step(*args, fast, 0.025, table=table)
        # the 40 ms step times period / 0.04, clipped to the new bound
        np.testing.assert_allclose(quick, np.clip(slow * 0.25, -0.025, 0.025), atol=1e-12)
    finally:
        world.close()
