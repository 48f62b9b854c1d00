"""Training and evaluation of the LSTM obstacle predictor (``armreflex.sw.predictor``).

Data. Trajectories of the motion models in ``[data] kinds``, sampled every
0.1 s: the untargeted ones from ``armreflex.sim.motion.sample_trajectories``
(``linear_bounce``, ``turning``, ``stop_and_go``, ``conveyor``; the shipped
``lstm.toml``), the targeted ``reach`` and ``dwell`` aimed at a synthetic end
effector (``armreflex.training.trajectories``; ``lstm_targeted.toml``). A
training example is a window of H + 5 consecutive positions drawn uniformly
from all trajectories: H of history, 5 of future. Two
augmentations: a random rotation about the vertical axis (the motion models
are isotropic in the horizontal plane, the workspace is not), and, with
probability ``startup_pad_prob``, the start-up padding of
:class:`~armreflex.sw.predictor.ObstacleTracker` (the first samples replaced
by a repeated one, as if the obstacle had just been seen).

Loss: the paper's eq. 7 over the five horizon steps. The paper calls it a
"mean square error" but prints ``L = ‖p̂_{t+1} − p^gt_{t+1}‖₂``, the
Euclidean norm. ``[train] loss`` selects:

* ``"l2"`` (shipped): eq. 7 as printed, ``mean_k ‖p̂_{t+k} − p_{t+k}‖`` (m);
* ``"mse"``: its square, ``mean_k ‖p̂_{t+k} − p_{t+k}‖²`` (m²).

We ship ``"l2"`` because the reported metrics (ADE, FDE) are means of the
norm. Bounces off the box and random stops are unpredictable from the
history; the minimiser of the squared loss is the conditional *mean*, which
hedges towards them on every ordinary window, while the norm's minimiser
(the geometric median) does not. Measured at 3000 steps: the MSE-trained
model lost to constant velocity on straight lines (FDE ratio 1.05), the
L2-trained one beat it (0.89) and did better on every other motion model.

Seeds. The training trajectories of kind ``k`` (index in ``ALL_KINDS``)
use ``seed * 16 + k``. The held-out set uses fixed seeds
``EVAL_SEED_BASE + k`` (2·10⁹ + k), disjoint from every training seed with
``0 ≤ seed < 10⁸``, so the report compares every run on the same data.

Metrics, per motion model, over the held-out windows (stride
``eval_stride`` samples):

* ADE — average displacement error, m: mean over windows and the 5 steps of
  ``‖p̂_{t+k} − p_{t+k}‖``;
* FDE — final displacement error at +0.5 s, m;
* relative error, % (our definition of the paper's "trajectory error of
  4.2 %"): ``100 · Σ FDE / Σ L``, where L is the ground-truth path length
  over the 0.5 s horizon (sum of the five step lengths). A ratio of sums,
  so stopped windows (L ≈ 0) do not blow it up.

Checkpoints are written atomically every ``checkpoint_every`` steps
(model, optimiser and RNG states, step, wall time) to
``<checkpoint_dir>/lstm_seed<seed>.ckpt``; ``resume=True`` continues from
it bit-for-bit. The final model goes to ``out_path`` as
``{"config", "state_dict"}`` (``torch.load(weights_only=True)``), its
manifest beside it.

Command line (the ``armreflex train lstm`` CLI wraps :func:`train_lstm`)::

    python -m armreflex.training.lstm --config training/configs/lstm.toml \\
        --seed 0 --out models/lstm.pt --report-dir reports [--resume]
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
import tomllib
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from armreflex.common.files import write_atomic, write_json
from armreflex.sim.motion import ALL_KINDS, MOTION_KINDS, TARGETED_KINDS, sample_trajectories
from armreflex.sim.scene import load_scene
from armreflex.sw.predictor import (
    HORIZON_STEPS,
    PREDICTION_DT_S,
    ConstantVelocityPredictor,
    LSTMConfig,
    LSTMNet,
    LSTMPredictor,
    Predictor,
)
from armreflex.training.trajectories import scene_trajectories, targeted_trajectories
from tqdm import tqdm

log = logging.getLogger(__name__)

EVAL_SEED_BASE = 2_000_000_000
MAX_SEED = 10**8
TIMING_CALLS = 2000
DEFAULT_CONFIG = Path(__file__).resolve().parent / "configs" / "lstm.toml"


class LSTMTrainError(ValueError):
    """Bad LSTM training config, seed or checkpoint."""


@dataclass(frozen=True)
class DataConfig:
    """Trajectory data for training and the held-out evaluation."""

    kinds: tuple[str, ...] = MOTION_KINDS
    n_train_per_kind: int = 300
    train_duration_s: float = 30.0
    n_eval_per_kind: int = 100
    eval_duration_s: float = 20.0
    eval_stride: int = 5
    speed_mps: tuple[float, float] = (0.1, 0.5)
    arm_speed_mps: tuple[float, float] = (0.05, 0.2)


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation settings."""

    steps: int = 40000
    batch_size: int = 256
    lr: float = 3e-3
    lr_min: float = 1e-4
    grad_clip: float = 1.0
    startup_pad_prob: float = 0.1
    yaw_augment: bool = True
    checkpoint_every: int = 2000
    log_every: int = 1000
    checkpoint_dir: str = "out/checkpoints"
    threads: int = 1
    loss: str = "l2"


