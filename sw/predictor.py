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
  head rather than rolling eq. 6 forward five times: one torch call, no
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


class LSTMPredictor:
    """LSTM obstacle predictor (inference, batched over all obstacles).

    Parameters
    ----------
    net : LSTMNet
        A trained network (it is put in eval mode).

    Notes
    -----
    One :meth:`predict` call is one batched torch forward in
    ``torch.inference_mode``; it does not change torch's thread count, so a
    caller that wants single-threaded inference calls
    ``torch.set_num_threads(1)`` once.
    """

    def __init__(self, net: LSTMNet) -> None:
        self.net = net.eval()
        self.config = net.config
        self.history_len = net.config.history_len

    @classmethod
    def load(cls, path: str | Path | None = None) -> LSTMPredictor:
        """Load a model file written by ``armreflex.training.lstm``.

        Parameters
        ----------
        path : path-like, optional
            Default: ``lstm.pt`` in :func:`~armreflex.common.files.models_dir`.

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
        return cls(net)

    def _forward_np(self, history: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`LSTMNet.forward` with the cheap element-wise parts in numpy.

        Small-tensor torch ops cost microseconds each; this path runs the
        features and the decoding in numpy and only the LSTM and the head in
        torch (tests check it against ``LSTMNet.forward``).
        """
        cfg = self.config
        h = _pad_front(_check_history(history, 2), self.history_len)
        origin = h[:, -1:, :]
        h = h - origin  # frame at the last position: float32 then loses nothing
        vel = np.diff(h, axis=1) / cfg.dt_s
        acc = np.zeros_like(vel)
        acc[:, 1:] = np.diff(vel, axis=1) / cfg.dt_s
        x = np.concatenate(
            (vel / cfg.vel_scale_mps, acc / cfg.acc_scale_mps2, h[:, 1:] / cfg.pos_scale_m),
            axis=2,
        ).astype(np.float32)
        with torch.inference_mode():
            _, (h_n, _) = self.net.lstm(torch.from_numpy(x))
            dv = self.net.head(h_n[-1]).numpy().astype(np.float64)
        v_hat = vel[:, -1:, :] + dv.reshape(-1, cfg.horizon_steps, 3) * cfg.vel_scale_mps
        p_hat = origin + cfg.dt_s * np.cumsum(v_hat, axis=1)
        return v_hat, p_hat

    def predict(self, history: np.ndarray) -> np.ndarray:
        """See :class:`Predictor`; shorter histories are front-padded with their first sample."""
        return self._forward_np(history)[1]

    def predict_with_velocity(self, history: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Like :meth:`predict`, also returning the predicted velocities (N, 5, 3), m/s."""
        return self._forward_np(history)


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
        self.reset()

    def reset(self) -> None:
        """Forget all histories (call at every episode start)."""
        self._times: list[float] = []
        self._positions: list[np.ndarray] = []
        self._n: int | None = None

    def update(self, time_s: float, positions_m: np.ndarray) -> None:
        """Record the obstacles' positions (N, 3) at ``time_s`` (strictly increasing).

        Raises
        ------
        PredictorError
            On a changed obstacle count, a non-increasing time or bad values.
        """
        p = np.asarray(positions_m, dtype=np.float64).reshape(-1, 3)
        if not np.all(np.isfinite(p)):
            raise PredictorError("ObstacleTracker.update: non-finite position")
        if self._n is not None and p.shape[0] != self._n:
            raise PredictorError(
                f"ObstacleTracker.update: {p.shape[0]} obstacles, expected {self._n}; call reset()"
            )
        if self._times and time_s <= self._times[-1]:
            raise PredictorError(
                f"ObstacleTracker.update: time {time_s} not after {self._times[-1]}"
            )
        if self._times:
            speed = np.linalg.norm(p - self._positions[-1], axis=1) / (time_s - self._times[-1])
            for i in np.flatnonzero(speed > self.max_speed_mps):
                for past in self._positions:
                    past[i] = p[i]
        self._n = p.shape[0]
        self._times.append(float(time_s))
        self._positions.append(p.copy())
        # keep one sample older than the window so interpolation spans it
        while len(self._times) > 2 and self._times[1] <= time_s - self._keep_s:
            self._times.pop(0)
            self._positions.pop(0)

    def history(self) -> np.ndarray:
        """(N, history_len, 3) positions on the 0.1 s grid ending at the latest update."""
        if not self._times:
            raise PredictorError("ObstacleTracker: no positions recorded yet")
        t = np.asarray(self._times)
        pos = np.stack(self._positions, axis=1)  # (N, T, 3)
        grid = t[-1] - self.dt_s * np.arange(self.history_len - 1, -1, -1)
        if len(t) == 1:
            return np.repeat(pos[:, :1], self.history_len, axis=1)
        # np.interp clamps outside [t0, t_end]: the start-up padding
        idx = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, len(t) - 2)
        w = np.clip((grid - t[idx]) / (t[idx + 1] - t[idx]), 0.0, 1.0)[None, :, None]
        return pos[:, idx] * (1.0 - w) + pos[:, idx + 1] * w

    def predict(self) -> np.ndarray:
        """(N, 5, 3) predicted positions at +0.1 … +0.5 s after the latest update."""
        if self._n == 0:
            return np.zeros((0, HORIZON_STEPS, 3))
        return self.predictor.predict(self.history())

    def predicted_displacement(self) -> np.ndarray:
        """(N, 3) predicted displacement at the 0.5 s horizon (the observation's pred_rel shift)."""
        if self._n == 0:
            return np.zeros((0, 3))
        h = self.history()
        return self.predictor.predict(h)[:, -1] - h[:, -1]
