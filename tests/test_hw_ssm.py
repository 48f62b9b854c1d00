"""hw_model's speed-and-separation interlock: the integer rule, its boundaries, its meaning."""

from __future__ import annotations

import math

import numpy as np
import pytest
from armreflex.hw_model import codec
from armreflex.hw_model import interlock as il
from armreflex.hw_model.image import AcceleratorImage, load_image, random_image
from armreflex.hw_model.interlock import InterlockConfig, Status

RADII = (0.10, 0.09, 0.08)


def ssm_image(n_spheres: int = 3, n_obstacles: int = 2, **kw) -> AcceleratorImage:
    cfg = InterlockConfig(mode="ssm", n_spheres=n_spheres, n_obstacles=n_obstacles,
                          sphere_radii_m=tuple(RADII[i % 3] for i in range(n_spheres)), **kw)
    return random_image(4, (4,), 0, act_dim=2, interlock=cfg)


def reference_status(img, s, w, o, u, v) -> tuple[int, int]:
    """The rule written out pair by pair in Python integers (module docstring of interlock)."""
    f = img.ssm
    dmin = f.floor_reach(img.pos_frac)
    stop = slow = False
    best = il.D2_NONE
    for j in range(img.n_obstacles):
        if not v[j]:
            continue
        for i in range(img.n_spheres):
            e = [int(s[i][a]) - int(o[j][a]) for a in range(3)]
            d2 = sum(x * x for x in e)
            best = min(best, d2)
            L = math.isqrt(d2)
            A = f.sphere_radius[i] + f.obstacle_radius + f.margin + math.isqrt(
                sum(int(x) ** 2 for x in w[i]))
            c = sum(int(u[j][a]) * e[a] for a in range(3))
            g = sum(int(w[i][a]) * e[a] for a in range(3))
            q, qs = L - A, L - A - f.slow_margin
            if (q < dmin or q * L < c) and not (f.retreat and g > 0):
                stop = True
            if qs < dmin or qs * L < c:
                slow = True
    return (Status.STOP if stop else Status.SLOW if slow else Status.OK), best


def random_case(img, rng, n):
    S, M = img.n_spheres, img.n_obstacles
    s = rng.integers(-3000, 3000, size=(n, S, 3))
    w = rng.integers(-400, 400, size=(n, S, 3))
    o = s[:, rng.integers(S, size=M)] + rng.integers(-1500, 1500, size=(n, M, 3))
    u = rng.integers(-2000, 2000, size=(n, M, 3))
    v = rng.random((n, M)) < 0.8
    return s, w, np.clip(o, -32768, 32767), u, v


@pytest.mark.parametrize("kw", [{}, {"retreat": False}, {"min_closing_speed_mps": 1.6}])
def test_rule_equals_the_written_out_reference(kw):
    img = ssm_image(**kw)
    s, w, o, u, v = random_case(img, np.random.default_rng(1), 400)
    st, d2 = il.ssm_interlock(img, s, w, o, u, v)
    want = [reference_status(img, *(x[b] for x in (s, w, o, u, v))) for b in range(len(s))]
    assert st.tolist() == [int(x[0]) for x in want]
    assert d2.tolist() == [x[1] for x in want]
    assert len(set(st.tolist())) == 3


def _one_pair(img, ex, ux, wx=0):
    """Sphere 0 at the origin, obstacle 0 at (-ex, 0, 0): E = (ex, 0, 0), L = ex exactly."""
    S, M = img.n_spheres, img.n_obstacles
    s = np.full((1, S, 3), 30000)
    s[0, 0] = 0
    w = np.zeros((1, S, 3), dtype=np.int64)
    w[0, 0, 0] = wx
    o = np.full((1, M, 3), -30000)
    o[0, 0] = [-ex, 0, 0]
    u = np.zeros((1, M, 3), dtype=np.int64)
    u[0, 0, 0] = ux
    v = np.zeros((1, M), dtype=bool)
    v[0, 0] = True
    return s, w, o, u, v


