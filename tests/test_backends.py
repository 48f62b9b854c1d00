"""Backends share one interface, apply the interlock, and the watchdog holds on faults."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from armreflex.hw_model import interlock as hwi
from armreflex.hw_model import mlp as hwm
from armreflex.hw_model.image import random_float_actor
from armreflex.sim import kinematics
from armreflex.sw.backends import (
    Backend,
    Decision,
    FixedBackend,
    FloatBackend,
    SafetyInput,
    Watchdog,
    make_backend,
)
from armreflex.sw.observation import OBS_DIM, OBS_LAYOUT_VERSION
from armreflex.sw.policy_io import MLPPolicy

SIZES = (OBS_DIM, 16, 16, 6)


@pytest.fixture(scope="module")
def actor_and_image():
    weights, biases = random_float_actor(SIZES, seed=3)
    from armreflex.hw_model.image import image_from_float

    image = image_from_float(
        weights, biases, obs_layout_version=OBS_LAYOUT_VERSION, n_spheres=kinematics.N_SPHERES,
        n_obstacles=5
    )
    return MLPPolicy(weights, biases, head="tanh", action_scale=0.1), image


def _far_safety(image) -> SafetyInput:
    spheres, _ = kinematics.arm_spheres(kinematics.HOME_Q)
    far = spheres[:1] + np.array([[3.0, 3.0, 3.0]])
    return SafetyInput.padded(spheres, far, far, image.n_obstacles)


def _near_safety(image) -> SafetyInput:
    spheres, _ = kinematics.arm_spheres(kinematics.HOME_Q)
    return SafetyInput.padded(spheres, spheres[3:4], spheres[3:4], image.n_obstacles)


def test_fixed_backend_is_the_hw_model_pipeline(actor_and_image):
    _, image = actor_and_image
    rng = np.random.default_rng(0)
    backend = FixedBackend(image)
    safety = _far_safety(image)
    for _ in range(20):
        obs = rng.uniform(-2, 2, OBS_DIM).astype(np.float32)
        d = backend.decide(obs, safety)
        y = hwm.forward_int(image, hwm.quantize_input(image, obs[None].astype(np.float64)))
        np.testing.assert_array_equal(d.raw_int, y[0])
        assert d.status == hwi.STATUS_OK


def test_float_and_fixed_agree_within_quantisation(actor_and_image):
    actor, image = actor_and_image
    rng = np.random.default_rng(1)
    fixed, flt = FixedBackend(image), FloatBackend(image, actor)
    safety = _far_safety(image)
    errs = []
    for _ in range(50):
        obs = rng.uniform(-1, 1, OBS_DIM).astype(np.float32)
        diff = fixed.decide(obs, safety).dq_rad - flt.decide(obs, safety).dq_rad
        errs.append(np.max(np.abs(diff)))
    # documented tolerance of the fixed-point actor: a few LSBs of tanh's LUT, well under 1 mrad
    assert max(errs) < 2e-3


@pytest.mark.parametrize("name", ["fixed", "float"])
def test_interlock_stops_every_backend(actor_and_image, name):
    actor, image = actor_and_image
    backend = make_backend(name, image, actor)
    obs = np.full(OBS_DIM, 0.5, dtype=np.float32)
    d = backend.decide(obs, _near_safety(image))
    assert d.status == hwi.STATUS_STOP
    np.testing.assert_array_equal(d.dq_rad, np.zeros(6))
    assert np.any(d.actor_dq_rad != 0)


def test_image_of_another_observation_layout_is_refused(actor_and_image):
    import dataclasses

    _, image = actor_and_image
    old = dataclasses.replace(image, obs_layout_version=OBS_LAYOUT_VERSION - 1)
    for name in ("fixed", "float"):
        with pytest.raises(ValueError, match="observation layout") as exc:
            make_backend(name, old, actor_and_image[0])
        assert "\n" not in str(exc.value)


def test_unknown_backend_is_refused(actor_and_image):
    _, image = actor_and_image
    with pytest.raises(ValueError, match="unknown backend"):
        make_backend("gpu", image)


class _Faulty(Backend):
    name = "faulty"

    def __init__(self, image, mode: str) -> None:
        super().__init__(image)
        self.mode = mode
        self.release = threading.Event()

    def decide(self, obs, safety) -> Decision:
        if self.mode == "stall":
            self.release.wait(5.0)
        if self.mode == "raise":
            raise RuntimeError("bus error")
        dq = np.full(6, np.nan if self.mode == "nan" else 0.05)
        return Decision(dq, 0, dq)


def _in_thread(fn):
    """Run ``fn`` on a worker thread (the watchdog's threaded mode) and return its result."""
    box = []
    t = threading.Thread(target=lambda: box.append(fn()))
    t.start()
    t.join(10)
    return box[0]


@pytest.mark.parametrize("threaded", [False, True], ids=["main-thread", "worker-thread"])
@pytest.mark.parametrize(
    ("mode", "counter"), [("stall", "late_held"), ("raise", "errors"), ("nan", "non_finite")]
)
def test_watchdog_holds_on_fault(actor_and_image, mode, counter, threaded):
    _, image = actor_and_image
    inner = _Faulty(image, mode)
    dog = Watchdog(inner, deadline_s=0.05, realtime=True)
    safety = _far_safety(image)
    obs = np.zeros(OBS_DIM, dtype=np.float32)
    call = (lambda: _in_thread(lambda: dog.decide(obs, safety))) if threaded else (
        lambda: dog.decide(obs, safety))
    d = call()
    assert d.held and d.status == hwi.STATUS_STOP
    np.testing.assert_array_equal(d.dq_rad, np.zeros(6))
    assert getattr(dog.stats, counter) == 1
    if mode == "stall":
        # still stalled: the next decision holds too (at once in the threaded mode,
        # where the late call is still running; after the deadline in the main thread,
        # where the timer aborted it)
        assert call().held
        assert dog.stats.late == dog.stats.late_held == 2
        inner.release.set()
    dog.close()


@pytest.mark.parametrize("mode", ["raise", "nan"])
def test_watchdog_holds_faults_outside_realtime(actor_and_image, mode):
    _, image = actor_and_image
    dog = Watchdog(_Faulty(image, mode), deadline_s=0.05)
    d = dog.decide(np.zeros(OBS_DIM, dtype=np.float32), _far_safety(image))
    assert d.held and d.status == hwi.Status.STOP and dog.stats.held == 1
    dog.close()


class _Slowed(Backend):
    """The fixed backend with an injected sleep: a loaded machine."""

    name = "slowed"

    def __init__(self, image, sleep_s: float) -> None:
        super().__init__(image)
        self.inner, self.sleep_s = FixedBackend(image), sleep_s

    def decide(self, obs, safety) -> Decision:
        time.sleep(self.sleep_s)
        return self.inner.decide(obs, safety)


@pytest.mark.parametrize("threaded", [False, True], ids=["main-thread", "worker-thread"])
def test_slowed_backend_same_decisions_unless_realtime(actor_and_image, threaded):
    """Outside realtime a late decision passes through (counted); in realtime it holds."""
    _, image = actor_and_image
    rng = np.random.default_rng(4)
    obs = [rng.uniform(-1, 1, OBS_DIM).astype(np.float32) for _ in range(3)]
    safety = _far_safety(image)
    fast = Watchdog(FixedBackend(image), deadline_s=0.02)
    slow = Watchdog(_Slowed(image, 0.05), deadline_s=0.02)
    hard = Watchdog(_Slowed(image, 0.05), deadline_s=0.02, realtime=True)

    def run(dog):
        return [_in_thread(lambda o=o: dog.decide(o, safety)) if threaded else dog.decide(o, safety)
                for o in obs]

    want, got, held = run(fast), run(slow), run(hard)
    for a, b in zip(want, got, strict=True):
        np.testing.assert_array_equal(b.raw_int, a.raw_int)
        assert b.status == a.status and not b.held
        assert b.late and not a.late and b.latency_s >= 0.05
    assert slow.stats.late == 3 and slow.stats.held == 0
    assert all(d.held and d.late for d in held)
    np.testing.assert_array_equal(held[0].dq_rad, np.zeros(6))
    assert hard.stats.late_held >= 1 and hard.stats.held == hard.stats.late_held
    for dog in (fast, slow, hard):
        dog.close()


def test_watchdog_passes_good_decisions(actor_and_image):
    _, image = actor_and_image
    dog = Watchdog(_Faulty(image, "ok"), deadline_s=1.0)
    d = dog.decide(np.zeros(OBS_DIM, dtype=np.float32), _far_safety(image))
    assert not d.held and not d.late and d.latency_s is not None
    np.testing.assert_array_equal(d.dq_rad, np.full(6, 0.05))
    assert dog.stats.held == 0 and dog.stats.late == 0
    dog.close()


def test_policy_file_round_trip(tmp_path, actor_and_image):
    actor, _ = actor_and_image
    path = actor.save(tmp_path / "actor.npz")
    back = MLPPolicy.load(path)
    obs = np.linspace(-1, 1, OBS_DIM, dtype=np.float32)
    np.testing.assert_array_equal(actor(obs), back(obs))
    bad = tmp_path / "bad.npz"
    bad.write_bytes(path.read_bytes()[:100])
    from armreflex.sw.policy_io import PolicyFileError

    with pytest.raises(PolicyFileError, match=r"bad\.npz"):
        MLPPolicy.load(bad)
