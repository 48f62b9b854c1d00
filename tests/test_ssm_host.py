"""The host side of the speed-and-separation interlock (issue 34 item 2).

What the host sends (the sensed obstacle velocities and the judged step's sphere
velocities), that every backend gives hw_model's status bit for bit, the retreat rule
through the real backends, the ``--interlock`` setting and the scene's closing-speed floor.
"""

from __future__ import annotations

import dataclasses
import json
import shutil

import numpy as np
import pytest
from armreflex.app import cli
from armreflex.app.bench_cells import CellCache
from armreflex.app.evaluate import loop_options
from armreflex.app.hw_cli import with_mode
from armreflex.hw_model import codec
from armreflex.hw_model import interlock as il
from armreflex.hw_model.image import image_from_float, random_float_actor, random_image
from armreflex.hw_model.interlock import InterlockConfig, Status, shipped_config
from armreflex.sim import kinematics as kin
from armreflex.sim.scene import SceneError, load_scene, parse_scene
from armreflex.sim.world import World, WorldConfig
from armreflex.sw.backends import FixedBackend, FloatBackend, JudgedStep, SafetyInput
from armreflex.sw.controller import planner_image
from armreflex.sw.local_obs import LocalObserver
from armreflex.sw.observation import FIELDS, K_OBSTACLES, OBS_DIM, OBS_LAYOUT_VERSION
from armreflex.sw.planners import PlannerOptions
from armreflex.sw.policy_io import MLPPolicy
from armreflex.sw.prior import PriorBackend

SIZES = (OBS_DIM, 16, 16, 6)
RADII = tuple(float(r) for r in kin.SPHERE_RADII_M)
HINT = FIELDS["dq_hint"].slice
PERIOD_S = 0.04
MAX_DQ = 0.1


@pytest.fixture(scope="module")
def actor_and_images():
    weights, biases = random_float_actor(SIZES, seed=5)
    radii_img = image_from_float(weights, biases, obs_layout_version=OBS_LAYOUT_VERSION,
                                 n_spheres=kin.N_SPHERES, n_obstacles=K_OBSTACLES)
    ssm_img = planner_image(radii_img, "ssm", PERIOD_S)
    return MLPPolicy(weights, biases, head="tanh", action_scale=0.1), radii_img, ssm_img


def _hw_status(img, safety: SafetyInput) -> int:
    """hw_model's status written out from its integer parts (not through the codec)."""
    s = il.quantize_positions(img, safety.spheres_m)[None]
    w = il.quantize_reach(img, safety.sphere_velocities(), "sphere")[None]
    o = il.quantize_positions(img, safety.obstacles_m[0])[None]
    u = il.quantize_reach(img, safety.obstacle_velocities(), "obstacle")[None]
    st, _ = il.ssm_interlock(img, s, w, o, u, safety.valid[0][None])
    return int(st[0])


def _random_safety(rng, img) -> SafetyInput:
    q = rng.uniform(-np.pi, np.pi, 6)
    spheres, _ = kin.arm_spheres(q)
    m = img.n_obstacles
    near = spheres[rng.integers(kin.N_SPHERES, size=m)]
    obstacles = near + rng.uniform(-0.45, 0.45, (m, 3))
    n_valid = int(rng.integers(0, m + 1))
    return SafetyInput.padded(spheres, obstacles[:n_valid], obstacles[:n_valid], m,
                              velocities_mps=rng.uniform(-2.0, 2.0, (n_valid, 3)),
                              step=JudgedStep(q, rng.uniform(-MAX_DQ, MAX_DQ, 6), PERIOD_S))


def test_float_fixed_and_prior_backends_give_hw_models_status_bit_for_bit(actor_and_images):
    actor, _, img = actor_and_images
    fixed, floating, prior = FixedBackend(img), FloatBackend(img, actor), PriorBackend(img, MAX_DQ)
    rng = np.random.default_rng(11)
    seen = set()
    for _ in range(300):
        safety = _random_safety(rng, img)
        obs = rng.uniform(-1, 1, OBS_DIM).astype(np.float32)
        obs[HINT] = (safety.step.step_rad / MAX_DQ).astype(np.float32)
        # the prior judges its own step: the hint, as the observer would have built it
        safety = dataclasses.replace(
            safety, step=dataclasses.replace(safety.step, step_rad=obs[HINT].astype(np.float64)
                                             * MAX_DQ))
        want = _hw_status(img, safety)
        seen.add(want)
        d_fixed, d_float = fixed.decide(obs, safety), floating.decide(obs, safety)
        assert int(d_fixed.status) == int(d_float.status) == want
        assert int(prior.decide(obs, safety).status) == want
        reply, _ = codec.reply_of(img, fixed.request(obs, safety))
        np.testing.assert_array_equal(d_fixed.raw_int, reply.action)
        if want == Status.STOP:
            assert not d_float.dq_rad.any() and not d_fixed.dq_rad.any()
    assert seen == {Status.OK, Status.SLOW, Status.STOP}


