"""Obstacle trajectory predictors (inference): constant velocity and the LSTM.

Every predictor has one interface::

    predict(history) -> future
    history : ndarray (N, H, 3), positions (m) of N obstacles sampled every
              PREDICTION_DT_S = 0.1 s, oldest first, last row = now
    future  : ndarray (N, 5, 3), predicted positions at +0.1 … +0.5 s

:class:`ObstacleTracker` turns the positions seen at the decision rate
(every 0.04 s by default) into such histories, by linear interpolation onto
the 0.1 s grid ending at the latest sample, and returns the predicted
displacement at the 0.5 s horizon — the ``pred_rel`` shift of the
observation (``armreflex.sw.observation``).

Models
------
:class:`ConstantVelocityPredictor` (the baseline): ``v = (p_t − p_{t−1}) / Δt``
from the last two samples, ``p̂_{t+k} = p_t + k Δt v``.

:class:`LSTMPredictor` — the paper's eq. 6, ``(v̂, p̂)_{t+1} = LSTM(v_t, p_t, Δt; θ)``:

* input per history step ``t = 1 … H−1`` (9 values): the finite-difference
  velocity ``v_t = (p_t − p_{t−1}) / Δt`` (m/s), its change
  ``(v_t − v_{t−1}) / Δt`` (m/s², 0 at the first step; it makes turning
  rates directly visible) and the position relative to the *last* observed
  one, ``p_t − p_now`` (m), so the model is translation invariant. Δt is
  fixed (0.1 s), so it is not fed as an input;
* a one-layer LSTM with 64 hidden units; its last hidden state feeds a
  linear head that outputs, for all 5 horizon steps at once, the velocity
  change ``Δv̂_k`` relative to the last observed velocity (a multi-horizon
  head rather than rolling eq. 6 forward five times: one forward pass, no
  compounding of the one-step error);
* ``v̂_k = v_now + Δv̂_k`` and ``p̂_k = p_now + Δt Σ_{j ≤ k} v̂_j`` — the
  predicted (v, p) of eq. 6 at each step. The head is zero-initialised, so an
  untrained network *is* the constant-velocity model; training (eq. 7, the
  mean squared position error over the horizon, ``armreflex.training.lstm``)
  learns the correction (turns, stops, belt curves).

The model file (``models/lstm.pt``) is a dict ``{"config": {...}, "state_dict": {...}}``
that loads with ``torch.load(weights_only=True)``; ``config`` holds plain
JSON values (:class:`LSTMConfig`).
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
import torch
from armreflex.common.files import models_dir
from torch import nn

log = logging.getLogger(__name__)

PREDICTION_DT_S = 0.1
HORIZON_STEPS = 5
HORIZON_S = PREDICTION_DT_S * HORIZON_STEPS
N_FEATURES = 9
LSTM_FILE = "lstm.pt"
"""The shipped model's file name in :func:`~armreflex.common.files.models_dir`."""


class PredictorError(ValueError):
    """Bad predictor input or model file."""


class Predictor(Protocol):
    """The shared predictor interface."""

    history_len: int

    def predict(self, history: np.ndarray) -> np.ndarray:
        """(N, H, 3) positions every 0.1 s → (N, 5, 3) positions at +0.1 … +0.5 s."""
        ...


def _check_history(history: np.ndarray, min_len: int) -> np.ndarray:
    h = np.asarray(history, dtype=np.float64)
    if h.ndim != 3 or h.shape[2] != 3:
        raise PredictorError(f"predictor history shape {h.shape}: expected (N, H, 3)")
    if h.shape[1] < min_len:
        raise PredictorError(f"predictor history length {h.shape[1]}: need at least {min_len}")
    if not np.all(np.isfinite(h)):
        raise PredictorError("predictor history: non-finite position")
    return h


class ConstantVelocityPredictor:
    """Constant-velocity extrapolation from the last two samples (the baseline).

    Parameters
    ----------
    dt_s : float
        Sample period of the history, s.
    horizon_steps : int
        Number of future steps.
    """

    history_len = 2

    def __init__(self, dt_s: float = PREDICTION_DT_S, horizon_steps: int = HORIZON_STEPS) -> None:
        self.dt_s = dt_s
        self.horizon_steps = horizon_steps

    def predict(self, history: np.ndarray) -> np.ndarray:
        """See :class:`Predictor`."""
        h = _check_history(history, 2)
        step = h[:, -1] - h[:, -2]
        k = np.arange(1, self.horizon_steps + 1, dtype=np.float64)[None, :, None]
        return h[:, -1][:, None, :] + k * step[:, None, :]


