"""The local layer's reward: the paper's equations 2–5, 8 and 9.

The paper's terms, with its constants (section 2.2 and 3.2):

* eq. 3, path: ``R_path = -λ1 ‖s_rob − s_goal‖₂`` with λ1 = 0.8. In the local
  (SAC) layer ``s_goal`` is the **current waypoint** laid by the global layer,
  not the final goal: the local layer's task is to reach the waypoint, and the
  global layer moves the waypoint on (eq. 1 trigger). For the single-layer
  ablation and the DDPG baseline the waypoint *is* the final goal.
* eq. 4, safety: ``R_safe = -λ2`` if ``d_min < d_th`` else
  ``-λ2 exp(-k (d_min − d_th))``, with λ2 = 1.5 and d_th = 0.2 m. The paper
  leaves the attenuation k open. We use **k = 10 m⁻¹**
  (:data:`K_ATTENUATION_PER_M`): the penalty falls to e⁻¹ ≈ 37 % of λ2 at
  0.1 m beyond the threshold and to e⁻³ ≈ 5 % at d0 = 0.5 m, the edge of the
  potential field of eq. 8. So the two distance-shaped terms share one
  influence radius: beyond d0 neither shapes the policy noticeably, inside it
  both grow. A smaller k (e.g. 3 m⁻¹) would still charge 40 % of λ2 at 0.5 m
  and penalise free-space motion everywhere in the UR5's workspace; a larger
  k (e.g. 30 m⁻¹) would make eq. 4 a near-step at d_th with no gradient to
  learn from. Eq. 4 is continuous at ``d_min = d_th`` (both branches give −λ2).
* eq. 5, energy: ``R_energy = -λ3 ‖Δq‖₂`` with λ3 = 0.3, Δq in rad (the
  action, per decision).
* eq. 2: ``R_total = w1 R_path + w2 R_safe + w3 R_energy`` with the fuzzy
  weights (``armreflex.sw.fuzzy``), w1 + w2 + w3 = 1.
* eq. 8, repulsion: the paper prints ``R_repel = Σ η (1/d_i − 1/d0)²`` for
  ``d_i < d0`` (η = 10, d0 = 0.5 m), which is **positive** and so, added to
  the reward in eq. 9, would *reward* closeness — the opposite of the text
  ("enhance the punishment of obstacle avoidance at close range"). We use the
  penalty ``R_repel = −η Σ_{d_i < d0} (1/d_i − 1/d0)²``. The paper's d_i are
  the distances from the arm to the *dynamic* obstacles; the caller decides
  which distances to pass (the env passes the arm–obstacle surface distance
  of each dynamic obstacle).
* Distance floor: 1/d diverges at contact, and the arm–obstacle surface
  distance reaches 0 (or goes negative in penetration). Every d_i is clamped
  to ``d_i ≥ D_FLOOR_M = 0.05 m`` before eq. 8. 0.05 m is the smallest
  clearance the arm's collision-sphere model resolves reliably (its spheres
  over-approximate the links by a few centimetres), so distances below it
  carry no extra information, and the floor bounds one obstacle's term at
  η (1/0.05 − 1/0.5)² = 3240, which keeps the critic's targets finite. The
  clamp changes nothing for d_i ≥ 0.05 m.
* eq. 9: ``R_SAC = R_total + R_repel``.

Terminal events (collision, reaching the waypoint or goal) are **not** in the
paper. :class:`RewardParams` carries two optional extras, both off by default
(0.0), which the env may switch on through its config: a one-off
``collision_penalty`` and a ``reach_bonus``. They are returned separately
(:func:`r_terminal`, :attr:`RewardTerms.terminal`) and are never mixed into
the paper's equations.

All functions are pure and take SI units: metres and radians.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

LAMBDA_PATH = 0.8
LAMBDA_SAFE = 1.5
LAMBDA_ENERGY = 0.3
D_TH_M = 0.2
D0_M = 0.5
ETA_REPEL = 10.0
K_ATTENUATION_PER_M = 10.0
D_FLOOR_M = 0.05

# Optional terminal extras (not in the paper); 0.0 means off.
COLLISION_PENALTY_DEFAULT = 0.0
REACH_BONUS_DEFAULT = 0.0
# Suggested values when the env switches the extras on: one collision costs
# about as much as 50 decisions at the d_th penalty, one reach is worth a few
# seconds of the path term at 0.5 m.
COLLISION_PENALTY_SUGGESTED = 50.0
REACH_BONUS_SUGGESTED = 10.0


class RewardConfigError(ValueError):
    """A reward parameter or input is out of range."""


@dataclass(frozen=True)
class RewardParams:
    """Constants of the reward; the defaults are the paper's.

    Parameters
    ----------
    lambda_path, lambda_safe, lambda_energy : float
        λ1, λ2, λ3 of eqs 3–5.
    d_th_m : float
        Safety threshold of eq. 4, m.
    k_per_m : float
        Attenuation k of eq. 4, 1/m.
    d0_m : float
        Influence radius of eq. 8, m.
    eta : float
        Repulsion coefficient η of eq. 8.
    d_floor_m : float
        Lower clamp of the distances in eq. 8, m.
    collision_penalty : float
        Optional extra (not in the paper): subtracted once on collision. 0 = off.
    reach_bonus : float
        Optional extra (not in the paper): added once on reaching. 0 = off.
    """

    lambda_path: float = LAMBDA_PATH
    lambda_safe: float = LAMBDA_SAFE
    lambda_energy: float = LAMBDA_ENERGY
    d_th_m: float = D_TH_M
    k_per_m: float = K_ATTENUATION_PER_M
    d0_m: float = D0_M
    eta: float = ETA_REPEL
    d_floor_m: float = D_FLOOR_M
    collision_penalty: float = COLLISION_PENALTY_DEFAULT
    reach_bonus: float = REACH_BONUS_DEFAULT

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not np.isfinite(value) or value < 0.0:
                raise RewardConfigError(
                    f"reward parameter {name}={value!r}: must be finite and >= 0"
                )
        if self.d0_m <= 0.0 or self.d_floor_m <= 0.0:
            raise RewardConfigError(
                f"reward parameters d0_m={self.d0_m}, d_floor_m={self.d_floor_m}: must be > 0"
            )
        if self.d_floor_m >= self.d0_m:
            raise RewardConfigError(
                f"reward parameter d_floor_m={self.d_floor_m}: must be below d0_m={self.d0_m}"
            )

    @classmethod
    def from_mapping(cls, values: dict[str, float]) -> RewardParams:
        """Build from a config table (e.g. a TOML ``[reward]`` section).

        Raises
        ------
        RewardConfigError
            On an unknown key or a bad value.
        """
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(values) - known)
        if unknown:
            raise RewardConfigError(
                f"reward config: unknown key(s) {unknown}; known: {sorted(known)}"
            )
        return cls(**{k: float(v) for k, v in values.items()})


PAPER = RewardParams()


@dataclass(frozen=True)
class RewardTerms:
    """One decision's reward, term by term, for logging.

    ``sac`` is eq. 9 (the paper's reward); ``terminal`` holds the optional
    extras; ``reward = sac + terminal`` is what the env returns.
    """

    path: float
    safe: float
    energy: float
    repel: float
    w1: float
    w2: float
    w3: float
    total: float
    sac: float
    terminal: float
    reward: float

    def as_dict(self) -> dict[str, float]:
        """The terms as a flat ``{name: value}`` dict (e.g. for an ``info`` dict)."""
        return asdict(self)


def r_path(ee_pos_m: np.ndarray, target_pos_m: np.ndarray, params: RewardParams = PAPER) -> float:
    """Eq. 3: ``-λ1 ‖ee − target‖₂``; ``target`` is the current waypoint.

    Parameters
    ----------
    ee_pos_m, target_pos_m : ndarray, shape (3,)
        End-effector and target positions, m.
    params : RewardParams

    Returns
    -------
    float
    """
    diff = np.asarray(ee_pos_m, dtype=np.float64) - np.asarray(target_pos_m, dtype=np.float64)
    return float(-params.lambda_path * np.linalg.norm(diff))


def r_safe(d_min_m: float | np.ndarray, params: RewardParams = PAPER) -> float | np.ndarray:
    """Eq. 4: ``-λ2`` below ``d_th``, ``-λ2 exp(-k (d − d_th))`` from ``d_th`` up.

    Parameters
    ----------
    d_min_m : float or ndarray
        Minimum arm–obstacle distance, m (array: evaluated element-wise).
        With no obstacle pass ``inf`` (gives 0).
    params : RewardParams

    Returns
    -------
    float, or ndarray shaped like ``d_min_m``
    """
    d = np.asarray(d_min_m, dtype=np.float64)
    if np.isnan(d).any():
        raise RewardConfigError("r_safe: d_min is NaN")
    excess = np.maximum(d - params.d_th_m, 0.0)
    out = np.where(d < params.d_th_m, -params.lambda_safe,
                   -params.lambda_safe * np.exp(-params.k_per_m * excess))
    return float(out) if out.ndim == 0 else out


def r_energy(dq_rad: np.ndarray, params: RewardParams = PAPER) -> float:
    """Eq. 5: ``-λ3 ‖Δq‖₂`` of this decision's joint increment (rad).

    Parameters
    ----------
    dq_rad : ndarray, shape (6,)
    params : RewardParams

    Returns
    -------
    float
    """
    return float(-params.lambda_energy * np.linalg.norm(np.asarray(dq_rad, dtype=np.float64)))


def r_repel(distances_m: np.ndarray, params: RewardParams = PAPER) -> float:
    """Eq. 8 as a penalty: ``-η Σ_{d_i < d0} (1/max(d_i, d_floor) − 1/d0)²``.

    Parameters
    ----------
    distances_m : ndarray, shape (N,)
        Arm-to-obstacle distances of the (dynamic) obstacles, m. Empty gives 0.
    params : RewardParams

    Returns
    -------
    float
        ≤ 0.
    """
    d = np.asarray(distances_m, dtype=np.float64).reshape(-1)
    if np.isnan(d).any():
        raise RewardConfigError("r_repel: a distance is NaN")
    d = d[d < params.d0_m]
    d = np.maximum(d, params.d_floor_m)
    return float(-params.eta * np.sum((1.0 / d - 1.0 / params.d0_m) ** 2))


def _check_weights(weights: np.ndarray) -> np.ndarray:
    w = np.asarray(weights, dtype=np.float64).reshape(-1)
    if w.shape != (3,) or not np.all(np.isfinite(w)) or np.any(w < 0.0):
        raise RewardConfigError(f"reward weights {w.tolist()}: need 3 finite values >= 0")
    if abs(w.sum() - 1.0) > 1e-6:
        raise RewardConfigError(f"reward weights {w.tolist()}: must sum to 1 (eq. 2)")
    return w


def r_total(
    weights: np.ndarray,
    ee_pos_m: np.ndarray,
    target_pos_m: np.ndarray,
    d_min_m: float,
    dq_rad: np.ndarray,
    params: RewardParams = PAPER,
) -> float:
    """Eq. 2: ``w1 R_path + w2 R_safe + w3 R_energy``.

    Parameters
    ----------
    weights : ndarray, shape (3,)
        (w1, w2, w3), non-negative, summing to 1.
    ee_pos_m, target_pos_m : ndarray, shape (3,)
        End effector and current waypoint, m.
    d_min_m : float
        Minimum arm–obstacle distance, m.
    dq_rad : ndarray, shape (6,)
        The decision's joint increment, rad.
    params : RewardParams

    Returns
    -------
    float
    """
    w = _check_weights(weights)
    return float(
        w[0] * r_path(ee_pos_m, target_pos_m, params)
        + w[1] * r_safe(d_min_m, params)
        + w[2] * r_energy(dq_rad, params)
    )


def r_sac(
    weights: np.ndarray,
    ee_pos_m: np.ndarray,
    target_pos_m: np.ndarray,
    d_min_m: float,
    dq_rad: np.ndarray,
    dynamic_distances_m: np.ndarray,
    params: RewardParams = PAPER,
) -> float:
    """Eq. 9: ``R_total + R_repel`` (the paper's local-layer reward, no extras).

    Parameters are those of :func:`r_total` plus ``dynamic_distances_m``,
    shape (N,), the arm distance to each dynamic obstacle (m) for eq. 8.
    """
    return r_total(weights, ee_pos_m, target_pos_m, d_min_m, dq_rad, params) + r_repel(
        dynamic_distances_m, params
    )


def r_terminal(collided: bool, reached: bool, params: RewardParams = PAPER) -> float:
    """Optional terminal extras (not in the paper): ``reach_bonus − collision_penalty``.

    Both default to 0 (off), so with :data:`PAPER` this returns 0.
    """
    return float(reached) * params.reach_bonus - float(collided) * params.collision_penalty


def reward_terms(
    weights: np.ndarray,
    ee_pos_m: np.ndarray,
    target_pos_m: np.ndarray,
    d_min_m: float,
    dq_rad: np.ndarray,
    dynamic_distances_m: np.ndarray,
    collided: bool = False,
    reached: bool = False,
    params: RewardParams = PAPER,
) -> RewardTerms:
    """Every term of one decision's reward (see :class:`RewardTerms`).

    Parameters are those of :func:`r_sac` plus the terminal flags.
    """
    w = _check_weights(weights)
    path = r_path(ee_pos_m, target_pos_m, params)
    safe = float(r_safe(d_min_m, params))
    energy = r_energy(dq_rad, params)
    repel = r_repel(dynamic_distances_m, params)
    total = float(w[0] * path + w[1] * safe + w[2] * energy)
    sac = total + repel
    terminal = r_terminal(collided, reached, params)
    return RewardTerms(
        path=path, safe=safe, energy=energy, repel=repel,
        w1=float(w[0]), w2=float(w[1]), w3=float(w[2]),
        total=total, sac=sac, terminal=terminal, reward=sac + terminal,
    )