def test_the_request_carries_the_velocities_only_for_an_ssm_image(actor_and_images):
    _, radii_img, ssm_img = actor_and_images
    safety = _random_safety(np.random.default_rng(2), ssm_img)
    obs = np.zeros(OBS_DIM, dtype=np.float32)
    geo = FixedBackend(ssm_img).request(obs, safety).geo
    s, w, o, u, v = codec.decode_ssm_geometry(ssm_img, geo)
    np.testing.assert_array_equal(w, il.quantize_reach(ssm_img, safety.sphere_velocities(),
                                                       "sphere"))
    np.testing.assert_array_equal(u, il.quantize_reach(ssm_img, safety.obstacle_velocities(),
                                                       "obstacle"))
    np.testing.assert_array_equal(s, il.quantize_positions(ssm_img, safety.spheres_m))
    np.testing.assert_array_equal(o, il.quantize_positions(ssm_img, safety.obstacles_m[0]))
    np.testing.assert_array_equal(v, safety.valid[0])
    assert len(FixedBackend(radii_img).request(obs, safety).geo) == \
        codec.image_geometry_length(radii_img)


def test_sphere_velocity_is_the_judged_steps_displacement_over_the_period():
    q, dq = kin.HOME_Q.copy(), np.array([0.05, -0.02, 0.0, 0.01, 0.0, 0.03])
    spheres, _ = kin.arm_spheres(q)
    safety = SafetyInput.padded(spheres, np.zeros((0, 3)), np.zeros((0, 3)), 2,
                                step=JudgedStep(q, dq, 0.01))
    want = (kin.arm_spheres(q + dq)[0] - spheres) / 0.01
    np.testing.assert_array_equal(safety.sphere_velocities(), want)
    assert safety.with_step(dq) is safety
    np.testing.assert_array_equal(safety.with_step(np.zeros(6)).sphere_velocities(), 0.0)


def _retreat_case(img, toward: bool) -> tuple[np.ndarray, SafetyInput]:
    """The flange's sphere sweeping sideways (shoulder pan), an obstacle 2 cm off its surface
    ahead of it (``toward``) or behind it, at rest: inside S_p either way."""
    q = kin.HOME_Q.copy()
    dq = np.array([0.05, 0, 0, 0, 0, 0])
    spheres, _ = kin.arm_spheres(q)
    vel = (kin.arm_spheres(q + dq)[0] - spheres) / PERIOD_S
    i = int(np.argmax(np.linalg.norm(vel, axis=1)))
    ahead = vel[i] / np.linalg.norm(vel[i])
    gap = RADII[i] + img.interlock.obstacle_radius_m + 0.02
    obstacle = spheres[i] + (ahead if toward else -ahead) * gap
    obs = np.zeros(OBS_DIM, dtype=np.float32)
    obs[HINT] = (dq / MAX_DQ).astype(np.float32)
    step = JudgedStep(q, obs[HINT].astype(np.float64) * MAX_DQ, PERIOD_S)
    return obs, SafetyInput.padded(spheres, obstacle[None], obstacle[None], img.n_obstacles,
                                   velocities_mps=np.zeros((1, 3)), step=step)


@pytest.mark.parametrize("backend", ["prior", "fixed"])
def test_retreat_passes_a_step_away_and_stops_a_step_toward(actor_and_images, backend):
    _, _, img = actor_and_images
    no_retreat = img.with_interlock(dataclasses.replace(img.interlock, retreat=False))

    def make(image):
        return PriorBackend(image, MAX_DQ) if backend == "prior" else FixedBackend(image)

    obs, toward = _retreat_case(img, toward=True)
    assert make(img).decide(obs, toward).status == Status.STOP
    obs, away = _retreat_case(img, toward=False)
    d = make(img).decide(obs, away)
    assert d.status == Status.SLOW  # passed, slowed: the pair is inside S_p ...
    assert make(no_retreat).decide(obs, away).status == Status.STOP  # ... which would stop it
    if backend == "prior":
        np.testing.assert_allclose(d.dq_rad, away.step.step_rad * img.interlock.slow_factor)


