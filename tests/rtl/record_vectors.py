"""Record accelerator test vectors from real sim episodes (run by hand, output committed).

    .venv/bin/python tests/rtl/record_vectors.py --decisions 120 --seed 0

Steps the local-layer env (``armreflex.training.envs.LocalAvoidEnv``, kinematic
world) with the observation's own ``dq_hint`` plus seeded noise, and records
per decision the normalised observation and the interlock input that a
constant-velocity :class:`armreflex.sw.local_obs.LocalObserver` derives from
the same world (the arm-sphere centres and the nearest moving obstacles'
current and predicted positions, under the observer's one nearest-obstacle
rule). The file is read by ``tests/rtl/test_cosim.py::test_recorded_episode_vectors``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from armreflex.hw_model.interlock import InterlockConfig
from armreflex.rtl.harness.vectors import save_recorded
from armreflex.sw import observation as obsmod
from armreflex.sw.local_obs import LocalObserver
from armreflex.training.envs import LocalAvoidEnv


def record(decisions: int, seed: int) -> dict[str, np.ndarray]:
    """Run episodes until ``decisions`` decisions are recorded."""
    env = LocalAvoidEnv()
    safety_observer = LocalObserver("cv", "fixed",
                                    interlock_slots=InterlockConfig().n_obstacles)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    safety_observer.reset()
    rows: dict[str, list] = {"obs": [], "spheres": [], "obstacles": [], "valid": []}
    episode = 0
    while len(rows["obs"]) < decisions:
        _, _, safety = safety_observer.observe(env.world, env.world.goal_pos)
        rows["obs"].append(np.asarray(obs, dtype=np.float64))
        rows["spheres"].append(safety.spheres_m)
        rows["obstacles"].append(safety.obstacles_m)
        rows["valid"].append(safety.valid)
        hint = np.asarray(obs)[obsmod.FIELDS["dq_hint"].slice]
        action = np.clip(hint + rng.normal(0.0, 0.3, 6), -1.0, 1.0)
        obs, _, term, trunc, _ = env.step(action.astype(np.float32))
        if term or trunc:
            episode += 1
            obs, _ = env.reset(seed=seed + episode)
            safety_observer.reset()
    env.close()
    return {k: np.stack(v) for k, v in rows.items()}


def main() -> None:
    """Command line entry."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--decisions", type=int, default=120)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=str(Path(__file__).parent / "vectors" / "episodes_seed0.npz"))
    a = p.parse_args()
    rec = record(a.decisions, a.seed)
    save_recorded(a.out, rec["obs"], rec["spheres"], rec["obstacles"], rec["valid"])
    print(f"wrote {a.out}: {len(rec['obs'])} decisions, S={rec['spheres'].shape[1]}, "
          f"valid points {int(rec['valid'].sum())}")


if __name__ == "__main__":
    main()
