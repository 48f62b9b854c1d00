"""The safety interlock: its configuration, its status, and its integer arithmetic.

:class:`InterlockConfig` is the one description of the interlock (DESIGN.md
contracts 9 and 16): which rule (``mode``), its thresholds or its
speed-and-separation parameters, the slow factor and the sphere and obstacle
counts. The quantiser writes it into the image, and every backend and the
RTL read it from there. Two rules:

**Fixed radii** (``mode = "radii"``, every image before SSM). Inputs are
int16 positions with ``pos_frac`` fraction bits (m): S arm-sphere centres
and, for each of M obstacles, its current and predicted position with a
valid bit each. For every valid pair the squared distance

    d2 = Σ_axis (o - s)²        (17-bit differences, < 2^34)

is compared with the thresholds of its kind (0 current, 1 predicted):
``d2 < stop_sq[k]`` → stop, ``d2 < slow_sq[k]`` → slow (strictly less, so a
pair exactly at the threshold does not trigger and a threshold of 0
disables). The thresholds are centre-to-centre distances that already
include the sphere and obstacle radii. Status is the worst over all pairs.

**Speed and separation** (``mode = "ssm"``, ISO/TS 15066's protective
separation distance ``S_p``). For arm sphere i and perceived obstacle j,
with the surface distance ``d_ij = |p_i − o_j| − r_i − r_j``::

    S_p = v_h·(T_r + T_s) + v_r·(T_r + T_s/2) + C
    v_h = max(u_j · ê_ij, v_min)      obstacle closing speed (ê_ij: unit vector o_j → p_i)
    v_r = |w_i|                        arm-sphere speed of the step being judged
    STOP if d_ij < S_p,   SLOW if d_ij < S_p + M_slow,   else OK

(``v_r·T_s/2`` is the stopping distance at constant deceleration; ``v_min``
is the optional floor, ISO 13855's 1.6 m/s for a hand.) **Retreat**: a pair
inside ``S_p`` does not stop the arm when the step moves that sphere away
from that obstacle, ``w_i · (p_i − o_j) > 0``; the step then passes at the
slow factor (a pair inside ``S_p`` is inside ``S_p + M_slow``), so a step
that increases the separation from every obstacle inside the protective
distance is never held.

The integer form, exact (no division, no rounding but one floor root). The
host sends velocities as *reach* words, int16 at ``pos_frac``: the obstacle's
``U_j = u_j·(T_r + T_s)`` and the sphere's ``W_i = w_i·(T_r + T_s/2)``
(:func:`quantize_reach`; the times live in the image), so the hardware holds
no time constant. With ``E = P_i − O_j`` (17-bit), ``L = isqrt(E·E)``,
``K_i = isqrt(W_i·W_i)``, ``A_i = R_i + K_i`` (``R_i = r_i + r_obs + C`` in
position units), ``Q = L − A_i`` and ``c = U_j·E``::

    stop_ij = (Q < D_min) or (Q·L < c)              D_min = v_min·(T_r + T_s) in position units
    slow_ij = (Q − M_s < D_min) or ((Q − M_s)·L < c)
    STOP  iff some valid pair has stop_ij and not (retreat and W_i·E > 0)
    SLOW  iff not STOP and some valid pair has slow_ij;  OK otherwise

``d < max(u·ê, v_min)·T + A − R`` multiplied through by ``L > 0`` is the
first line; flooring the root only makes the distance smaller, so the
integer rule stops at least wherever the real one does. ``L = 0`` always
stops (``A_i ≥ R_i ≥ 1``). Widths: ``L, K < 2^17``, ``Q`` 18-bit signed,
``Q·L`` and ``c`` below ``2^34`` in magnitude.

Gate (both modes): stop → 0 (hold), slow → ``floor((a·slow_factor + 2^14) / 2^15)``,
ok → ``a``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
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
MODES = ("radii", "ssm")
SSM_MAX_DISTANCE_M = 0.5  # each radius and margin: within it, A_i + M_s stays below 2^17
SSM_MAX_TIME_S = 1.0
SSM_MAX_SPEED_MPS = 5.0
SSM_PRODUCT_BITS = 35  # Q·L and c, signed

__all__ = ["D2_BITS", "D2_NONE", "INTERLOCK_CHOICES", "MODES", "SLOW_FRAC", "STATUS_OK",
           "STATUS_SLOW", "STATUS_STOP", "InterlockConfig", "SsmFields", "Status", "gate",
           "image_under", "interlock", "quantize_positions", "quantize_reach", "shipped_config",
           "ssm_interlock", "weakness"]
INTERLOCK_CHOICES = ("image", *MODES)
"""What ``--interlock`` takes: the image's own interlock, or one of :data:`MODES`."""
REACTION_PERIODS = 2
"""SSM's ``T_r`` in decision periods (:func:`shipped_config`): a change is sensed up to one
period late, and the step then in flight runs one more period before the next decision."""


