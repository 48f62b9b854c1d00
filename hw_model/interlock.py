"""The safety interlock: its configuration, its status, and its integer arithmetic.

:class:`InterlockConfig` is the one description of the interlock (DESIGN.md
contract 9): thresholds in metres, the slow factor, the sphere and obstacle
counts, and so which checks are on. The quantiser writes it into the image,
and every backend and the RTL read it from there.

Inputs are int16 positions with ``pos_frac`` fraction bits (m): S arm-sphere
centres and, for each of M obstacles, its current and predicted position with a
valid bit each. For every valid pair the squared distance

    d2 = Σ_axis (o - s)²        (17-bit differences, < 2^34)

is compared with the thresholds of its kind (0 current, 1 predicted):
``d2 < stop_sq[k]`` → stop, ``d2 < slow_sq[k]`` → slow (strictly less, so a
pair exactly at the threshold does not trigger and a threshold of 0 disables).
The thresholds are centre-to-centre distances that already include the
sphere and obstacle radii. Status is the worst over all pairs.

Gate: stop → 0 (hold), slow → ``floor((a·slow_factor + 2^14) / 2^15)``,
ok → ``a``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import IntEnum
from typing import TYPE_CHECKING

import numpy as np
from armreflex.hw_model import formats as fmt

if TYPE_CHECKING:
    from armreflex.hw_model.image import AcceleratorImage

D2_BITS = 34  # three squared 17-bit differences: < 3·2^32 < 2^34
D2_NONE = (1 << D2_BITS) - 1
SLOW_FRAC = 15  # the slow factor is Q0.15
MAX_POINTS = 64  # spheres, obstacles: the image loader's bound

__all__ = ["D2_BITS", "D2_NONE", "SLOW_FRAC", "STATUS_OK", "STATUS_SLOW", "STATUS_STOP",
           "InterlockConfig", "Status", "gate", "interlock", "quantize_positions"]


class Status(IntEnum):
    """Interlock status of one decision (the worst over all sphere–obstacle pairs)."""

    OK = 0
    SLOW = 1
    STOP = 2


# aliases kept for callers that predate Status (sw/controller.py)
STATUS_OK, STATUS_SLOW, STATUS_STOP = Status.OK, Status.SLOW, Status.STOP


@dataclass(frozen=True)
class InterlockConfig:
    """What the interlock checks, in metres: the one definition (DESIGN.md contract 9).

    The defaults are the shipped images' settings (training/quantize.py has
    the probe that chose them). Distances are centre to centre and already
    include the arm-sphere and obstacle radii; a pair strictly closer than a
    threshold triggers it, and a threshold of 0 turns that check off.

    Parameters
    ----------
    stop_distance_m, slow_distance_m : float
        Thresholds against the obstacles' current positions, m.
    pred_stop_distance_m, pred_slow_distance_m : float
        Thresholds against their predicted positions at the horizon, m (0: off).
    slow_factor : float
        Action scale in "slow", in [0, 1] (stored as Q0.15).
    n_spheres : int
        S, arm collision spheres (``armreflex.sim.kinematics.N_SPHERES``).
    n_obstacles : int
        M, obstacle slots (each with a current and a predicted point).
    """

    stop_distance_m: float = 0.12
    slow_distance_m: float = 0.20
    pred_stop_distance_m: float = 0.0
    pred_slow_distance_m: float = 0.0
    slow_factor: float = 0.5
    n_spheres: int = 12
    n_obstacles: int = 5

    def __post_init__(self) -> None:
        for name in ("stop_distance_m", "slow_distance_m", "pred_stop_distance_m",
                     "pred_slow_distance_m"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) \
                    or not 0.0 <= v <= 8.0:
                raise ValueError(f"InterlockConfig.{name} = {v!r} must be a distance in [0, 8] m")
        for stop, slow in (("stop_distance_m", "slow_distance_m"),
                           ("pred_stop_distance_m", "pred_slow_distance_m")):
            if getattr(self, stop) > getattr(self, slow):
                raise ValueError(f"InterlockConfig.{stop} = {getattr(self, stop)} exceeds "
                                 f"{slow} = {getattr(self, slow)}")
        sf = self.slow_factor
        if not isinstance(sf, (int, float)) or isinstance(sf, bool) or not 0.0 <= sf <= 1.0:
            raise ValueError(f"InterlockConfig.slow_factor = {sf!r} must be in [0, 1]")
        for name in ("n_spheres", "n_obstacles"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or not 1 <= v <= MAX_POINTS:
                raise ValueError(f"InterlockConfig.{name} = {v!r} must be an integer in "
                                 f"[1, {MAX_POINTS}]")

    # -- which checks are on ----------------------------------------------------------
    @property
    def checks_current(self) -> bool:
        """Whether the current obstacle positions are checked."""
        return self.stop_distance_m > 0 or self.slow_distance_m > 0

    @property
    def checks_predicted(self) -> bool:
        """Whether the predicted obstacle positions are checked."""
        return self.pred_stop_distance_m > 0 or self.pred_slow_distance_m > 0

    def summary(self) -> str:
        """One line for logs and reports."""
        def d(v: float) -> str:
            return f"{v:.3f} m" if v > 0 else "off"

        return (f"stop {d(self.stop_distance_m)}, slow {d(self.slow_distance_m)} (predicted: "
                f"stop {d(self.pred_stop_distance_m)}, slow {d(self.pred_slow_distance_m)}), "
                f"slow factor {self.slow_factor:g}, {self.n_spheres} spheres, "
                f"{self.n_obstacles} obstacles")

    # -- the integer form the hardware compares ---------------------------------------------
    def stop_sq(self, pos_frac: int) -> tuple[int, int]:
        """Squared stop thresholds (current, predicted) in ``2**(-2·pos_frac)`` m²."""
        return (_sq(self.stop_distance_m, pos_frac), _sq(self.pred_stop_distance_m, pos_frac))

    def slow_sq(self, pos_frac: int) -> tuple[int, int]:
        """Squared slow thresholds (current, predicted), as :meth:`stop_sq`."""
        return (_sq(self.slow_distance_m, pos_frac), _sq(self.pred_slow_distance_m, pos_frac))

    @property
    def slow_factor_q15(self) -> int:
        """The slow factor in Q0.15 (``32768`` = 1.0)."""
        return round(self.slow_factor * (1 << SLOW_FRAC))

    def on_grid(self, pos_frac: int) -> InterlockConfig:
        """This configuration as an image with ``pos_frac`` position bits represents it.

        Distances are rounded to the position grid and the slow factor to
        Q0.15, so ``image.interlock == cfg.on_grid(image.pos_frac)`` says that
        an image was built with ``cfg``.
        """
        unit = float(1 << pos_frac)
        return replace(
            self,
            stop_distance_m=round(self.stop_distance_m * unit) / unit,
            slow_distance_m=round(self.slow_distance_m * unit) / unit,
            pred_stop_distance_m=round(self.pred_stop_distance_m * unit) / unit,
            pred_slow_distance_m=round(self.pred_slow_distance_m * unit) / unit,
            slow_factor=self.slow_factor_q15 / float(1 << SLOW_FRAC),
        )

    @classmethod
    def from_integers(cls, stop_sq: tuple[int, int], slow_sq: tuple[int, int], slow_factor_q15: int,
                      pos_frac: int, n_spheres: int, n_obstacles: int) -> InterlockConfig:
        """The configuration that an image's integer interlock fields stand for.

        Parameters
        ----------
        stop_sq, slow_sq : tuple of int
            Squared thresholds (current, predicted), ``2**(-2·pos_frac)`` m².
        slow_factor_q15 : int
            Slow factor, Q0.15.
        pos_frac : int
            Position fraction bits.
        n_spheres, n_obstacles : int
            S and M.

        Returns
        -------
        InterlockConfig
        """
        unit = float(1 << pos_frac)

        def dist(v: int) -> float:
            return math.sqrt(v) / unit

        return cls(stop_distance_m=dist(stop_sq[0]), slow_distance_m=dist(slow_sq[0]),
                   pred_stop_distance_m=dist(stop_sq[1]), pred_slow_distance_m=dist(slow_sq[1]),
                   slow_factor=slow_factor_q15 / float(1 << SLOW_FRAC), n_spheres=n_spheres,
                   n_obstacles=n_obstacles)


def _sq(distance_m: float, pos_frac: int) -> int:
    return min(round(distance_m * (1 << pos_frac)) ** 2, D2_NONE)


def quantize_positions(image: AcceleratorImage, pos_m: np.ndarray) -> np.ndarray:
    """Encode positions (m) as int16 with ``image.pos_frac`` fraction bits (saturating).

    Parameters
    ----------
    image : AcceleratorImage
        Supplies ``pos_frac``.
    pos_m : ndarray (..., 3)
        Positions, m.

    Returns
    -------
    ndarray of int64, same shape
    """
    return fmt.quantize_float(pos_m, image.pos_frac, fmt.ACT_BITS)


def interlock(
    image: AcceleratorImage,
    sphere_centres_int: np.ndarray,
    obstacle_pos_int: np.ndarray,
    obstacle_valid: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Interlock status of a batch.

    Parameters
    ----------
    image : AcceleratorImage
        Supplies S, M and the thresholds.
    sphere_centres_int : ndarray (B, S, 3)
        Arm-sphere centres, int16.
    obstacle_pos_int : ndarray (B, 2, M, 3)
        Obstacle positions, int16: ``[:, 0]`` current, ``[:, 1]`` predicted.
    obstacle_valid : ndarray (B, 2, M) or (B, M) of bool
        Valid bit per obstacle point (a (B, M) mask applies to both kinds).

    Returns
    -------
    status : ndarray of int64 (B,)
        :class:`Status` values.
    min_d2 : ndarray of int64 (B,)
        Smallest squared distance over valid pairs, ``D2_NONE`` if none.
    """
    s = np.asarray(sphere_centres_int, dtype=np.int64)
    o = np.asarray(obstacle_pos_int, dtype=np.int64)
    B, S, M = s.shape[0], image.n_spheres, image.n_obstacles
    if s.shape != (B, S, 3) or o.shape != (B, 2, M, 3):
        raise ValueError(
            f"interlock expects spheres (B,{S},3) and obstacles (B,2,{M},3), got {s.shape}, "
            f"{o.shape}"
        )
    for a, what in ((s, "sphere_centres_int"), (o, "obstacle_pos_int")):
        if a.size and (a.min() < fmt.INT16_MIN or a.max() > fmt.INT16_MAX):
            raise ValueError(f"{what} has values outside int16")
    v = np.asarray(obstacle_valid, dtype=bool)
    if v.shape == (B, M):
        v = np.stack([v, v], axis=1)
    if v.shape != (B, 2, M):
        raise ValueError(f"obstacle_valid must be (B,2,{M}) or (B,{M}), got {v.shape}")
    diff = o[:, :, :, None, :] - s[:, None, None, :, :]  # (B, 2, M, S, 3)
    d2 = np.sum(diff * diff, axis=-1)  # (B, 2, M, S)
    valid = v[:, :, :, None]
    stop_t = np.asarray(image.stop_sq, dtype=np.int64)[None, :, None, None]
    slow_t = np.asarray(image.slow_sq, dtype=np.int64)[None, :, None, None]
    stop = np.any(valid & (d2 < stop_t), axis=(1, 2, 3))
    slow = np.any(valid & (d2 < slow_t), axis=(1, 2, 3))
    status = np.where(stop, int(Status.STOP), np.where(slow, int(Status.SLOW), int(Status.OK)))
    min_d2 = np.min(np.where(valid, d2, D2_NONE).reshape(B, -1), axis=1)
    return status.astype(np.int64), min_d2.astype(np.int64)


def gate(image: AcceleratorImage, action_int: np.ndarray, status: np.ndarray) -> np.ndarray:
    """Apply the interlock status to an integer action.

    Parameters
    ----------
    image : AcceleratorImage
        Supplies ``slow_factor`` (Q0.15).
    action_int : ndarray (B, D_L)
        Actor output from :func:`armreflex.hw_model.mlp.forward_int`.
    status : ndarray (B,)
        From :func:`interlock`.

    Returns
    -------
    ndarray of int64 (B, D_L)
    """
    a = np.asarray(action_int, dtype=np.int64)
    st = np.asarray(status, dtype=np.int64)[:, None]
    slowed = fmt.round_shift(a * int(image.slow_factor), SLOW_FRAC)
    return np.where(st == Status.STOP, 0, np.where(st == Status.SLOW, slowed, a))