@dataclass(frozen=True)
class LSTMConfig:
    """Architecture and scaling of the LSTM predictor (stored in the model file).

    Parameters
    ----------
    history_len : int
        Positions per history, H (H − 1 velocity steps).
    hidden : int
        LSTM hidden units (paper: 64).
    horizon_steps : int
        Predicted steps (paper: 5).
    dt_s : float
        Sample period, s.
    vel_scale_mps : float
        Velocities are divided by this before the LSTM, and the head's
        output is multiplied by it.
    acc_scale_mps2 : float
        Accelerations (second differences) are divided by this.
    pos_scale_m : float
        Relative positions are divided by this before the LSTM.
    """

    history_len: int = 20
    hidden: int = 64
    horizon_steps: int = HORIZON_STEPS
    dt_s: float = PREDICTION_DT_S
    vel_scale_mps: float = 0.5
    acc_scale_mps2: float = 1.0
    pos_scale_m: float = 0.5

    def __post_init__(self) -> None:
        if self.history_len < 3 or self.hidden < 1 or self.horizon_steps < 1:
            raise PredictorError(f"LSTM config {asdict(self)}: need history_len>=3, hidden>=1")
        if min(self.dt_s, self.vel_scale_mps, self.acc_scale_mps2, self.pos_scale_m) <= 0:
            raise PredictorError(f"LSTM config {asdict(self)}: dt and scales must be > 0")

    @classmethod
    def from_dict(cls, values: dict) -> LSTMConfig:
        """Build from a dict, refusing unknown keys."""
        unknown = sorted(set(values) - set(cls.__dataclass_fields__))
        if unknown:
            raise PredictorError(f"LSTM config: unknown key(s) {unknown}")
        return cls(**values)


