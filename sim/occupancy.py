"""The static occupancy grid: one class, one cell convention.

Convention
----------
``origin_m`` is the **lower corner** of cell ``(0, 0, 0)``. Cell ``(i, j, k)``
spans ``origin_m + [i, j, k] · resolution_m`` to ``… + resolution_m``; its
centre is ``origin_m + ([i, j, k] + 0.5) · resolution_m`` and a world point
``p`` lies in cell ``floor((p − origin_m) / resolution_m)``.

Every user reads the grid through :meth:`OccupancyGrid.centre_of` and
:meth:`OccupancyGrid.cell_of`: :meth:`armreflex.sim.world.World.static_occupancy`
builds it, the A* planner (:mod:`armreflex.sw.astar_apf`), the PPO global layer
(:mod:`armreflex.sw.global_plan`) and the training envs plan on it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class GridError(ValueError):
    """An occupancy grid of the wrong shape, origin or resolution (named in the message)."""


@dataclass(frozen=True)
class OccupancyGrid:
    """Voxel grid of the static obstacles and the table (see the module docstring).

    Parameters
    ----------
    occupied : ndarray of bool, shape (nx, ny, nz)
        True where a cell is blocked.
    origin_m : ndarray, shape (3,)
        Lower corner of cell (0, 0, 0), m, world frame.
    resolution_m : float
        Cell edge, m.
    reachable_mask : ndarray of bool, shape (nx, ny, nz), optional
        Cells whose centre the flange can plausibly reach (``World.static_occupancy``
        fills it; ``None`` for maps without an arm, e.g. random training maps).
    """

    occupied: np.ndarray
    origin_m: np.ndarray
    resolution_m: float
    reachable_mask: np.ndarray | None = None

    def __post_init__(self) -> None:
        occ = np.asarray(self.occupied)
        if occ.ndim != 3 or occ.dtype != bool:
            raise GridError(
                f"OccupancyGrid.occupied: expected a (nx, ny, nz) bool array, got "
                f"{occ.dtype} {occ.shape}"
            )
        origin = np.asarray(self.origin_m, dtype=np.float64)
        if origin.shape != (3,) or not np.all(np.isfinite(origin)):
            raise GridError(f"OccupancyGrid.origin_m: expected 3 finite values, got {origin!r}")
        object.__setattr__(self, "origin_m", origin)
        if not (np.isfinite(self.resolution_m) and self.resolution_m > 0):
            raise GridError(f"OccupancyGrid.resolution_m: must be > 0, got {self.resolution_m!r}")
        if self.reachable_mask is not None and np.shape(self.reachable_mask) != occ.shape:
            raise GridError(
                f"OccupancyGrid.reachable_mask: shape {np.shape(self.reachable_mask)} "
                f"!= occupied {occ.shape}"
            )

    @property
    def shape(self) -> tuple[int, int, int]:
        """Grid shape (nx, ny, nz)."""
        return self.occupied.shape

    def cell_of(self, xyz: np.ndarray) -> np.ndarray:
        """Index of the cell containing world point(s) ``xyz`` (…, 3), clipped into the grid."""
        idx = np.floor((np.asarray(xyz, dtype=np.float64) - self.origin_m) / self.resolution_m)
        return np.clip(idx.astype(int), 0, np.array(self.shape) - 1)

    def index_of(self, xyz: np.ndarray) -> tuple[int, int, int]:
        """:meth:`cell_of` of one point as a tuple (for indexing ``occupied``)."""
        i = self.cell_of(np.asarray(xyz, dtype=np.float64).reshape(3))
        return int(i[0]), int(i[1]), int(i[2])

    def centre_of(self, idx: tuple[int, int, int] | np.ndarray) -> np.ndarray:
        """World position of cell centre(s), m (works on (…, 3) index arrays)."""
        return self.origin_m + (np.asarray(idx, dtype=np.float64) + 0.5) * self.resolution_m
