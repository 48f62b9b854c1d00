"""Training throughput of the local SAC layer: the old settings beside the new, one run.

Two settings of ``training/configs/local.toml``, measured in the same process
on the same machine, one after the other:

* **before** (the configs up to 0.x): 4 envs in one process (``DummyVecEnv``),
  a 69-96-96-6 actor, ``gradient_steps = 4`` per step of 4 transitions
  (one update per transition);
* **after** (shipped): 4 env processes (``SubprocVecEnv``), a 69-64-64-6
  actor, ``gradient_steps = 1`` per step of 4 transitions (one update per
  four transitions: on this CPU a SAC update costs several env steps).

For each it times the env alone (random residual actions, resets included)
and SAC updates alone on a filled buffer, and combines them into the
learning rate the training loop sees:
``1 / (1/env_rate + updates_per_transition/update_rate)`` transitions/s.
On a machine busy with other work the absolute figures drop; the ratio of
the two settings, measured back to back, is the number to read. Run::

    .venv/bin/python benchmarks/bench_training.py [--transitions 2000] [--updates 300]
"""

from __future__ import annotations

import argparse
import copy
import time
from pathlib import Path

import numpy as np

SETTINGS = {
    "before": {"n_envs": 4, "vec_env": "dummy", "pi": [96, 96], "gradient_steps": 4},
    "after": {"n_envs": 4, "vec_env": "subproc", "pi": [64, 64], "gradient_steps": 1},
}


def _config(base: dict, setting: dict) -> dict:
    cfg = copy.deepcopy(base)
    cfg["run"].update(n_envs=setting["n_envs"], vec_env=setting["vec_env"])
    cfg["policy"]["pi"] = list(setting["pi"])
    cfg["algo"]["gradient_steps"] = setting["gradient_steps"]
    cfg["algo"]["buffer_size"] = 20000
    return cfg


def measure(cfg: dict, transitions: int, updates: int, seed: int) -> dict[str, float]:
    """Env transitions/s, SAC updates/s and the combined learning rate of one setting."""
    import torch
    from armreflex.training import learners

    torch.set_num_threads(1)
    env = learners.make_vec_env(cfg, seed)
    try:
        model = learners.build_model(cfg, env, seed)
        obs = env.reset()
        rng = np.random.default_rng(seed)
        n = env.num_envs
        t0 = time.perf_counter()
        done = 0
        while done < transitions:
            act = rng.normal(0.0, 0.3, (n, 6)).clip(-1, 1).astype(np.float32)
            new_obs, rew, dones, infos = env.step(act)
            model.replay_buffer.add(obs, new_obs, act, rew, dones, infos)
            obs = new_obs
            done += n
        env_rate = done / (time.perf_counter() - t0)
        model._setup_learn(1, callback=None, reset_num_timesteps=False)
        t0 = time.perf_counter()
        model.train(gradient_steps=updates, batch_size=model.batch_size)
        update_rate = updates / (time.perf_counter() - t0)
    finally:
        env.close()
    per_transition = cfg["algo"]["gradient_steps"] / cfg["run"]["n_envs"]
    learning = 1.0 / (1.0 / env_rate + per_transition / update_rate)
    return {"env_transitions_per_s": env_rate, "updates_per_s": update_rate,
            "updates_per_transition": per_transition, "learning_transitions_per_s": learning}


def main() -> None:
    """Measure both settings and print the table and the ratio."""
    from armreflex.training import learners

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="training/configs/local.toml")
    ap.add_argument("--transitions", type=int, default=2000)
    ap.add_argument("--updates", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    base = learners.load_config(args.config)
    out = {name: measure(_config(base, s), args.transitions, args.updates, args.seed)
           for name, s in SETTINGS.items()}
    print("| setting | env transitions/s | SAC updates/s | updates/transition "
          "| learning transitions/s |")
    print("|---|---|---|---|---|")
    for name, r in out.items():
        print(f"| {name} | {r['env_transitions_per_s']:.0f} | {r['updates_per_s']:.0f} | "
              f"{r['updates_per_transition']:.2f} | {r['learning_transitions_per_s']:.0f} |")
    ratio = out["after"]["learning_transitions_per_s"] / out["before"]["learning_transitions_per_s"]
    print(f"after / before: {ratio:.2f}x learning transitions/s")
    if args.json:
        from armreflex.common.files import write_json

        write_json(args.json, {**out, "ratio_after_before": ratio})


if __name__ == "__main__":
    main()