@dataclass(frozen=True)
class LSTMTrainConfig:
    """The whole ``lstm.toml``: ``[model]``, ``[data]``, ``[train]`` tables."""

    model: LSTMConfig = field(default_factory=LSTMConfig)
    data: DataConfig = field(default_factory=DataConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict."""
        d = asdict(self)
        d["data"]["kinds"] = list(d["data"]["kinds"])
        d["data"]["speed_mps"] = list(d["data"]["speed_mps"])
        return d


def _table(cls: type, values: dict[str, Any], where: str) -> Any:
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise LSTMTrainError(f"{where}: unknown key(s) {unknown}; known: {sorted(known)}")
    out = {}
    for key, value in values.items():
        default = getattr(cls(), key)
        if isinstance(default, tuple):
            value = tuple(value)
        elif isinstance(default, bool):
            if not isinstance(value, bool):
                raise LSTMTrainError(f"{where}.{key}={value!r}: expected true/false")
        elif isinstance(default, (int, float)) and not isinstance(value, (int, float)):
            raise LSTMTrainError(f"{where}.{key}={value!r}: expected a number")
        elif isinstance(default, int) and not isinstance(default, bool):
            if float(value) != int(value):
                raise LSTMTrainError(f"{where}.{key}={value!r}: expected an integer")
            value = int(value)
        out[key] = value
    try:
        return cls(**out)
    except ValueError as exc:
        raise LSTMTrainError(f"{where}: {exc}") from exc


def load_config(path: str | Path | None = None) -> LSTMTrainConfig:
    """Read an LSTM training config (TOML).

    Raises
    ------
    LSTMTrainError
        On a missing file, bad TOML, an unknown key or a bad value; the
        message names the file and the field.
    """
    path = Path(path) if path is not None else DEFAULT_CONFIG
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise LSTMTrainError(f"{path}: config file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise LSTMTrainError(f"{path}: invalid TOML ({exc})") from None
    unknown = sorted(set(raw) - {"model", "data", "train"})
    if unknown:
        raise LSTMTrainError(f"{path}: unknown table(s) {unknown}; known: model, data, train")
    cfg = LSTMTrainConfig(
        model=_table(LSTMConfig, raw.get("model", {}), f"{path} [model]"),
        data=_table(DataConfig, raw.get("data", {}), f"{path} [data]"),
        train=_table(TrainConfig, raw.get("train", {}), f"{path} [train]"),
    )
    bad = [k for k in cfg.data.kinds if k not in ALL_KINDS]
    if bad:
        raise LSTMTrainError(f"{path} [data].kinds: unknown {bad}; known {list(ALL_KINDS)}")
    if cfg.data.arm_speed_mps[0] < 0 or cfg.data.arm_speed_mps[1] < cfg.data.arm_speed_mps[0]:
        raise LSTMTrainError(f"{path} [data].arm_speed_mps={list(cfg.data.arm_speed_mps)}: "
                             "expected 0 <= low <= high")
    t = cfg.train
    if t.steps < 0 or t.batch_size < 1 or t.checkpoint_every < 1 or t.threads < 1:
        raise LSTMTrainError(f"{path} [train]: steps>=0, batch_size, checkpoint_every, threads>=1")
    if t.loss not in ("mse", "l2"):
        raise LSTMTrainError(f"{path} [train].loss={t.loss!r}: expected 'mse' or 'l2'")
    if not 0.0 <= t.startup_pad_prob <= 1.0:
        raise LSTMTrainError(f"{path} [train].startup_pad_prob={t.startup_pad_prob}: not in [0, 1]")
    if abs(cfg.model.dt_s - PREDICTION_DT_S) > 1e-12 or cfg.model.horizon_steps != HORIZON_STEPS:
        raise LSTMTrainError(f"{path} [model]: dt_s must be 0.1 and horizon_steps 5 (the contract)")
    return cfg


# -- data ---------------------------------------------------------------------
def _kind_index(kind: str) -> int:
    return ALL_KINDS.index(kind)


def _trajectories(kind: str, n: int, duration_s: float, seed: int, d: DataConfig) -> np.ndarray:
    """Trajectories of any motion model in ``d.kinds`` (targeted ones via a synthetic arm)."""
    if kind in TARGETED_KINDS:
        return targeted_trajectories(kind, n, duration_s, PREDICTION_DT_S, seed,
                                     speed_mps=d.speed_mps, arm_speed_mps=d.arm_speed_mps)
    return sample_trajectories(kind, n, duration_s, PREDICTION_DT_S, seed,
                               speed_mps=d.speed_mps)


def training_trajectories(cfg: LSTMTrainConfig, seed: int) -> np.ndarray:
    """(n_kinds · n_train_per_kind, T, 3) training trajectories for ``seed``."""
    d = cfg.data
    return np.concatenate([
        _trajectories(k, d.n_train_per_kind, d.train_duration_s, seed * 16 + _kind_index(k), d)
        for k in d.kinds
    ])


def heldout_windows(
    kind: str, n: int, duration_s: float, stride: int, history_len: int,
    speed_mps: tuple[float, float] = (0.1, 0.5), data: DataConfig | None = None,
) -> np.ndarray:
    """Held-out evaluation windows (W, H + 5, 3) of one motion model (fixed seeds).

    ``data`` (optional) supplies the synthetic arm's speed range for the
    targeted kinds; ``speed_mps`` always sets the obstacle speeds.
    """
    d = replace(data or DataConfig(), speed_mps=tuple(speed_mps))
    traj = _trajectories(kind, n, duration_s, EVAL_SEED_BASE + _kind_index(kind), d)
    return make_windows(traj, history_len + HORIZON_STEPS, stride)


def make_windows(traj: np.ndarray, length: int, stride: int) -> np.ndarray:
    """All windows of ``length`` samples every ``stride`` samples, (W, length, 3)."""
    T = traj.shape[1]
    starts = np.arange(0, T - length + 1, stride)
    idx = starts[:, None] + np.arange(length)[None, :]
    return traj[:, idx].reshape(-1, length, 3)


def _batch(traj: np.ndarray, cfg: LSTMTrainConfig, rng: np.random.Generator) -> np.ndarray:
    H, K, B = cfg.model.history_len, HORIZON_STEPS, cfg.train.batch_size
    n, T, _ = traj.shape
    ti = rng.integers(0, n, B)
    si = rng.integers(0, T - H - K + 1, B)
    w = traj[ti[:, None], si[:, None] + np.arange(H + K)[None, :]]
    w = w - w[:, H - 1 : H]  # translation invariance: origin at "now"
    if cfg.train.yaw_augment:
        a = rng.uniform(-math.pi, math.pi, B)
        c, s = np.cos(a), np.sin(a)
        x, y = w[..., 0].copy(), w[..., 1].copy()
        w[..., 0] = c[:, None] * x - s[:, None] * y
        w[..., 1] = s[:, None] * x + c[:, None] * y
    pad = rng.random(B) < cfg.train.startup_pad_prob
    if pad.any():
        m = rng.integers(1, H - 1, B)  # samples 0..m-1 replaced by sample m
        for b in np.flatnonzero(pad):
            w[b, : m[b]] = w[b, m[b]]
    return w


# -- metrics ------------------------------------------------------------------
def displacement_metrics(
    pred: np.ndarray, future: np.ndarray, last: np.ndarray
) -> dict[str, float]:
    """ADE, FDE (m) and relative error (%) of predictions (see the module docstring).

    Parameters
    ----------
    pred, future : ndarray, shape (W, 5, 3)
        Predicted and true future positions, m.
    last : ndarray, shape (W, 3)
        Last observed positions, m.
    """
    err = np.linalg.norm(pred - future, axis=2)
    steps = np.diff(np.concatenate((last[:, None], future), axis=1), axis=1)
    travelled = np.linalg.norm(steps, axis=2).sum(axis=1)
    return {
        "ade_m": float(err.mean()),
        "fde_m": float(err[:, -1].mean()),
        "rel_error_pct": float(100.0 * err[:, -1].sum() / max(travelled.sum(), 1e-12)),
        "n_windows": len(pred),
    }


def evaluate_predictor(predictor: Predictor, windows: np.ndarray, history_len: int) -> dict:
    """Metrics of one predictor on windows (W, H + 5, 3) whose first ``history_len`` are history."""
    hist = windows[:, :history_len]
    future = windows[:, history_len : history_len + HORIZON_STEPS]
    return displacement_metrics(predictor.predict(hist), future, hist[:, -1])


def straight_mask(windows: np.ndarray, history_len: int, tol_m: float = 1e-6) -> np.ndarray:
    """Windows moving in a straight line at constant velocity from the last observed step on.

    True where the last history step and the five future steps are the same
    vector (within ``tol_m``) and not zero: the windows on which constant
    velocity is exact (no bounce, stop or turn in the horizon).
    """
    steps = np.diff(windows[:, history_len - 2 : history_len + HORIZON_STEPS], axis=1)
    same = np.abs(steps - steps[:, :1]).max(axis=(1, 2)) < tol_m
    return same & (np.linalg.norm(steps[:, 0], axis=1) > 1e-4)


def evaluate_heldout(lstm: LSTMPredictor, data: DataConfig) -> dict[str, dict[str, Any]]:
    """``{kind: {"lstm": metrics, "cv": metrics, "straight": {...}}}`` on the held-out set.

    ``straight`` (present when there are such windows) repeats both metrics
    on the :func:`straight_mask` subset.
    """
    cv = ConstantVelocityPredictor()
    H = lstm.history_len
    out: dict[str, dict[str, Any]] = {}
    for kind in data.kinds:
        w = heldout_windows(kind, data.n_eval_per_kind, data.eval_duration_s, data.eval_stride,
                            H, data.speed_mps, data)
        out[kind] = {"lstm": evaluate_predictor(lstm, w, H), "cv": evaluate_predictor(cv, w, H)}
        m = straight_mask(w, H)
        if m.any():
            out[kind]["straight"] = {
                "fraction": float(m.mean()),
                "lstm": evaluate_predictor(lstm, w[m], H),
                "cv": evaluate_predictor(cv, w[m], H),
            }
    return out


SCENE_EVAL_SEED = 3_000_000_000
"""First task seed of :func:`evaluate_scenes` (disjoint from training's and the bench's)."""

SCORED_SCENES = ("dynamic", "dynamic-fast", "goal-blocked", "cluttered", "warehouse")
"""The scenes whose own obstacle motions :func:`evaluate_scenes` scores by default."""


def evaluate_scenes(
    predictor: Predictor,
    scenes: tuple[str, ...] = SCORED_SCENES,
    n_episodes: int = 40,
    duration_s: float = 20.0,
    stride: int = 3,
) -> dict[str, dict[str, Any]]:
    """``{scene: {"lstm": metrics, "cv": metrics}}`` on each scene's own obstacle motions.

    The motions of ``n_episodes`` sampled tasks per scene (task seeds from
    :data:`SCENE_EVAL_SEED`), aimed at a synthetic arm going from start to
    goal (:func:`armreflex.training.trajectories.scene_trajectories`): the
    motions the bench's planners meet, the targeted ``reach`` and ``dwell``
    included, without the physics or the sensor.
    """
    H = getattr(predictor, "history_len", 20)
    cv = ConstantVelocityPredictor()
    out: dict[str, dict[str, Any]] = {}
    for name in scenes:
        traj = scene_trajectories(load_scene(name), n_episodes, duration_s, PREDICTION_DT_S,
                                  SCENE_EVAL_SEED)
        w = make_windows(traj, H + HORIZON_STEPS, stride)
        out[name] = {"lstm": evaluate_predictor(predictor, w, H),
                     "cv": evaluate_predictor(cv, w, H)}
    return out


def evaluate_and_time(predictor: LSTMPredictor, cfg: LSTMTrainConfig) -> dict[str, Any]:
    """The manifest's ``evaluation`` and ``inference_ms_5_obstacles`` entries."""
    torch.set_num_threads(cfg.train.threads)
    return {
        "evaluation": evaluate_heldout(predictor, cfg.data),
        "inference_ms_5_obstacles": {
            "lstm": inference_timing(predictor),
            "cv": inference_timing(ConstantVelocityPredictor()),
            "calls": TIMING_CALLS,
            "threads": torch.get_num_threads(),
        },
    }


# -- files --------------------------------------------------------------------
def checkpoint_path(cfg: LSTMTrainConfig, seed: int) -> Path:
    """Where the periodic checkpoint of a run lives."""
    return Path(cfg.train.checkpoint_dir) / f"lstm_seed{seed}.ckpt"


def position_loss(p_hat: torch.Tensor, p_true: torch.Tensor, kind: str) -> torch.Tensor:
    """Eq. 7 over the horizon: ``"mse"`` mean ‖·‖² (m²) or ``"l2"`` mean ‖·‖ (m)."""
    sq = ((p_hat - p_true) ** 2).sum(dim=2)
    if kind == "mse":
        return sq.mean()
    return torch.sqrt(sq + 1e-10).mean()


def _lr(cfg: TrainConfig, step: int) -> float:
    if cfg.steps <= 1:
        return cfg.lr
    f = step / (cfg.steps - 1)
    return cfg.lr_min + 0.5 * (cfg.lr - cfg.lr_min) * (1.0 + math.cos(math.pi * f))


# -- training -----------------------------------------------------------------
def train_lstm(
    config_path: str | Path | None,
    seed: int,
    out_path: str | Path,
    resume: bool = False,
    progress: bool = False,
    *,
    manifest_path: str | Path | None = None,
    report_dir: str | Path | None = None,
    max_steps_this_run: int | None = None,
) -> dict[str, Any]:
    """Train the LSTM predictor, evaluate it on held-out data, save model and manifest.

    Parameters
    ----------
    config_path : path or None
        TOML config (None: ``training/configs/lstm.toml``).
    seed : int
        Training seed, ``0 ≤ seed < 10⁸`` (data, initialisation, batches).
    out_path : path
        Model file to write (``{"config", "state_dict"}``).
    resume : bool
        Continue from this seed's checkpoint; :class:`LSTMTrainError` when
        there is none (no silent fresh start).
    progress : bool
        Show a tqdm progress bar.
    manifest_path : path, optional
        Manifest JSON (default: ``<out stem>_manifest.json`` beside the model).
    report_dir : path, optional
        If given, also write ``prediction.json`` and ``prediction.md`` there.
    max_steps_this_run : int, optional
        Stop after this many optimiser steps in this call (time slicing, and
        the tests' stand-in for an interruption): the checkpoint is written
        and ``{"complete": False, "step": ...}`` is returned; a later call
        with ``resume=True`` continues.

    Returns
    -------
    dict
        The manifest (``"complete": True``): config, seed, steps, wall time,
        final loss and the held-out evaluation per motion model.
    """
    if not 0 <= int(seed) < MAX_SEED:
        raise LSTMTrainError(f"lstm seed={seed}: must be in [0, {MAX_SEED})")
    cfg = load_config(config_path)
    out_path = Path(out_path)
    manifest_path = (Path(manifest_path) if manifest_path is not None
                     else out_path.with_name(f"{out_path.stem}_manifest.json"))
    torch.set_num_threads(cfg.train.threads)
    run = _TrainRun.fresh(cfg, seed)
    if resume and run.ckpt.is_file():
        run.resume()
    elif resume:  # no silent fresh start: the caller asked to continue something
        raise LSTMTrainError(f"--resume: no checkpoint at {run.ckpt}; run without --resume "
                             "to start fresh")

    t_data = time.perf_counter()
    traj = training_trajectories(cfg, seed)
    log.info("training data %s in %.1f s", traj.shape, time.perf_counter() - t_data)
    run.t0, run.c0 = time.perf_counter(), time.process_time()
    run.fit(traj, progress, max_steps_this_run)
    wall_s, cpu_s = run.wall_s(), run.cpu_s()
    run.save_checkpoint()
    if run.step < cfg.train.steps:
        log.info("stopped at step %d of %d; checkpoint %s", run.step, cfg.train.steps, run.ckpt)
        return {"complete": False, "step": run.step, "checkpoint": str(run.ckpt)}
    return _finish(run, out_path, manifest_path, report_dir, wall_s, cpu_s)


@dataclass
class _TrainRun:
    """One LSTM training run's state: model, optimiser, RNGs, progress and clocks.

    ``wall_before`` / ``cpu_before`` are the times of the runs resumed from;
    ``t0`` / ``c0`` the clocks at this call's first optimiser step.
    """

    cfg: LSTMTrainConfig
    seed: int
    ckpt: Path
    net: LSTMNet
    opt: torch.optim.Optimizer
    rng: np.random.Generator
    step: int = 0
    wall_before: float = 0.0
    cpu_before: float = 0.0
    losses: list[list[float]] = field(default_factory=list)
    t0: float = 0.0
    c0: float = 0.0

    @classmethod
    def fresh(cls, cfg: LSTMTrainConfig, seed: int) -> _TrainRun:
        """A new run: the network initialised from ``seed``, Adam, the batch RNG."""
        torch.manual_seed(seed)
        net = LSTMNet(cfg.model)
        opt = torch.optim.Adam(net.parameters(), lr=cfg.train.lr)
        return cls(cfg, seed, checkpoint_path(cfg, seed), net, opt, np.random.default_rng(seed))

    def resume(self) -> None:
        """Continue from :attr:`ckpt` (model, optimiser, RNGs, step, times, losses).

        Raises
        ------
        LSTMTrainError
            An unreadable or incomplete checkpoint, or one of another config or seed.
        """
        ckpt = self.ckpt
        try:
            state = torch.load(ckpt, map_location="cpu", weights_only=True)
        except Exception as exc:  # torch raises several types for a bad file
            kind = exc.__class__.__name__
            raise LSTMTrainError(f"{ckpt}: unreadable checkpoint ({kind})") from exc
        same = isinstance(state, dict) and state.get("config") == self.cfg.as_dict()
        if not same or state.get("seed") != self.seed:
            raise LSTMTrainError(f"{ckpt}: checkpoint was made with another config or seed")
        try:
            self.net.load_state_dict(state["model"])
            self.opt.load_state_dict(state["optimizer"])
            self.rng.bit_generator.state = state["numpy_rng"]
            torch.set_rng_state(state["torch_rng"])
            self.step, self.wall_before = state["step"], state["wall_s"]
            self.losses = list(state["losses"])
            self.cpu_before = state["cpu_s"]
        except (KeyError, RuntimeError, ValueError, TypeError) as exc:
            raise LSTMTrainError(f"{ckpt}: incomplete or corrupt checkpoint ({exc})") from exc
        log.info("resumed %s at step %d", ckpt, self.step)

    def wall_s(self) -> float:
        """Wall time of the run so far, resumed runs included, s."""
        return self.wall_before + time.perf_counter() - self.t0

    def cpu_s(self) -> float:
        """CPU time of the run so far, resumed runs included, s."""
        return self.cpu_before + time.process_time() - self.c0

    def save_checkpoint(self) -> None:
        """Write the checkpoint atomically (everything :meth:`resume` reads)."""
        write_atomic(self.ckpt, lambda tmp: torch.save({
            "config": self.cfg.as_dict(), "seed": self.seed, "step": self.step,
            "wall_s": self.wall_s(), "cpu_s": self.cpu_s(),
            "model": self.net.state_dict(), "optimizer": self.opt.state_dict(),
            "numpy_rng": self.rng.bit_generator.state, "torch_rng": torch.get_rng_state(),
            "losses": self.losses,
        }, tmp))

    def optimiser_step(self, traj: np.ndarray) -> torch.Tensor:
        """One step on a fresh batch of ``traj`` at the scheduled learning rate; its loss."""
        H = self.cfg.model.history_len
        for g in self.opt.param_groups:
            g["lr"] = _lr(self.cfg.train, self.step)
        w = torch.from_numpy(_batch(traj, self.cfg, self.rng).astype(np.float32))
        _, p_hat = self.net(w[:, :H])
        loss = position_loss(p_hat, w[:, H:], self.cfg.train.loss)
        self.opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.net.parameters(), self.cfg.train.grad_clip)
        self.opt.step()
        return loss

    def fit(self, traj: np.ndarray, progress: bool, max_steps_this_run: int | None) -> None:
        """Optimise up to ``[train] steps`` (at most ``max_steps_this_run`` in this call).

        The loss curve gets the mean loss every ``log_every`` steps and at the
        last step; a checkpoint is written every ``checkpoint_every`` steps.
        """
        t = self.cfg.train
        bar = None
        if progress:
            bar = tqdm(total=t.steps, initial=self.step, desc="lstm", unit="step")
        self.net.train()
        running = []
        start_step = self.step
        budget = t.steps if max_steps_this_run is None else max_steps_this_run
        while self.step < t.steps and self.step - start_step < budget:
            loss = self.optimiser_step(traj)
            self.step += 1
            running.append(loss.item())
            if self.step % t.log_every == 0 or self.step == t.steps:
                self.losses.append([self.step, float(np.mean(running))])
                log.info("step %d loss (%s) %.3e", self.step, t.loss, self.losses[-1][1])
                running = []
            if self.step % t.checkpoint_every == 0:
                self.save_checkpoint()
            if bar is not None:
                bar.update(1)
                if self.step % 50 == 0:
                    bar.set_postfix(loss=f"{loss.item():.2e}")
        if bar is not None:
            bar.close()