class Status(IntEnum):
    """Interlock status of one decision (the worst over all sphere–obstacle pairs)."""

    OK = 0
    SLOW = 1
    STOP = 2


# aliases kept for callers that predate Status (sw/controller.py)
STATUS_OK, STATUS_SLOW, STATUS_STOP = Status.OK, Status.SLOW, Status.STOP


@dataclass(frozen=True)
class SsmFields:
    """The speed-and-separation parameters as an image stores them (all integers).

    Attributes
    ----------
    sphere_radius : tuple of int
        ``r_i`` per arm sphere, position units (``2**-pos_frac`` m).
    obstacle_radius : int
        ``r_j``, the largest perceived obstacle, position units.
    margin : int
        ``C``, position units.
    slow_margin : int
        ``M_slow``, the slow band beyond ``S_p``, position units.
    reaction_us, stop_us : int
        ``T_r`` and ``T_s``, µs.
    min_speed_mmps : int
        ``v_min``, the closing-speed floor, mm/s (0: none).
    retreat : bool
        The retreat rule is on.
    """

    sphere_radius: tuple[int, ...]
    obstacle_radius: int
    margin: int
    slow_margin: int
    reaction_us: int
    stop_us: int
    min_speed_mmps: int
    retreat: bool

    def radius_sum(self) -> tuple[int, ...]:
        """``R_i = r_i + r_obs + C`` per sphere, position units."""
        return tuple(int(r) + int(self.obstacle_radius) + int(self.margin)
                     for r in self.sphere_radius)

    def floor_reach(self, pos_frac: int) -> int:
        """``D_min = v_min·(T_r + T_s)`` in position units, rounded half up (integers only)."""
        num = int(self.min_speed_mmps) * (int(self.reaction_us) + int(self.stop_us)) << pos_frac
        return (num + 500_000_000) // 1_000_000_000

    @property
    def obstacle_time_s(self) -> float:
        """``T_r + T_s``: what an obstacle velocity is multiplied by into a reach, s."""
        return (int(self.reaction_us) + int(self.stop_us)) * 1e-6

    @property
    def sphere_time_s(self) -> float:
        """``T_r + T_s/2``: what an arm-sphere velocity is multiplied by into a reach, s."""
        return (2 * int(self.reaction_us) + int(self.stop_us)) * 0.5e-6

    def to_json(self) -> dict:
        """The header form (``retreat`` as 0/1)."""
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["sphere_radius"] = [int(v) for v in self.sphere_radius]
        d["retreat"] = int(bool(self.retreat))
        return d