def test_the_observer_sends_the_sensed_velocities_and_the_hint_step():
    world = World(WorldConfig(kinematic=True, decision_period_s=0.01))
    try:
        world.reset("dynamic-fast", seed=1003)
        for _ in range(3):
            world.step(np.full(6, 0.01))
        observer = LocalObserver("cv", "fuzzy", max_dq_rad=0.025, decision_period_s=0.01)
        obs, _, safety = observer.observe(world, world.goal_pos)
        st = world.snapshot()
    finally:
        world.close()
    n = int(safety.valid[0].sum())
    assert n >= 1
    pos = np.asarray(st.obstacle_positions)
    rows = [int(np.flatnonzero((pos == c).all(axis=1))[0]) for c in safety.obstacles_m[0, :n]]
    np.testing.assert_array_equal(safety.obstacle_vel_mps[:n],
                                  np.asarray(st.obstacle_velocities)[rows])
    assert not safety.obstacle_vel_mps[n:].any()
    hint = obs[HINT].astype(np.float64) * 0.025
    np.testing.assert_array_equal(safety.step.step_rad, hint)
    np.testing.assert_allclose(safety.sphere_velocities(),
                               (kin.arm_spheres(st.q + hint)[0] - st.spheres_m) / 0.01)


def test_shipped_config_is_the_one_construction(actor_and_images):
    _, radii_img, _ = actor_and_images
    hw_img, _ = with_mode(radii_img, "ssm")
    assert hw_img.interlock == shipped_config(
        "ssm", n_spheres=kin.N_SPHERES, n_obstacles=K_OBSTACLES,
        slow_factor=radii_img.interlock.slow_factor, sphere_radii_m=RADII).on_grid(
            radii_img.pos_frac)
    # the reaction time: two decision periods, never below the 100 Hz default
    assert planner_image(radii_img, "ssm", 0.04).interlock.reaction_time_s == 0.08
    assert planner_image(radii_img, "ssm", 0.01).interlock.reaction_time_s == 0.02
    assert planner_image(radii_img, "image", 0.04) is radii_img
    assert planner_image(radii_img, "radii", 0.01) is radii_img
    assert il.weakness(planner_image(radii_img, "ssm", 0.04).interlock, radii_img.pos_frac) is None


def test_bogus_interlock_fails_with_one_line(actor_and_images, capsys):
    _, radii_img, _ = actor_and_images
    with pytest.raises(SystemExit) as exc:
        cli.main(["eval", "--planner", "apf", "--scene", "dynamic-fast", "--interlock", "bogus"])
    assert exc.value.code == cli.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "--interlock" in err and "bogus" in err
    for call in (lambda: planner_image(radii_img, "bogus"),
                 lambda: loop_options(None, 25, "bogus")):
        with pytest.raises(ValueError, match="bogus") as e:
            call()
        assert "\n" not in str(e.value)


def test_scene_closing_speed_floor(actor_and_images):
    _, radii_img, _ = actor_and_images
    base = {"sampling": {"start_region": [[0.3, -0.3, 0.2], [0.5, 0.3, 0.5]],
                         "goal_region": [[0.3, -0.3, 0.2], [0.5, 0.3, 0.5]]}}
    assert parse_scene(base, "s.toml").min_closing_speed_mps == 0.0
    scene = parse_scene({**base, "interlock": {"min_closing_speed_mps": 1.6}}, "s.toml")
    assert scene.min_closing_speed_mps == 1.6
    for bad in ({"min_closing_speed_mps": -1}, {"min_closing_speed_mps": "fast"},
                {"min_closing_speed_mps": 9.0}, {"v_min": 1.6}):
        with pytest.raises(SceneError, match="interlock"):
            parse_scene({**base, "interlock": bad}, "s.toml")
    options = loop_options(None, 25, "ssm", scene)
    assert (options.interlock, options.min_closing_speed_mps) == ("ssm", 1.6)
    img = planner_image(radii_img, options.interlock, options.decision_period_s,
                        options.min_closing_speed_mps)
    assert img.interlock.min_closing_speed_mps == 1.6
    # the radii have no closing speed: the floor does not change a radii image
    assert planner_image(radii_img, "image", 0.04, 1.6) is radii_img
    assert loop_options(None, 25, None, load_scene("dynamic-fast")) == PlannerOptions()


