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
    calls = {"getLinkState": 0, "getClosestPoints": 0, "dh_frames": 0}
    for name in ("getLinkState", "getClosestPoints"):
        real = getattr(pb, name)

        def spy(*a, _real=real, _name=name, **k):
            calls[_name] += 1
            return _real(*a, **k)
        monkeypatch.setattr(pb, name, spy)
    real_dh = kin.dh_frames

    def dh_spy(q):
        calls["dh_frames"] += 1
        return real_dh(q)
    monkeypatch.setattr(kin, "dh_frames", dh_spy)
    world.step(np.zeros(6))
    for key in calls:
        calls[key] = 0
    observer = LocalObserver("cv", "fuzzy")
    observer.observe(world, world.goal_pos)
    world.snapshot()
    # (the flange pose is usually already cached: World.step read it for the metrics)
    assert calls["getLinkState"] <= 1
    assert calls["getClosestPoints"] == 0 and calls["dh_frames"] == 1


def test_bad_interlock_slots_raise():
    with pytest.raises(ObserverConfigError, match="interlock_slots"):
        LocalObserver("none", "fixed", interlock_slots=0)
