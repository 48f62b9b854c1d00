"""The sampling MPC (``mpc``, ``mpc-cv``, ``mpc-oracle``): its model, its sampler, its oracle."""

from __future__ import annotations

import numpy as np
import pybullet as pb
import pytest
from armreflex.sim import geometry
from armreflex.sim import kinematics as kin
from armreflex.sim.oracle import MotionOracle
from armreflex.sim.scene import load_scene
from armreflex.sim.world import World, WorldConfig
from armreflex.sw.controller import shipped_models_present
from armreflex.sw.episode import run_episode
from armreflex.sw.mpc_body import ArmBody, fk_batch
from armreflex.sw.mpc_config import CONFIG_FILE, MPCConfigError, MPCSettings, load_settings
from armreflex.sw.mpc_geometry import StaticSDF, StaticShapes, body_distances, link_distances

needs_models = pytest.mark.skipif(not shipped_models_present(), reason="shipped models missing")


def _quat_matrix(quat: tuple[float, ...]) -> np.ndarray:
    return np.array(pb.getMatrixFromQuaternion(quat)).reshape(3, 3)


def test_rollout_kinematics_match_pybullet() -> None:
    """Batched FK, the flange, the capsule ends and the interlock spheres against PyBullet."""
    rng = np.random.default_rng(3)
    qs = rng.uniform(kin.JOINT_LOWER / 2, kin.JOINT_UPPER / 2, (12, 6))
    k = fk_batch(qs)
    body = ArmBody()
    points = body.place(k.frames)
    a, b = body.capsule_ends(k.frames)
    world = World(WorldConfig(kinematic=True))
    try:
        world.reset("static", 0)
        arm, cid = world.arm_id, world.client_id
        for n, q in enumerate(qs):
            for j in range(6):
                pb.resetJointState(arm, j, float(q[j]), physicsClientId=cid)
            flange = pb.getLinkState(arm, 6, computeForwardKinematics=True, physicsClientId=cid)
            assert np.allclose(k.ee[n], flange[4], atol=1e-9)
            frames = [pb.getLinkState(arm, j, computeForwardKinematics=True,
                                      physicsClientId=cid) for j in range(6)]
            for c, cap in enumerate(kin.LINK_CAPSULES):
                pos, rot = np.array(frames[cap.link][4]), _quat_matrix(frames[cap.link][5])
                assert np.allclose(a[n, :, c], pos + rot @ np.array(cap.p0), atol=1e-9)
                assert np.allclose(b[n, :, c], pos + rot @ np.array(cap.p1), atol=1e-9)
                assert np.allclose(points[n][:, body.capsule_a[c]], a[n, :, c], atol=1e-12)
            centres, _ = kin.arm_spheres(q)  # the interlock's spheres (tested against PyBullet
            assert np.allclose(points[n][:, body.spheres].T, centres, atol=1e-12)  # elsewhere)
            assert np.allclose(k.jacobian[n], kin.position_jacobian(q), atol=1e-12)
    finally:
        world.close()


