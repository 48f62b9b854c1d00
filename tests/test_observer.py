"""The observer: one snapshot per decision, one nearest-obstacle rule (observation, interlock)."""

import numpy as np
import pybullet as pb
import pytest
from armreflex.sim import kinematics as kin
from armreflex.sim.world import World, WorldConfig
from armreflex.sw import observation as obsmod
from armreflex.sw.local_obs import LocalObserver, ObserverConfigError


@pytest.fixture()
def world():
    w = World(WorldConfig(kinematic=True))
    w.reset("dynamic", seed=7)  # 3 to 5 moving spheres
    yield w
    w.close()


def _rows(obs: np.ndarray, k: int) -> np.ndarray:
    start = obsmod.FIELDS[f"obs{k}_rel"].start
    return obs[start:start + 3]


def test_interlock_takes_the_nearest_moving_obstacles_in_the_observation_order(world):
    obs_all = LocalObserver("cv", "fuzzy", interlock_slots=2)
    for _ in range(5):
        world.step(np.full(6, 0.02))
    obs, state, safety = obs_all.observe(world, world.goal_pos)
    st = world.snapshot()
    # the table is the last row, a static obstacle
    rel = np.vstack([st.obstacle_points_m - st.arm_points_m,
                     st.table_point_m - st.table_arm_point_m])
    order = np.argsort(np.linalg.norm(rel, axis=1), kind="stable")
    assert len(rel) - 1 in order[:obsmod.K_OBSTACLES]  # low enough to be among the nearest
    # the observation lists the K nearest by surface distance ...
    for k, i in enumerate(order[:obsmod.K_OBSTACLES]):
        np.testing.assert_array_equal(_rows(obs, k), np.clip(rel[i], -obsmod.CLIP, obsmod.CLIP)
                                      .astype(np.float32))
    # ... and the interlock the first two moving ones of the same order
    moving = [i for i in order if i < len(st.dynamic_mask) and st.dynamic_mask[i]][:2]
    assert safety.obstacles_m.shape == (2, 2, 3) and safety.valid.all()
    np.testing.assert_array_equal(safety.obstacles_m[0], st.obstacle_positions[moving])
    np.testing.assert_array_equal(safety.obstacles_m[1],
                                  st.obstacle_positions[moving] + state.pred_disp[moving])
    np.testing.assert_array_equal(safety.spheres_m, kin.arm_spheres(world.q)[0])
    # the clearance is the table's or the obstacles', whichever is nearer
    assert state.table_m == st.table_clearance_m
    assert obs[obsmod.FIELDS["clearance"].slice][0] == pytest.approx(
        min(state.d_min, state.table_m) * obsmod.CLEARANCE_SCALE, abs=1e-6)


def test_padding_rows_are_invalid(world):
    _, state, safety = LocalObserver("none", "fixed", interlock_slots=8).observe(
        world, world.goal_pos)
    n = int(state.dyn.sum())
    assert safety.valid[:, :n].all() and not safety.valid[:, n:].any()


def test_one_flange_query_and_no_closest_point_query_per_decision(world, monkeypatch):
    """The snapshot fetches the flange once and measures moving spheres analytically."""
    calls = {"getLinkState": 0, "getClosestPoints": 0, "arm_frames": 0}
    for name in ("getLinkState", "getClosestPoints"):
        real = getattr(pb, name)

        def spy(*a, _real=real, _name=name, **k):
            calls[_name] += 1
            return _real(*a, **k)
        monkeypatch.setattr(pb, name, spy)
    real_frames = kin.arm_frames

    def frames_spy(q):
        calls["arm_frames"] += 1
        return real_frames(q)
    monkeypatch.setattr(kin, "arm_frames", frames_spy)
    world.step(np.zeros(6))
    for key in calls:
        calls[key] = 0
    observer = LocalObserver("cv", "fuzzy")
    observer.observe(world, world.goal_pos)
    world.snapshot()
    # (the flange pose is usually already cached: World.step read it for the metrics)
    assert calls["getLinkState"] <= 1
    assert calls["getClosestPoints"] == 0 and calls["arm_frames"] == 1  # one FK per decision


def test_bad_interlock_slots_raise():
    with pytest.raises(ObserverConfigError, match="interlock_slots"):
        LocalObserver("none", "fixed", interlock_slots=0)


