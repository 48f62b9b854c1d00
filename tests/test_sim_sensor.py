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