def test_distances_match_the_geometry_module() -> None:
    """Capsule–sphere, table and static distances against the reference functions."""
    rng = np.random.default_rng(5)
    qs = rng.uniform(-2.5, 2.5, (2 * 8, 6))
    body = ArmBody()
    k = fk_batch(qs)
    a, b = (e.reshape(2, 8, 3, -1) for e in body.capsule_ends(k.frames))
    centres = rng.uniform([0.2, -0.4, 0.1], [0.8, 0.4, 0.6], (2, 4, 3))
    radii = np.array([0.05, 0.06, 0.07, 0.06])
    shapes = StaticShapes(load_scene("cluttered").static)
    fine = np.take(body.place(k.frames), body.fine, axis=-1).reshape(2, 8, 3, -1)
    dist = body_distances(body, a, b, centres, radii, fine, shapes.nearest)
    self_m = link_distances(body, a, b)
    for t in range(2):
        for n in range(8):
            q = qs[t * 8 + n]
            ca, cb = geometry.capsule_segments(kin.link_frames(q))
            ref, _ = geometry.capsule_sphere_distances(ca, cb, geometry.CAPSULE_RADII_M,
                                                       centres[t], radii)
            assert np.allclose(dist.moving_m[t, n], ref.min(axis=0), atol=1e-9)
            assert dist.table_m[t, n] == pytest.approx(geometry.table_closest(ca, cb)[0], abs=1e-9)
            # the fine spheres contain the capsules: never farther than the capsules' surface
            surf = np.linspace(0, 1, 200)[:, None]
            seg = [ca[c] + surf * (cb[c] - ca[c]) for c in range(len(ca))]
            exact = min(float(shapes.nearest(*s.T).min()) - geometry.CAPSULE_RADII_M[c]
                        for c, s in enumerate(seg))
            assert exact - 0.01 <= dist.static_m[t, n] <= exact + 1e-9
            brute = min(float(np.min(np.linalg.norm(seg[i][:, None] - seg[j][None], axis=2)))
                        - geometry.CAPSULE_RADII_M[i] - geometry.CAPSULE_RADII_M[j]
                        for i, j in ((0, 2), (0, 3), (0, 4), (0, 5), (1, 3), (1, 4), (1, 5),
                                     (2, 5)))
            assert self_m[t, n] == pytest.approx(brute, abs=2e-3)


def test_static_sdf_close_to_exact_shapes() -> None:
    """The 1 cm distance grid is within 5 mm of the exact boxes and cylinders near them."""
    shapes = StaticShapes(load_scene("cluttered").static)
    sdf = StaticSDF(shapes)
    rng = np.random.default_rng(0)
    p = rng.uniform([0.2, -0.6, 0.0], [0.9, 0.6, 0.6], (20000, 3))
    exact = shapes.nearest(p[:, 0], p[:, 1], p[:, 2])
    approx = sdf(p[:, 0], p[:, 1], p[:, 2])
    near = exact < sdf.reach_m - 0.02
    assert near.sum() > 1000
    assert np.max(np.abs(exact[near] - approx[near])) < 5e-3
    assert np.all(approx[~near] >= sdf.reach_m - 0.025)


def test_shipped_settings_are_the_defaults() -> None:
    """The shipped TOML holds every setting, and it is what the dataclass defaults say."""
    assert load_settings() == MPCSettings()
    assert CONFIG_FILE.is_file()
    assert MPCSettings().horizon_s >= 0.5


@pytest.mark.parametrize("table, line, key", [
    ("sampler", "samples = -3", "sampler.samples"),
    ("sampler", "horizon_steps = 0", "sampler.horizon_steps"),
    ("sampler", "temperature = \"hot\"", "sampler.temperature"),
    ("cost", "hit = nan", "cost.hit"),
    ("cost", "progres = 1.0", "cost.progres"),
    ("sampler", "refine_mean = 1", "sampler.refine_mean"),
])
def test_bad_setting_refused_with_one_line(tmp_path, table: str, line: str, key: str) -> None:
    path = tmp_path / "mpc.toml"
    path.write_text(f"[{table}]\n{line}\n")
    with pytest.raises(MPCConfigError) as err:
        load_settings(path)
    msg = str(err.value)
    assert "\n" not in msg and str(path) in msg and key in msg