def test_every_boundary_of_both_branches():
    img = ssm_image(min_closing_speed_mps=0.5)
    f = img.ssm
    A = f.radius_sum()[0]
    dmin = f.floor_reach(img.pos_frac)
    assert dmin == round(0.5 * 0.06 * 4096)
    ms = f.slow_margin

    def status(ex, ux=0, wx=0):
        return int(il.ssm_interlock(img, *_one_pair(img, ex, ux, wx))[0][0])

    # the floor branch, still obstacle: Q < D_min stops, Q == D_min does not
    assert status(A + dmin - 1) == Status.STOP
    assert status(A + dmin) == Status.SLOW
    assert status(A + dmin + ms - 1) == Status.SLOW
    assert status(A + dmin + ms) == Status.OK
    # the closing branch: Q·L < c with c = U_x·L, so U_x = Q is the boundary
    ex = A + dmin + 500
    q = ex - A
    assert status(ex, ux=q) == Status.SLOW  # Q·L == c: not below
    assert status(ex, ux=q + 1) == Status.STOP
    ex = A + dmin + ms + 400
    qs = ex - A - ms
    assert status(ex, ux=qs) == Status.OK
    assert status(ex, ux=qs + 1) == Status.SLOW
    # an obstacle moving away never adds to S_p
    assert status(A + dmin + 1, ux=-5000) == Status.SLOW


def test_retreat_passes_only_a_step_away_from_the_obstacle():
    img = ssm_image()
    A = img.ssm.radius_sum()[0]

    def status(wx, image=img):
        return int(il.ssm_interlock(image, *_one_pair(image, A - 10, 0, wx))[0][0])

    assert status(0) == Status.STOP  # held still
    assert status(-3) == Status.STOP  # toward the obstacle
    assert status(3) == Status.SLOW  # away: passes, slowed
    assert status(3, ssm_image(retreat=False)) == Status.STOP
    # the arm's own speed widens the protective distance: |W| = 3 → A + 3
    assert int(il.ssm_interlock(img, *_one_pair(img, A + 2, 0, -3))[0][0]) == Status.STOP
    assert int(il.ssm_interlock(img, *_one_pair(img, A + 2, 0, 0))[0][0]) == Status.SLOW


def test_retreat_needs_every_pair_inside_to_retreat():
    img = ssm_image(n_spheres=1, n_obstacles=2)
    A = img.ssm.radius_sum()[0]
    s = np.zeros((1, 1, 3), dtype=np.int64)
    w = np.array([[[5, 0, 0]]])  # moving +x: away from obstacle 0 (on -x), toward obstacle 1
    o = np.array([[[-(A - 10), 0, 0], [A - 10, 0, 0]]])
    u = np.zeros((1, 2, 3), dtype=np.int64)
    both = np.array([[True, True]])
    assert il.ssm_interlock(img, s, w, o, u, both)[0][0] == Status.STOP
    assert il.ssm_interlock(img, s, w, o, u, np.array([[True, False]]))[0][0] == Status.SLOW


def test_integer_rule_is_conservative_against_real_numbers():
    """Where the real-valued S_p says stop, the integer rule stops too (floors only shrink d)."""
    img = ssm_image(n_spheres=1, n_obstacles=1, min_closing_speed_mps=0.3, retreat=False)
    cfg = img.interlock
    rng = np.random.default_rng(4)
    n, disagree = 3000, 0
    for _ in range(n):
        p = rng.uniform(-0.5, 0.5, 3)
        o = p + rng.uniform(-0.6, 0.6, 3)
        uv, wv = rng.uniform(-2, 2, 3), rng.uniform(-1, 1, 3)
        geo = codec.quantize_geometry(img, p[None], np.stack([o[None], o[None]]),
                                      np.ones((2, 1), bool), wv[None], uv[None])
        st = int(codec.interlock_of(img, geo[None])[0][0])
        ps, os_ = geo[:3] / 4096, geo[6:9] / 4096  # the quantised positions
        e = ps - os_
        L = float(np.linalg.norm(e))
        vh = max(float(uv @ e) / L, cfg.min_closing_speed_mps)
        sp = (vh * (cfg.reaction_time_s + cfg.stop_time_s) + cfg.margin_m + float(
            np.linalg.norm(wv)) * (cfg.reaction_time_s + cfg.stop_time_s / 2))
        d = L - cfg.sphere_radii_m[0] - cfg.obstacle_radius_m
        if d < sp - 1e-3:
            assert st == Status.STOP, (d, sp)
        elif d > sp + 1e-3:
            disagree += st == Status.STOP
    assert disagree < n * 0.002  # the real rule's margin of 1 mm covers the floors


