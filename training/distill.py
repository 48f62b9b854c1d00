"""``armreflex train distill``: the MPC teacher distilled into the accelerator's actor by DAgger.

Round 0 labels the teacher's own roll-outs; round r ≥ 1 rolls out a β_r-mixture of the
student and the teacher, the teacher labelling every visited decision in shadow
(:mod:`armreflex.training.distill_data`). After each round every label so far is the
training set, and the student is trained on it again (behaviour cloning, from the last
round's weights; round 0 starts from a zero output layer, which is exactly the floor).

The student is the shipped residual actor's shape (``sw.policy_io``'s ``"residual"``
head, 69-64-64-6 by default): its action is ``max_dq · clip(hint + g · tanh(z), −1, 1)``
on the observation's APF step ``hint``, so the accelerator's residual add and the
interlock stay as they are. Its target is the teacher's Δq in those units,
``clip((Δq / max_dq − hint) / g, −1, 1)``, the MSE between it and ``tanh(z)`` the loss;
the share of labels clipped there is reported per round (a larger ``residual_gain``
clips fewer). With ``target = "plan"`` (the default) Δq is the teacher's step before its
interlock gate: the student's own step passes the same gate, so it should learn the
step, not the gate; decisions the gate stopped carry no step and are left out.

Checkpoints, in ``<out stem>.distill/`` beside ``--out``, each written atomically at
the end of its round: ``labels_rNN.npz`` (that round's labels, compressed),
``student_rNN.npz`` (the policy file of :mod:`armreflex.sw.policy_io`, as
``models/local_sac.npz``) with its accelerator image ``student_rNN_image.npz``
(:func:`armreflex.training.quantize.quantize`, calibrated on the labels' observations),
and ``state.json`` (the rounds done, their figures). ``--resume`` continues after the
last round in ``state.json``; the run's settings must match it. At the end the last
student and its image are copied to ``--out`` (default ``models/<name>.npz``) and
``<out stem>_image.npz``, with the run's record in ``<out stem>_distill.json`` and the
manifest beside them. Everything is a function of the seed, the config and the teacher.
"""

from __future__ import annotations

import hashlib
import json
import logging
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np
from armreflex.common.files import models_dir, read_text, write_atomic, write_json
from armreflex.hw_model.image import load_image
from armreflex.sim.rates import decision_period_s, max_dq_rad
from armreflex.sw.observation import OBS_DIM, OBS_LAYOUT_VERSION
from armreflex.sw.policy_io import MLPPolicy
from armreflex.training.distill_config import DistillConfig, load_distill_config
from armreflex.training.distill_data import (
    HINT,
    Student,
    label_round,
    load_labels,
    plan_round,
    save_labels,
)
from armreflex.training.train_config import relative_path

logger = logging.getLogger(__name__)

TEACHERS = ("mpc", "mpc-oracle", "mpc-cv")
"""The teachers: the MPC planners (``mpc-cv`` is the cheapest, for tests)."""
STATE_FILE = "state.json"


class DistillError(ValueError):
    """A distillation run cannot start or resume (one line)."""


def residual_targets(columns: dict[str, np.ndarray], cfg: DistillConfig,
                     max_dq: float) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
    """The residual targets, which labels train, and the clipped shares.

    Returns
    -------
    targets : ndarray (N, 6), float32
        ``clip((Δq / max_dq − hint) / g, −1, 1)``.
    usable : ndarray (N,), bool
        Labels with a step (``target = "plan"``: not stopped by the teacher's gate).
    shares : dict
        ``clipped_share`` (usable labels with any joint clipped), ``clipped_joint_share``
        (their joint values clipped), ``stopped_share`` (labels left out, of all).
    """
    dq = columns["teacher_plan" if cfg.target == "plan" else "teacher_dq"].astype(np.float64)
    usable = np.all(np.isfinite(dq), axis=1)
    raw = (np.nan_to_num(dq) / max_dq - columns["hint"].astype(np.float64)) / cfg.residual_gain
    over = np.abs(raw[usable]) > 1.0 + 1e-6
    n = max(1, int(usable.sum()))
    shares = {"clipped_share": float(over.any(axis=1).sum() / n),
              "clipped_joint_share": float(over.mean()) if over.size else 0.0,
              "stopped_share": float(1.0 - usable.mean()) if len(usable) else 0.0}
    return np.clip(raw, -1.0, 1.0).astype(np.float32), usable, shares


