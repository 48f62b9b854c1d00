"""The local layer's observation vector: the one definition of its layout.

Every consumer (the training env, the HRL controller, the quantiser and the
accelerator backends) builds observations through :func:`encode` and reads the
layout from :data:`LAYOUT`. Nothing else rebuilds the vector by hand.

Layout version 2 (``OBS_DIM`` = 69 values, ``float32``), in order:

====================  =====  ======================  ========================
field                 size   unit (raw)              normalisation
====================  =====  ======================  ========================
``q``                 6      rad                     ÷ π
``ee_to_waypoint``    3      m (waypoint − EE)       ÷ 0.5
``dq_hint``           6      rad per decision        the APF joint step, ÷ max_dq
``obstacles``         5×10   see below               see below
``clearance``         1      m                       ÷ 0.5
``fuzzy_weights``     3      1 (w1, w2, w3)          none
====================  =====  ======================  ========================

Each of the ``K_OBSTACLES`` = 5 nearest obstacles (nearest by surface
distance to the arm; the table top is one of them, a static obstacle, see
:mod:`armreflex.sw.local_obs`) contributes 10 values:

* ``rel`` (3): closest obstacle point − closest arm point, m, ÷ 1.0. Its norm
  is the surface distance, so static boxes and moving spheres share one form.
* ``vel`` (3): obstacle velocity, m/s, ÷ 0.5.
* ``pred_rel`` (3): ``rel`` shifted by the predicted displacement of the
  obstacle at the prediction horizon (0.5 s), m, ÷ 1.0.
* ``present`` (1): 1 for a real obstacle, 0 for padding. Padding rows are
  ``rel = pred_rel = (0, 0, PAD_DISTANCE_M)`` and ``vel = 0``.

After normalisation every value is clipped to ±``CLIP``, which the
accelerator's input format must represent.

``clearance`` is the smallest surface distance of the arm to an obstacle or
the table.

``dq_hint`` is the artificial-potential-field joint step
(:func:`armreflex.sw.apf.apf_step`): attraction of the end effector to
the waypoint through a damped pseudo-inverse of the Jacobian, plus Khatib
repulsion from every obstacle within d0 = 0.5 m of the arm and from the
table top within 0.1 m, at the current closest points. (Repelling from
predicted points flips the normal when an obstacle's predicted position lies
beyond the arm, and doubled the hint follower's collisions; the prediction
reaches the policy through ``pred_rel``.)
This is the paper's potential-field term given to the policy as an input, not
only as a reward (eq. 8): the policy is free to ignore it, and warm-starting
the actor on it makes SAC training fit this CPU's budget. Version 1 had the
attraction only. The table entered the obstacle rows, the clearance and the
hint without a version change (the vector's fields, units and scales are the
same; what the world shows in them grew): policies trained before it had
never seen the table.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

OBS_LAYOUT_VERSION = 2
K_OBSTACLES = 5
CLIP = 4.0
PAD_DISTANCE_M = 2.0

Q_SCALE = 1.0 / np.pi
POS_SCALE = 1.0 / 0.5
REL_SCALE = 1.0
VEL_SCALE = 1.0 / 0.5
CLEARANCE_SCALE = 1.0 / 0.5


@dataclass(frozen=True)
class Field:
    """One named slice of the observation vector.

    Parameters
    ----------
    name : str
        Field name.
    start : int
        First index in the vector.
    size : int
        Number of values.
    unit : str
        Unit of the raw value before normalisation.
    """

    name: str
    start: int
    size: int
    unit: str

    @property
    def slice(self) -> slice:
        """The slice of the observation vector holding this field."""
        return slice(self.start, self.start + self.size)


def _build_layout() -> tuple[Field, ...]:
    spec = [
        ("q", 6, "rad / pi"),
        ("ee_to_waypoint", 3, "m / 0.5"),
        ("dq_hint", 6, "rad / max_dq"),
    ]
    for k in range(K_OBSTACLES):
        spec += [
            (f"obs{k}_rel", 3, "m"),
            (f"obs{k}_vel", 3, "m/s / 0.5"),
            (f"obs{k}_pred_rel", 3, "m"),
            (f"obs{k}_present", 1, "flag"),
        ]
    spec += [("clearance", 1, "m / 0.5"), ("fuzzy_weights", 3, "1")]
    fields, start = [], 0
    for name, size, unit in spec:
        fields.append(Field(name, start, size, unit))
        start += size
    return tuple(fields)


LAYOUT: tuple[Field, ...] = _build_layout()
OBS_DIM: int = LAYOUT[-1].start + LAYOUT[-1].size
FIELDS: dict[str, Field] = {f.name: f for f in LAYOUT}
OBSTACLE_BLOCK = 10


def nearest_obstacles(obstacle_rel_m: np.ndarray) -> np.ndarray:
    """The one nearest-obstacle rule: obstacle indices by surface distance, nearest first.

    Parameters
    ----------
    obstacle_rel_m : ndarray, shape (N, 3)
        Closest obstacle point minus closest arm point, per obstacle, m; its
        norm is the surface distance.

    Returns
    -------
    ndarray of int, shape (N,)
        A stable ordering (ties keep the input order). The observation takes
        the first ``K_OBSTACLES``; the interlock the first moving ones
        (:class:`armreflex.sw.local_obs.LocalObserver`).
    """
    rel = np.asarray(obstacle_rel_m, dtype=np.float64).reshape(-1, 3)
    # np.linalg.norm(rel, axis=1)'s own reduction, without its wrapper
    return np.argsort(np.sqrt(np.add.reduce(rel * rel, axis=1)), kind="stable")


_PAD_BLOCK = np.array([0.0, 0.0, PAD_DISTANCE_M * REL_SCALE, 0.0, 0.0, 0.0,
                       0.0, 0.0, PAD_DISTANCE_M * REL_SCALE, 0.0])
# the fields' slices, looked up once (encode runs every decision)
_Q, _WP, _HINT = FIELDS["q"].slice, FIELDS["ee_to_waypoint"].slice, FIELDS["dq_hint"].slice
_BLOCKS = slice(FIELDS["obs0_rel"].start, FIELDS["obs0_rel"].start + K_OBSTACLES * OBSTACLE_BLOCK)
_CLEARANCE, _WEIGHTS = FIELDS["clearance"].start, FIELDS["fuzzy_weights"].slice


def _scale_vector() -> np.ndarray:
    """Each value's normalisation factor (``dq_hint`` is divided by ``max_dq`` apart: 1)."""
    scale = np.ones(OBS_DIM)
    scale[_Q] = Q_SCALE
    scale[_WP] = POS_SCALE
    block = np.array([REL_SCALE] * 3 + [VEL_SCALE] * 3 + [REL_SCALE] * 3 + [1.0])
    scale[_BLOCKS] = np.tile(block, K_OBSTACLES)
    scale[_CLEARANCE] = CLEARANCE_SCALE
    return scale


