"""Obstacle predictors: CV baseline, LSTM (shipped model beats CV), tracker, training smoke."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from armreflex.sw.predictor import (
    ConstantVelocityPredictor,
    LSTMConfig,
    LSTMNet,
    LSTMPredictor,
    ObstacleTracker,
    PredictorError,
)
from armreflex.training import lstm as lstm_training

REPO = Path(__file__).resolve().parents[1]


def _line(n: int, h: int, dt: float = 0.1, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    p0, v = rng.uniform(-1, 1, (n, 3)), rng.uniform(-0.5, 0.5, (n, 3))
    t = np.arange(h) * dt
    return p0[:, None] + v[:, None] * t[None, :, None], v


def test_cv_predictor_by_hand() -> None:
    # last two samples (0,0,0) → (0.01, 0.02, 0): one step per 0.1 s
    hist = np.array([[[0.0, 0.0, 0.0], [0.01, 0.02, 0.0]]])
    out = ConstantVelocityPredictor().predict(hist)
    expected = np.array([[0.01 * (1 + k), 0.02 * (1 + k), 0.0] for k in range(1, 6)])
    np.testing.assert_allclose(out[0], expected, atol=1e-15)
    with pytest.raises(PredictorError, match="shape"):
        ConstantVelocityPredictor().predict(np.zeros((2, 5)))


def test_untrained_lstm_is_constant_velocity_and_translation_invariant() -> None:
    torch.manual_seed(0)
    net = LSTMNet(LSTMConfig(history_len=8))
    lstm = LSTMPredictor(net)
    hist, _ = _line(4, 8)
    hist = hist + np.random.default_rng(1).normal(scale=0.01, size=hist.shape)
    np.testing.assert_allclose(lstm.predict(hist), ConstantVelocityPredictor().predict(hist),
                               atol=1e-6)
    with torch.no_grad():  # a non-trivial head: still translation invariant
        net.head.weight.normal_(0.0, 0.3)
    lstm = LSTMPredictor(net)  # the numpy engine copies the weights at construction
    # the numpy inference path is the training network's forward
    v_t, p_t = net(torch.from_numpy(hist.astype(np.float32)))
    v_np, p_np = lstm.predict_with_velocity(hist)
    np.testing.assert_allclose(p_np, p_t.detach().numpy(), atol=1e-5)
    np.testing.assert_allclose(v_np, v_t.detach().numpy(), atol=1e-4)
    shift = np.array([5.0, -3.0, 2.0])
    a = lstm.predict(hist)
    b = lstm.predict(hist + shift)
    np.testing.assert_allclose(b, a + shift, atol=1e-6)
    assert not np.allclose(a, ConstantVelocityPredictor().predict(hist), atol=1e-4)
    # shorter histories are front-padded, longer ones cropped
    assert lstm.predict(hist[:, -3:]).shape == (4, 5, 3)
    np.testing.assert_allclose(lstm.predict(np.concatenate([hist[:, :2], hist], axis=1)),
                               a, atol=1e-6)


def test_tracker_resamples_decision_rate_to_prediction_grid() -> None:
    traj, v = _line(3, 60, dt=0.04)
    tracker = ObstacleTracker(ConstantVelocityPredictor(), history_len=6)
    with pytest.raises(PredictorError, match="no positions"):
        tracker.history()
    tracker.update(0.0, traj[:, 0])
    np.testing.assert_array_equal(tracker.predicted_displacement(), np.zeros((3, 3)))
    for t in range(1, 60):
        tracker.update(0.04 * t, traj[:, t])
    # linear motion: the interpolated 0.1 s history is exact, CV displacement is v·0.5 s
    t_now = 0.04 * 59
    grid = t_now - 0.1 * np.arange(5, -1, -1)
    p0 = traj[:, 0]
    np.testing.assert_allclose(tracker.history(), p0[:, None] + v[:, None] * grid[None, :, None],
                               atol=1e-12)
    np.testing.assert_allclose(tracker.predicted_displacement(), v * 0.5, atol=1e-12)
    assert len(tracker._times) <= 16  # bounded memory
    with pytest.raises(PredictorError, match="expected 3"):
        tracker.update(10.0, np.zeros((2, 3)))
    with pytest.raises(PredictorError, match="not after"):
        tracker.update(0.0, traj[:, 0])
    tracker.reset()
    tracker.update(0.0, np.zeros((2, 3)))
    assert tracker.predict().shape == (2, 5, 3)


def test_tracker_restarts_history_after_teleport() -> None:
    tracker = ObstacleTracker(ConstantVelocityPredictor(), history_len=6)
    for t in range(20):  # obstacle 0 moves at 0.25 m/s in x, obstacle 1 at rest
        tracker.update(0.04 * t, np.array([[0.01 * t, 0.0, 0.0], [0.0, 1.0, 0.0]]))
    np.testing.assert_allclose(tracker.predicted_displacement()[0], [0.125, 0.0, 0.0], atol=1e-12)
    # obstacle 0 jumps 1 m in one decision (a part re-entering an open belt)
    tracker.update(0.8, np.array([[-0.8, 0.0, 0.0], [0.0, 1.0, 0.0]]))
    np.testing.assert_array_equal(tracker.predicted_displacement(), np.zeros((2, 3)))
    np.testing.assert_array_equal(tracker.history()[0], np.tile([-0.8, 0.0, 0.0], (6, 1)))


def test_load_rejects_bad_files(tmp_path: Path) -> None:
    with pytest.raises(PredictorError, match="not found"):
        LSTMPredictor.load(tmp_path / "none.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a torch file")
    with pytest.raises(PredictorError, match="not a loadable"):
        LSTMPredictor.load(bad)
    wrong = tmp_path / "wrong.pt"
    torch.save({"config": {"history_len": 8, "hidden": 16}, "state_dict": {}}, wrong)
    with pytest.raises(PredictorError, match="does not match"):
        LSTMPredictor.load(wrong)


def test_shipped_lstm_beats_constant_velocity() -> None:
    lstm = LSTMPredictor.load(REPO / "models" / "lstm.pt")
    assert lstm.config.hidden == 64 and lstm.config.horizon_steps == 5
    assert (REPO / "models" / "lstm.pt").stat().st_size < 1_000_000
    cv = ConstantVelocityPredictor()
    H = lstm.history_len
    for kind in ("turning", "stop_and_go", "conveyor"):
        w = lstm_training.heldout_windows(kind, 30, 20.0, 5, H)
        m_lstm = lstm_training.evaluate_predictor(lstm, w, H)
        m_cv = lstm_training.evaluate_predictor(cv, w, H)
        assert m_lstm["ade_m"] < m_cv["ade_m"], (kind, m_lstm, m_cv)
        assert m_lstm["fde_m"] < m_cv["fde_m"], (kind, m_lstm, m_cv)
    manifest = json.loads((REPO / "models" / "lstm_manifest.json").read_text())
    assert manifest["complete"] and manifest["steps"] == manifest["config"]["train"]["steps"]


def _tiny_config(tmp_path: Path) -> Path:
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(f"""
[model]
history_len = 6
hidden = 8
[data]
kinds = ["turning", "conveyor"]
n_train_per_kind = 4
train_duration_s = 4.0
n_eval_per_kind = 2
eval_duration_s = 3.0
[train]
steps = 6
batch_size = 16
checkpoint_every = 2
log_every = 2
loss = "l2"
checkpoint_dir = "{tmp_path / 'ckpt'}"
""")
    return cfg


def test_training_smoke_checkpoint_and_resume(tmp_path: Path) -> None:
    cfg = _tiny_config(tmp_path)
    full = lstm_training.train_lstm(cfg, 3, tmp_path / "a" / "lstm.pt")
    assert full["complete"] and full["steps"] == 6
    assert set(full["evaluation"]) == {"turning", "conveyor"}
    assert (tmp_path / "a" / "lstm_manifest.json").is_file()

    part = lstm_training.train_lstm(cfg, 3, tmp_path / "b" / "lstm.pt", max_steps_this_run=4)
    assert part == {"complete": False, "step": 4, "checkpoint": part["checkpoint"]}
    assert not (tmp_path / "b" / "lstm.pt").exists()
    done = lstm_training.train_lstm(cfg, 3, tmp_path / "b" / "lstm.pt", resume=True,
                                    report_dir=tmp_path / "rep")
    assert done["steps"] == 6
    a = torch.load(tmp_path / "a" / "lstm.pt", weights_only=True)["state_dict"]
    b = torch.load(tmp_path / "b" / "lstm.pt", weights_only=True)["state_dict"]
    for key in a:  # interrupted + resumed training is bit-identical to one run
        assert torch.equal(a[key], b[key]), key
    assert (tmp_path / "rep" / "prediction.md").read_text().startswith("# Obstacle prediction")
    assert json.loads((tmp_path / "rep" / "prediction.json").read_text())["evaluation"]
    Path(part["checkpoint"]).write_bytes(b"garbage")
    with pytest.raises(lstm_training.LSTMTrainError, match="unreadable checkpoint"):
        lstm_training.train_lstm(cfg, 3, tmp_path / "c" / "lstm.pt", resume=True)


def test_bad_config_fails_cleanly(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[train]\nstepz = 3\n")
    with pytest.raises(lstm_training.LSTMTrainError, match=r"bad.toml \[train\]: unknown key"):
        lstm_training.load_config(bad)
    bad.write_text("[data]\nkinds = ['zigzag']\n")
    with pytest.raises(lstm_training.LSTMTrainError, match="zigzag"):
        lstm_training.load_config(bad)
    with pytest.raises(lstm_training.LSTMTrainError, match="not found"):
        lstm_training.load_config(tmp_path / "missing.toml")
    with pytest.raises(lstm_training.LSTMTrainError, match="seed"):
        lstm_training.train_lstm(None, -1, tmp_path / "x.pt")


def test_direct_lstm_call_is_bit_identical_to_the_module() -> None:
    """The torch engine's direct aten call gives exactly nn.LSTM's result (shipped weights)."""
    pred = LSTMPredictor.load(engine="torch")
    rng = np.random.default_rng(0)
    for n in (1, 3, 5):
        x = rng.normal(size=(n, pred.history_len - 1, 9)).astype(np.float32)
        with torch.inference_mode():
            _, (h_n, _) = pred.net.lstm(torch.from_numpy(x))
            ref = pred.net.head(h_n[-1]).numpy()
        np.testing.assert_array_equal(pred._head_torch(x), ref.astype(np.float64))


def test_numpy_and_torch_engines_agree_on_the_shipped_model() -> None:
    """The numpy engine's predicted positions are within 1e-5 m of torch's (and of the module)."""
    fast, ref = LSTMPredictor.load(), LSTMPredictor.load(engine="torch")
    assert (fast.engine, ref.engine) == ("numpy", "torch")
    rng = np.random.default_rng(0)
    worst = 0.0
    for n in (1, 2, 3, 5):
        for _ in range(5):
            h = np.cumsum(rng.normal(scale=0.03, size=(n, fast.history_len, 3)), axis=1)
            h += rng.uniform(-1.0, 1.0, size=(n, 1, 3))
            v_np, p_np = fast.predict_with_velocity(h)
            v_t, p_t = ref.predict_with_velocity(h)
            with torch.inference_mode():
                _, p_m = ref.net(torch.from_numpy(h - h[:, -1:]).float())
            worst = max(worst, float(np.abs(p_np - p_t).max()),
                        float(np.abs(p_np - h[:, -1:] - p_m.numpy()).max()))
            assert np.abs(v_np - v_t).max() < 1e-4
    assert worst < 1e-5
    assert worst > 0.0  # not the same summation order: not the same bits


def test_lstm_reuses_the_result_of_an_identical_history() -> None:
    """An unchanged history returns the cached prediction (equal values, a fresh array)."""
    pred = LSTMPredictor.load()
    h = np.cumsum(np.random.default_rng(3).normal(scale=0.03, size=(3, pred.history_len, 3)),
                  axis=1)
    a = pred.predict(h)
    a[:] = 0.0  # the caller's array is its own
    b, c = pred.predict(h.copy()), pred.predict(h)
    np.testing.assert_array_equal(b, c)
    assert np.abs(b).max() > 0
    h2 = h.copy()
    h2[1, -1, 0] += 1e-3
    assert not np.array_equal(pred.predict(h2)[1], b[1])


def test_bad_engine_fails_cleanly() -> None:
    with pytest.raises(PredictorError, match="engine='jax'"):
        LSTMPredictor(LSTMNet(LSTMConfig()), engine="jax")
    pred = LSTMPredictor(LSTMNet(LSTMConfig()))
    with pytest.raises(PredictorError, match="engine='jax'"):
        pred.engine = "jax"
    assert pred.engine == "numpy"


def test_changing_the_engine_drops_the_cached_result() -> None:
    pred = LSTMPredictor.load()
    h = np.cumsum(np.random.default_rng(4).normal(scale=0.03, size=(2, pred.history_len, 3)),
                  axis=1)
    a = pred.predict(h)
    pred.engine = "torch"
    np.testing.assert_array_equal(pred.predict(h), LSTMPredictor.load(engine="torch").predict(h))
    assert not np.array_equal(pred.predict(h), a)


def test_tracker_buffer_matches_a_plain_list_history() -> None:
    """Long runs (buffer growth and window trimming) keep the exact interpolated history."""
    tr = ObstacleTracker(ConstantVelocityPredictor(), history_len=20)
    rng = np.random.default_rng(5)
    times, samples = [], []
    for k in range(300):
        t, p = 0.04 * (k + 1), rng.uniform(-0.5, 0.5, (2, 3)) * 0.01 + 0.001 * k
        tr.update(t, p)
        times.append(t)
        samples.append(p)
        if k % 37 == 0 or k == 299:
            grid = t - 0.1 * np.arange(19, -1, -1)
            want = np.stack([[np.interp(grid, times, np.asarray(samples)[:, i, ax])
                              for ax in range(3)] for i in range(2)], axis=0).transpose(0, 2, 1)
            np.testing.assert_allclose(tr.history(), want, rtol=0, atol=1e-12)


def _reference_head(pred: LSTMPredictor, x: np.ndarray) -> np.ndarray:
    """The numpy engine's first form: every step's matmul and gate ufuncs, one by one."""
    w_ih, w_hh, b, w_out, b_out = pred._np
    hid = w_hh.shape[1]
    n, steps = x.shape[0], x.shape[1]
    zx = np.matmul(w_ih, x.astype(np.float32).transpose(1, 2, 0)) + b
    z = np.empty((4 * hid, n), dtype=np.float32)
    c = np.zeros((hid, n), dtype=np.float32)
    h = np.zeros((hid, n), dtype=np.float32)
    tmp = np.empty((hid, n), dtype=np.float32)
    sig, g_g = z[: 3 * hid], z[3 * hid:]
    i_g, f_g, o_g = z[:hid], z[hid: 2 * hid], z[2 * hid: 3 * hid]
    for t in range(steps):
        np.matmul(w_hh, h, out=z)
        z += zx[t]
        np.tanh(z, out=z)
        sig *= 0.5
        sig += 0.5
        c *= f_g
        np.multiply(i_g, g_g, out=tmp)
        c += tmp
        np.tanh(c, out=h)
        h *= o_g
    return (w_out @ h + b_out).T.astype(np.float64)


def _reference_forward(pred: LSTMPredictor, history: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The first form of the features and the decoding around :func:`_reference_head`."""
    cfg = pred.config
    h = history[:, -pred.history_len:]
    origin = h[:, -1:, :]
    h = h - origin
    vel = np.diff(h, axis=1) / cfg.dt_s
    acc = np.zeros_like(vel)
    acc[:, 1:] = np.diff(vel, axis=1) / cfg.dt_s
    x = np.concatenate((vel / cfg.vel_scale_mps, acc / cfg.acc_scale_mps2,
                        h[:, 1:] / cfg.pos_scale_m), axis=2)
    dv = _reference_head(pred, x)
    v_hat = vel[:, -1:, :] + dv.reshape(-1, cfg.horizon_steps, 3) * cfg.vel_scale_mps
    return v_hat, origin + cfg.dt_s * np.cumsum(v_hat, axis=1)


