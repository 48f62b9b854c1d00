"""Fuzzy dynamic-weight controller for the reward weights (w1, w2, w3).

The paper (section 2.2) adapts the weights of eq. 2 — path (w1), safety (w2)
and energy (w3) — to the environment's complexity

    C = n_dynamic / (1 + mean speed [m/s])

and the distance to the goal. Note that C as printed *falls* with obstacle
speed (faster obstacles make it smaller); we implement the paper's formula
as printed. The controller is a zero-order Takagi–Sugeno system.

Inputs and membership functions
-------------------------------
``trap(a, b, c, d)`` rises linearly from 0 at ``a`` to 1 at ``b``, is 1 up to
``c`` and falls to 0 at ``d``; ``tri(a, b, c) = trap(a, b, b, c)``.

=================  ==================================  ===========================
variable           term                                membership
=================  ==================================  ===========================
C (1)              Low                                 trap(−∞, −∞, 0.5, 1.75)
C                  Medium                              tri(0.5, 1.75, 3.0)
C                  High                                trap(1.75, 3.0, ∞, ∞)
dist to goal (m)   Near                                trap(−∞, −∞, 0.15, 0.5)
dist to goal       Large                               trap(0.15, 0.5, ∞, ∞)
=================  ==================================  ===========================

Each input's terms form a partition of unity (memberships sum to 1 at every
value), so at least one rule always fires. The C breakpoints spread the
shipped scenes (``sim/scenes``, C at their mean speeds) over the terms:
``static`` C = 0 (Low), ``narrow`` one obstacle at ~0.2 m/s, C ≈ 0.8 (Low,
some Medium), ``assembly`` two at ~0.25 m/s, C ≈ 1.6 (Medium), and
``warehouse``/``welding``/``dynamic`` four or five obstacles, C ≈ 3.1–3.8
(High).
The distance breakpoints follow the UR5's workspace: start–goal distances
are 0.3–1.2 m, and the last 0.15 m is the fine approach.

Outputs
-------
Each weight has three linguistic levels with singleton values
Low = 0.15, Medium = 0.35, High = 0.6 (:data:`LEVELS`).

Rule base (the paper's three rules, R1–R3, plus R4, which completes it for
the one input combination the paper leaves open: low complexity near the
goal)::

    R1  IF C is High                   THEN w1 Low,    w2 High,   w3 Low
    R2  IF C is Low AND dist is Large  THEN w1 High,   w2 Low,    w3 Low
    R3  IF C is Medium                 THEN w1 Medium, w2 Medium, w3 High
    R4  IF C is Low AND dist is Near   THEN w1 Medium, w2 Low,    w3 High

AND is the product. Defuzzification is the firing-strength weighted average
of the singletons, per output; the three results are then divided by their
sum, so w1 + w2 + w3 = 1 and every weight is ≥ 0.15/1.55 ≈ 0.097 > 0.

Because the memberships are piecewise linear and sum to one, between two
neighbouring C terms each normalised weight is a linear-fractional function
of C and hence monotone. With the rule outputs above this gives:
w2 is non-decreasing in C, w1 is non-increasing in C where the goal is Large,
and w1 is non-decreasing in the goal distance where C is Low.

The fixed-weight ablation uses :data:`FIXED_WEIGHTS` = (1/3, 1/3, 1/3): no
objective preferred, the same as the controller's output averaged over no
information.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LEVELS: dict[str, float] = {"low": 0.15, "medium": 0.35, "high": 0.6}

FIXED_WEIGHTS: np.ndarray = np.full(3, 1.0 / 3.0)
FIXED_WEIGHTS.setflags(write=False)


class FuzzyInputError(ValueError):
    """An input of the fuzzy controller is out of range."""


def trapezoid(x: float, a: float, b: float, c: float, d: float) -> float:
    """Trapezoidal membership ``trap(a, b, c, d)`` at ``x`` (see module doc).

    ``a = b = -inf`` gives a left shoulder, ``c = d = inf`` a right shoulder.
    """
    if x < b:
        return 0.0 if x <= a else (x - a) / (b - a)
    if x <= c:
        return 1.0
    return 0.0 if x >= d else (d - x) / (d - c)


def complexity(n_dynamic: int, mean_speed_mps: float) -> float:
    """The paper's environment complexity ``C = n_dynamic / (1 + mean speed)``.

    Raises
    ------
    FuzzyInputError
        For a negative count or speed, or a non-finite speed.
    """
    if n_dynamic < 0:
        raise FuzzyInputError(f"fuzzy input n_dynamic={n_dynamic}: must be >= 0")
    if not np.isfinite(mean_speed_mps) or mean_speed_mps < 0.0:
        raise FuzzyInputError(f"fuzzy input mean_speed_mps={mean_speed_mps}: must be finite, >= 0")
    return float(n_dynamic) / (1.0 + float(mean_speed_mps))


@dataclass(frozen=True)
class FuzzyWeights:
    """The fuzzy weight controller; breakpoints as in the module docstring.

    Parameters
    ----------
    c_low_end, c_mid, c_high_start : float
        C breakpoints: Low is 1 up to ``c_low_end``, Medium peaks at
        ``c_mid``, High is 1 from ``c_high_start``.
    near_end_m, large_start_m : float
        Distance breakpoints, m: Near is 1 up to ``near_end_m``, Large is 1
        from ``large_start_m``.
    """

    c_low_end: float = 0.5
    c_mid: float = 1.75
    c_high_start: float = 3.0
    near_end_m: float = 0.15
    large_start_m: float = 0.5

    def __post_init__(self) -> None:
        if not (0.0 <= self.c_low_end < self.c_mid < self.c_high_start):
            raise FuzzyInputError("fuzzy breakpoints: need 0 <= c_low_end < c_mid < c_high_start")
        if not (0.0 <= self.near_end_m < self.large_start_m):
            raise FuzzyInputError("fuzzy breakpoints: need 0 <= near_end_m < large_start_m")

    def c_memberships(self, c: float) -> tuple[float, float, float]:
        """(Low, Medium, High) memberships of complexity ``c``."""
        inf = np.inf
        low = trapezoid(c, -inf, -inf, self.c_low_end, self.c_mid)
        med = trapezoid(c, self.c_low_end, self.c_mid, self.c_mid, self.c_high_start)
        high = trapezoid(c, self.c_mid, self.c_high_start, inf, inf)
        return low, med, high

    def dist_memberships(self, dist_m: float) -> tuple[float, float]:
        """(Near, Large) memberships of the distance to the goal, m."""
        inf = np.inf
        near = trapezoid(dist_m, -inf, -inf, self.near_end_m, self.large_start_m)
        large = trapezoid(dist_m, self.near_end_m, self.large_start_m, inf, inf)
        return near, large

    def weights_from_complexity(self, c: float, dist_to_goal_m: float) -> np.ndarray:
        """(w1, w2, w3) for a given complexity ``c`` and goal distance (m)."""
        if not np.isfinite(c) or c < 0.0:
            raise FuzzyInputError(f"fuzzy input C={c}: must be finite and >= 0")
        if not np.isfinite(dist_to_goal_m) or dist_to_goal_m < 0.0:
            raise FuzzyInputError(f"fuzzy input dist_to_goal_m={dist_to_goal_m}: must be >= 0")
        c_low, c_med, c_high = self.c_memberships(c)
        near, large = self.dist_memberships(dist_to_goal_m)
        lo, md, hi = LEVELS["low"], LEVELS["medium"], LEVELS["high"]
        rules = (
            (c_high, (lo, hi, lo)),  # R1
            (c_low * large, (hi, lo, lo)),  # R2
            (c_med, (md, md, hi)),  # R3
            (c_low * near, (md, lo, hi)),  # R4
        )
        strength = np.array([s for s, _ in rules])
        outputs = np.array([o for _, o in rules])
        raw = strength @ outputs / strength.sum()
        return raw / raw.sum()

    def weights(self, n_dynamic: int, mean_speed_mps: float, dist_to_goal_m: float) -> np.ndarray:
        """(w1, w2, w3) for the current scene state.

        Parameters
        ----------
        n_dynamic : int
            Number of dynamic obstacles.
        mean_speed_mps : float
            Their mean speed, m/s (0 when there are none).
        dist_to_goal_m : float
            End-effector distance to the final goal, m.

        Returns
        -------
        ndarray, shape (3,), float64
            Positive weights summing to 1.
        """
        return self.weights_from_complexity(complexity(n_dynamic, mean_speed_mps), dist_to_goal_m)