def _encode_reference(q, ee, waypoint, hint, rel, vel, disp, clearance_m, weights, max_dq_rad):
    """The encoder's first, field-by-field form (zeros, np.clip, one block table)."""
    f = obsmod.FIELDS
    obs = np.zeros(obsmod.OBS_DIM)
    obs[f["q"].slice] = q * obsmod.Q_SCALE
    obs[f["ee_to_waypoint"].slice] = (waypoint - ee) * obsmod.POS_SCALE
    obs[f["dq_hint"].slice] = np.clip(hint, -max_dq_rad, max_dq_rad) / max_dq_rad
    order = np.argsort(np.linalg.norm(rel, axis=1), kind="stable")[:obsmod.K_OBSTACLES]
    n, k = len(order), obsmod.K_OBSTACLES
    blocks = np.empty((k, obsmod.OBSTACLE_BLOCK))
    blocks[:n, 0:3] = rel[order] * obsmod.REL_SCALE
    blocks[:n, 3:6] = vel[order] * obsmod.VEL_SCALE
    blocks[:n, 6:9] = (rel[order] + disp[order]) * obsmod.REL_SCALE
    blocks[:n, 9] = 1.0
    pad = obsmod.PAD_DISTANCE_M * obsmod.REL_SCALE
    blocks[n:] = [0.0, 0.0, pad, 0.0, 0.0, 0.0, 0.0, 0.0, pad, 0.0]
    base = f["obs0_rel"].start
    obs[base:base + k * obsmod.OBSTACLE_BLOCK] = blocks.reshape(-1)
    obs[f["clearance"].slice] = float(clearance_m) * obsmod.CLEARANCE_SCALE
    obs[f["fuzzy_weights"].slice] = weights
    return np.clip(obs, -obsmod.CLIP, obsmod.CLIP).astype(np.float32)


def test_encode_is_its_field_by_field_form_bit_for_bit():
    """One scaled vector, in-place fields and min/max for np.clip change no bit, with
    fewer and more obstacles than rows, clipped values and signed zeros."""
    rng = np.random.default_rng(11)
    for trial in range(200):
        n = trial % 9
        q = rng.uniform(-7.0, 7.0, 6)
        ee, wp = rng.uniform(-1.0, 1.0, 3), rng.uniform(-3.0, 3.0, 3)
        hint = rng.uniform(-0.2, 0.2, 6) * (trial % 2)  # all -0.0/0.0 every other trial
        rel = rng.normal(scale=1.5, size=(n, 3))
        vel, disp = rng.normal(scale=2.0, size=(n, 3)), rng.normal(scale=0.3, size=(n, 3))
        if n:
            rel[0] = -0.0
        w = rng.dirichlet(np.ones(3))
        clearance = float(rng.uniform(-0.1, 3.0))
        want = _encode_reference(q, ee, wp, -hint, rel, vel, disp, clearance, w, 0.1)
        got = obsmod.encode(q, ee, wp, -hint, rel, vel, disp, clearance, w, max_dq_rad=0.1)
        assert got.dtype == np.float32
        np.testing.assert_array_equal(got.view(np.int32), want.view(np.int32))


def test_observation_is_the_reference_encoding_of_the_snapshot(world):
    """observe's in-place rows (obstacles, then the table) encode what the snapshot holds."""
    observer = LocalObserver("cv", "fixed")
    for _ in range(4):
        world.step(np.full(6, 0.03))
        obs, state, _ = observer.observe(world, world.goal_pos)
        st = world.snapshot()
        rel = np.vstack([st.obstacle_points_m - st.arm_points_m,
                         st.table_point_m - st.table_arm_point_m])
        zero = np.zeros((1, 3))
        hint = obs[obsmod.FIELDS["dq_hint"].slice].astype(np.float64) * 0.1
        want = _encode_reference(st.q, st.ee_pos, world.goal_pos, hint, rel,
                                 np.vstack([st.obstacle_velocities, zero]),
                                 np.vstack([state.pred_disp, zero]),
                                 min(state.d_min, state.table_m), state.weights, 0.1)
        skip = obsmod.FIELDS["dq_hint"].slice  # the hint is the APF step's (tested there)
        np.testing.assert_array_equal(np.delete(obs, np.r_[skip]), np.delete(want, np.r_[skip]))
    moving = st.dynamic_mask  # the predicted displacements were not all zero
    assert np.abs(state.pred_disp[moving]).max() > 0 and not state.pred_disp[~moving].any()
