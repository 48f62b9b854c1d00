"""``armreflex quantize``: a trained SAC (or DDPG) actor → an accelerator image.

1. The float actor is read from its exported ``.npz`` (``sw.policy_io``; for
   an SB3 ``.zip`` the ``.npz`` written beside it at training time).
2. Calibration observations come from seeded closed-loop episodes of the
   float actor in the kinematic world (the same encoder as training), so the
   hidden-layer formats are chosen on the inputs the actor really sees.
3. :func:`armreflex.hw_model.image.image_from_float` quantises it, with the
   shipped :class:`~armreflex.hw_model.interlock.InterlockConfig` (``INTERLOCK``).
   A residual actor (head ``"residual"``: the action adds the observation's
   ``dq_hint``) keeps its gain and hint index in the image, and its hint
   inputs get ``input_offset`` 0 and the scale that makes a hint word an
   action word (:func:`~armreflex.hw_model.image.residual_input_scale`), so the
   accelerator's residual add needs no multiplier.
4. Two measurements on the same seeds: the action error between float and
   fixed point over the calibration and held-out observations, and the
   closed-loop success of the float and the fixed backend (dynamic physics).

The image and a JSON report beside it (``<image>.json``) are written atomically.
"""

from __future__ import annotations

import argparse
import hashlib
import logging
import time
from pathlib import Path

import numpy as np
from armreflex.common.files import write_json
from armreflex.hw_model import formats as fmt
from armreflex.hw_model import mlp as hwm
from armreflex.hw_model.image import AcceleratorImage, image_from_float, residual_input_scale
from armreflex.hw_model.interlock import InterlockConfig
from armreflex.sim import kinematics as kin
from armreflex.sim.metrics import aggregate
from armreflex.sim.scene import load_scene
from armreflex.sw.controller import HRLController, spec_for_actor
from armreflex.sw.observation import OBS_LAYOUT_VERSION
from armreflex.sw.policy_io import MLPPolicy

logger = logging.getLogger(__name__)

# The interlock: InterlockConfig's defaults (hw_model/interlock.py) are the shipped
# settings, centre to centre (they include both radii; arm spheres are 0.064-0.100 m,
# moving obstacles 0.05-0.07 m). Chosen on a 20-episode probe of the dynamic scene
# (seeds 0-19, the full HRL, fixed backend):
#   no interlock                          85 % success, 5 % collisions
#   stop 0.19, slow 0.26, pred-slow 0.22  70 % / 25 % (holding still lets obstacles hit)
#   slow 0.20 only                        90 % / 0 %
#   stop 0.12, slow 0.20                  90 % / 0 %   <- shipped
#   stop 0.12, slow 0.20, pred-slow 0.20  85 % / 0 %
# "Stop" holds the arm, which cannot dodge an obstacle that keeps coming, so it is
# kept for near contact only; "slow" halves every joint step near an obstacle.
INTERLOCK = InterlockConfig(n_spheres=kin.N_SPHERES)
CALIBRATION_SCENES = ("static", "dynamic", "assembly", "warehouse", "narrow", "welding")
INPUT_SCALE = float(1 << 12)  # Q3.12 observation words (the image's input format)
ACTION_FRAC = 15  # Q0.15 rad actions
QUANTISABLE_HEADS = ("tanh", "residual")


class QuantizeError(ValueError):
    """The model file cannot be quantised."""


def _actor_file(path: Path) -> Path:
    """The policy ``.npz`` of a model: itself, or the one exported beside an SB3 ``.zip``."""
    return path if path.suffix == ".npz" else path.with_suffix(".npz")


def load_float_actor(model: str | Path) -> MLPPolicy:
    """The float actor of an SB3 ``.zip`` (via its exported ``.npz``) or a policy ``.npz``."""
    path = Path(model)
    npz = _actor_file(path)
    if not path.exists():
        raise QuantizeError(f"{path}: no such model file")
    if not npz.is_file():
        raise QuantizeError(f"{path}: no exported actor {npz.name} beside it (retrain or export)")
    actor = MLPPolicy.load(npz)
    if actor.head not in QUANTISABLE_HEADS:
        raise QuantizeError(f"{npz}: head {actor.head!r} is not a continuous tanh actor "
                            "(nor a residual one)")
    return actor