def new_student(cfg: DistillConfig, seed: int) -> Any:
    """A torch MLP of the config's hidden sizes, its output layer zero (the floor)."""
    import torch  # deferred: torch, only while training
    from torch import nn

    torch.manual_seed(seed)
    sizes = [OBS_DIM, *cfg.hidden, 6]
    layers: list[Any] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    with torch.no_grad():
        layers[-1].weight.zero_()
        layers[-1].bias.zero_()
    return nn.Sequential(*layers)


def load_weights(net: Any, policy: MLPPolicy) -> Any:
    """Put a policy file's layers into ``net`` (a resumed round goes on from them)."""
    import torch  # deferred: torch, only while training

    linears = [m for m in net if isinstance(m, torch.nn.Linear)]
    if [tuple(m.weight.shape) for m in linears] != [w.shape for w in policy.weights]:
        raise DistillError(f"student layers {[w.shape for w in policy.weights]} do not match "
                           f"the config's hidden sizes")
    with torch.no_grad():
        for m, w, b in zip(linears, policy.weights, policy.biases, strict=True):
            m.weight.copy_(torch.as_tensor(w))
            m.bias.copy_(torch.as_tensor(b))
    return net


def fit_student(net: Any, x: np.ndarray, y: np.ndarray, train: np.ndarray, val: np.ndarray,
                cfg: DistillConfig, seed: int) -> dict[str, float]:
    """Behaviour cloning: MSE between ``tanh(net(x))`` and the residual targets ``y``.

    Parameters
    ----------
    net : torch.nn.Sequential
        The student (:func:`new_student`), trained in place.
    x : ndarray (N, 69)
        The students' observations.
    y : ndarray (N, 6)
        The residual targets (:func:`residual_targets`).
    train, val : ndarray (N,), bool
        The rows that train and the rows that validate (held-out episodes).
    cfg : DistillConfig
        Adam's rate and weight decay, the epochs and the batch size.
    seed : int
        The batches' order.

    Returns
    -------
    dict
        ``train_mse`` and ``val_mse`` after training (None without rows).
    """
    import torch  # deferred: torch, only while training

    gen = torch.Generator().manual_seed(seed)
    xt, yt = torch.as_tensor(x, dtype=torch.float32), torch.as_tensor(y, dtype=torch.float32)
    idx = torch.as_tensor(np.flatnonzero(train))
    opt = torch.optim.Adam(net.parameters(), lr=cfg.learning_rate,
                           weight_decay=cfg.weight_decay)
    for _ in range(cfg.epochs):
        order = idx[torch.randperm(len(idx), generator=gen)]
        for start in range(0, len(order), cfg.batch_size):
            b = order[start:start + cfg.batch_size]
            loss = torch.mean((torch.tanh(net(xt[b])) - yt[b]) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()

    def mse(rows: np.ndarray) -> float | None:
        if not rows.any():
            return None
        with torch.no_grad():
            r = torch.as_tensor(np.flatnonzero(rows))
            return float(torch.mean((torch.tanh(net(xt[r])) - yt[r]) ** 2))

    return {"train_mse": mse(train), "val_mse": mse(val)}


def student_policy(net: Any, cfg: DistillConfig, meta: dict[str, Any]) -> MLPPolicy:
    """The trained net as the residual policy file of :mod:`armreflex.sw.policy_io`.

    Parameters
    ----------
    net : torch.nn.Sequential
    cfg : DistillConfig
        The residual gain and the rate (the action scale is its joint-step bound).
    meta : dict
        The policy's ``meta``: the teacher, the config hash, the rate, the round.

    Returns
    -------
    MLPPolicy
        Head ``"residual"`` on the observation's ``dq_hint``, as ``models/local_sac.npz``.
    """
    import torch  # deferred: torch, only while training

    linears = [m for m in net if isinstance(m, torch.nn.Linear)]
    return MLPPolicy([m.weight.detach().numpy().astype(np.float32) for m in linears],
                     [m.bias.detach().numpy().astype(np.float32) for m in linears],
                     head="residual", action_scale=max_dq_rad(decision_period_s(
                         cfg.decision_hz)), meta=meta, residual_gain=cfg.residual_gain,
                     residual_index=int(HINT.start))


def quantise_student(policy_path: Path, obs: np.ndarray, seed: int, n: int,
                     check: np.ndarray) -> dict[str, float]:
    """Write the student's accelerator image beside its policy file (``<stem>_image.npz``),
    calibrated on ``n`` of the labels' observations drawn from ``seed``; returns the
    fixed-point action's error against the float actor's on the observations ``check``."""
    # deferred: the quantiser (and its closed-loop tools), only when a round ends
    from armreflex.training.quantize import action_error, actor_description, quantize

    rng = np.random.default_rng(seed)
    rows = rng.choice(len(obs), size=min(n, len(obs)), replace=False)
    actor = MLPPolicy.load(policy_path)
    image = quantize(actor, obs[np.sort(rows)].astype(np.float32),
                     actor_description(policy_path))
    image.save(policy_path.with_name(policy_path.stem + "_image.npz"))
    if not len(check):
        return {}
    err = action_error(actor, image, check.astype(np.float32))
    return {"fixed_vs_float_max_rad": err["max_abs_rad"],
            "fixed_vs_float_mean_rad": err["mean_abs_rad"]}


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _student(path: Path) -> Student:
    """A round's student as the next round rolls it out (its actor, image and digest)."""
    return Student(MLPPolicy.load(path), load_image(path.with_name(path.stem + "_image.npz")),
                   _digest(path))


def _header(teacher: str, cfg: DistillConfig, seed: int, teacher_digest: str) -> dict:
    """What labels and students carry (contract 14): teacher, its settings, config, rate."""
    return {"teacher": teacher, "teacher_settings_sha256": teacher_digest,
            "config_sha256": cfg.digest(), "config": relative_path(Path(cfg.path)),
            "seed": int(seed), "decision_hz": cfg.decision_hz,
            "obs_layout_version": OBS_LAYOUT_VERSION}


def _start(ckpt: Path, header: dict, resume: bool) -> dict[str, Any]:
    """The checkpoint state to go on from: fresh, or the one of a matching run."""
    path = ckpt / STATE_FILE
    if not resume:
        if ckpt.exists():
            shutil.rmtree(ckpt)
        return {"header": header, "rounds": []}
    if not path.is_file():
        raise DistillError(f"--resume: no checkpoint {path}; run without --resume")
    state = json.loads(read_text(path))
    for key in ("teacher", "teacher_settings_sha256", "config_sha256", "seed", "decision_hz"):
        if state["header"].get(key) != header[key]:
            raise DistillError(f"--resume: {path} was written with {key}="
                               f"{state['header'].get(key)!r}, this run has {header[key]!r}")
    return state


def _round(r: int, ckpt: Path, state: dict, student: Student | None, args: dict,
           parts: list[dict[str, np.ndarray]]) -> Student:
    """Label round ``r``, retrain on every label so far, checkpoint; returns the student."""
    cfg, seed, t0 = args["cfg"], args["seed"], time.perf_counter()
    tasks = plan_round(cfg, seed, r)
    cols, outcome = label_round(tasks, student, args["teacher"], cfg, args["workers"],
                                args["models"], args["progress"])
    label_s = time.perf_counter() - t0
    save_labels(ckpt / f"labels_r{r:02d}.npz", cols, {**state["header"], "round": r})
    parts.append(cols)
    data = {k: np.concatenate([p[k] for p in parts]) for k in cols}
    y, usable, shares = residual_targets(data, cfg, max_dq_rad(decision_period_s(
        cfg.decision_hz)))
    net = new_student(cfg, seed)
    if student is not None:
        load_weights(net, student.actor)
    fit = fit_student(net, data["obs"].astype(np.float32), y, usable & ~data["holdout"],
                      usable & data["holdout"], cfg, seed * 1000 + r)
    path = ckpt / f"student_r{r:02d}.npz"
    meta = {**state["header"], "source": f"{cfg.name}.npz", "round": r,
            "labels": len(data["obs"])}
    student_policy(net, cfg, meta).save(path)
    val_obs = data["obs"][data["holdout"]][:4096]
    fixed = quantise_student(path, data["obs"], seed * 1000 + r, cfg.calibration, val_obs)
    row = {"round": r, "beta": cfg.beta_of(r), "labels": len(cols["obs"]),
           "labels_total": len(data["obs"]), "label_s": round(label_s, 1),
           "labels_per_s": round(len(cols["obs"]) / max(label_s, 1e-9), 2),
           "teacher_acted_share": float(cols["teacher_acted"].mean()) if len(cols["obs"])
           else 0.0, **outcome, **shares, **fit, **fixed,
           "wall_s": round(time.perf_counter() - t0, 1)}
    state["rounds"].append(row)
    write_json(ckpt / STATE_FILE, state)
    logger.info("round %d: %d labels (%.1f/s), rollout success %.2f, clipped %.1f %%, "
                "val mse %s", r, row["labels"], row["labels_per_s"], row["success_rate"],
                100 * shares["clipped_share"], fit["val_mse"])
    return _student(path)


def distill(teacher: str, config: str | Path | None = None, seed: int = 0,
            out: str | Path | None = None, workers: int = 2, resume: bool = False,
            progress: bool = True, models: Path | None = None) -> dict[str, Any]:
    """Run (or resume) a distillation and install its student; returns the run's record.

    Parameters
    ----------
    teacher : {"mpc", "mpc-oracle", "mpc-cv"}
    config : path-like, optional
        The distillation config (default :data:`~armreflex.training.distill_config.CONFIG_FILE`).
    seed : int
        The run's seed: episodes, mixtures, initial weights and batches follow from it.
    out : path-like, optional
        The student's policy file (default ``<models>/<config name>.npz``); its image is
        ``<stem>_image.npz`` beside it, the checkpoints in ``<stem>.distill/``.
    workers : int
        Labelling processes (0: this process).
    resume : bool
        Go on after the last completed round of the checkpoint (it must exist).
    progress : bool
        Show the labelling progress bar.
    models : Path, optional
        The models folder the teacher and the student's observer read (the LSTM, the
        global policy, the floor's image).

    Raises
    ------
    DistillError, DistillConfigError
        A bad teacher, seed, worker count or config, or a checkpoint that does not match.
    """
    import torch  # deferred: torch, only while training

    if teacher not in TEACHERS:
        raise DistillError(f"--teacher {teacher!r}: choose one of {', '.join(TEACHERS)}")
    if seed < 0 or workers < 0:
        raise DistillError(f"--seed {seed}, --workers {workers}: must be >= 0")
    from armreflex.sw.mpc import make_mpc_planner  # deferred: pybullet and the MPC

    cfg = load_distill_config(config)
    out = Path(out) if out is not None else models_dir(models) / f"{cfg.name}.npz"
    if out.suffix != ".npz":
        raise DistillError(f"--out {out}: a policy file ends in .npz")
    ckpt = out.with_name(out.stem + ".distill")
    planner = make_mpc_planner(teacher, models=models,
                               decision_period_s=decision_period_s(cfg.decision_hz))
    header = _header(teacher, cfg, seed, planner.settings.digest())
    planner.close()
    state = _start(ckpt, header, resume)
    torch.set_num_threads(1)  # reproducible training; the labelling processes fork after it
    done = len(state["rounds"])
    parts = [load_labels(ckpt / f"labels_r{r:02d}.npz")[0] for r in range(done)]
    student = _student(ckpt / f"student_r{done - 1:02d}.npz") if done else None
    args = {"cfg": cfg, "seed": seed, "teacher": teacher, "workers": workers,
            "models": models, "progress": progress}
    t0 = time.perf_counter()
    for r in range(done, cfg.rounds):
        student = _round(r, ckpt, state, student, args, parts)
    session = sum(row["labels"] for row in state["rounds"][done:])
    return _install(ckpt, out, state, time.perf_counter() - t0, session)


def _install(ckpt: Path, out: Path, state: dict, wall_s: float,
             session_labels: int) -> dict[str, Any]:
    """Copy the last student and its image to ``out``; write the record and the manifest."""
    from armreflex.training.checkpoint import update_manifest  # deferred: the training stack

    last = len(state["rounds"]) - 1
    src = ckpt / f"student_r{last:02d}.npz"
    image = out.with_name(out.stem + "_image.npz")
    for a, b in ((src, out), (src.with_name(src.stem + "_image.npz"), image)):
        write_atomic(b, a.read_bytes())
    record = {**state["header"], "file": out.name, "image": image.name, "kind": "distilled",
              "rounds": state["rounds"], "labels": state["rounds"][-1]["labels_total"],
              "wall_s_this_session": round(wall_s, 1), "labels_this_session": session_labels,
              "label_s": round(sum(r["label_s"] for r in state["rounds"]), 1)}
    write_json(out.with_name(out.stem + "_distill.json"), record)
    update_manifest(out.parent / "manifest.json", out.stem,
                    {k: v for k, v in record.items() if k != "rounds"})
    return record
