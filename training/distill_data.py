"""DAgger's labels: seeded episodes in which the MPC teacher labels every decision.

One episode (:func:`label_episode`) runs the world with two planners on it:

* the **student**: the HRL controller over the student's spec (the deployed observer:
  LSTM predictions, fuzzy weights, the PPO waypoints, stall rule, handover, interlock).
  Its observation (:attr:`~armreflex.sw.controller.HRLController.last_obs`) is the
  label's input: exactly what the deployed student sees. In round 0 there is no
  student yet, and the controller is the floor over the same spec (its observation is
  the same; its step is never applied);
* the **teacher** (``mpc``, ``mpc-oracle``, ``mpc-cv``: :mod:`armreflex.sw.mpc`), asked
  every decision on the same world (``act(world)``), its warm start then told the step
  the world really got (``optimizer.applied``), so its plan follows what happened.

Each decision the teacher acts with probability β (the round's, from the config) and the
student otherwise; round 0 is β = 1. A label is the student's observation, the teacher's
gated Δq, its interlock status and its step before the gate (the gated step undone for a
slow; unknown, NaN, for a stop). The targets are made from these at training time
(:mod:`armreflex.training.distill`), so a residual bound can change without relabelling.

Episodes are planned from the run's seed (:func:`plan_round`): scenes drawn by the
config's weights, world seeds from the training range (≥ 1,000,000, never the bench's
1000–1199 nor validation's 100000+), the sensor's noise and dropout drawn per episode.
An episode is a pure function of its task and the student, so worker processes
(:func:`label_round`) give the same labels as one.
"""

from __future__ import annotations

import json
import logging
import re
import signal
import zipfile
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from armreflex.common.files import write_atomic
from armreflex.hw_model.image import AcceleratorImage
from armreflex.hw_model.interlock import SLOW_FRAC, Status
from armreflex.sim.rates import decision_period_s
from armreflex.sim.sensor import SensorConfig
from armreflex.sw.controller import SPECS, HRLController, PlannerSpec
from armreflex.sw.observation import FIELDS, OBS_DIM
from armreflex.sw.policy_io import MLPPolicy
from armreflex.training.distill_config import DistillConfig
from armreflex.training.envs import TRAIN_SEED_BASE

logger = logging.getLogger(__name__)

HINT = FIELDS["dq_hint"].slice
SEED_TAG = 0x0D15_7111
"""Mixed into every generator of the planning, so its draws differ from the other seeds'."""
COLUMNS = {"obs": np.float16, "hint": np.float32, "teacher_dq": np.float16,
           "teacher_plan": np.float16, "status": np.int8, "teacher_acted": np.bool_,
           "round": np.int16, "episode": np.int32, "step": np.int16, "scene": np.int8,
           "holdout": np.bool_}
"""The columns of a label set and how they are stored: ``obs`` in float16 (3 significant
digits of values of order 1), the teacher's steps too (6e-5 rad at 0.1 rad, 0.06 % of the
bound), the hint, from which the target is made, in float32; about 140 bytes a label
compressed."""


@dataclass(frozen=True)
class EpisodeTask:
    """One labelled episode: everything it depends on but the student."""

    round: int
    episode: int
    scene: str
    scene_index: int
    world_seed: int
    noise_m: float
    dropout: float
    beta: float
    mix_seed: int
    holdout: bool


def plan_round(cfg: DistillConfig, seed: int, round_index: int) -> list[EpisodeTask]:
    """The episodes of one round, drawn from ``(seed, round)`` alone.

    Parameters
    ----------
    cfg : DistillConfig
        Episodes per round, scene weights, sensor ranges, β, the hold-out rule.
    seed : int
        The run's seed.
    round_index : int
        The round (0: the teacher alone).

    Returns
    -------
    list of EpisodeTask
        Scenes by weight, world seeds in [1,000,000, 2**31), the sensor's noise and
        dropout uniform in the config's ranges, a seed for each episode's β draws.
    """
    rng = np.random.default_rng([SEED_TAG, int(seed), int(round_index)])
    names = [s for s, _ in cfg.scene_weights]
    w = np.array([wt for _, wt in cfg.scene_weights], dtype=np.float64)
    n = cfg.episodes_per_round
    picks = rng.choice(len(names), size=n, p=w / w.sum())
    seeds = rng.integers(TRAIN_SEED_BASE, 2**31 - 1, size=n)
    noise = rng.uniform(*cfg.noise_m, size=n)
    dropout = rng.uniform(*cfg.dropout, size=n)
    mix = rng.integers(0, 2**31 - 1, size=n)
    every = cfg.holdout_every
    return [EpisodeTask(round_index, k, names[picks[k]], int(picks[k]), int(seeds[k]),
                        float(noise[k]), float(dropout[k]), cfg.beta_of(round_index),
                        int(mix[k]), bool(every and k % every == every - 1))
            for k in range(n)]


@dataclass
class Student:
    """The student a round rolls out (None in round 0): actor, image and a content key."""

    actor: MLPPolicy
    image: AcceleratorImage
    key: str


