"""A global layer that lays waypoints only where the static map needs them: an experiment.

The deployed global layer (:class:`armreflex.sw.global_plan.GlobalLayer`) hands the
local layer its shortened PPO roll-out, resampled every 0.1 m, on every scene. On an
open map that is a straight line of close waypoints. :class:`WhereNeeded` hands over
the goal alone whenever the straight segment from the plan's start to the goal is free
on the clearance grid (the shortened path is that one segment), at the first plan and
at every replan, and the layer's waypoints otherwise.

It is not deployed: ``scripts/waypoints_where_needed.py`` patches it into the
controller in its own process, and a local layer's training env lays its waypoints
with it under ``[env] waypoints = "global-where-needed"``
(``training/configs/local_where_needed.toml``). Adopting it would move it into
``armreflex.sw.global_plan`` as an option of the deployed layer (a change of the
bench's hashed code, so every cell re-measured).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from armreflex.sw.global_plan import GlobalLayer, shorten_path


class WhereNeeded(GlobalLayer):
    """The deployed global layer, but the goal alone where the start–goal segment is free.

    Parameters are those of :class:`armreflex.sw.global_plan.GlobalLayer`.
    """

    def waypoints(self, world: Any, start: np.ndarray) -> np.ndarray:
        """The layer's waypoints, or the goal alone when a free segment reaches it.

        Parameters
        ----------
        world : object
            The world (its static occupancy grid and goal).
        start : ndarray, shape (3,)
            Where the plan starts (the end effector), m.

        Returns
        -------
        ndarray, shape (W, 3)
            The waypoints, m; the last one is the goal.
        """
        wps = super().waypoints(world, start)
        clearance = self.clearance_map(world)
        if self.policy is None or clearance is None:
            return wps
        fine, free = clearance
        path = shorten_path(np.array([np.asarray(start, dtype=np.float64), *wps]), fine, free,
                            margin_m=self.inflate_m + fine.resolution_m)
        if len(path) > 2:
            return wps
        return wps[-1:].copy()