_SCALE = _scale_vector()
_PAD_RAW = np.array([0.0, 0.0, PAD_DISTANCE_M, 0.0, 0.0, 0.0, 0.0, 0.0, PAD_DISTANCE_M, 0.0])
"""A padding row before the scaling: ``_PAD_RAW · scale`` is :data:`_PAD_BLOCK`, bit for bit."""


def encode(
    q: np.ndarray,
    ee_pos: np.ndarray,
    waypoint: np.ndarray,
    dq_hint_rad: np.ndarray,
    obstacle_rel_m: np.ndarray,
    obstacle_vel_mps: np.ndarray,
    obstacle_pred_disp_m: np.ndarray,
    clearance_m: float,
    fuzzy_weights: np.ndarray,
    max_dq_rad: float = 0.1,
    order: np.ndarray | None = None,
) -> np.ndarray:
    """Build one normalised observation vector.

    Parameters
    ----------
    q : ndarray, shape (6,)
        Joint angles, rad.
    ee_pos, waypoint : ndarray, shape (3,)
        End-effector position and current waypoint, m, world frame.
    dq_hint_rad : ndarray, shape (6,)
        The APF joint step (:func:`armreflex.sw.apf.apf_step`), rad.
    obstacle_rel_m : ndarray, shape (N, 3)
        Closest obstacle point minus closest arm point, per obstacle, m.
    obstacle_vel_mps : ndarray, shape (N, 3)
        Obstacle velocities, m/s.
    obstacle_pred_disp_m : ndarray, shape (N, 3)
        Predicted obstacle displacement at the prediction horizon, m
        (zeros for the "no prediction" ablation).
    clearance_m : float
        Current minimum distance of the arm to an obstacle or the table, m.
    fuzzy_weights : ndarray, shape (3,)
        (w1, w2, w3) from the fuzzy controller.
    max_dq_rad : float
        Per-decision joint step bound, rad.
    order : ndarray of int, optional
        :func:`nearest_obstacles` of ``obstacle_rel_m`` when the caller has it.

    Returns
    -------
    ndarray, shape (OBS_DIM,), float32
    """
    # the raw values are written in place into one vector and normalised by one product
    # (each value's product is the one a field-by-field encoder would make, so the same
    # bits); np.minimum/np.maximum are np.clip's values without its wrapper
    raw = np.empty(OBS_DIM, dtype=np.float64)
    raw[_Q] = np.asarray(q, dtype=np.float64)
    np.subtract(np.asarray(waypoint, dtype=np.float64), np.asarray(ee_pos, dtype=np.float64),
                out=raw[_WP])
    hint = np.maximum(np.asarray(dq_hint_rad, dtype=np.float64), -max_dq_rad)
    np.divide(np.minimum(hint, max_dq_rad, out=hint), max_dq_rad, out=raw[_HINT])

    rel = np.asarray(obstacle_rel_m, dtype=np.float64).reshape(-1, 3)
    vel = np.asarray(obstacle_vel_mps, dtype=np.float64).reshape(-1, 3)
    disp = np.asarray(obstacle_pred_disp_m, dtype=np.float64).reshape(-1, 3)
    if order is None:
        order = nearest_obstacles(rel)
    order = np.asarray(order)[:K_OBSTACLES]
    n = len(order)
    blocks = raw[_BLOCKS].reshape(K_OBSTACLES, OBSTACLE_BLOCK)
    rel_k = rel[order]
    blocks[:n, 0:3] = rel_k
    blocks[:n, 3:6] = vel[order]
    np.add(rel_k, disp[order], out=blocks[:n, 6:9])
    blocks[:n, 9] = 1.0
    blocks[n:] = _PAD_RAW
    raw[_CLEARANCE] = float(clearance_m)
    raw[_WEIGHTS] = np.asarray(fuzzy_weights, dtype=np.float64)
    raw *= _SCALE
    np.maximum(raw, -CLIP, out=raw)
    return np.minimum(raw, CLIP, out=raw).astype(np.float32)