def actor_description(model: str | Path) -> str:
    """An image's description of its actor: file name and content hash, not the folder.

    So an actor quantised from another folder (a staging folder, a fresh clone)
    gives the same image bytes, and the bench's cells of that image stay valid.

    Parameters
    ----------
    model : str or Path
        The SB3 ``.zip`` or policy ``.npz`` given to ``armreflex quantize``.

    Returns
    -------
    str
        ``quantised from <name>.npz (sha256 <first 16 hex digits>)``.
    """
    npz = _actor_file(Path(model))
    digest = hashlib.sha256(npz.read_bytes()).hexdigest()[:16]
    return f"quantised from {npz.name} (sha256 {digest})"


def residual_of(actor: MLPPolicy) -> tuple[float, int]:
    """``(residual_gain, residual_index)`` of a residual actor, ``(0.0, -1)`` otherwise.

    Parameters
    ----------
    actor : MLPPolicy
        The float actor.

    Returns
    -------
    (float, int)
    """
    if getattr(actor, "head", "tanh") != "residual":
        return 0.0, -1
    gain = float(getattr(actor, "residual_gain", 0.0))
    index = int(getattr(actor, "residual_index", -1))
    if not 0.0 < gain <= fmt.RESIDUAL_GAIN_MAX or index < 0:
        raise QuantizeError(f"residual actor with residual_gain {gain!r} and residual_index "
                            f"{index!r}: need a gain in (0, {fmt.RESIDUAL_GAIN_MAX}] and an "
                            f"index >= 0")
    return gain, index


def input_scale(actor: MLPPolicy) -> np.ndarray:
    """Per-input ``input_scale``: Q3.12, and the action format at a residual actor's hint.

    Parameters
    ----------
    actor : MLPPolicy
        The float actor.

    Returns
    -------
    ndarray (D,)
        ``2**12`` everywhere except a residual actor's hint inputs, which get
        ``action_scale · 2**15`` (:func:`~armreflex.hw_model.image.residual_input_scale`).
    """
    scale = np.full(actor.obs_dim, INPUT_SCALE)
    _, index = residual_of(actor)
    if index >= 0:
        scale[index:index + actor.act_dim] = residual_input_scale(actor.action_scale,
                                                                   ACTION_FRAC)
    return scale


def calibration_observations(actor: MLPPolicy, episodes: int, seed: int) -> np.ndarray:
    """Observations met by the float actor in seeded kinematic episodes over all scenes."""
    from armreflex.sim.world import World, WorldConfig  # deferred: pybullet, only for episodes

    spec = spec_for_actor(actor)
    world = World(WorldConfig(kinematic=True))
    ctl = HRLController(spec, actor, None, backend="float")
    out: list[np.ndarray] = []
    try:
        for k in range(episodes):
            world.reset(CALIBRATION_SCENES[k % len(CALIBRATION_SCENES)], seed + k)
            ctl.reset(world)
            while not world.done:
                world.step(ctl.act(world))
                out.append(ctl.last_obs)
    finally:
        world.close()
        ctl.close()
    return np.array(out)


def quantize(actor: MLPPolicy, calibration_x: np.ndarray, description: str,
             interlock: InterlockConfig = INTERLOCK) -> AcceleratorImage:
    """Quantise a float actor with the project's interlock configuration.

    Parameters
    ----------
    actor : MLPPolicy
        The float actor (tanh or residual head; a residual actor's hint inputs
        get the scale of :func:`input_scale` and ``input_offset`` 0).
    calibration_x : ndarray (B, D)
        Observations for the hidden-layer formats.
    description : str
        Stored in the image.
    interlock : InterlockConfig
        The interlock written into the image (by default the shipped one).

    Returns
    -------
    AcceleratorImage
    """
    gain, index = residual_of(actor)
    return image_from_float(
        actor.weights, actor.biases, OBS_LAYOUT_VERSION, input_scale(actor), 0.0,
        interlock=interlock, action_max_rad=actor.action_scale, action_frac=ACTION_FRAC,
        calibration_x=calibration_x, description=description, residual_gain=gain,
        residual_index=index,
    )


