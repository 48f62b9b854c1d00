"""The training run's SB3 callback: progress, learning curve, milestones, validation, checkpoints.

:class:`TrainCallback` is what :func:`armreflex.training.learners.train` hands
to ``model.learn``. It counts *learning* steps (env steps after the warm
start), writes the learning curve (``CURVE_FILE``) every ``[run] log_every``,
keeps a model copy at each ``[run] milestones`` count, validates every
``[eval] validate_every`` (keeping the best policy), checkpoints every
``[run] checkpoint_every`` steps or ``checkpoint_every_s`` wall seconds, and
stops the run at its end (``[run] stop_at``).
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
import torch
from armreflex.common.files import write_atomic
from armreflex.training.checkpoint import CURVE_FILE, write_checkpoint
from armreflex.training.evaluation import validate_policy
from armreflex.training.train_config import BEST_POLICY_FILE, VALIDATION_FILE
from stable_baselines3.common.callbacks import BaseCallback
from tqdm import tqdm

log = logging.getLogger(__name__)

CURVE_HEADER = ("steps,wall_s,episodes,success_rate,collision_rate,mean_return,"
                "learning_steps\n")
VALIDATION_HEADER = "learning_steps,wall_s,success_rate,collision_rate,score\n"


class TrainCallback(BaseCallback):
    """Progress bar (learning steps), learning curve (CSV), milestones and checkpoints.

    Parameters
    ----------
    cfg : dict
        The run's config (:func:`~armreflex.training.train_config.load_config`).
    ckpt_dir : Path
        The run's checkpoint folder (curve, validation, milestones, checkpoints).
    end : int
        The learning steps the run ends at (:func:`~armreflex.training.train_config.stop_steps`).
    state : dict
        The checkpoint state, shared with the run and updated in place
        (``episodes``, ``best``; ``wall_s`` and ``warm_start_steps`` are read).
    progress : bool
        Show a tqdm bar over the learning steps.
    """

    def __init__(self, cfg: dict[str, Any], ckpt_dir: Path, end: int, state: dict[str, Any],
                 progress: bool) -> None:
        super().__init__()
        self.cfg, self.ckpt_dir, self.end, self.state = cfg, ckpt_dir, end, state
        self.run_cfg = cfg["run"]
        self.warm = int(state["warm_start_steps"])
        self.progress = progress
        self.outcomes: deque[tuple[bool, bool]] = deque(maxlen=100)
        self.returns: deque[float] = deque(maxlen=100)
        self.bar: Any = None
        self.t0 = time.monotonic()
        self.last_ckpt_t = self.t0
        self.last_ckpt = 0
        self.last_log = 0
        self.curve = ckpt_dir / CURVE_FILE
        self.milestones = sorted(int(m) for m in self.run_cfg["milestones"])
        self.validate_every = int(cfg["eval"].get("validate_every", 0))
        self.last_val = 0
        self.started = False  # set once model.learn has bound the model

    def learning_steps(self) -> int:
        """Env steps since the warm start (what ``--steps`` counts)."""
        return int(self.num_timesteps) - self.warm

    def wall(self) -> float:
        """Training wall time over all sessions, warm start included (s)."""
        return self.state["wall_s"] + time.monotonic() - self.t0

    def _on_training_start(self) -> None:
        self.started = True
        self.last_ckpt = self.last_log = self.learning_steps()
        if self.progress:
            self.bar = tqdm(total=self.end, initial=self.learning_steps(), unit="step",
                            desc=f"{self.run_cfg['name']} learning", dynamic_ncols=True)
        if not self.curve.exists():
            write_atomic(self.curve, CURVE_HEADER)
        self.last_val = self.learning_steps()
        if self.validate_every and not (self.ckpt_dir / VALIDATION_FILE).exists():
            self.validate()

    def _count_episodes(self) -> None:
        for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
            if done:
                self.outcomes.append((bool(info.get("is_success", False)),
                                      bool(info.get("collision", False))))
                if "episode" in info:
                    self.returns.append(float(info["episode"]["r"]))
                self.state["episodes"] = self.state.get("episodes", 0) + 1

    def _on_step(self) -> bool:
        self._count_episodes()
        learned = self.learning_steps()
        run = self.run_cfg
        if self.bar is not None:
            self.bar.update(self.model.n_envs)
        if learned - self.last_log >= run["log_every"]:
            self.last_log = learned
            self._log_row()
        for m in self.milestones:
            if learned >= m and not (self.ckpt_dir / f"model_{m}.zip").exists():
                write_atomic(self.ckpt_dir / f"model_{m}.zip", self.model.save)
        if self.validate_every and learned // self.validate_every > \
                self.last_val // self.validate_every:
            self.validate()
        every, every_s = run["checkpoint_every"], float(run["checkpoint_every_s"])
        if (learned // every > self.last_ckpt // every
                or (every_s > 0 and time.monotonic() - self.last_ckpt_t >= every_s)):
            self.checkpoint()
        return learned < self.end  # False: the run's end (stop_at) reached; SB3 stops

    def _rates(self) -> tuple[float, float, float]:
        if not self.outcomes:
            return math.nan, math.nan, math.nan
        arr = np.array(self.outcomes, dtype=float)
        ret = float(np.mean(self.returns)) if self.returns else math.nan
        return float(arr[:, 0].mean()), float(arr[:, 1].mean()), ret

    def _log_row(self) -> None:
        sr, cr, ret = self._rates()
        with self.curve.open("a") as fh:
            fh.write(f"{self.num_timesteps},{self.wall():.1f},{self.state.get('episodes', 0)},"
                     f"{sr:.3f},{cr:.3f},{ret:.3f},{self.learning_steps()}\n")
        if self.bar is not None:
            self.bar.set_postfix(success=f"{sr:.2f}", collision=f"{cr:.2f}")
        log.info("%s: %d learning steps (+%d warm start), success %.2f, collision %.2f, "
                 "return %.2f", self.run_cfg["name"], self.learning_steps(), self.warm, sr, cr,
                 ret)

    def validate(self) -> None:
        """Validation episodes of the deterministic policy; keep the best policy."""
        self.last_val = learned = self.learning_steps()
        row = validate_policy(self.model, self.cfg)
        path = self.ckpt_dir / VALIDATION_FILE
        old = path.read_text() if path.exists() else VALIDATION_HEADER
        write_atomic(path, old + f"{learned},{self.wall():.1f},{row['success_rate']:.4f},"
                     f"{row['collision_rate']:.4f},{row['score']:.4f}\n")
        best = self.state.get("best")
        if best is None or row["score"] > best["score"]:
            self.state["best"] = {"learning_steps": learned, **row}
            write_atomic(self.ckpt_dir / BEST_POLICY_FILE,
                         lambda tmp: torch.save(self.model.policy.state_dict(), tmp))
        best = self.state["best"]
        log.info("%s: validation at %d learning steps: success %.3f, collision %.3f "
                 "(best %.3f at %d)", self.run_cfg["name"], learned, row["success_rate"],
                 row["collision_rate"], best["score"], best["learning_steps"])

    def checkpoint(self) -> None:
        """Write model, replay buffer and state to the checkpoint folder (all or nothing)."""
        learned = self.learning_steps()
        snap = {**self.state, "steps": int(self.num_timesteps),
                "learning_steps": learned, "wall_s": round(self.wall(), 1)}

        def written() -> None:  # only a complete set counts as this step's checkpoint
            self.last_ckpt, self.last_ckpt_t = learned, time.monotonic()

        write_checkpoint(self.model, self.ckpt_dir, snap,
                         bool(self.run_cfg["save_replay_buffer"]), on_written=written)
        log.info("%s: checkpoint at %d learning steps in %s", self.run_cfg["name"], learned,
                 self.ckpt_dir)

    def _on_training_end(self) -> None:
        if self.learning_steps() > self.last_log:  # the run's end gets its curve row,
            self.last_log = self.learning_steps()  # on a log_every multiple or not
            self._log_row()
        if self.bar is not None:
            self.bar.close()