def _finish(run: _TrainRun, out_path: Path, manifest_path: Path, report_dir: str | Path | None,
            wall_s: float, cpu_s: float) -> dict[str, Any]:
    """Save the trained model, evaluate and time it, write its manifest (and the report).

    Parameters
    ----------
    run : _TrainRun
        The completed run.
    out_path, manifest_path : Path
        The model file and its manifest.
    report_dir : path or None
        Where :func:`write_prediction_report` writes, if given.
    wall_s, cpu_s : float
        The run's training wall and CPU time, s.

    Returns
    -------
    dict
        The manifest.
    """
    cfg, net, losses = run.cfg, run.net, run.losses
    net.eval()
    final = {"config": asdict(cfg.model), "state_dict": net.state_dict()}
    write_atomic(out_path, lambda tmp: torch.save(final, tmp))
    predictor = LSTMPredictor.load(out_path)
    t_eval = time.perf_counter()
    results = evaluate_and_time(predictor, cfg)
    manifest = {
        "complete": True,
        "model": "lstm_predictor",
        "file": out_path.name,
        "file_bytes": out_path.stat().st_size,
        "n_parameters": int(sum(p.numel() for p in net.parameters())),
        "config": cfg.as_dict(),
        "seed": int(run.seed),
        "steps": int(run.step),
        "wall_time_s": round(wall_s, 1),
        "cpu_time_s": round(cpu_s, 1),
        "threads": cfg.train.threads,
        "loss": cfg.train.loss,
        "final_loss": losses[-1][1] if losses else None,
        "loss_curve": losses,
        "eval_seeds": {k: EVAL_SEED_BASE + _kind_index(k) for k in cfg.data.kinds},
        **results,
    }
    log.info("held-out evaluation and timing in %.1f s", time.perf_counter() - t_eval)
    write_json(manifest_path, manifest)
    if report_dir is not None:
        write_prediction_report(manifest, Path(report_dir))
    return manifest