def action_error(actor: MLPPolicy, image: AcceleratorImage, x: np.ndarray) -> dict[str, float]:
    """Float vs fixed-point actor output over observations ``x`` (rad)."""
    fixed = hwm.dequantize_action(image, hwm.forward_int(image, hwm.quantize_input(image, x)))
    err = np.abs(fixed - actor(x.astype(np.float32)))
    return {"max_abs_rad": float(err.max()), "mean_abs_rad": float(err.mean()),
            "p99_abs_rad": float(np.percentile(err, 99)), "n_vectors": len(x)}


def main(args: argparse.Namespace) -> int:
    """Entry point of ``armreflex quantize``."""
    t0 = time.perf_counter()
    actor = load_float_actor(args.model)
    n_calib = max(6, args.episodes if args.calibration_episodes is None
                  else args.calibration_episodes)
    print(f"calibrating on {n_calib} seeded kinematic episodes …")
    calib = calibration_observations(actor, n_calib, args.seed)
    held = calibration_observations(actor, 6, args.seed + 10_000)
    image = quantize(actor, calib, actor_description(args.model))
    out = image.save(args.out)
    report = {
        "model": str(args.model), "image": str(out), "sha256": image.sha256(),
        "layer_sizes": list(image.layer_sizes), "total_macs": image.total_macs,
        "calibration_episodes": n_calib,
        "action_error_calibration": action_error(actor, image, calib),
        "action_error_heldout": action_error(actor, image, held),
    }
    print(f"wrote {out}  ({'→'.join(map(str, image.layer_sizes))}, {image.total_macs} MACs)")
    e = report["action_error_heldout"]
    print(f"action error on {e['n_vectors']} held-out observations: max {e['max_abs_rad']:.2e} "
          f"rad, mean {e['mean_abs_rad']:.2e} rad")
    if args.episodes > 0:
        report["closed_loop"] = closed_loop(args.model, actor, image, args.episodes, args.seed)
        c = report["closed_loop"]
        print(f"closed loop, dynamic scene, {args.episodes} episodes: success float "
              f"{c['float']['success_rate']:.1%}, fixed {c['fixed']['success_rate']:.1%} "
              f"(difference {100 * c['success_difference']:+.1f} points)")
    report["wall_time_s"] = round(time.perf_counter() - t0, 1)
    write_json(Path(out).with_suffix(".json"), report)
    return 0


def closed_loop(model: str, actor: MLPPolicy, image: AcceleratorImage, episodes: int,
                seed: int) -> dict:
    """Success of the float and fixed backends on the same seeded dynamic-scene episodes."""
    # deferred: pybullet (the world, and the episode runner that imports it), only for episodes
    from armreflex.sim.world import World, WorldConfig
    from armreflex.sw.episode import run_episode

    spec = spec_for_actor(actor)
    scene = load_scene("dynamic")
    out = {}
    world = World(WorldConfig())
    try:
        for backend in ("float", "fixed"):
            ctl = HRLController(spec, actor, image, backend=backend)
            ms = [run_episode(world, ctl, scene, seed + k).metrics for k in range(episodes)]
            ctl.close()
            agg = aggregate(ms)
            out[backend] = {k: agg[k] for k in ("success_rate", "collision_rate")}
    finally:
        world.close()
    out["success_difference"] = out["fixed"]["success_rate"] - out["float"]["success_rate"]
    out["episodes"], out["seed"], out["scene"] = episodes, seed, "dynamic"
    return out