def test_eval_runs_at_100_hz_under_ssm(tmp_path):
    out = tmp_path / "ssm.json"
    rc = cli.main(["eval", "--planner", "apf", "--scene", "dynamic-fast", "--decision-hz", "100",
                   "--interlock", "ssm", "--episodes", "2", "--seed", "1000", "--backend",
                   "fixed", "--quiet", "--json", str(out)])
    assert rc == 0
    summary = json.loads(out.read_text())
    assert (summary["interlock"], summary["decision_hz"], summary["episodes"]) == ("ssm", 100, 2)
    assert len(summary["per_episode"]) == 2


def test_default_interlock_is_the_images_own():
    assert PlannerOptions().interlock == "image"
    assert InterlockConfig().mode == "radii"


def test_the_prior_backend_judges_the_step_it_executes(actor_and_images):
    """The MPC puts its own step in the hint's place: the interlock judges that step."""
    _, _, img = actor_and_images
    obs, toward = _retreat_case(img, toward=True)
    prior = PriorBackend(img, MAX_DQ)
    assert prior.decide(obs, toward).status == Status.STOP
    reverse = obs.copy()
    reverse[HINT] = -obs[HINT]  # the executed step now moves away: the retreat passes it
    d = prior.decide(reverse, toward)
    assert d.status == Status.SLOW
    assert _hw_status(img, toward.with_step(reverse[HINT].astype(np.float64) * MAX_DQ)) == \
        Status.SLOW


def test_bench_cells_key_the_interlock_when_not_the_images_own(tmp_path):
    keys = {il_: CellCache(1, 1000, 1, tmp_path, interlock=il_)._rate_key
            for il_ in (None, "image", "radii", "ssm")}
    assert keys[None] == keys["image"] == ""
    assert "interlock=ssm" in keys["ssm"] and keys["ssm"] != keys["radii"] != ""


@pytest.mark.skipif(shutil.which("iverilog") is None, reason="iverilog missing")
def test_rtl_backend_gives_the_fixed_backends_ssm_decisions_over_an_episode():
    """The exported Verilog under Icarus, fed the observer's SSM input at 100 Hz."""
    from armreflex.sw.rtl_backend import RTLBackend  # deferred: Amaranth and cocotb (optional)

    radii = random_image(OBS_DIM, (16, 16), seed=5, n_spheres=kin.N_SPHERES,
                         n_obstacles=K_OBSTACLES, obs_layout_version=OBS_LAYOUT_VERSION)
    image = planner_image(radii, "ssm", 0.01)
    fixed, rtl = FixedBackend(image), RTLBackend(image, lanes=4)
    world = World(WorldConfig(kinematic=True, decision_period_s=0.01))
    observer = LocalObserver("cv", "fuzzy", max_dq_rad=0.025, decision_period_s=0.01)
    statuses, compared = set(), 0
    try:
        world.reset("dynamic-fast", seed=1000)
        observer.reset()
        while not world.done and compared < 40:
            obs, _, safety = observer.observe(world, world.goal_pos)
            if compared % 8 == 7:  # an obstacle on a sphere, closing: the stop path too
                obstacles, valid = safety.obstacles_m.copy(), safety.valid.copy()
                obstacles[:, 0], valid[:, 0] = safety.spheres_m[4] + 0.05, True
                vel = safety.obstacle_velocities().copy()
                vel[0] = [-1.0, 0.0, 0.0]
                safety = dataclasses.replace(safety, obstacles_m=obstacles, valid=valid,
                                             obstacle_vel_mps=vel)
            a, b = fixed.decide(obs, safety), rtl.decide(obs, safety)
            np.testing.assert_array_equal(b.raw_int, a.raw_int)
            assert b.status == a.status == _hw_status(image, safety)
            statuses.add(int(a.status))
            compared += 1
            world.step(a.dq_rad)
    finally:
        rtl.close()
        world.close()
    assert compared >= 20 and Status.STOP in statuses