class _Labeller:
    """A process's world, teacher and student controller (reused across episodes)."""

    def __init__(self, teacher: str, cfg: DistillConfig, models: Path | None) -> None:
        # deferred: pybullet and the MPC load in the labelling process only
        from armreflex.sim.world import World, WorldConfig
        from armreflex.sw.mpc import make_mpc_planner

        period = decision_period_s(cfg.decision_hz)
        self.world = World(WorldConfig(decision_period_s=period, kinematic=cfg.kinematic))
        self.teacher = make_mpc_planner(teacher, models=models, decision_period_s=period)
        self.spec = student_spec(cfg.name)
        self.models, self.period = models, period
        self.floor = HRLController.from_spec(replace(self.spec, actor=SPECS["apf"].actor,
                                                     prior_only=True), "floor", "fixed",
                                             models, decision_period_s=period)
        self.student: HRLController | None = None
        self.student_key = ""
        self.slow = self.teacher.image.slow_factor / float(1 << SLOW_FRAC)

    def controller(self, student: Student | None) -> HRLController:
        """The round's student controller (the floor's observer in round 0)."""
        if student is None:
            return self.floor
        if student.key != self.student_key:
            if self.student is not None:
                self.student.close()
            self.student = HRLController(self.spec, student.actor, student.image, "fixed",
                                         self.models, decision_period_s=self.period)
            self.student.name, self.student_key = self.spec.actor, student.key
        return self.student

    def episode(self, task: EpisodeTask, student: Student | None) -> dict[str, Any]:
        """One episode's label columns and outcome (module docstring)."""
        world, teacher = self.world, self.teacher
        ctl = self.controller(student)
        world.set_sensor(SensorConfig(rate_hz=float(world.config.decision_hz),
                                      noise_m=task.noise_m, dropout=task.dropout))
        world.reset(task.scene, task.world_seed)
        teacher.reset(world)
        ctl.reset(world)
        mix = np.random.default_rng([SEED_TAG, task.mix_seed])
        rows: dict[str, list] = {k: [] for k in ("obs", "teacher_dq", "teacher_plan",
                                                 "status", "teacher_acted")}
        while not world.done:
            before = teacher.status_counts.copy()
            dq_t = np.asarray(teacher.act(world), dtype=np.float64)
            status = int(np.argmax(teacher.status_counts - before))
            dq_s = np.asarray(ctl.act(world), dtype=np.float64)
            acted = student is None or bool(mix.random() < task.beta)
            dq = dq_t if acted else dq_s
            teacher.optimizer.applied(dq)
            plan = {Status.OK: dq_t, Status.SLOW: dq_t / self.slow}.get(
                Status(status), np.full(6, np.nan))
            for key, value in (("obs", ctl.last_obs), ("teacher_dq", dq_t),
                               ("teacher_plan", plan), ("status", status),
                               ("teacher_acted", acted)):
                rows[key].append(value)
            world.step(dq)
        m = world.episode_metrics()
        return {"rows": rows, "success": bool(m.success), "collision": bool(m.collision)}

    def close(self) -> None:
        """Release the world, the planners and their watchdogs."""
        for c in (self.floor, self.student, self.teacher):
            if c is not None:
                c.close()
        self.world.close()


def student_spec(name: str) -> PlannerSpec:
    """The student's planner spec: the shipped one whose actor is ``<name>.npz``.

    ``reflex`` (and ``reflex_oracle``) have the floor's observer, the teacher's;
    ``reflex_nolstm`` sees constant-velocity predictions and ``reflex_goal`` the goal
    only (:data:`armreflex.sw.controller.SPECS`). A student for another rate,
    ``<stem>_<hz>hz`` (:meth:`~armreflex.sw.controller.PlannerSpec.at_rate`), has its
    25 Hz planner's observer. Another name gets the floor's observer.
    """
    base = re.sub(r"_\d+hz$", "", name)
    for spec in SPECS.values():
        if spec.actor == f"{base}.npz" and not spec.prior_only:
            return replace(spec, actor=f"{name}.npz")
    return replace(SPECS["apf"], actor=f"{name}.npz", prior_only=False)


_LABELLER: _Labeller | None = None


def _init_worker(teacher: str, cfg: DistillConfig, models: Path | None) -> None:
    """A labelling process: one torch thread, its own world and planners."""
    import torch  # deferred: the torch thread setting of a fresh worker process

    global _LABELLER
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    torch.set_num_threads(1)
    _LABELLER = _Labeller(teacher, cfg, models)


def _label_task(task: EpisodeTask, student: Student | None) -> tuple[EpisodeTask, dict]:
    """One episode in a worker process."""
    if _LABELLER is None:
        raise RuntimeError("distill worker: not initialised")
    return task, _LABELLER.episode(task, student)