def test_numpy_engine_is_its_step_by_step_form_bit_for_bit() -> None:
    """The fused gate buffer, the skipped first recurrent matmul (h = 0) and the in-place
    features and decoding change no bit of the engine's result."""
    pred = LSTMPredictor.load()
    rng = np.random.default_rng(6)
    for trial in range(60):
        n = 1 + trial % 6
        h = np.cumsum(rng.normal(scale=[0.003, 0.03, 0.1][trial % 3],
                                 size=(n, pred.history_len, 3)), axis=1)
        h += rng.uniform(-1.5, 1.5, size=(n, 1, 3))
        if trial % 10 == 0:
            h[0] = h[0, -1]  # an obstacle at rest: zero features
        x, _, _ = pred._features(h)
        np.testing.assert_array_equal(pred._head_numpy(x), _reference_head(pred, x))
        v_ref, p_ref = _reference_forward(pred, h)
        pred._last = None
        v, p = pred.predict_with_velocity(h)
        np.testing.assert_array_equal(v, v_ref)
        np.testing.assert_array_equal(p, p_ref)


def test_tracker_prediction_is_the_predictor_on_its_history() -> None:
    """The tracker's unchecked path to the LSTM gives what ``predict`` gives."""
    pred, other = LSTMPredictor.load(), LSTMPredictor.load()
    tracker = ObstacleTracker(pred)
    rng = np.random.default_rng(8)
    for k in range(60):
        tracker.update(0.04 * k, 0.01 * k + rng.normal(scale=0.005, size=(3, 3)))
        disp = tracker.predicted_displacement()
        h = tracker.history()
        ref = other.predict(h)
        np.testing.assert_array_equal(disp, ref[:, -1] - h[:, -1])
        np.testing.assert_array_equal(tracker.predict(), ref)