def test_codec_round_trip_and_evaluate():
    img = ssm_image(n_spheres=3, n_obstacles=17)  # two valid words
    rng = np.random.default_rng(2)
    s, w, o, u, v = random_case(img, rng, 6)
    geo = codec.encode_ssm_geometry(img, s, w, o, u, v)
    assert geo.shape == (6, codec.image_geometry_length(img)) == (6, 18 + 102 + 2)
    for a, b in zip(codec.decode_ssm_geometry(img, geo), (s, w, o, u, v), strict=True):
        np.testing.assert_array_equal(a, b)
    x = rng.integers(-4000, 4000, size=(6, 4))
    out = codec.evaluate(img, x, geo)
    st, _ = il.ssm_interlock(img, s, w, o, u, v)
    np.testing.assert_array_equal(out["status"], st)
    again = codec.evaluate(img, x, geo, actor_int=out["actor"])
    np.testing.assert_array_equal(again["action"], out["action"])
    with pytest.raises(ValueError, match="encode_ssm_geometry"):
        codec.encode_geometry(img, s, np.stack([o, o], 1), np.stack([v, v], 1))
    with pytest.raises(ValueError, match="sphere_vel_mps"):
        codec.quantize_geometry(img, s[0] / 4096, np.zeros((2, 17, 3)), np.ones((2, 17), bool))


def test_reach_words_carry_the_times():
    img = ssm_image(reaction_time_s=0.03, stop_time_s=0.05)
    vel = np.array([[1.0, -2.0, 0.5]])
    np.testing.assert_array_equal(il.quantize_reach(img, vel, "obstacle"),
                                  np.floor(vel * 0.08 * 4096 + 0.5))
    np.testing.assert_array_equal(il.quantize_reach(img, vel, "sphere"),
                                  np.floor(vel * 0.055 * 4096 + 0.5))
    assert il.quantize_reach(img, np.array([[100.0, 0, 0]]), "obstacle")[0, 0] == 32767


def test_ssm_image_round_trip(tmp_path):
    img = ssm_image(min_closing_speed_mps=1.6, reaction_time_s=0.08)
    assert img.format_version == 3 and img.interlock_mode == "ssm"
    back = load_image(img.save(tmp_path / "ssm.npz"))
    assert back.ssm == img.ssm and back.sha256() == img.sha256()
    assert back.interlock == img.interlock
    assert back.interlock.min_closing_speed_mps == 1.6
    radii = img.with_interlock(InterlockConfig(n_spheres=3, n_obstacles=2))
    assert radii.ssm is None and radii.format_version == 1
    assert radii.with_interlock(img.interlock).ssm == img.ssm


@pytest.mark.parametrize(("field", "value", "needle"), [
    ("mode", "iso", "mode"),
    ("sphere_radii_m", (0.1,), "one per sphere"),
    ("sphere_radii_m", (0.1, 0.0, 0.1), "sphere_radii_m"),
    ("reaction_time_s", -0.01, "reaction_time_s"),
    ("margin_m", 0.6, "margin_m"),
    ("min_closing_speed_mps", float("nan"), "min_closing_speed_mps"),
    ("retreat", 1, "retreat"),
])
def test_bad_ssm_config_is_refused_in_one_line(field, value, needle):
    kw = {"mode": "ssm", "n_spheres": 3, "sphere_radii_m": (0.1, 0.1, 0.1), field: value}
    with pytest.raises(ValueError, match=needle) as exc:
        InterlockConfig(**kw)
    assert "\n" not in str(exc.value)


def test_rule_refuses_a_radii_image():
    img = random_image(4, (4,), 0, act_dim=2)
    with pytest.raises(ValueError, match="SSM"):
        il.ssm_interlock(img, *random_case(ssm_image(), np.random.default_rng(0), 1))
    with pytest.raises(ValueError, match="SSM"):
        il.quantize_reach(img, np.zeros((1, 3)), "sphere")