def reevaluate(
    config_path: str | Path | None,
    model_path: str | Path,
    manifest_path: str | Path | None = None,
    report_dir: str | Path | None = None,
) -> dict[str, Any]:
    """Re-run the held-out evaluation and timing of a trained model; update its manifest.

    The manifest's config must equal ``config_path``'s (same data, same
    seeds), so the figures stay comparable.

    Raises
    ------
    LSTMTrainError
        If the manifest is missing or was made with another config.
    """
    cfg = load_config(config_path)
    model_path = Path(model_path)
    manifest_path = (Path(manifest_path) if manifest_path is not None
                     else model_path.with_name(f"{model_path.stem}_manifest.json"))
    if not manifest_path.is_file():
        raise LSTMTrainError(f"{manifest_path}: manifest not found")
    manifest = json.loads(manifest_path.read_text())
    if manifest.get("config") != cfg.as_dict():
        raise LSTMTrainError(f"{manifest_path}: made with another config than {config_path}")
    manifest.update(evaluate_and_time(LSTMPredictor.load(model_path), cfg))
    write_json(manifest_path, manifest)
    if report_dir is not None:
        write_prediction_report(manifest, Path(report_dir))
    return manifest


def inference_timing(
    predictor: Predictor, n_obstacles: int = 5, calls: int | None = None
) -> float:
    """Median wall time of one ``predict`` call on ``n_obstacles`` histories, ms."""
    calls = TIMING_CALLS if calls is None else calls
    rng = np.random.default_rng(0)
    h = np.cumsum(rng.normal(scale=0.02, size=(n_obstacles, predictor.history_len, 3)), axis=1)
    # a different history per call: the LSTM predictor returns a repeated history's cached result
    shifts = 1e-6 * rng.standard_normal((50 + calls, 1, 1, 3))
    for k in range(50):
        predictor.predict(h + shifts[k])
    times = []
    for k in range(calls):
        hk = h + shifts[50 + k]
        t = time.perf_counter()
        predictor.predict(hk)
        times.append(time.perf_counter() - t)
    return float(np.median(times) * 1e3)


