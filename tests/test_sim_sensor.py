"""The obstacle sensor: sampled, noisy, dropping positions; velocities estimated, never read."""

from __future__ import annotations

import numpy as np
import pytest
from armreflex.sim.sensor import ObstacleSensor, SensorConfig, SensorConfigError


def _track(cfg: SensorConfig, seed: int = 1, seconds: float = 1.0, dt: float = 0.04):
    v = np.array([[0.3, -0.2, 0.1]])
    s = ObstacleSensor(cfg)
    s.reset(seed, np.zeros((1, 3)))
    out = []
    for k in range(1, round(seconds / dt) + 1):
        s.update(k * dt, v * k * dt)
        out.append((s.positions[0], s.velocities[0]))
    return out, v[0], s


def test_noiseless_sensor_at_the_decision_rate_reports_the_truth_and_its_velocity():
    out, v, _ = _track(SensorConfig(rate_hz=25.0))
    for k, (p, vel) in enumerate(out, start=1):
        np.testing.assert_allclose(p, v * k * 0.04, atol=1e-12)
        np.testing.assert_allclose(vel, v, atol=1e-9)


def test_a_slow_sensor_holds_its_last_report_between_samples():
    out, v, _ = _track(SensorConfig(rate_hz=10.0))
    held = [p for p, _ in out[:2]]  # decisions at 40 and 80 ms: still the t = 0 sample
    assert all(np.array_equal(p, np.zeros(3)) for p in held)
    np.testing.assert_allclose(out[2][0], v * 0.12, atol=1e-12)  # due at 0.1 s, taken at 0.12
    np.testing.assert_allclose(out[2][1], v, atol=1e-9)  # stamped with its time: unbiased
    assert np.array_equal(out[3][0], out[2][0])  # 0.16 s: held until the 0.2 s sample


def test_noise_and_dropout_are_seeded_and_counted():
    cfg = SensorConfig(noise_m=0.01, dropout=0.3)
    a, _, sa = _track(cfg, seed=4)
    b, _, _ = _track(cfg, seed=4)
    c, _, _ = _track(cfg, seed=5)
    assert all(np.array_equal(x[0], y[0]) for x, y in zip(a, b, strict=True))
    assert any(not np.array_equal(x[0], y[0]) for x, y in zip(a, c, strict=True))
    assert 0 < sa.dropped < sa.samples


@pytest.mark.parametrize("kwargs, field", [
    ({"rate_hz": 0.0}, "rate_hz"), ({"rate_hz": float("nan")}, "rate_hz"),
    ({"noise_m": -0.01}, "noise_m"), ({"noise_m": 1.0}, "noise_m"),
    ({"dropout": 1.0}, "dropout"), ({"dropout": True}, "dropout"),
])
def test_bad_settings_are_refused(kwargs, field):
    with pytest.raises(SensorConfigError, match=field):
        SensorConfig(**kwargs)


class _MaskedSensor(ObstacleSensor):
    """The sensor's first update: every sample through the received mask."""

    def update(self, time_s, true_positions_m):
        if self._next_s > time_s + 1e-9:
            return
        period = self.config.period_s
        self._next_s += period * (np.floor((time_s + 1e-9 - self._next_s) / period) + 1)
        truth = np.asarray(true_positions_m, dtype=np.float64).reshape(-1, 3)
        self.samples += 1
        got = np.ones(len(truth), dtype=bool)
        if self.config.dropout > 0:
            got = self._rng.random(len(truth)) >= self.config.dropout
            self.dropped += int((~got).sum())
        if not got.any():
            return
        new = self._noisy(truth[got])
        dt = time_s - self._last_t[got]
        self._vel[got] = (new - self._pos[got]) / dt[:, None]
        self._pos[got] = new
        self._last_t[got] = time_s


@pytest.mark.parametrize("cfg", [SensorConfig(), SensorConfig(rate_hz=10.0, noise_m=0.01),
                                 SensorConfig(noise_m=0.005, dropout=0.3),
                                 SensorConfig(dropout=0.05)])
def test_update_without_masks_is_the_masked_update_bit_for_bit(cfg):
    """All samples received: the unmasked update's reports are the masked one's."""
    fast, ref = ObstacleSensor(cfg), _MaskedSensor(cfg)
    rng = np.random.default_rng(3)
    truth = rng.uniform(-1.0, 1.0, (4, 3))
    fast.reset(7, truth)
    ref.reset(7, truth)
    for k in range(1, 120):
        truth = truth + rng.normal(scale=0.02, size=truth.shape)
        fast.update(0.04 * k, truth)
        ref.update(0.04 * k, truth)
        np.testing.assert_array_equal(fast.positions, ref.positions)
        np.testing.assert_array_equal(fast.velocities, ref.velocities)
    assert (fast.samples, fast.dropped) == (ref.samples, ref.dropped)
