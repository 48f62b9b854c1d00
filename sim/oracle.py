"""PRIVILEGED: the moving obstacles' true future, for the ``mpc-oracle`` measuring instrument only.

Every planner a robot could run sees the obstacles through the sensor (the
world's snapshot, DESIGN.md contract 12). The oracle is the one clearly named
exception (contract 14): :class:`MotionOracle` deep-copies the world's motion
models (:meth:`armreflex.sim.world.World.clone_motion_models`) and steps the
copies forward exactly as the world will step the originals, so the MPC that
uses it (``mpc-oracle``) rolls out against where each obstacle *will* be. Its
success rate is the headroom of that MPC with perfect prediction: a ceiling to
measure against, never a planner to ship. Nothing of it may reach a shipped
planner, a student's observation or the accelerator.

The targeted models (a ``reach`` hand aims at the end effector when it
launches) are told, before each future decision, where the arm will be then:
the caller's planned flange path, as the world tells the originals the flange
position before each step. The world's own models are never touched (the
copies share no state with them: positions, phases and random generators are
all copied).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from armreflex.sim.rates import REFERENCE_PERIOD_S


class MotionOracle:
    """The true future positions of the moving obstacles over a look-ahead (module docstring).

    Parameters
    ----------
    physics_dt_s : float
        The world's physics step, s.
    steps_per_decision : int
        Physics steps per look-ahead step (:meth:`for_world`).
    """

    def __init__(self, physics_dt_s: float, steps_per_decision: int) -> None:
        if not physics_dt_s > 0 or steps_per_decision < 1:
            raise ValueError(f"MotionOracle: physics_dt_s={physics_dt_s!r}, steps_per_decision="
                             f"{steps_per_decision!r}: both must be positive")
        self.physics_dt_s = float(physics_dt_s)
        self.steps_per_decision = int(steps_per_decision)

    @classmethod
    def for_world(cls, world: Any, step_s: float = REFERENCE_PERIOD_S) -> MotionOracle:
        """The oracle of ``world``'s physics (``world.config``), looking ahead in steps of
        ``step_s`` (the MPC's 40 ms plan step at every decision rate; at 25 Hz one
        decision, at 100 Hz the targeted models then re-aim every 40 ms, not every 10)."""
        steps = round(step_s / world.config.physics_dt_s)
        return cls(world.config.physics_dt_s, steps)

    def future_positions(self, world: Any, arm_path_m: np.ndarray) -> np.ndarray:
        """The moving obstacles' true centres now and after each of the next decisions.

        Parameters
        ----------
        world : World
            The world whose motion models are copied (and left untouched).
        arm_path_m : ndarray (H, 3)
            Where the flange will be at the start of each of the next H decisions, m
            (row 0: now); the targeted models aim at it.

        Returns
        -------
        ndarray (H + 1, M, 3)
            Row 0 the centres now, row h after h decisions, m, in the world's order of
            the moving obstacles.
        """
        path = np.asarray(arm_path_m, dtype=np.float64).reshape(-1, 3)
        models = world.clone_motion_models()
        out = np.empty((len(path) + 1, len(models), 3))
        out[0] = [m.position_tuple for m in models]
        dt, n = self.physics_dt_s, self.steps_per_decision
        for h, arm in enumerate(path):
            for m in models:
                m.set_targets(arm_m=arm)
            for _ in range(n):
                for m in models:
                    m.step(dt)
            out[h + 1] = [m.position_tuple for m in models]
        return out