def test_bad_file_refused_with_one_line(tmp_path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[sampler\nsamples = 3\n")
    for path in (bad, tmp_path / "missing.toml"):
        with pytest.raises(MPCConfigError) as err:
            load_settings(path)
        assert "\n" not in str(err.value) and str(path) in str(err.value)
    unknown = tmp_path / "unknown.toml"
    unknown.write_text("[sampling]\nsamples = 8\n")
    with pytest.raises(MPCConfigError, match=r"unknown table \[sampling\]"):
        load_settings(unknown)


def _advance(world: World, steps: int, dq: np.ndarray) -> None:
    for _ in range(steps):
        world.step(dq)


def test_oracle_leaves_the_world_untouched() -> None:
    """Predicting with the oracle changes nothing: positions and future match an untouched run."""
    scene = load_scene("dynamic-fast")
    dq = np.array([0.02, -0.01, 0.01, 0.0, 0.01, 0.0])
    worlds = [World(WorldConfig(kinematic=True)) for _ in range(2)]
    try:
        for w in worlds:
            w.reset(scene, 7)
            _advance(w, 5, dq)
        oracle = MotionOracle.for_world(worlds[0])
        path = np.repeat(worlds[0].ee_pos[None], 13, axis=0) + np.linspace(0, 0.2, 13)[:, None]
        for _ in range(3):
            oracle.future_positions(worlds[0], path)
        for w in worlds:
            _advance(w, 20, dq)
        assert np.array_equal(worlds[0].obstacle_positions, worlds[1].obstacle_positions)
        assert np.array_equal(worlds[0].obstacle_velocities, worlds[1].obstacle_velocities)
        # the models' random generators too: their futures stay equal
        a = oracle.future_positions(worlds[0], path)
        b = oracle.future_positions(worlds[1], path)
        assert np.array_equal(a, b)
    finally:
        for w in worlds:
            w.close()


def test_oracle_predicts_the_true_future() -> None:
    """With the arm where the oracle was told it would be, its future is what happens."""
    world = World(WorldConfig(kinematic=True))
    try:
        world.reset("dynamic-fast", 11)
        _advance(world, 3, np.zeros(6))
        future = MotionOracle.for_world(world).future_positions(
            world, np.repeat(world.ee_pos[None], 13, axis=0))
        dyn = world.dynamic_mask
        assert np.array_equal(future[0], world.obstacle_positions[dyn])
        for h in range(1, 14):
            world.step(np.zeros(6))
            assert np.allclose(future[h], world.obstacle_positions[dyn], atol=1e-12)
    finally:
        world.close()


def _planner(name: str = "mpc"):
    from armreflex.sw.mpc import make_mpc_planner

    return make_mpc_planner(name)


@needs_models
def test_the_floors_rollout_is_a_sample_and_never_beaten_by_the_plan() -> None:
    """Sample 0 starts with the floor's action exactly, and the plan costs no more than it."""
    from armreflex.sw.prior import PriorBackend

    planner = _planner()
    floor = PriorBackend(planner.image)
    world = World(WorldConfig())
    try:
        world.reset("dynamic-fast", 100003)
        planner.reset(world)
        for _ in range(12):
            dq = planner.act(world)
            last = planner.optimizer.last
            assert last is not None and last.apf == 0
            assert last.plan_cost <= last.costs[last.apf]
            floor_dq = floor.decide(planner.last_obs, planner.last_safety).actor_dq_rad
            assert np.array_equal(last.first_steps[last.apf], floor_dq)
            world.step(dq)
            if world.done:
                break
    finally:
        world.close()
        planner.close()


def _dq_sequence(name: str, scene: str, seed: int) -> list[np.ndarray]:
    planner = _planner(name)
    world = World(WorldConfig())
    out: list[np.ndarray] = []
    try:
        world.reset(scene, seed)
        planner.reset(world)
        for _ in range(15):
            out.append(planner.act(world))
            world.step(out[-1])
            if world.done:
                break
    finally:
        world.close()
        planner.close()
    return out


@needs_models
def test_same_seed_same_steps() -> None:
    """The sampler is seeded from the episode seed: the same episode gives the same steps."""
    a = _dq_sequence("mpc", "goal-blocked", 100004)
    b = _dq_sequence("mpc", "goal-blocked", 100004)
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


@needs_models
@pytest.mark.parametrize("name, scene", [("mpc", "dynamic"), ("mpc-cv", "cluttered"),
                                         ("mpc-oracle", "dynamic-fast")])
def test_smoke_episode(name: str, scene: str) -> None:
    """A whole episode runs; the row has the HRL controller's counters; nothing is held."""
    planner = _planner(name)
    world = World(WorldConfig())
    try:
        result = run_episode(world, planner, load_scene(scene), 100001)
    finally:
        world.close()
        planner.close()
    assert set(result.stats) == {"late_decisions", "holds", "interlock_stops",
                                 "interlock_slows", "replans", "global_fallbacks",
                                 "stall_skips", "goal_handovers"}
    assert result.stats["holds"] == 0  # no backend error became a hold
    assert result.metrics.episode_time_s > 0
    assert len(result.waypoints) >= 1
    assert planner.name in planner.describe()


@needs_models
def test_unknown_name_and_bad_config_refused(tmp_path) -> None:
    from armreflex.sw.mpc import make_mpc_planner

    with pytest.raises(ValueError, match="unknown MPC planner"):
        make_mpc_planner("mpc-magic")
    bad = tmp_path / "mpc.toml"
    bad.write_text("[sampler]\nsamples = -3\n")
    with pytest.raises(ValueError, match=r"sampler\.samples"):
        make_mpc_planner("mpc", config=bad)


@needs_models
def test_prediction_tap_leaves_the_observation_unchanged() -> None:
    """The observer hook that hands ``mpc`` the LSTM's predictions adds nothing to the APF step."""
    from armreflex.common.files import models_dir
    from armreflex.sw.local_obs import LocalObserver
    from armreflex.sw.mpc_optimizer import PredictionTap

    lstm = str(models_dir() / "lstm.pt")
    tap = PredictionTap()
    plain, tapped = LocalObserver("lstm", lstm_path=lstm), LocalObserver("lstm", lstm_path=lstm,
                                                                         apf_rows=tap)
    world = World(WorldConfig(kinematic=True))
    try:
        world.reset("dynamic-fast", 5)
        for _ in range(8):
            wp = world.goal_pos
            obs_a, _, safety_a = plain.observe(world, wp)
            obs_b, _, safety_b = tapped.observe(world, wp)
            assert np.array_equal(obs_a, obs_b)
            assert np.array_equal(safety_a.obstacles_m, safety_b.obstacles_m)
            assert tap.predicted is not None and tap.predicted.shape[1:] == (5, 3)
            world.step(np.full(6, 0.02))
    finally:
        world.close()


@needs_models
@pytest.mark.parametrize("name, privileged", [("mpc", False), ("mpc-cv", False),
                                              ("mpc-oracle", True)])
def test_only_the_oracle_reads_the_true_future(monkeypatch, name: str, privileged: bool) -> None:
    """``mpc`` and ``mpc-cv`` never touch the world's motion models; ``mpc-oracle`` does."""
    planner = _planner(name)
    world = World(WorldConfig())
    calls = []
    real = world.clone_motion_models
    monkeypatch.setattr(world, "clone_motion_models", lambda: calls.append(1) or real())
    try:
        world.reset("dynamic-fast", 100002)
        planner.reset(world)
        for _ in range(5):
            world.step(planner.act(world))
    finally:
        world.close()
        planner.close()
    assert bool(calls) == privileged


def test_the_warm_start_shifts_by_the_loops_share_of_a_plan_step() -> None:
    from armreflex.sw.mpc_optimizer import shift_plan

    plan = np.arange(12.0).reshape(4, 3)
    assert np.array_equal(shift_plan(plan, 1.0), np.concatenate([plan[1:], plan[-1:]]))
    quarter = shift_plan(plan, 0.25)
    assert np.allclose(quarter[:3], plan[:3] + 0.25 * 3.0) and np.allclose(quarter[3], plan[3])


@needs_models
def test_at_100_hz_a_decision_applies_a_quarter_plan_step_and_a_25_hz_world_is_refused() -> None:
    from armreflex.sw.mpc import make_mpc_planner

    planner = make_mpc_planner("mpc", decision_period_s=0.01)
    world = World(WorldConfig(decision_period_s=0.01))
    try:
        world.reset("dynamic", 100002)
        planner.reset(world)
        for _ in range(5):
            dq = planner.act(world)
            assert np.all(np.abs(dq) <= world.config.max_dq_rad + 1e-12)  # 0.025 rad
            world.step(dq)
        assert planner.optimizer.step_ratio == 0.25
    finally:
        world.close()
    slow = World(WorldConfig())
    try:
        slow.reset("dynamic", 100002)
        with pytest.raises(ValueError, match="built for 100 Hz decisions, but the world "
                                             "decides at 25 Hz"):
            planner.reset(slow)
    finally:
        slow.close()
        planner.close()


def _ssm_image():
    from armreflex.hw_model.image import random_image
    from armreflex.hw_model.interlock import image_under

    img = random_image(69, (8,), seed=3, n_spheres=kin.N_SPHERES, n_obstacles=5)
    radii = tuple(float(r) for r in kin.SPHERE_RADII_M)
    return image_under(img, "ssm", sphere_radii_m=radii, decision_period_s=0.04)[0]


def test_ssm_gate_model_is_the_interlocks_rule() -> None:
    """The roll-outs' SSM model gives hw_model's integer status on random pairs (those
    within 3 mm of a threshold, where the integers' rounding decides, left out)."""
    from armreflex.hw_model import interlock as ilk
    from armreflex.sw.mpc_rollout import SsmGateModel, gate_model

    image = _ssm_image()
    model = gate_model(image.interlock)
    assert isinstance(model, SsmGateModel) and model.needs_motion
    rng = np.random.default_rng(5)
    S, M, B = kin.N_SPHERES, 5, 400
    spheres = rng.normal(0, 0.05, (S, B, 3)) + rng.uniform(-0.8, 0.8, (1, B, 3))  # arm by arm
    centres = rng.uniform(-0.5, 0.5, (M, 3))
    w = rng.normal(0, 0.6, (S, B, 3))
    u = rng.normal(0, 1.0, (M, 3))
    got = model.factor(spheres, centres, w, u)
    status, _ = ilk.ssm_interlock(
        image, ilk.quantize_positions(image, spheres.transpose(1, 0, 2)),
        ilk.quantize_reach(image, w.transpose(1, 0, 2), "sphere"),
        np.broadcast_to(ilk.quantize_positions(image, centres), (B, M, 3)),
        np.broadcast_to(ilk.quantize_reach(image, u, "obstacle"), (B, M, 3)),
        np.ones((B, M), dtype=bool))
    want = np.choose(status, [1.0, model.slow_factor, 0.0])  # OK, SLOW, STOP
    # the margin of every pair to its thresholds, m: far from all of them the rules agree
    e = spheres[:, :, None] - centres[None, None]
    dist = np.linalg.norm(e, axis=-1)
    closing = np.maximum(np.einsum("skmx,mx->skm", e, u) / dist, model.min_speed_mps)
    s_p = (closing * model.obstacle_time_s + model.margin_m
           + (np.linalg.norm(w, axis=-1) * model.sphere_time_s)[..., None])
    d = dist - model.sphere_radii_m[:, None, None] - model.obstacle_radius_m
    near = np.minimum(np.abs(d - s_p), np.abs(d - s_p - model.slow_margin_m)) < 0.003
    clear = ~near.any(axis=(0, 2))
    assert clear.sum() > 200 and min(np.sum(got[clear] == v) for v in (0.0, 0.5, 1.0)) > 20
    np.testing.assert_array_equal(got[clear], want[clear])


def test_ssm_gate_model_stops_an_approach_and_passes_a_retreat_slowed() -> None:
    from armreflex.sw.mpc_rollout import gate_model

    model = gate_model(_ssm_image().interlock)
    r = float(model.sphere_radii_m[0])
    spheres = np.zeros((kin.N_SPHERES, 1, 3))
    spheres[:] = [5.0, 5.0, 5.0]  # far away but sphere 0
    spheres[0, 0] = [0.0, 0.0, 0.0]
    gap = 0.12  # surface distance
    centre = np.array([[r + model.obstacle_radius_m + gap, 0.0, 0.0]])
    toward = np.array([[-1.5, 0.0, 0.0]])  # the hand closes at 1.5 m/s
    at_rest = np.zeros((kin.N_SPHERES, 1, 3))
    assert model.factor(spheres, centre, at_rest, 0 * toward)[0] == 1.0  # a still hand: ok
    assert model.factor(spheres, centre, at_rest, toward)[0] == 0.0  # a fast one: stop
    away = at_rest.copy()
    away[0, 0] = [-0.5, 0.0, 0.0]  # the sphere moves away from it
    assert model.factor(spheres, centre, away, toward)[0] == model.slow_factor
