"""The loop's rates: physics, decisions, the joint-step bound and the global layer.

The decision rate is one setting of the whole loop (``--decision-hz``, a scene's
``[world] decision_hz``, a training config's ``[world] decision_hz``). From it follow:

* the decision period ``1 / decision_hz`` = a whole number of physics steps at
  :data:`PHYSICS_HZ`;
* the per-decision joint-step bound ``max_dq_rad = MAX_JOINT_SPEED_RPS · period``
  (0.1 rad at 25 Hz, 0.025 rad at 100 Hz: the top joint speed stays 2.5 rad/s, under
  the UR5's π rad/s);
* the obstacle sensor's rate, unless set apart
  (:attr:`armreflex.sim.world.WorldConfig.sensor`);
* the watchdog's deadline (:class:`armreflex.sw.controller.HRLController`).

The global layer keeps its :data:`GLOBAL_PERIOD_S` at every rate. The APF gains are
per decision of :data:`REFERENCE_PERIOD_S` (the 25 Hz loop they were tuned in);
:meth:`armreflex.sw.apf.APFGains.at_period` rescales them so that the field is the
same velocity field at every rate.
"""

from __future__ import annotations

import math

PHYSICS_HZ = 200
"""Physics rate, Hz (the paper's PyBullet rate)."""
DEFAULT_DECISION_HZ = 25
"""The decision rate unless one is asked for, Hz: 0.04 s, the rate every shipped model
was trained at."""
REFERENCE_PERIOD_S = 0.04
"""The decision period of :data:`DEFAULT_DECISION_HZ`, s; the APF gains are per decision
of this period."""
MAX_JOINT_SPEED_RPS = 2.5
"""Top joint speed the per-decision bound allows, rad/s (0.1 rad per 0.04 s)."""
GLOBAL_PERIOD_S = 0.4
"""The global layer's period at every decision rate, s (2.5 Hz)."""
MIN_DECISION_HZ = 25
"""Slowest decision rate the tools support, Hz (a slower loop steps more than the
accelerator's 0.1 rad action range)."""
MAX_DECISION_HZ = 100
"""Fastest decision rate the tools support, Hz (the host decision must fit the period)."""
SUPPORTED_DECISION_HZ = tuple(hz for hz in range(MIN_DECISION_HZ, MAX_DECISION_HZ + 1)
                              if PHYSICS_HZ % hz == 0)
"""The rates that are a whole number of physics steps within the supported range:
25, 40, 50 and 100 Hz."""


class RateError(ValueError):
    """A refused decision rate; ``str()`` is one line naming where it came from."""


def check_decision_hz(value: object, where: str) -> int:
    """A decision rate, checked: one of :data:`SUPPORTED_DECISION_HZ`.

    Parameters
    ----------
    value : object
        The rate as given (an integer, Hz; a float with an integral value is accepted).
    where : str
        The option, file or key it came from, for the message (``--decision-hz``,
        ``scene.toml: world.decision_hz``).

    Returns
    -------
    int
        The rate, Hz.

    Raises
    ------
    RateError
        Not a number, not a whole number of physics steps, or outside the supported range.
    """
    ok = (isinstance(value, int | float) and not isinstance(value, bool)
          and math.isfinite(value) and float(value).is_integer())
    if not ok:
        raise RateError(f"{where}: {value!r} is not a whole number of Hz; choose one of "
                        f"{_choices()}")
    hz = int(value)
    if hz <= 0 or PHYSICS_HZ % hz:
        raise RateError(f"{where}: {hz} Hz is not a whole number of {PHYSICS_HZ} Hz physics "
                        f"steps; choose one of {_choices()}")
    if hz not in SUPPORTED_DECISION_HZ:
        raise RateError(f"{where}: {hz} Hz is outside the supported {MIN_DECISION_HZ}-"
                        f"{MAX_DECISION_HZ} Hz; choose one of {_choices()}")
    return hz


def _choices() -> str:
    return ", ".join(str(hz) for hz in SUPPORTED_DECISION_HZ) + " Hz"


def decision_period_s(decision_hz: float) -> float:
    """The decision period of a rate, s (``1 / decision_hz``: exactly 0.04 at 25 Hz)."""
    return 1.0 / decision_hz


def decision_hz_of(period_s: float) -> float:
    """The decision rate of a period, Hz (``1 / period_s``: exactly 25.0 at 0.04 s)."""
    return 1.0 / period_s


def max_dq_rad(period_s: float, max_joint_speed_rps: float = MAX_JOINT_SPEED_RPS) -> float:
    """The per-decision joint-step bound of a period, rad (exactly 0.1 at 0.04 s)."""
    return max_joint_speed_rps * period_s