def write_prediction_report(manifest: dict[str, Any], report_dir: Path) -> None:
    """Write ``prediction.json`` and ``prediction.md`` (LSTM vs constant velocity), atomically."""
    ev = manifest["evaluation"]
    timing = manifest.get("inference_ms_5_obstacles")
    data = {
        "metric_definitions": {
            "ade_m": "mean over windows and the 5 horizon steps of the position error, m",
            "fde_m": "mean position error at +0.5 s, m",
            "rel_error_pct": "100 * sum(FDE) / sum(ground-truth path length over the 0.5 s "
                             "horizon), over all held-out windows",
        },
        "seed": manifest["seed"], "steps": manifest["steps"],
        "wall_time_s": manifest["wall_time_s"], "eval_seeds": manifest["eval_seeds"],
        "cpu_time_s": manifest.get("cpu_time_s"),
        "inference_ms_5_obstacles": timing, "evaluation": ev,
    }
    write_json(report_dir / "prediction.json", data)
    lines = _heldout_table(manifest) + _straight_table(ev) + _report_notes(manifest)
    write_atomic(report_dir / "prediction.md", "\n".join(lines))


def _heldout_table(manifest: dict[str, Any]) -> list[str]:
    """``prediction.md``'s title, the run's description and the held-out table, as lines."""
    cpu = manifest.get("cpu_time_s")
    cpu_text = f"{cpu} s CPU" if cpu is not None else "CPU time not recorded"
    lines = [
        "# Obstacle prediction: LSTM vs constant velocity",
        "",
        f"LSTM (64 hidden units, history {manifest['config']['model']['history_len']} × 0.1 s, "
        f"horizon 5 × 0.1 s), seed {manifest['seed']}, {manifest['steps']} steps, "
        f"{manifest['wall_time_s']} s wall ({cpu_text}) on {manifest['threads']} CPU "
        "thread(s). Held-out "
        "trajectories: fixed seeds disjoint from the training seeds "
        "(`armreflex.training.lstm`).",
        "",
        "ADE: mean position error over the 5 horizon steps. FDE: error at +0.5 s. "
        "Relative error: 100 · ΣFDE / Σ(true path length over the 0.5 s horizon) — our "
        "reading of the paper's \"trajectory error 4.2 %\".",
        "",
        "| motion model | windows | ADE LSTM (m) | ADE CV (m) | FDE LSTM (m) | FDE CV (m) "
        "| rel. err LSTM (%) | rel. err CV (%) | FDE LSTM/CV |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for kind, r in manifest["evaluation"].items():
        lo, cv = r["lstm"], r["cv"]
        lines.append(
            f"| {kind} | {lo['n_windows']} | {lo['ade_m']:.4f} | {cv['ade_m']:.4f} "
            f"| {lo['fde_m']:.4f} | {cv['fde_m']:.4f} | {lo['rel_error_pct']:.1f} "
            f"| {cv['rel_error_pct']:.1f} | {lo['fde_m'] / max(cv['fde_m'], 1e-12):.2f} |"
        )
    return lines


def _straight_table(ev: dict[str, Any]) -> list[str]:
    """The straight constant-velocity windows' table (no lines when there are none)."""
    straight = {k: r["straight"] for k, r in ev.items() if "straight" in r}
    if not straight:
        return []
    lines = [
        "",
        "Straight constant-velocity windows only (the last observed step and all five "
        "future steps equal: no bounce, stop or turn in the horizon; constant velocity "
        "is exact there by construction):",
        "",
        "| motion model | fraction of windows | FDE LSTM (m) | FDE CV (m) "
        "| rel. err LSTM (%) | rel. err CV (%) |",
        "|---|---|---|---|---|---|",
    ]
    for kind, r in straight.items():
        lines.append(
            f"| {kind} | {r['fraction']:.2f} | {r['lstm']['fde_m']:.4f} "
            f"| {r['cv']['fde_m']:.4f} | {r['lstm']['rel_error_pct']:.1f} "
            f"| {r['cv']['rel_error_pct']:.1f} |"
        )
    return lines


def _report_notes(manifest: dict[str, Any]) -> list[str]:
    """``prediction.md``'s reading of the tables, inference timing and reproduce line."""
    timing = manifest.get("inference_ms_5_obstacles")
    lines = [
        "",
        "Reading the tables. The LSTM's lead on `linear_bounce` comes from the windows with "
        "a bounce in the horizon: the motion model's box is fixed, so after one bounce in "
        "its 2 s history the LSTM can anticipate the next face. On straight windows constant "
        "velocity is exact and the LSTM is a few millimetres off at 0.5 s — a tie for "
        "obstacle avoidance, not a win. `stop_and_go` re-draws a random direction at every "
        "restart, which no predictor can know; the LSTM gains only by anticipating stops "
        "after long moving phases. The paper's 4.2 % is not comparable: its motion is "
        "not specified, ours includes random stops, redirections and bounces.",
    ]
    if timing is not None:
        lines += ["", f"Inference: {timing['lstm']:.3f} ms per call for 5 obstacles (LSTM), "
                  f"{timing['cv']:.3f} ms (CV); median of {timing['calls']} calls, "
                  f"{timing.get('threads', 1)} torch thread(s), the training machine's CPU "
                  "(`armreflex.training.lstm.inference_timing`)."]
    lines += ["", "Reproduce: `python -m armreflex.training.lstm --config "
              "training/configs/lstm.toml --seed "
              f"{manifest['seed']} --out models/lstm.pt --report-dir reports`", ""]
    return lines


def _print_scene_scores(model: str, scenes: tuple[str, ...]) -> int:
    """Print :func:`evaluate_scenes` of ``model`` as one line per scene; the exit status."""
    try:
        res = evaluate_scenes(LSTMPredictor.load(model), scenes)
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{model}: 0.5 s error on each scene's own obstacle motions (evaluate_scenes)")
    for name, r in res.items():
        lo, cv = r["lstm"], r["cv"]
        print(f"{name:14s} ADE lstm {lo['ade_m']:.4f} m  cv {cv['ade_m']:.4f} m   "
              f"FDE lstm {lo['fde_m']:.4f} m  cv {cv['fde_m']:.4f} m  ({lo['n_windows']} windows)")
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m armreflex.training.lstm``: train, evaluate, write model, manifest, report."""
    ap = argparse.ArgumentParser(prog="python -m armreflex.training.lstm", description=__doc__
                                 .splitlines()[0])
    ap.add_argument("--config", default=str(DEFAULT_CONFIG))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="models/lstm.pt")
    ap.add_argument("--report-dir", default="reports")
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--evaluate-only", action="store_true",
                    help="re-evaluate the model at --out; update its manifest and the report")
    ap.add_argument("--scenes", nargs="+", metavar="SCENE", default=None,
                    help="only score the model at --out (and constant velocity) on these "
                    "scenes' own obstacle motions (evaluate_scenes); nothing is trained or "
                    "written")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if args.scenes is not None:
        return _print_scene_scores(args.out, tuple(args.scenes))
    try:
        if args.evaluate_only:
            manifest = reevaluate(args.config, args.out, report_dir=args.report_dir)
        else:
            manifest = train_lstm(args.config, args.seed, args.out, args.resume,
                                  not args.no_progress, report_dir=args.report_dir)
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for kind, r in manifest["evaluation"].items():
        print(f"{kind:14s} FDE lstm {r['lstm']['fde_m']:.4f} m  cv {r['cv']['fde_m']:.4f} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
