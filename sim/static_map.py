"""The static map of a scene: a voxel grid of its static obstacles and the table.

:func:`static_occupancy` is what :meth:`World.static_occupancy
<armreflex.sim.world.World.static_occupancy>` caches per scene; the global layer
plans on it (:mod:`armreflex.sw.global_plan`). The grid's convention is
:class:`~armreflex.sim.occupancy.OccupancyGrid`'s.
"""

from __future__ import annotations

import math

import numpy as np
from armreflex.sim import kinematics as kin
from armreflex.sim.occupancy import OccupancyGrid
from armreflex.sim.scene import Scene

DEFAULT_BOUNDS_M = ((-0.2, -0.8, 0.0), (1.0, 0.8, 0.9))
"""The grid's default box, m: lower and upper corner."""


def map_bounds(resolution_m: float, bounds: np.ndarray | None) -> np.ndarray:
    """Check a grid's resolution and box; the box as a (2, 3) float array, m.

    Raises
    ------
    ValueError
        A resolution that is not > 0, or a box of another shape or with an empty side.
    """
    if not (isinstance(resolution_m, int | float) and resolution_m > 0):
        raise ValueError(f"static_occupancy: resolution_m must be > 0, got {resolution_m!r}")
    b = np.array(DEFAULT_BOUNDS_M if bounds is None else bounds, dtype=np.float64)
    if b.shape != (2, 3) or np.any(b[1] <= b[0]):
        raise ValueError(f"static_occupancy: bad bounds {b.tolist()}")
    return b


def static_occupancy(scene: Scene, resolution_m: float, b: np.ndarray, reach_m: float,
                     column_m: float) -> OccupancyGrid:
    """Voxel grid of ``scene``'s static obstacles and the table.

    Parameters
    ----------
    scene : Scene
    resolution_m : float
        Cell edge, m.
    b : ndarray, shape (2, 3)
        Grid box, m (:func:`map_bounds`).
    reach_m : float
        Reach radius around the shoulder for ``reachable_mask``, m.
    column_m : float
        Horizontal keep-out radius around the base axis, m.

    Returns
    -------
    OccupancyGrid
        A cell is occupied where an obstacle (or the table top) comes within
        the cell's half diagonal of its centre.
    """
    shape = tuple(np.maximum(np.ceil((b[1] - b[0]) / resolution_m).astype(int), 1))
    idx = np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), -1)
    centres = (b[0] + (idx + 0.5) * resolution_m).reshape(-1, 3)
    half_diag = resolution_m * math.sqrt(3) / 2
    occ = centres[:, 2] - resolution_m / 2 <= kin.TABLE_TOP_Z + 1e-9
    for o in scene.static:
        occ |= o.distance(centres) <= half_diag
    shoulder = kin.BASE_POSITION_WORLD + np.array([0.0, 0.0, kin.DH_D[0]])
    reach = np.linalg.norm(centres - shoulder, axis=1) <= reach_m
    reach &= (
        np.hypot(
            centres[:, 0] - kin.BASE_POSITION_WORLD[0],
            centres[:, 1] - kin.BASE_POSITION_WORLD[1],
        )
        >= column_m
    )
    reach &= centres[:, 2] > kin.TABLE_TOP_Z
    return OccupancyGrid(
        occ.reshape(shape), b[0].copy(), float(resolution_m), reach.reshape(shape)
    )