def label_round(tasks: list[EpisodeTask], student: Student | None, teacher: str,
                cfg: DistillConfig, workers: int, models: Path | None = None,
                progress: bool = True) -> tuple[dict[str, np.ndarray], dict[str, float]]:
    """Label every episode of a round.

    Parameters
    ----------
    tasks : list of EpisodeTask
        The round's episodes (:func:`plan_round`).
    student : Student or None
        The student that acts with probability 1 − β (None: round 0, the teacher alone).
    teacher : str
        ``mpc``, ``mpc-oracle`` or ``mpc-cv``.
    cfg : DistillConfig
        The world's rate and stepping mode, the student's name.
    workers : int
        Processes (``concurrent.futures``, one torch thread each; 0: this process).
    models : Path, optional
        The models folder (default :func:`~armreflex.common.files.models_dir`).
    progress : bool
        Show a tqdm bar.

    Returns
    -------
    columns : dict of ndarray
        :data:`COLUMNS`, in episode order whatever the number of workers.
    outcome : dict
        The episodes' count, success and collision rates.
    """
    from tqdm import tqdm  # deferred: the progress bar, only while labelling

    bar = tqdm(total=len(tasks), desc=f"round {tasks[0].round} labels" if tasks else "labels",
               unit="ep", disable=not progress, leave=False)
    done: dict[int, dict] = {}
    try:
        if workers == 0:
            here = _Labeller(teacher, cfg, models)
            try:
                for task in tasks:
                    done[task.episode] = here.episode(task, student)
                    bar.update(1)
            finally:
                here.close()
        else:
            pool = ProcessPoolExecutor(workers, initializer=_init_worker,
                                       initargs=(teacher, cfg, models))
            try:
                futures = [pool.submit(_label_task, t, student) for t in tasks]
                labels = 0
                for fut in as_completed(futures):
                    task, result = fut.result()
                    done[task.episode] = result
                    labels += len(result["rows"]["obs"])
                    bar.update(1)
                    bar.set_postfix(labels=labels)
            finally:  # on Ctrl-C or an error: finish the running episodes, drop the rest
                pool.shutdown(wait=True, cancel_futures=True)
    finally:
        bar.close()
    return _columns(tasks, done), _outcome(tasks, done)


def _columns(tasks: list[EpisodeTask], done: dict[int, dict]) -> dict[str, np.ndarray]:
    """The label columns of a round's episodes, in episode order, in their stored types."""
    parts: dict[str, list[np.ndarray]] = {k: [] for k in COLUMNS}
    for task in tasks:
        rows = done[task.episode]["rows"]
        n = len(rows["obs"])
        obs = np.asarray(rows["obs"], dtype=np.float32).reshape(n, OBS_DIM)
        parts["obs"].append(obs)
        parts["hint"].append(obs[:, HINT])
        for key in ("teacher_dq", "teacher_plan"):
            parts[key].append(np.asarray(rows[key], dtype=np.float64).reshape(n, 6))
        parts["status"].append(np.asarray(rows["status"]))
        parts["teacher_acted"].append(np.asarray(rows["teacher_acted"], dtype=bool))
        for key, value in (("round", task.round), ("episode", task.episode),
                           ("scene", task.scene_index), ("holdout", task.holdout)):
            parts[key].append(np.full(n, value))
        parts["step"].append(np.arange(n))
    return {k: np.concatenate(v).astype(COLUMNS[k]) if v else np.zeros(0, COLUMNS[k])
            for k, v in parts.items()}


def _outcome(tasks: list[EpisodeTask], done: dict[int, dict]) -> dict[str, float]:
    """The round's episodes: count, success and collision rates."""
    results = [done[t.episode] for t in tasks]
    n = max(1, len(results))
    return {"episodes": len(results),
            "success_rate": sum(r["success"] for r in results) / n,
            "collision_rate": sum(r["collision"] for r in results) / n}


def save_labels(path: Path, columns: dict[str, np.ndarray], header: dict[str, Any]) -> Path:
    """Write a round's labels as compressed npz with a JSON header, atomically."""
    blob = np.frombuffer(json.dumps(header, sort_keys=True).encode(), dtype=np.uint8)
    arrays = {"header": blob, **{k: columns[k].astype(COLUMNS[k]) for k in COLUMNS}}
    return write_atomic(path, lambda tmp: np.savez_compressed(tmp, **arrays))


def load_labels(path: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """A round's labels and header, as :func:`save_labels` wrote them.

    Raises
    ------
    ValueError
        Not a label file, or a column missing or of another length (one line).
    """
    try:
        with np.load(path, allow_pickle=False) as z:
            header = json.loads(bytes(z["header"]).decode())
            columns = {k: np.array(z[k]) for k in COLUMNS}
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{path}: not a distillation label file ({exc})") from None
    n = len(columns["obs"])
    bad = [k for k, v in columns.items() if len(v) != n]
    if bad or columns["obs"].shape[1:] != (OBS_DIM,):
        raise ValueError(f"{path}: label columns {bad or ['obs']} do not match "
                         f"{n} rows of {OBS_DIM} observations")
    return columns, header
