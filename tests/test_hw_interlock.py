"""hw_model interlock: InterlockConfig, Status, threshold semantics and the gate."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from armreflex.hw_model import interlock as il
from armreflex.hw_model.image import image_from_float, random_float_actor, random_image
from armreflex.hw_model.interlock import InterlockConfig, Status


def test_model_threshold_semantics():
    img = random_image(4, (4,), 0, n_spheres=1, n_obstacles=1, act_dim=2)
    stop = img.stop_sq[0]
    r = int(np.sqrt(stop))
    assert r * r == stop
    sph = np.zeros((3, 1, 3), dtype=np.int64)
    obs = np.full((3, 2, 1, 3), 30000, dtype=np.int64)
    obs[:, 0, 0] = [[r, 0, 0], [r - 1, 0, 0], [r + 1, 0, 0]]
    st, d2 = il.interlock(img, sph, obs, np.array([[[1], [0]]] * 3, dtype=bool))
    assert list(st) == [Status.SLOW, Status.STOP, Status.SLOW]
    assert list(d2) == [r * r, (r - 1) ** 2, (r + 1) ** 2]
    st, d2 = il.interlock(img, sph, obs, np.zeros((3, 2, 1), dtype=bool))
    assert list(st) == [Status.OK] * 3 and list(d2) == [il.D2_NONE] * 3
    a = np.array([[1000, -1000], [1000, -1000], [1000, -1]])
    g = il.gate(img, a, np.array([Status.OK, Status.STOP, Status.SLOW]))
    assert g.tolist() == [[1000, -1000], [0, 0], [500, 0]]


def test_status_enum_and_aliases():
    assert [int(s) for s in Status] == [0, 1, 2]
    assert (il.STATUS_OK, il.STATUS_SLOW, il.STATUS_STOP) == (Status.OK, Status.SLOW, Status.STOP)
    from armreflex.hw_model import image

    assert image.STATUS_SLOW is Status.SLOW  # the controller's import keeps working


def test_default_config_is_the_shipped_one():
    cfg = InterlockConfig()
    assert (cfg.stop_distance_m, cfg.slow_distance_m) == (0.12, 0.20)
    assert (cfg.pred_stop_distance_m, cfg.pred_slow_distance_m) == (0.0, 0.0)
    assert (cfg.slow_factor, cfg.n_spheres, cfg.n_obstacles) == (0.5, 12, 5)
    assert cfg.checks_current and not cfg.checks_predicted
    assert cfg.stop_sq(12) == (492 ** 2, 0) and cfg.slow_sq(12) == (819 ** 2, 0)
    assert cfg.slow_factor_q15 == 16384


def test_image_carries_its_config():
    cfg = InterlockConfig(stop_distance_m=0.1, slow_distance_m=0.3, pred_stop_distance_m=0.05,
                          pred_slow_distance_m=0.25, slow_factor=0.25, n_spheres=4,
                          n_obstacles=3)
    w, b = random_float_actor((5, 4, 2), seed=0)
    img = image_from_float(w, b, 1, interlock=cfg)
    assert img.interlock == cfg.on_grid(img.pos_frac)
    assert img.interlock != InterlockConfig().on_grid(img.pos_frac)
    assert (img.stop_sq, img.slow_sq) == (cfg.stop_sq(img.pos_frac), cfg.slow_sq(img.pos_frac))
    assert (img.n_spheres, img.n_obstacles, img.slow_factor) == (4, 3, 8192)
    # integers -> config -> integers is the identity
    back = img.interlock
    assert (back.stop_sq(img.pos_frac), back.slow_sq(img.pos_frac)) == (img.stop_sq, img.slow_sq)
    # the n_spheres / n_obstacles shorthand overrides only the counts
    img2 = image_from_float(w, b, 1, interlock=cfg, n_spheres=2, n_obstacles=1)
    assert img2.interlock == dataclasses.replace(cfg.on_grid(12), n_spheres=2, n_obstacles=1)


@pytest.mark.parametrize(
    ("field", "value"),
    [("stop_distance_m", -0.1), ("slow_distance_m", float("nan")), ("stop_distance_m", 0.5),
     ("pred_stop_distance_m", 0.1), ("slow_factor", 1.5), ("n_spheres", 0),
     ("n_obstacles", 65), ("n_spheres", 2.0), ("slow_distance_m", True)],
)
def test_bad_config_is_refused_in_one_line(field, value):
    with pytest.raises(ValueError, match=field) as exc:
        InterlockConfig(**{field: value})
    assert "\n" not in str(exc.value)
