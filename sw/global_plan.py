"""The global layer's grid, its observation and the waypoint roll-out of a global policy.

The PPO global layer plans on the static occupancy grid of a scene
(:meth:`armreflex.sim.world.World.static_occupancy`, an
:class:`armreflex.sim.occupancy.OccupancyGrid`). This module is the one
definition of the policy's observation
(:func:`global_observation`) and of the roll-out that turns a policy into
waypoints (:func:`plan_with_policy`); the training env
(``armreflex.training.envs.GlobalPlanEnv``) and the HRL controller share it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from armreflex.sim.occupancy import OccupancyGrid

MOVES = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
"""The global layer's actions: one-cell moves +x, −x, +y, −y, +z, −z."""


def global_obs_dim(crop: int) -> int:
    """Length of :func:`global_observation`'s vector."""
    return crop**3 + 6


def global_observation(grid: OccupancyGrid, cell: np.ndarray, goal_cell: np.ndarray,
                       crop: int = 5) -> np.ndarray:
    """The global layer's observation (GlobalPlan-v0 and the HRL controller).

    Layout (float32): the ``crop³`` occupancy window centred on ``cell``
    (x-major, 1 = occupied or outside the grid), then (goal − cell centre)
    in m ÷ 0.5 clipped to ±4, then the cell centre in m (world frame).
    """
    half = crop // 2
    padded = np.pad(grid.occupied, half, constant_values=True)
    c = np.asarray(cell, dtype=int)
    window = padded[c[0]:c[0] + crop, c[1]:c[1] + crop, c[2]:c[2] + crop]
    rel = (np.asarray(goal_cell) - c) * grid.resolution_m / 0.5
    pos = grid.centre_of(c)
    return np.concatenate([window.reshape(-1).astype(np.float32),
                           np.clip(rel, -4.0, 4.0).astype(np.float32),
                           np.clip(pos, -4.0, 4.0).astype(np.float32)])


def _action_scores(policy: Any, obs: np.ndarray) -> np.ndarray:
    """Per-action preference (higher is better) of a global policy at one observation."""
    if hasattr(policy, "logits"):  # armreflex.sw.policy_io.MLPPolicy
        return np.asarray(policy.logits(obs), dtype=np.float64).reshape(6)
    if hasattr(policy, "policy") and hasattr(policy.policy, "get_distribution"):  # SB3 PPO
        import torch as th

        with th.no_grad():
            o = policy.policy.obs_to_tensor(obs)[0]
            probs = policy.policy.get_distribution(o).distribution.probs
        return probs.cpu().numpy().reshape(6)
    action, _ = policy.predict(obs, deterministic=True)
    scores = np.zeros(6)
    scores[int(action)] = 1.0
    return scores


def plan_with_policy(policy: Any, grid: OccupancyGrid, start_xyz: np.ndarray, goal_xyz: np.ndarray,
                     crop: int = 5, max_steps: int = 200,
                     avoid_revisits: bool = True) -> list[np.ndarray]:
    """Roll a trained global policy out on a grid; returns the waypoint cell centres.

    Greedy decoding takes the policy's best move. A deterministic policy on
    an egocentric window can oscillate between two cells whose windows look
    alike; with ``avoid_revisits`` the decoder takes the best-scoring move
    into a free cell not visited yet in this plan (falling back to the best
    free move when every neighbour was visited). Moves into occupied or
    outside cells are never taken.

    Parameters
    ----------
    policy : object
        An ``armreflex.sw.policy_io.MLPPolicy`` (argmax head), an SB3 PPO
        model, or anything with SB3's ``predict``.
    grid : OccupancyGrid
    start_xyz, goal_xyz : ndarray, shape (3,)
        World positions, m.
    crop : int
        Crop of the policy's observation.
    max_steps : int
        Move limit.
    avoid_revisits : bool
        Use the no-revisit decoding (else greedy).

    Returns
    -------
    list of ndarray
        Cell centres visited after the start; the goal cell is last when reached.
    """
    cell, goal = grid.cell_of(start_xyz), grid.cell_of(goal_xyz)
    shape = np.array(grid.occupied.shape)
    visited = {tuple(cell)}
    out: list[np.ndarray] = []
    for _ in range(max_steps):
        if np.array_equal(cell, goal):
            break
        scores = _action_scores(policy, global_observation(grid, cell, goal, crop))
        order = np.argsort(-scores, kind="stable")
        if not avoid_revisits:
            order = order[:1]
        free = []
        for a in order:
            new = cell + MOVES[int(a)]
            if np.all(new >= 0) and np.all(new < shape) and not grid.occupied[tuple(new)]:
                free.append(new)
        if not free:
            continue  # greedy decoding into a wall: stay (the env refuses the move too)
        fresh = [n for n in free if tuple(n) not in visited]
        cell = fresh[0] if fresh else free[0]
        visited.add(tuple(cell))
        out.append(grid.centre_of(cell))
    return out
