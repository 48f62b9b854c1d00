"""The rtl backend (Icarus in the loop) matches the fixed backend bit for bit over an episode."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from armreflex.hw_model.image import random_image
from armreflex.sim import kinematics as kin
from armreflex.sim.world import World, WorldConfig
from armreflex.sw.backends import FixedBackend, SafetyInput
from armreflex.sw.local_obs import LocalObserver
from armreflex.sw.observation import OBS_DIM, OBS_LAYOUT_VERSION

pytestmark = pytest.mark.skipif(shutil.which("iverilog") is None, reason="iverilog missing")


def test_rtl_backend_matches_fixed_over_an_episode():
    from armreflex.sw.rtl_backend import RTLBackend

    image = random_image(OBS_DIM, (16, 16), seed=5, n_spheres=kin.N_SPHERES, n_obstacles=5,
                         obs_layout_version=OBS_LAYOUT_VERSION)
    fixed, rtl = FixedBackend(image), RTLBackend(image, lanes=4)
    world = World(WorldConfig(kinematic=True))
    observer = LocalObserver("cv", "fuzzy", interlock_slots=image.n_obstacles)
    statuses, compared = set(), 0
    try:
        world.reset("dynamic", seed=3)
        observer.reset()
        while not world.done and compared < 60:
            obs, _, safety = observer.observe(world, world.goal_pos)
            # pull one obstacle onto the arm every tenth decision so that stop
            # decisions are compared too
            if compared % 10 == 9:
                obstacles, valid = safety.obstacles_m.copy(), safety.valid.copy()
                obstacles[:, 0] = safety.spheres_m[4]
                valid[:, 0] = True
                safety = SafetyInput(safety.spheres_m, obstacles, valid)
            a, b = fixed.decide(obs, safety), rtl.decide(obs, safety)
            np.testing.assert_array_equal(b.raw_int, a.raw_int)
            assert b.status == a.status
            assert b.cycles is not None and b.cycles > 0
            statuses.add(a.status)
            compared += 1
            world.step(a.dq_rad)
    finally:
        rtl.close()
        world.close()
    assert compared >= 20
    assert 2 in statuses  # the interlock's stop path was exercised