@dataclass(frozen=True)
class InterlockConfig:
    """What the interlock checks: the one definition (DESIGN.md contracts 9 and 16).

    The defaults are the shipped images' settings (training/quantize.py has
    the probe that chose the radii). Radii: distances are centre to centre and
    already include the arm-sphere and obstacle radii; a pair strictly closer
    than a threshold triggers it, and a threshold of 0 turns that check off.
    SSM: see the module docstring; the SSM defaults are the least a planner's
    image may have (:func:`weakness`), so a slower decision rate raises
    ``reaction_time_s`` above them.

    Parameters
    ----------
    stop_distance_m, slow_distance_m : float
        Radii: thresholds against the obstacles' current positions, m.
    pred_stop_distance_m, pred_slow_distance_m : float
        Radii: thresholds against their predicted positions at the horizon, m (0: off).
    slow_factor : float
        Action scale in "slow", in [0, 1] (stored as Q0.15); both modes.
    n_spheres : int
        S, arm collision spheres (``armreflex.sim.kinematics.N_SPHERES``).
    n_obstacles : int
        M, obstacle slots.
    mode : str
        ``"radii"`` (fixed thresholds) or ``"ssm"`` (speed and separation).
    reaction_time_s, stop_time_s : float
        SSM: ``T_r`` (sensing to the command taking effect) and ``T_s`` (the
        arm's stopping time), s, in [0, 1] (stored in µs).
    min_closing_speed_mps : float
        SSM: floor of the obstacle closing speed, m/s (0: none; ISO 13855
        assumes 1.6 for a hand), stored in mm/s.
    margin_m, slow_margin_m : float
        SSM: ``C`` and the slow band beyond ``S_p``, m, in [0, 0.5].
    obstacle_radius_m : float
        SSM: ``r_j``, the largest perceived obstacle, m, in [0, 0.5].
    sphere_radii_m : tuple of float
        SSM: ``r_i`` of every arm sphere, m, in (0, 0.5]
        (``armreflex.sim.kinematics.SPHERE_RADII_M``); ``n_spheres`` values
        in SSM mode, ignored in radii mode.
    retreat : bool
        SSM: the retreat rule (a step moving a sphere away from an obstacle
        inside ``S_p`` passes, slowed).
    """

    stop_distance_m: float = 0.12
    slow_distance_m: float = 0.20
    pred_stop_distance_m: float = 0.0
    pred_slow_distance_m: float = 0.0
    slow_factor: float = 0.5
    n_spheres: int = 12
    n_obstacles: int = 5
    mode: str = "radii"
    reaction_time_s: float = 0.02
    stop_time_s: float = 0.04
    min_closing_speed_mps: float = 0.0
    margin_m: float = 0.02
    slow_margin_m: float = 0.08
    obstacle_radius_m: float = 0.07
    sphere_radii_m: tuple[float, ...] = ()
    retreat: bool = True

    def __post_init__(self) -> None:
        for name in ("stop_distance_m", "slow_distance_m", "pred_stop_distance_m",
                     "pred_slow_distance_m"):
            _check_number(self, name, 0.0, 8.0, "a distance in [0, 8] m")
        for stop, slow in (("stop_distance_m", "slow_distance_m"),
                           ("pred_stop_distance_m", "pred_slow_distance_m")):
            if getattr(self, stop) > getattr(self, slow):
                raise ValueError(f"InterlockConfig.{stop} = {getattr(self, stop)} exceeds "
                                 f"{slow} = {getattr(self, slow)}")
        _check_number(self, "slow_factor", 0.0, 1.0, "in [0, 1]")
        for name in ("n_spheres", "n_obstacles"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or not 1 <= v <= MAX_POINTS:
                raise ValueError(f"InterlockConfig.{name} = {v!r} must be an integer in "
                                 f"[1, {MAX_POINTS}]")
        if self.mode not in MODES:
            raise ValueError(f"InterlockConfig.mode = {self.mode!r} must be one of {MODES}")
        self._check_ssm()

    def _check_ssm(self) -> None:
        for name in ("reaction_time_s", "stop_time_s"):
            _check_number(self, name, 0.0, SSM_MAX_TIME_S, f"a time in [0, {SSM_MAX_TIME_S}] s")
        _check_number(self, "min_closing_speed_mps", 0.0, SSM_MAX_SPEED_MPS,
                      f"a speed in [0, {SSM_MAX_SPEED_MPS}] m/s")
        for name in ("margin_m", "slow_margin_m", "obstacle_radius_m"):
            _check_number(self, name, 0.0, SSM_MAX_DISTANCE_M,
                          f"a distance in [0, {SSM_MAX_DISTANCE_M}] m")
        if not isinstance(self.retreat, bool):
            raise ValueError(f"InterlockConfig.retreat = {self.retreat!r} must be a bool")
        radii = self.sphere_radii_m
        if not isinstance(radii, tuple):
            raise ValueError(f"InterlockConfig.sphere_radii_m = {radii!r} must be a tuple")
        for i, r in enumerate(radii):
            if not isinstance(r, (int, float)) or isinstance(r, bool) or not math.isfinite(r) \
                    or not 0.0 < r <= SSM_MAX_DISTANCE_M:
                raise ValueError(f"InterlockConfig.sphere_radii_m[{i}] = {r!r} must be a "
                                 f"radius in (0, {SSM_MAX_DISTANCE_M}] m")
        if self.mode == "ssm" and len(radii) != self.n_spheres:
            raise ValueError(f"InterlockConfig.sphere_radii_m has {len(radii)} radii, "
                             f"mode 'ssm' needs one per sphere ({self.n_spheres})")

    # -- which checks are on ----------------------------------------------------------
    @property
    def checks_current(self) -> bool:
        """Whether the current obstacle positions are checked (always, in SSM)."""
        return self.mode == "ssm" or self.stop_distance_m > 0 or self.slow_distance_m > 0

    @property
    def checks_predicted(self) -> bool:
        """Whether the predicted obstacle positions are checked (radii only)."""
        return self.mode == "radii" and (self.pred_stop_distance_m > 0
                                         or self.pred_slow_distance_m > 0)

    def summary(self) -> str:
        """One line for logs and reports."""
        def d(v: float) -> str:
            return f"{v:.3f} m" if v > 0 else "off"

        counts = f"{self.n_spheres} spheres, {self.n_obstacles} obstacles"
        if self.mode == "ssm":
            floor = (f", closing-speed floor {self.min_closing_speed_mps:g} m/s"
                     if self.min_closing_speed_mps > 0 else "")
            return (f"SSM: T_r {self.reaction_time_s * 1e3:g} ms, T_s "
                    f"{self.stop_time_s * 1e3:g} ms, C {self.margin_m:.3f} m, slow band "
                    f"{self.slow_margin_m:.3f} m, obstacle radius {self.obstacle_radius_m:.3f} m"
                    f"{floor}, retreat {'on' if self.retreat else 'off'}, slow factor "
                    f"{self.slow_factor:g}, {counts}")
        return (f"stop {d(self.stop_distance_m)}, slow {d(self.slow_distance_m)} (predicted: "
                f"stop {d(self.pred_stop_distance_m)}, slow {d(self.pred_slow_distance_m)}), "
                f"slow factor {self.slow_factor:g}, {counts}")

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

    def ssm_fields(self, pos_frac: int) -> SsmFields | None:
        """The SSM parameters as integers at ``pos_frac`` (None in radii mode)."""
        return self._ssm_integers(pos_frac) if self.mode == "ssm" else None

    def _ssm_integers(self, pos_frac: int) -> SsmFields:
        unit = 1 << pos_frac
        return SsmFields(
            sphere_radius=tuple(round(r * unit) for r in self.sphere_radii_m),
            obstacle_radius=round(self.obstacle_radius_m * unit),
            margin=round(self.margin_m * unit), slow_margin=round(self.slow_margin_m * unit),
            reaction_us=round(self.reaction_time_s * 1e6), stop_us=round(self.stop_time_s * 1e6),
            min_speed_mmps=round(self.min_closing_speed_mps * 1e3), retreat=bool(self.retreat))

    def on_grid(self, pos_frac: int) -> InterlockConfig:
        """This configuration as an image with ``pos_frac`` position bits represents it.

        Distances are rounded to the position grid and the slow factor to
        Q0.15; in SSM mode also the SSM distances, the times to µs and the
        speed floor to mm/s (a radii image stores no SSM field, so those keep
        their values). ``image.interlock == cfg.on_grid(image.pos_frac)`` says
        that an image was built with ``cfg``.
        """
        unit = float(1 << pos_frac)

        def g(v: float) -> float:
            return round(v * unit) / unit

        cfg = replace(
            self,
            stop_distance_m=g(self.stop_distance_m), slow_distance_m=g(self.slow_distance_m),
            pred_stop_distance_m=g(self.pred_stop_distance_m),
            pred_slow_distance_m=g(self.pred_slow_distance_m),
            slow_factor=self.slow_factor_q15 / float(1 << SLOW_FRAC))
        if self.mode != "ssm":
            return cfg
        return replace(
            cfg,
            reaction_time_s=round(self.reaction_time_s * 1e6) / 1e6,
            stop_time_s=round(self.stop_time_s * 1e6) / 1e6,
            min_closing_speed_mps=round(self.min_closing_speed_mps * 1e3) / 1e3,
            margin_m=g(self.margin_m), slow_margin_m=g(self.slow_margin_m),
            obstacle_radius_m=g(self.obstacle_radius_m),
            sphere_radii_m=tuple(g(r) for r in self.sphere_radii_m))

    @classmethod
    def from_integers(cls, stop_sq: tuple[int, int], slow_sq: tuple[int, int], slow_factor_q15: int,
                      pos_frac: int, n_spheres: int, n_obstacles: int,
                      ssm: SsmFields | None = None) -> InterlockConfig:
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
        ssm : SsmFields, optional
            The SSM parameters (SSM mode); None for radii.

        Returns
        -------
        InterlockConfig
        """
        unit = float(1 << pos_frac)

        def dist(v: int) -> float:
            return math.sqrt(v) / unit

        extra: dict = {}
        if ssm is not None:
            extra = {"mode": "ssm",
                     "sphere_radii_m": tuple(int(r) / unit for r in ssm.sphere_radius),
                     "obstacle_radius_m": ssm.obstacle_radius / unit,
                     "margin_m": ssm.margin / unit, "slow_margin_m": ssm.slow_margin / unit,
                     "reaction_time_s": ssm.reaction_us / 1e6, "stop_time_s": ssm.stop_us / 1e6,
                     "min_closing_speed_mps": ssm.min_speed_mmps / 1e3,
                     "retreat": bool(ssm.retreat)}
        return cls(stop_distance_m=dist(stop_sq[0]), slow_distance_m=dist(slow_sq[0]),
                   pred_stop_distance_m=dist(stop_sq[1]), pred_slow_distance_m=dist(slow_sq[1]),
                   slow_factor=slow_factor_q15 / float(1 << SLOW_FRAC), n_spheres=n_spheres,
                   n_obstacles=n_obstacles, **extra)


def _check_number(cfg: InterlockConfig, name: str, lo: float, hi: float, what: str) -> None:
    v = getattr(cfg, name)
    if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) \
            or not lo <= v <= hi:
        raise ValueError(f"InterlockConfig.{name} = {v!r} must be {what}")


def _sq(distance_m: float, pos_frac: int) -> int:
    return min(round(distance_m * (1 << pos_frac)) ** 2, D2_NONE)


def weakness(cfg: InterlockConfig, pos_frac: int,
             reference: InterlockConfig | None = None) -> str | None:
    """Why ``cfg`` checks less than ``reference`` (default :class:`InterlockConfig`), or None.

    Compared as the image's integers at ``pos_frac``: in radii mode a stop or
    slow radius below the reference's (0 disables a check); in SSM mode a
    time, a margin, the obstacle radius or the speed floor below the
    reference's SSM values; in both a slow factor above it. Sphere counts and
    radii belong to the arm model and are checked where a planner loads the
    image (:func:`armreflex.hw_model.image.check_planner_image`).

    Parameters
    ----------
    cfg : InterlockConfig
        The configuration (an image's ``interlock``).
    pos_frac : int
        Position fraction bits of the image.
    reference : InterlockConfig, optional
        The least a planner's image may check.

    Returns
    -------
    str or None
        A one-line reason, or None when ``cfg`` is at least as strict.
    """
    ref = InterlockConfig() if reference is None else reference
    if cfg.mode == "ssm":
        got_i, ref_i = cfg._ssm_integers(pos_frac), ref._ssm_integers(pos_frac)
        keys = (("reaction_time_s", "reaction_us"), ("stop_time_s", "stop_us"),
                ("margin_m", "margin"), ("slow_margin_m", "slow_margin"),
                ("obstacle_radius_m", "obstacle_radius"),
                ("min_closing_speed_mps", "min_speed_mmps"))
        pairs = [(name, getattr(got_i, k), getattr(ref_i, k), getattr(cfg, name),
                  getattr(ref, name)) for name, k in keys]
    else:
        pairs = [(name, getattr(cfg, m)(pos_frac)[0], getattr(ref, m)(pos_frac)[0],
                  getattr(cfg, name), getattr(ref, name))
                 for name, m in (("stop_distance_m", "stop_sq"), ("slow_distance_m", "slow_sq"))]
    for name, got, want, got_f, want_f in pairs:
        if got < want:
            off = " (the check is off)" if got == 0 else ""
            return f"{name} = {got_f:g} is below the shipped {want_f:g}{off}"
    if cfg.slow_factor_q15 > ref.slow_factor_q15:
        return f"slow_factor = {cfg.slow_factor:g} is above the shipped {ref.slow_factor:g}"
    return None


def shipped_config(mode: str, *, n_spheres: int, n_obstacles: int, slow_factor: float = 0.5,
                   sphere_radii_m: tuple[float, ...] = (), decision_period_s: float | None = None,
                   min_closing_speed_mps: float = 0.0) -> InterlockConfig:
    """The shipped interlock of ``mode``: the one construction of an SSM configuration.

    ``"radii"``: :class:`InterlockConfig`'s radii with these counts and slow factor.
    ``"ssm"``: its SSM defaults with the arm's sphere radii, the reaction time
    ``T_r = max(0.02 s, REACTION_PERIODS × decision_period_s)`` (the default
    0.02 s is two 100 Hz periods, so a slower loop only widens the margin) and
    the closing-speed floor ``min_closing_speed_mps`` (a scene's setting; ISO
    13855 takes 1.6 m/s for a hand). Radii have no closing speed: the floor is
    ignored there.

    Parameters
    ----------
    mode : {"radii", "ssm"}
    n_spheres, n_obstacles : int
        S and M (the image's).
    slow_factor : float
        The slow gate's factor (the image's).
    sphere_radii_m : tuple of float
        SSM: the arm's sphere radii (``armreflex.sim.kinematics.SPHERE_RADII_M``), one per sphere.
    decision_period_s : float, optional
        SSM: the loop's decision period, s (None: the default ``T_r``).
    min_closing_speed_mps : float
        SSM: the closing-speed floor, m/s (0: none).

    Returns
    -------
    InterlockConfig

    Raises
    ------
    ValueError
        An unknown mode, or SSM radii that do not match ``n_spheres`` (one line).
    """
    if mode not in MODES:
        raise ValueError(f"interlock {mode!r}: choose one of {MODES}")
    counts = {"n_spheres": n_spheres, "n_obstacles": n_obstacles, "slow_factor": slow_factor}
    if mode == "radii":
        return InterlockConfig(**counts)
    if len(sphere_radii_m) != n_spheres:
        raise ValueError(f"interlock 'ssm': the image has {n_spheres} spheres, the arm model "
                         f"{len(sphere_radii_m)}")
    reaction = InterlockConfig.reaction_time_s
    if decision_period_s is not None:
        reaction = max(reaction, round(REACTION_PERIODS * float(decision_period_s), 6))
    return InterlockConfig(mode="ssm", sphere_radii_m=tuple(float(r) for r in sphere_radii_m),
                           reaction_time_s=reaction,
                           min_closing_speed_mps=float(min_closing_speed_mps), **counts)


def image_under(image: AcceleratorImage, choice: str, *, sphere_radii_m: tuple[float, ...],
                decision_period_s: float | None = None, min_closing_speed_mps: float = 0.0
                ) -> tuple[AcceleratorImage, str]:
    """``image`` under the interlock ``choice`` asks for, and a note (empty if unchanged).

    ``"image"`` keeps the image's own interlock; a mode the image already has keeps
    it too; another mode gives the image :func:`shipped_config`'s (its counts and
    slow factor). A closing-speed floor above an SSM image's own is applied
    (it never lowers one).

    Parameters
    ----------
    image : AcceleratorImage
    choice : {"image", "radii", "ssm"}
        :data:`INTERLOCK_CHOICES`.
    sphere_radii_m, decision_period_s, min_closing_speed_mps
        As :func:`shipped_config`'s.

    Returns
    -------
    (AcceleratorImage, str)

    Raises
    ------
    ValueError
        An unknown choice or a configuration that does not fit the image (one line).
    """
    if choice not in INTERLOCK_CHOICES:
        raise ValueError(f"--interlock {choice!r}: choose one of {INTERLOCK_CHOICES}")
    img, note = image, ""
    if choice not in ("image", image.interlock_mode):
        cfg = shipped_config(choice, n_spheres=image.n_spheres, n_obstacles=image.n_obstacles,
                             slow_factor=image.interlock.slow_factor,
                             sphere_radii_m=tuple(sphere_radii_m),
                             decision_period_s=decision_period_s)
        img = image.with_interlock(cfg)
        note = (", under the shipped radii" if choice == "radii"
                else ", under SSM (the shipped SSM settings)")
    own = img.interlock
    if own.mode == "ssm" and min_closing_speed_mps > own.min_closing_speed_mps:
        img = img.with_interlock(replace(own, min_closing_speed_mps=float(min_closing_speed_mps)))
        note += f", closing-speed floor {min_closing_speed_mps:g} m/s"
    return img, note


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


def quantize_reach(image: AcceleratorImage, vel_mps: np.ndarray, kind: str) -> np.ndarray:
    """SSM reach words: a velocity (m/s) times the image's time, as int16 positions.

    ``kind = "obstacle"``: ``u·(T_r + T_s)``; ``kind = "sphere"``:
    ``w·(T_r + T_s/2)``; each axis ``sat16(floor(v·T·2**pos_frac + 0.5))``.

    Parameters
    ----------
    image : AcceleratorImage
        An SSM image (its ``ssm`` times and ``pos_frac``).
    vel_mps : ndarray (..., 3)
        Velocities, m/s (world frame).
    kind : str
        ``"obstacle"`` or ``"sphere"``.

    Returns
    -------
    ndarray of int64, same shape
    """
    if image.ssm is None:
        raise ValueError("quantize_reach: the image's interlock is not in SSM mode")
    if kind not in ("obstacle", "sphere"):
        raise ValueError(f"quantize_reach: kind {kind!r} is not 'obstacle' or 'sphere'")
    t = image.ssm.obstacle_time_s if kind == "obstacle" else image.ssm.sphere_time_s
    return fmt.quantize_float(np.asarray(vel_mps, dtype=np.float64) * t, image.pos_frac,
                              fmt.ACT_BITS)


def _int16(a, what: str) -> np.ndarray:
    a = np.asarray(a, dtype=np.int64)
    if a.size and (a.min() < fmt.INT16_MIN or a.max() > fmt.INT16_MAX):
        raise ValueError(f"{what} has values outside int16")
    return a


def interlock(
    image: AcceleratorImage,
    sphere_centres_int: np.ndarray,
    obstacle_pos_int: np.ndarray,
    obstacle_valid: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Interlock status of a batch under the fixed radii (``mode = "radii"``).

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
    _int16(s, "sphere_centres_int")
    _int16(o, "obstacle_pos_int")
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


def ssm_pairs(image: AcceleratorImage, spheres: np.ndarray, sphere_reach: np.ndarray,
              obstacles: np.ndarray, obstacle_reach: np.ndarray) -> dict[str, np.ndarray]:
    """The per-pair integers of the SSM rule, each (B, M, S) (module docstring).

    Returns
    -------
    dict of ndarray
        ``d2``, ``L``, ``A`` (``R_i + K_i``), ``Q``, ``c`` (``U·E``), ``g``
        (``W·E``), ``stop``, ``slow`` (before the retreat rule and the valid
        bits) and ``retreat`` (``g > 0``).
    """
    ssm = image.ssm
    e = spheres[:, None, :, :] - obstacles[:, :, None, :]  # (B, M, S, 3): P_i - O_j
    d2 = np.sum(e * e, axis=-1)
    L = fmt.isqrt(d2)
    K = fmt.isqrt(np.sum(sphere_reach * sphere_reach, axis=-1))  # (B, S)
    A = np.asarray(ssm.radius_sum(), dtype=np.int64)[None, :] + K
    Q = L - A[:, None, :]
    Qs = Q - int(ssm.slow_margin)
    c = np.sum(obstacle_reach[:, :, None, :] * e, axis=-1)
    g = np.sum(sphere_reach[:, None, :, :] * e, axis=-1)
    dmin = ssm.floor_reach(image.pos_frac)
    stop = (Q < dmin) | (Q * L < c)
    slow = (Qs < dmin) | (Qs * L < c)
    return {"d2": d2, "L": L, "A": np.broadcast_to(A[:, None, :], Q.shape), "Q": Q, "c": c,
            "g": g, "stop": stop, "slow": slow, "retreat": g > 0}


def ssm_interlock(
    image: AcceleratorImage,
    sphere_centres_int: np.ndarray,
    sphere_reach_int: np.ndarray,
    obstacle_pos_int: np.ndarray,
    obstacle_reach_int: np.ndarray,
    obstacle_valid: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Interlock status of a batch under speed-and-separation monitoring (``mode = "ssm"``).

    Parameters
    ----------
    image : AcceleratorImage
        An SSM image (S, M, its :class:`SsmFields`, ``pos_frac``).
    sphere_centres_int, sphere_reach_int : ndarray (B, S, 3)
        Arm-sphere centres and reach words ``W_i`` (:func:`quantize_reach`), int16.
    obstacle_pos_int, obstacle_reach_int : ndarray (B, M, 3)
        Current obstacle centres and reach words ``U_j``, int16.
    obstacle_valid : ndarray (B, M) of bool
        Valid bit per obstacle.

    Returns
    -------
    status : ndarray of int64 (B,)
        :class:`Status` values.
    min_d2 : ndarray of int64 (B,)
        Smallest squared centre distance over valid pairs, ``D2_NONE`` if none.
    """
    if image.ssm is None:
        raise ValueError("ssm_interlock: the image's interlock is not in SSM mode")
    s = _int16(sphere_centres_int, "sphere_centres_int")
    w = _int16(sphere_reach_int, "sphere_reach_int")
    o = _int16(obstacle_pos_int, "obstacle_pos_int")
    u = _int16(obstacle_reach_int, "obstacle_reach_int")
    B, S, M = s.shape[0], image.n_spheres, image.n_obstacles
    if s.shape != (B, S, 3) or w.shape != (B, S, 3) or o.shape != (B, M, 3) \
            or u.shape != (B, M, 3):
        raise ValueError(f"ssm_interlock expects spheres and reaches (B,{S},3), obstacles and "
                         f"reaches (B,{M},3); got {s.shape}, {w.shape}, {o.shape}, {u.shape}")
    v = np.asarray(obstacle_valid, dtype=bool)
    if v.shape != (B, M):
        raise ValueError(f"obstacle_valid must be (B,{M}), got {v.shape}")
    p = ssm_pairs(image, s, w, o, u)
    valid = v[:, :, None]
    hold = p["stop"] & ~p["retreat"] if image.ssm.retreat else p["stop"]
    stop = np.any(valid & hold, axis=(1, 2))
    slow = np.any(valid & p["slow"], axis=(1, 2))
    status = np.where(stop, int(Status.STOP), np.where(slow, int(Status.SLOW), int(Status.OK)))
    min_d2 = np.min(np.where(valid, p["d2"], D2_NONE).reshape(B, -1), axis=1)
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
        From :func:`interlock` or :func:`ssm_interlock`.

    Returns
    -------
    ndarray of int64 (B, D_L)
    """
    a = np.asarray(action_int, dtype=np.int64)
    st = np.asarray(status, dtype=np.int64)[:, None]
    slowed = fmt.round_shift(a * int(image.slow_factor), SLOW_FRAC)
    return np.where(st == Status.STOP, 0, np.where(st == Status.SLOW, slowed, a))