class LSTMNet(nn.Module):
    """The network of :class:`LSTMPredictor` (module docstring), on torch tensors.

    Parameters
    ----------
    config : LSTMConfig
    """

    def __init__(self, config: LSTMConfig) -> None:
        super().__init__()
        self.config = config
        self.lstm = nn.LSTM(N_FEATURES, config.hidden, batch_first=True)
        self.head = nn.Linear(config.hidden, 3 * config.horizon_steps)
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)

    def forward(self, history: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Predict future velocities and positions.

        Parameters
        ----------
        history : Tensor, shape (N, H, 3)
            Positions, m, every ``dt_s``.

        Returns
        -------
        v_hat : Tensor, shape (N, horizon, 3)
            Predicted velocities, m/s.
        p_hat : Tensor, shape (N, horizon, 3)
            Predicted positions, m (same frame as ``history``).
        """
        cfg = self.config
        last = history[:, -1:, :]
        vel = (history[:, 1:] - history[:, :-1]) / cfg.dt_s
        acc = torch.cat((torch.zeros_like(vel[:, :1]), vel[:, 1:] - vel[:, :-1]), dim=1) / cfg.dt_s
        rel = history[:, 1:] - last
        x = torch.cat(
            (vel / cfg.vel_scale_mps, acc / cfg.acc_scale_mps2, rel / cfg.pos_scale_m), dim=2
        )
        _, (h_n, _) = self.lstm(x)
        dv = self.head(h_n[-1]).view(-1, cfg.horizon_steps, 3) * cfg.vel_scale_mps
        v_hat = vel[:, -1:, :] + dv
        p_hat = last + cfg.dt_s * torch.cumsum(v_hat, dim=1)
        return v_hat, p_hat


def _pad_front(h: np.ndarray, length: int) -> np.ndarray:
    """Keep the last ``length`` samples; repeat the first one if there are fewer."""
    if h.shape[1] >= length:
        return h[:, -length:]
    pad = np.repeat(h[:, :1], length - h.shape[1], axis=1)
    return np.concatenate((pad, h), axis=1)


ENGINES = ("numpy", "torch")
"""Inference engines of :class:`LSTMPredictor`."""


class LSTMPredictor:
    """LSTM obstacle predictor (inference, batched over all obstacles).

    Parameters
    ----------
    net : LSTMNet
        A trained network (it is put in eval mode).
    engine : {"numpy", "torch"}
        ``"numpy"`` (the default) runs the recurrence in float32 numpy with
        the weights exported once at construction into numpy arrays
        (:func:`_numpy_weights`; a later change of ``net`` is not seen), so no
        torch call is made per decision: at this size (≤ 5 obstacles, 64
        hidden units, 19 steps) torch's per-call overhead costs more than the
        arithmetic. It is not bit-identical to torch's kernel (another
        summation order; tests bound the difference of the predicted positions
        at 1e-5 m, about 1e-7 m measured). ``"torch"`` calls the aten LSTM
        kernel directly: bit for bit :class:`LSTMNet`'s result. The attribute
        may be changed between calls.

    Notes
    -----
    The numpy engine's cost is numpy's per-call overhead, not its arithmetic,
    so each step is one matmul and eight in-place ufuncs on a state kept
    transposed, (hidden, N) (:meth:`_head_numpy`). Its values are those of
    its first, step-by-step form bit for bit (``tests/test_predictor.py``
    keeps that form as the reference): every element goes through the same
    float32 operations in the same order, and the matmuls are the same calls
    on the same layouts (BLAS's summation order depends on the shapes: one
    column goes to ``sgemv``, a few to one ``sgemm`` kernel, more to another,
    so merging the calls would change bits). The window is run whole at every
    decision: the network starts each 19-step window from a zero state on
    inputs relative to the newest position, so no step of the last decision's
    window can be reused (a streaming LSTM would be another model).

    The torch engine runs in ``torch.inference_mode`` and does not change
    torch's thread count, so a caller that wants single-threaded inference
    calls ``torch.set_num_threads(1)`` once. Both engines keep the last
    history and its result: an identical history (an obstacle at rest, or a
    repeated call) returns the cached arrays' values without recomputing.
    """

    def __init__(self, net: LSTMNet, engine: str = "numpy") -> None:
        if engine not in ENGINES:
            raise PredictorError(f"LSTMPredictor engine={engine!r}: expected one of {ENGINES}")
        self.net = net.eval()
        self.config = net.config
        self._engine = engine
        self.history_len = net.config.history_len
        lstm = net.lstm
        # the LSTM's aten op called directly (the kernel nn.LSTM.forward calls, without
        # its per-call argument checks): bit for bit the same result, a fraction of the cost
        self._lstm_args = ([w for layer in lstm.all_weights for w in layer], lstm.bias,
                           lstm.num_layers, 0.0, False, False, True)
        self._hidden = lstm.hidden_size
        self._np = _numpy_weights(net)
        self._last: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    @property
    def engine(self) -> str:
        """The inference engine, ``"numpy"`` or ``"torch"``."""
        return self._engine

    @engine.setter
    def engine(self, engine: str) -> None:
        if engine not in ENGINES:
            raise PredictorError(f"LSTMPredictor engine={engine!r}: expected one of {ENGINES}")
        self._engine = engine
        self._last = None  # the cached result is the old engine's

    @classmethod
    def load(cls, path: str | Path | None = None, engine: str = "numpy") -> LSTMPredictor:
        """Load a model file written by ``armreflex.training.lstm``.

        Parameters
        ----------
        path : path-like, optional
            Default: ``lstm.pt`` in :func:`~armreflex.common.files.models_dir`.
        engine : {"numpy", "torch"}
            See :class:`LSTMPredictor`.

        Raises
        ------
        PredictorError
            If the file is missing or not a valid LSTM model file.
        """
        path = Path(path) if path is not None else models_dir() / LSTM_FILE
        if not path.is_file():
            raise PredictorError(f"{path}: LSTM model file not found")
        try:
            blob = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as exc:  # torch raises several types for a bad file
            kind = exc.__class__.__name__
            raise PredictorError(f"{path}: not a loadable torch file ({kind})") from exc
        if not isinstance(blob, dict) or "config" not in blob or "state_dict" not in blob:
            raise PredictorError(f"{path}: expected a dict with 'config' and 'state_dict'")
        net = LSTMNet(LSTMConfig.from_dict(dict(blob["config"])))
        try:
            net.load_state_dict(blob["state_dict"])
        except RuntimeError as exc:
            raise PredictorError(f"{path}: state_dict does not match its config") from exc
        return cls(net, engine)

    def _head_torch(self, x: np.ndarray) -> np.ndarray:
        """LSTM + head on float32 features (N, H-1, 9) with the aten kernel → (N, 3·horizon)."""
        weights, bias, layers, dropout, train, bidir, batch_first = self._lstm_args
        with torch.inference_mode():
            xt = torch.from_numpy(x.astype(np.float32))
            h0 = torch.zeros(layers, xt.shape[0], self._hidden, dtype=xt.dtype)
            _, h_n, _ = torch.lstm(xt, (h0, h0), weights, bias, layers, dropout, train, bidir,
                                   batch_first)
            head = self.net.head
            dv = torch.nn.functional.linear(h_n[-1], head.weight, head.bias).numpy()
        return dv.astype(np.float64)

    def _input_projection(self, x: np.ndarray) -> np.ndarray:
        """``W_ih x_t + b`` of every step, (T, 4·hid, N) float32, from ``x`` (N, T, 9) float32."""
        return np.matmul(self._np[0], x.transpose(1, 2, 0)) + self._np[2]

    def _head_numpy(self, x: np.ndarray) -> np.ndarray:
        """LSTM + head in float32 numpy (see :func:`_numpy_weights` for the gate layout).

        The state is kept transposed, (hidden, N), in one buffer with the gates
        (rows i, f, o, g, then the cell c), so that every gate is a contiguous
        row block and ``c·f`` and ``i·g`` are one multiply of the blocks
        ``(g, c)`` and ``(i, f)``. At the first step ``h = 0``, so the
        recurrent matmul (exact zeros) is left out.
        """
        w_hh, w_out, b_out = self._np[1], self._np[3], self._np[4]
        hid = w_hh.shape[1]
        n, steps = x.shape[0], x.shape[1]
        zx = self._input_projection(np.ascontiguousarray(x, dtype=np.float32))
        buf = np.zeros((5 * hid, n), dtype=np.float32)
        h = np.zeros((hid, n), dtype=np.float32)
        prod = np.empty((2 * hid, n), dtype=np.float32)
        z, sig, c = buf[: 4 * hid], buf[: 3 * hid], buf[4 * hid:]
        o_g, i_f, g_c = buf[2 * hid: 3 * hid], buf[: 2 * hid], buf[3 * hid:]
        ig, cf = prod[:hid], prod[hid:]
        # the ufuncs bound once and called with positional outputs: numpy's call
        # overhead is most of each step's cost at this size
        matmul, add, multiply, tanh = np.matmul, np.add, np.multiply, np.tanh
        z[...] = zx[0]
        for t in range(steps):
            if t:
                matmul(w_hh, h, z)
                add(z, zx[t], z)
            tanh(z, z)  # i, f, o were pre-scaled by 1/2: σ(x) = (1 + tanh(x/2)) / 2
            multiply(sig, 0.5, sig)
            add(sig, 0.5, sig)
            multiply(g_c, i_f, prod)  # g·i and c·f
            add(cf, ig, c)  # c·f + i·g
            tanh(c, h)
            multiply(h, o_g, h)
        return (w_out @ h + b_out).T.astype(np.float64)

    def _features(self, history: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The LSTM's float32 inputs (N, H-1, 9), the velocities (N, H-1, 3) and the origin.

        The values of :meth:`LSTMNet.forward`'s features, computed in float64
        in the frame of the last position (float32 then loses nothing) and
        rounded once to float32.
        """
        cfg = self.config
        h = _pad_front(history, self.history_len)
        origin = h[:, -1:, :]
        h = h - origin
        vel = np.subtract(h[:, 1:], h[:, :-1])
        vel /= cfg.dt_s
        x = np.empty((*vel.shape[:2], N_FEATURES), dtype=np.float32)
        np.divide(vel, cfg.vel_scale_mps, out=x[:, :, 0:3])
        x[:, 0, 3:6] = 0.0
        acc = np.subtract(vel[:, 1:], vel[:, :-1])
        acc /= cfg.dt_s
        np.divide(acc, cfg.acc_scale_mps2, out=x[:, 1:, 3:6])
        np.divide(h[:, 1:], cfg.pos_scale_m, out=x[:, :, 6:9])
        return x, vel, origin

    def _forward_np(self, history: np.ndarray, checked: bool = False
                    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`LSTMNet.forward` with the features and the decoding in numpy.

        The recurrence runs in the configured engine (tests check both
        against ``LSTMNet.forward``). ``checked``: ``history`` is a finite
        float64 (N, H, 3) array already (the tracker's).
        """
        if not checked:
            history = _check_history(history, 2)
        last = self._last
        if last is not None and history.shape == last[0].shape and (history == last[0]).all():
            return last[1].copy(), last[2].copy()
        cfg = self.config
        x, vel, origin = self._features(history)
        dv = self._head_numpy(x) if self._engine == "numpy" else self._head_torch(x)
        v_hat = dv.reshape(-1, cfg.horizon_steps, 3)
        v_hat *= cfg.vel_scale_mps
        v_hat += vel[:, -1:, :]
        p_hat = np.cumsum(v_hat, axis=1)
        p_hat *= cfg.dt_s
        p_hat += origin
        self._last = (history.copy(), v_hat, p_hat)
        return v_hat.copy(), p_hat.copy()

    def predict(self, history: np.ndarray) -> np.ndarray:
        """See :class:`Predictor`; shorter histories are front-padded with their first sample."""
        return self._forward_np(history)[1]

    def predict_with_velocity(self, history: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Like :meth:`predict`, also returning the predicted velocities (N, 5, 3), m/s."""
        return self._forward_np(history)


def _numpy_weights(net: LSTMNet) -> tuple[np.ndarray, ...]:
    """The float32 weights of the numpy engine, as ``(out, in)`` matrices and column biases.

    torch's gate order i, f, g, o is reordered to i, f, o, g, and the rows of
    the three sigmoid gates are halved, so that one ``tanh`` over all four
    gates gives ``tanh(x/2)`` for them (``σ(x) = (1 + tanh(x/2)) / 2``) and
    ``tanh(x)`` for g.
    """
    lstm, head = net.lstm, net.head
    hid = lstm.hidden_size
    order = np.r_[0: 2 * hid, 3 * hid: 4 * hid, 2 * hid: 3 * hid]
    scale = np.r_[np.full(3 * hid, 0.5), np.ones(hid)]

    def _np(t: torch.Tensor) -> np.ndarray:
        return t.detach().to(torch.float64).numpy()

    def _f32(a: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(a, dtype=np.float32)

    w_ih = _np(lstm.weight_ih_l0)[order] * scale[:, None]
    w_hh = _np(lstm.weight_hh_l0)[order] * scale[:, None]
    b = (_np(lstm.bias_ih_l0) + _np(lstm.bias_hh_l0))[order] * scale
    return (_f32(w_ih), _f32(w_hh), _f32(b[:, None]), _f32(_np(head.weight)),
            _f32(_np(head.bias)[:, None]))


class ObstacleTracker:
    """Per-obstacle position histories fed at the decision rate; predictions at 0.1 s.

    Parameters
    ----------
    predictor : Predictor
        Constant-velocity or LSTM predictor.
    history_len : int, optional
        Number of 0.1 s samples handed to the predictor (default: the
        predictor's own ``history_len``, at least 2).
    dt_s : float
        Prediction sample period, s.
    max_speed_mps : float
        A jump between two updates faster than this is a teleport (a
        conveyor part leaving an open belt and a new one arriving at its
        start): that obstacle's history restarts at the new position.

    Notes
    -----
    Before a full history has been seen (episode start, or after a
    teleport) the history is extended backwards with the first observed
    position, i.e. the obstacle is treated as having been at rest — the same
    start-up padding that :meth:`LSTMPredictor.predict` uses and that the
    LSTM is trained with.
    """

    def __init__(
        self,
        predictor: Predictor,
        history_len: int | None = None,
        dt_s: float = PREDICTION_DT_S,
        max_speed_mps: float = 3.0,
    ) -> None:
        self.predictor = predictor
        self.history_len = max(2, history_len or predictor.history_len)
        self.dt_s = dt_s
        self.max_speed_mps = max_speed_mps
        self._keep_s = (self.history_len - 1) * dt_s + 1e-9
        # grid offsets of the history, oldest first (the same product every call)
        self._offsets = self.dt_s * np.arange(self.history_len - 1, -1, -1)
        self.reset()

    def reset(self) -> None:
        """Forget all histories (call at every episode start)."""
        self._times: list[float] = []
        self._buf = np.empty((0, 0, 3))  # (capacity, N, 3); rows _start … _start+len(_times)
        self._start = 0
        self._n: int | None = None

    @property
    def _positions(self) -> np.ndarray:
        """The kept samples, (T, N, 3), oldest first (a view of the buffer)."""
        return self._buf[self._start: self._start + len(self._times)]

    def update(self, time_s: float, positions_m: np.ndarray) -> None:
        """Record the obstacles' positions (N, 3) at ``time_s`` (strictly increasing).

        Raises
        ------
        PredictorError
            On a changed obstacle count, a non-increasing time or bad values.
        """
        p = np.asarray(positions_m, dtype=np.float64).reshape(-1, 3)
        if not np.isfinite(p).all():
            raise PredictorError("ObstacleTracker.update: non-finite position")
        if self._n is not None and p.shape[0] != self._n:
            raise PredictorError(
                f"ObstacleTracker.update: {p.shape[0]} obstacles, expected {self._n}; call reset()"
            )
        if self._times and time_s <= self._times[-1]:
            raise PredictorError(
                f"ObstacleTracker.update: time {time_s} not after {self._times[-1]}"
            )
        past = self._positions
        if self._times:
            step = p - past[-1]
            # np.linalg.norm(step, axis=1)'s own reduction, without its wrapper
            speed = np.sqrt(np.add.reduce(step * step, axis=1)) / (time_s - self._times[-1])
            jumped = speed > self.max_speed_mps
            if jumped.any():
                past[:, jumped] = p[jumped]
        self._n = p.shape[0]
        self._times.append(float(time_s))
        # keep one sample older than the window so interpolation spans it
        drop = 0
        while len(self._times) - drop > 2 and self._times[drop + 1] <= time_s - self._keep_s:
            drop += 1
        del self._times[:drop]
        self._start += drop
        end = self._start + len(self._times)
        if end > len(self._buf):  # full: move the kept rows to the front of a larger buffer
            kept = self._buf[self._start: end - 1]
            buf = np.empty((max(64, 2 * len(self._times)), self._n, 3))
            if len(kept):
                buf[: len(kept)] = kept
            self._buf = buf
            self._start, end = 0, len(self._times)
        self._buf[end - 1] = p

    def history(self) -> np.ndarray:
        """(N, history_len, 3) positions on the 0.1 s grid ending at the latest update."""
        if not self._times:
            raise PredictorError("ObstacleTracker: no positions recorded yet")
        pos = self._positions  # (T, N, 3)
        if len(self._times) == 1:
            return np.repeat(pos[:1], self.history_len, axis=0).transpose(1, 0, 2)
        t = np.array(self._times)
        grid = t[-1] - self._offsets
        # np.interp clamps outside [t0, t_end]: the start-up padding. np.minimum/np.maximum
        # are np.clip's values (finite inputs) without its wrapper: this runs every decision
        idx = np.minimum(np.maximum(np.searchsorted(t, grid, side="right") - 1, 0), len(t) - 2)
        t0 = t[idx]
        w = np.minimum(np.maximum((grid - t0) / (t[idx + 1] - t0), 0.0), 1.0)[:, None, None]
        return (pos[idx] * (1.0 - w) + pos[idx + 1] * w).transpose(1, 0, 2)

    def predict(self) -> np.ndarray:
        """(N, 5, 3) predicted positions at +0.1 … +0.5 s after the latest update."""
        if self._n == 0:
            return np.zeros((0, HORIZON_STEPS, 3))
        return self._predict(self.history())

    def predicted_displacement(self) -> np.ndarray:
        """(N, 3) predicted displacement at the 0.5 s horizon (the observation's pred_rel shift)."""
        if self._n == 0:
            return np.zeros((0, 3))
        h = self.history()
        return self._predict(h)[:, -1] - h[:, -1]

    def _predict(self, history: np.ndarray) -> np.ndarray:
        """The predictor on a history of this tracker (finite float64: not checked again)."""
        if isinstance(self.predictor, LSTMPredictor):
            return self.predictor._forward_np(history, checked=True)[1]
        return self.predictor.predict(history)
