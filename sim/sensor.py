"""What the robot's obstacle sensor reports: sampled, noisy, sometimes missing positions.

Planners never read the simulator's ground truth of the moving obstacles
(that is for metrics and collisions). They read :class:`ObstacleSensor`'s
report in the world's snapshot (:meth:`armreflex.sim.world.World.snapshot`):

* positions are **sampled** at ``rate_hz`` (a tracker or depth camera), at
  the first decision at or after each sample time; between samples the last
  report is held;
* each sample gets Gaussian **noise** of ``noise_m`` per axis;
* each sample is **dropped** with probability ``dropout`` (the last report is
  held, as a tracker coasting through an occlusion);
* **velocities are estimated** from the reports, never read from the motion
  models: the finite difference of the last two received samples, zero until
  two have arrived.

The first sample is taken at the episode's start. The noise and dropout draws
come from a generator seeded by the episode seed, so an episode's reports are
reproducible. The defaults (25 Hz, no noise, no dropout) sample at every
decision of the 40 ms decision period.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

MAX_NOISE_M = 0.1
"""Cap on the sensor noise, m (beyond it the report is not a position any more)."""
MAX_RATE_HZ = 1000.0
"""Cap on the sensor rate, Hz."""


class SensorConfigError(ValueError):
    """A bad sensor setting (named in the message)."""


@dataclass(frozen=True)
class SensorConfig:
    """Settings of the obstacle sensor.

    Parameters
    ----------
    rate_hz : float
        Sampling rate, Hz (0 < rate ≤ :data:`MAX_RATE_HZ`).
    noise_m : float
        Standard deviation of the position noise per axis, m (≤ :data:`MAX_NOISE_M`).
    dropout : float
        Probability that a sample is lost, in [0, 1).
    """

    rate_hz: float = 25.0
    noise_m: float = 0.0
    dropout: float = 0.0

    def __post_init__(self) -> None:
        checks = (
            ("rate_hz", 0.0 < self.rate_hz <= MAX_RATE_HZ, f"in (0, {MAX_RATE_HZ:g}] Hz"),
            ("noise_m", 0.0 <= self.noise_m <= MAX_NOISE_M, f"in [0, {MAX_NOISE_M:g}] m"),
            ("dropout", 0.0 <= self.dropout < 1.0, "in [0, 1)"),
        )
        for name, ok, what in checks:
            v = getattr(self, name)
            if not isinstance(v, int | float) or isinstance(v, bool) or not math.isfinite(v) \
                    or not ok:
                raise SensorConfigError(f"sensor {name} = {v!r}: must be {what}")

    @property
    def period_s(self) -> float:
        """Time between samples, s."""
        return 1.0 / self.rate_hz


class ObstacleSensor:
    """Sampled, noisy obstacle positions and the velocities estimated from them.

    Parameters
    ----------
    config : SensorConfig
    """

    def __init__(self, config: SensorConfig | None = None) -> None:
        self.config = config or SensorConfig()
        self._rng = np.random.default_rng(0)
        self._pos = np.zeros((0, 3))
        self._vel = np.zeros((0, 3))
        self._last_t = np.zeros(0)
        self._next_s = 0.0
        self.samples = 0
        self.dropped = 0

    def reset(self, seed: int, true_positions_m: np.ndarray) -> None:
        """Start an episode: the first sample, at time 0, is always received.

        Parameters
        ----------
        seed : int
            The episode seed (the noise and dropout draws depend on it alone).
        true_positions_m : ndarray (N, 3)
            Ground-truth centres of the moving obstacles, m.
        """
        self._rng = np.random.default_rng([int(seed), 0x5E45])
        n = len(true_positions_m)
        self._pos = self._noisy(np.asarray(true_positions_m, dtype=np.float64).reshape(n, 3))
        self._vel = np.zeros((n, 3))
        self._last_t = np.zeros(n)
        self._next_s = self.config.period_s
        self.samples, self.dropped = 1, 0

    def _noisy(self, p: np.ndarray) -> np.ndarray:
        if self.config.noise_m > 0:
            return p + self._rng.normal(0.0, self.config.noise_m, p.shape)
        return p.copy()

    def update(self, time_s: float, true_positions_m: np.ndarray) -> None:
        """Take a sample if one is due by ``time_s`` (the world calls this every decision).

        The world knows the truth at its decision instants only, so a due
        sample is taken at ``time_s`` and stamped with it, and the next one is
        due a whole number of periods later: a sensor faster than the
        decision rate reports once per decision.

        Parameters
        ----------
        time_s : float
            The world's time, s.
        true_positions_m : ndarray (N, 3)
            Ground-truth centres now, m.
        """
        if self._next_s > time_s + 1e-9:
            return
        period = self.config.period_s
        self._next_s += period * (math.floor((time_s + 1e-9 - self._next_s) / period) + 1)
        truth = np.asarray(true_positions_m, dtype=np.float64).reshape(-1, 3)
        self.samples += 1
        if self.config.dropout > 0:
            got = self._rng.random(len(truth)) >= self.config.dropout
            self.dropped += int((~got).sum())
            if not got.all():
                self._receive_some(time_s, truth, got)
                return
        if not len(truth):
            return
        # every sample received: the masked update's values without its masks
        new = self._noisy(truth)
        dt = time_s - self._last_t
        self._vel = (new - self._pos) / dt[:, None]
        self._pos = new
        self._last_t.fill(time_s)

    def _receive_some(self, time_s: float, truth: np.ndarray, got: np.ndarray) -> None:
        """Update the obstacles whose sample arrived (``got``); the others hold."""
        if not got.any():
            return
        new = self._noisy(truth[got])
        dt = time_s - self._last_t[got]
        self._vel[got] = (new - self._pos[got]) / dt[:, None]
        self._pos[got] = new
        self._last_t[got] = time_s

    @property
    def positions(self) -> np.ndarray:
        """The last reported centres, m (N, 3)."""
        return self._pos.copy()

    @property
    def velocities(self) -> np.ndarray:
        """Velocities estimated from the reports, m/s (N, 3)."""
        return self._vel.copy()
