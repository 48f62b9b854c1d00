"""An image cannot switch safety off quietly (issue 34, item 6).

Each edit below recomputes the checksum, so only the meaning can refuse it:
a weakened or disabled interlock at load (unless an ablation asks for it),
and the arm's sphere count, the observation's obstacle count and the
observation layout version where a planner loads the image.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from armreflex.common.files import models_dir
from armreflex.hw_model.image import (
    ImageError,
    _digest,
    check_planner_image,
    load_image,
    load_planner_image,
    random_image,
)
from armreflex.hw_model.interlock import InterlockConfig, weakness
from armreflex.sim.kinematics import N_SPHERES, SPHERE_RADII_M
from armreflex.sw.observation import K_OBSTACLES, OBS_LAYOUT_VERSION

SHIPPED = models_dir() / "local_sac_image.npz"
needs_shipped = pytest.mark.skipif(not SHIPPED.is_file(), reason="no shipped image")
PLANNER = {"obs_layout_version": OBS_LAYOUT_VERSION, "n_spheres": N_SPHERES,
           "n_obstacles": K_OBSTACLES}


def rewrite(src, dst, **fields):
    """Copy an image with header fields replaced and the checksum recomputed."""
    with np.load(src, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    header = json.loads(arrays.pop("header").tobytes())
    header.pop("sha256")
    header.update(fields)
    header["sha256"] = _digest(header, arrays)
    blob = np.frombuffer(json.dumps(header, sort_keys=True).encode(), dtype=np.uint8)
    np.savez(dst, header=blob, **arrays)
    return dst


def refusal(path, planner: bool = False) -> str:
    """The one-line message that refuses ``path`` (at load, or at a planner's load)."""
    with pytest.raises(ImageError) as exc:
        if planner:
            load_planner_image(path, **PLANNER)
        else:
            load_image(path)
    msg = str(exc.value)
    assert "\n" not in msg and str(path) in msg
    return msg


@needs_shipped
def test_shipped_image_passes_every_check():
    img = load_planner_image(SHIPPED, **PLANNER, sphere_radii_m=tuple(SPHERE_RADII_M))
    assert weakness(img.interlock, img.pos_frac) is None


@needs_shipped
@pytest.mark.parametrize(("fields", "needle"), [
    ({"stop_sq": [0, 0]}, "stop_distance_m = 0 is below the shipped 0.12 (the check is off)"),
    ({"stop_sq": [0, 0], "slow_sq": [0, 0]}, "the check is off"),
    ({"stop_sq": [491 ** 2, 0]}, "stop_distance_m"),  # one grid step under 0.12 m
    ({"slow_sq": [700 ** 2, 0]}, "slow_distance_m"),
    ({"slow_factor": 32768}, "slow_factor = 1 is above the shipped 0.5"),
])
def test_weakened_interlock_is_refused_unless_an_ablation_asks(tmp_path, fields, needle):
    path = rewrite(SHIPPED, tmp_path / "weak.npz", **fields)
    msg = refusal(path)
    assert "interlock weakened" in msg and needle in msg and "allow_weak_interlock" in msg
    img = load_image(path, allow_weak_interlock=True)  # the ablation's explicit request
    assert img.sha256() != load_image(SHIPPED).sha256()


@needs_shipped
def test_stronger_interlock_loads(tmp_path):
    path = rewrite(SHIPPED, tmp_path / "strong.npz", stop_sq=[600 ** 2, 300 ** 2],
                   slow_sq=[900 ** 2, 400 ** 2], slow_factor=8192)
    assert load_image(path).interlock.checks_predicted


@needs_shipped
@pytest.mark.parametrize(("fields", "needle"), [
    ({"n_spheres": N_SPHERES + 1}, f"n_spheres = {N_SPHERES + 1}, the arm model has "
                                   f"{N_SPHERES}"),
    ({"n_obstacles": K_OBSTACLES - 1}, f"n_obstacles = {K_OBSTACLES - 1}, the observation has "
                                       f"{K_OBSTACLES}"),
    ({"obs_layout_version": 1}, f"built for observation layout v1, this code encodes "
                                f"v{OBS_LAYOUT_VERSION}"),
])
def test_planner_refuses_counts_and_layout_of_other_code(tmp_path, fields, needle):
    path = rewrite(SHIPPED, tmp_path / "other.npz", **fields)
    load_image(path)  # a consistent image by itself ...
    assert needle in refusal(path, planner=True)  # ... but not for this planner


@needs_shipped
def test_the_controller_loads_through_the_planner_check(tmp_path):
    from armreflex.sw.controller import SPECS, HRLController

    models = tmp_path / "models"
    shutil.copytree(models_dir(), models, ignore=shutil.ignore_patterns(
        "experiments", "seeds", "*.ckpt", "*.zip"))
    rewrite(SHIPPED, models / SPECS["hrl"].image, n_spheres=N_SPHERES + 1)
    with pytest.raises(ImageError, match="the arm model has"):
        HRLController.shipped("hrl", models=models)
    rewrite(SHIPPED, models / SPECS["hrl"].image, stop_sq=[0, 0])
    with pytest.raises(ImageError, match="interlock weakened"):
        HRLController.shipped("hrl-nointerlock", models=models)  # its ablation is the inputs


def _ssm_image(**kw):
    cfg = InterlockConfig(mode="ssm", n_spheres=2, n_obstacles=1, sphere_radii_m=(0.1, 0.08),
                          **kw)
    return random_image(4, (4,), 0, act_dim=2, interlock=cfg)


@pytest.mark.parametrize(("kw", "needle"), [
    ({"margin_m": 0.0}, "margin_m = 0 is below the shipped 0.02 (the check is off)"),
    ({"reaction_time_s": 0.01}, "reaction_time_s = 0.01 is below the shipped 0.02"),
    ({"stop_time_s": 0.0}, "stop_time_s"),
    ({"slow_margin_m": 0.01}, "slow_margin_m"),
    ({"obstacle_radius_m": 0.03}, "obstacle_radius_m"),
    ({"slow_factor": 0.9}, "slow_factor"),
])
def test_weakened_ssm_is_refused(tmp_path, kw, needle):
    path = _ssm_image(**kw).save(tmp_path / "ssm.npz")
    assert needle in refusal(path)
    assert load_image(path, allow_weak_interlock=True).ssm is not None


def test_ssm_at_or_above_the_defaults_loads(tmp_path):
    img = _ssm_image(reaction_time_s=0.08, min_closing_speed_mps=1.6, retreat=False)
    assert load_image(img.save(tmp_path / "ssm.npz")).ssm == img.ssm


def test_ssm_sphere_radii_checked_against_the_arm(tmp_path):
    img = _ssm_image()
    check_planner_image(img, "x", obs_layout_version=1, n_spheres=2, n_obstacles=1,
                        sphere_radii_m=(0.1, 0.08))
    with pytest.raises(ImageError, match=r"sphere_radius\[1\] = 0.0801 m is below the arm's"):
        check_planner_image(img, "x", obs_layout_version=1, n_spheres=2, n_obstacles=1,
                            sphere_radii_m=(0.1, 0.09))


@pytest.mark.parametrize(("edit", "needle"), [
    (lambda h: h.update(format_version=1), "'ssm' needs format_version 3"),
    (lambda h: h["ssm"].pop("margin"), "'margin' is missing"),
    (lambda h: h["ssm"].update(sphere_radius=[410]), "1 radii for 2 spheres"),
    (lambda h: h["ssm"].update(retreat=2), "retreat"),
    (lambda h: h["ssm"].update(stop_us=2_000_000), "stop_us"),
    (lambda h: h.pop("ssm"), "needs header object 'ssm'"),
])
def test_ssm_header_edits_are_refused(tmp_path, edit, needle):
    src = _ssm_image().save(tmp_path / "ssm.npz")
    with np.load(src, allow_pickle=False) as z:
        header = json.loads(z["header"].tobytes())
    header.pop("sha256")
    edit(header)
    path = rewrite(src, tmp_path / "edited.npz", **header)
    if "ssm" not in header:  # rewrite() only adds fields: drop the key by hand
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        h = json.loads(arrays.pop("header").tobytes())
        h.pop("ssm")
        h.pop("sha256")
        h["sha256"] = _digest(h, arrays)
        np.savez(path, header=np.frombuffer(json.dumps(h, sort_keys=True).encode(), np.uint8),
                 **arrays)
    assert needle in refusal(path)
