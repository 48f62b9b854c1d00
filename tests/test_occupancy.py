"""One occupancy grid, one convention: origin_m is the lower corner of cell (0, 0, 0)."""

import numpy as np
import pytest
from armreflex.sim.occupancy import GridError, OccupancyGrid
from armreflex.sim.world import World, WorldConfig
from armreflex.sw.astar_apf import plan_waypoints
from armreflex.sw.global_plan import plan_with_policy
from armreflex.sw.policy_io import MLPPolicy


def test_cell_and_centre_follow_the_corner_convention():
    g = OccupancyGrid(np.zeros((4, 4, 4), bool), np.array([-0.2, -0.2, 0.0]), 0.1)
    np.testing.assert_array_equal(g.cell_of([-0.2, -0.2, 0.0]), [0, 0, 0])
    np.testing.assert_array_equal(g.cell_of([-0.101, -0.2, 0.099]), [0, 0, 0])
    np.testing.assert_array_equal(g.cell_of([-0.099, 0.0, 0.25]), [1, 2, 2])
    np.testing.assert_allclose(g.centre_of((0, 0, 0)), [-0.15, -0.15, 0.05])
    cells = np.argwhere(np.ones(g.shape, bool))
    np.testing.assert_array_equal(g.cell_of(g.centre_of(cells)), cells)
    np.testing.assert_array_equal(g.cell_of([9.0, -9.0, 0.0]), [3, 0, 0])  # clipped


@pytest.mark.parametrize("kwargs, field", [
    ({"occupied": np.zeros((2, 2), bool)}, "occupied"),
    ({"origin_m": np.zeros(2)}, "origin_m"),
    ({"resolution_m": 0.0}, "resolution_m"),
])
def test_bad_grid_raises_naming_the_field(kwargs, field):
    args = {"occupied": np.zeros((2, 2, 2), bool), "origin_m": np.zeros(3), "resolution_m": 0.1}
    with pytest.raises(GridError, match=field):
        OccupancyGrid(**{**args, **kwargs})


def test_astar_and_global_layer_share_the_world_grid():
    with World(WorldConfig(kinematic=True)) as w:
        w.reset("static", seed=0)
        g = w.static_occupancy(0.1)
        assert isinstance(g, OccupancyGrid) and g.reachable_mask is not None
        wps = plan_waypoints(g, w.ee_pos, w.goal_pos, spacing_m=0.1)
        np.testing.assert_array_equal(wps[-1], w.goal_pos)
        # the PPO layer's waypoints are cell centres of the same grid
        policy = MLPPolicy.load(_models() / "global_ppo.npz")
        cells = plan_with_policy(policy, g, w.ee_pos, w.goal_pos)
        for c in cells:
            np.testing.assert_allclose(g.centre_of(g.cell_of(c)), c, atol=1e-12)


def _models():
    from armreflex.common.files import models_dir

    return models_dir()
