"""Accelerator image: round trip, and fuzz-style refusal of damaged files."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest
from armreflex.hw_model.image import (
    AcceleratorImage,
    ImageError,
    image_from_float,
    load_image,
    random_float_actor,
    random_image,
)


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    img = random_image(12, (8, 8), seed=7, n_spheres=3, n_obstacles=2)
    path = tmp_path_factory.mktemp("img") / "actor.npz"
    img.save(path)
    return img, path, path.read_bytes()


RESIDUAL_INDEX = 3  # hint inputs 3..8 of 12


def residual_image(gain=0.5, hint_scale=4096.0, **kw):
    scale = np.full(12, 2048.0)  # not the hint's: a moved residual_index is refused
    scale[RESIDUAL_INDEX:RESIDUAL_INDEX + 6] = hint_scale
    return random_image(12, (8, 8), seed=7, n_spheres=3, n_obstacles=2, residual_gain=gain,
                        residual_index=RESIDUAL_INDEX, input_scale=scale, **kw)


@pytest.fixture(scope="module")
def saved_residual(tmp_path_factory):
    img = residual_image()
    path = tmp_path_factory.mktemp("img") / "residual.npz"
    img.save(path)
    return img, path, path.read_bytes()


def _header(path):
    with np.load(path, allow_pickle=False) as z:
        return json.loads(z["header"].tobytes())


def _assert_refused(path):
    with pytest.raises(ImageError) as exc:
        load_image(path)
    msg = str(exc.value)
    assert msg and "\n" not in msg
    return msg


def test_round_trip(saved):
    img, path, _ = saved
    back = load_image(path)
    assert back.sha256() == img.sha256()
    assert back.layer_sizes == img.layer_sizes == (12, 8, 8, 6)
    for a, b in zip(back.weights + back.biases, img.weights + img.biases, strict=True):
        np.testing.assert_array_equal(a, b)
    assert AcceleratorImage.load(path).sha256() == img.sha256()


def test_residual_round_trip_and_version(saved, saved_residual):
    img, path, _ = saved_residual
    back = load_image(path)
    assert back.sha256() == img.sha256()
    assert back.residual and back.format_version == 2
    assert (back.residual_index, back.residual_gain) == (RESIDUAL_INDEX, 0.5)
    assert (back.residual_mul, back.residual_shift) == (13107, 14)  # 0.8 = 3276.8 / 4096
    assert back.residual_slice == slice(3, 9)
    head = _header(path)
    assert head["format_version"] == 2
    assert {k: head[k] for k in ("residual_index", "residual_gain", "residual_mul",
                                 "residual_shift")} == {"residual_index": 3, "residual_gain": 0.5,
                                                        "residual_mul": 13107,
                                                        "residual_shift": 14}
    # the table holds 0.1 · g · tanh
    assert np.abs(back.lut).max() == round(0.1 * 0.5 * 2**15)
    # an image without the add is written as before: version 1, no residual keys
    plain = _header(saved[1])
    assert plain["format_version"] == 1 and not any(k.startswith("residual") for k in plain)
    assert not load_image(saved[1]).residual
    assert load_image(saved[1]).residual_slice == slice(0, 0)


def test_shipped_images_still_load():
    """Images written before the residual add (models/) load unchanged, without it."""
    from armreflex.common.files import models_dir

    paths = sorted(models_dir().glob("*_image.npz"))
    assert paths
    for path in paths:
        img = load_image(path)
        if _header(path)["format_version"] == 1:
            assert not img.residual and img.residual_index == -1, path.name


def test_residual_factor_choices():
    from armreflex.hw_model.image import residual_factor, residual_input_scale

    assert residual_input_scale(0.1) == 3276.8
    assert residual_factor(0.1, 15, 3276.8) == (1, 0)  # the quantiser's: no multiplier
    assert residual_factor(0.1, 15, 6553.6) == (1, 1)
    assert residual_factor(0.1, 15, 4096.0) == (13107, 14)
    for scale in (3276.8, 3500.0, 4096.0, 9999.0, 32767.0):
        mul, shift = residual_factor(0.1, 15, scale)
        assert 1 <= mul <= min(32767, 1 << shift)
        assert abs(mul / 2**shift - 3276.8 / scale) <= 2**-15 * 3276.8 / scale
    for bad in (3000.0, 40000.0, float("nan")):
        with pytest.raises(ImageError, match="input_scale"):
            residual_factor(0.1, 15, bad)


@pytest.mark.parametrize(("kw", "needle"), [
    ({"residual_index": 7}, "residual_index"),  # 7 + 6 > 12
    ({"residual_gain": 0.0}, "residual_gain"),
    ({"residual_gain": 2.5}, "residual_gain"),
    ({"input_offset": 1.0}, "input_offset"),
])
def test_image_from_float_refuses_bad_residuals(kw, needle):
    Ws, bs = random_float_actor((12, 8, 6), seed=1)
    args = {"residual_gain": 0.5, "residual_index": 3, **kw}
    with pytest.raises(ImageError, match=needle):
        image_from_float(Ws, bs, 1, n_spheres=1, n_obstacles=1, **args)
    scale = np.full(12, 4096.0)
    scale[4] = 8192.0
    with pytest.raises(ImageError, match="one input_scale"):
        image_from_float(Ws, bs, 1, scale, n_spheres=1, n_obstacles=1, residual_gain=0.5,
                         residual_index=3)


def test_truncated_files_refused(saved, tmp_path):
    _, _, raw = saved
    cuts = sorted({0, 1, 10, 100, len(raw) // 3, len(raw) // 2, len(raw) - 200, len(raw) - 1})
    for n in cuts:
        p = tmp_path / f"cut{n}.npz"
        p.write_bytes(raw[:n])
        _assert_refused(p)


def test_flipped_bytes_refused(saved, tmp_path):
    _, _, raw = saved
    rng = np.random.default_rng(0)
    positions = rng.choice(len(raw), size=150, replace=False)
    refused = 0
    for i, pos in enumerate(positions):
        b = bytearray(raw)
        b[pos] ^= 1 << int(rng.integers(8))
        p = tmp_path / f"flip{i}.npz"
        p.write_bytes(bytes(b))
        try:
            img = load_image(p)
        except ImageError as exc:
            assert "\n" not in str(exc)
            refused += 1
        else:
            # a flip in zip metadata that does not change any payload byte is harmless
            assert img.sha256() == load_image(saved[1]).sha256()
    assert refused > 100


def _rewrite(src, dst, mutate_header=None, mutate_arrays=None, rehash=True):
    with np.load(src, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    header = json.loads(arrays.pop("header").tobytes())
    header.pop("sha256")
    if mutate_header:
        mutate_header(header)
    if mutate_arrays:
        mutate_arrays(arrays)
    from armreflex.hw_model.image import _digest

    header["sha256"] = _digest(header, arrays) if rehash else "0" * 64
    blob = np.frombuffer(json.dumps(header, sort_keys=True).encode(), dtype=np.uint8)
    np.savez(dst, header=blob, **arrays)


@pytest.mark.parametrize(
    ("name", "mh", "ma", "needle"),
    [
        ("version", lambda h: h.update(format_version=2), None, "format_version"),
        ("shape", None, lambda a: a.update(w1=np.zeros((8, 9), "<i2")), "shape"),
        ("sizes", lambda h: h.update(layer_sizes=[12, 8, 7, 6]), None, "shape"),
        ("dtype", None, lambda a: a.update(b0=a["b0"].astype("<i8")), "dtype"),
        ("missing", None, lambda a: a.pop("lut"), "lut"),
        ("extra", None, lambda a: a.update(junk=np.zeros(3)), "unexpected"),
        ("frac", lambda h: h.update(act_frac=[12, 10, 10, 40]), None, "act_frac"),
        ("shift", lambda h: h.update(w_frac=[0, 0, 0]), None, "shift"),
        ("thresh", lambda h: h.update(stop_sq=[10**9, 0], slow_sq=[5, 5]), None, "stop_sq"),
        ("slow", lambda h: h.update(slow_factor=40000), None, "slow_factor"),
        ("lutlen", None, lambda a: a.update(lut=np.zeros(100, "<i2")), "lut"),
        ("nan", None, lambda a: a.update(input_scale=a["input_scale"] * np.nan), "input_scale"),
        ("type", lambda h: h.update(n_spheres="3"), None, "n_spheres"),
    ],
)
def test_inconsistent_files_refused(saved, tmp_path, name, mh, ma, needle):
    p = tmp_path / f"{name}.npz"
    _rewrite(saved[1], p, mh, ma)
    assert needle in _assert_refused(p)


def test_bad_checksum_and_not_npz(saved, tmp_path):
    p = tmp_path / "sha.npz"
    _rewrite(saved[1], p, lambda h: h.update(description="edited"), rehash=False)
    assert "SHA-256" in _assert_refused(p)
    p2 = tmp_path / "text.npz"
    p2.write_text("hello")
    _assert_refused(p2)
    _assert_refused(tmp_path / "missing.npz")
    p3 = tmp_path / "pickle.npz"
    with zipfile.ZipFile(p3, "w") as zf:
        zf.writestr("header.npy", b"\x93NUMPY\x01\x00v\x00{'descr': '|O', 'fortran_order': False, "
                                  b"'shape': (1,), }" + b" " * 60 + b"\n" + b"\x80\x04N.")
    _assert_refused(p3)


def test_image_from_float_folds_input_scaling():
    Ws, bs = random_float_actor((5, 7, 6), seed=1)
    scale = np.array([4096.0, 2048.0, 8192.0, 4096.0, 1000.0])
    offset = np.array([0.0, 100.0, -50.0, 0.0, 3.0])
    img = image_from_float(Ws, bs, 1, scale, offset, n_spheres=2, n_obstacles=1)
    from armreflex.hw_model import mlp

    x = np.random.default_rng(0).uniform(-3, 3, size=(2000, 5))
    ref = mlp.float_forward((Ws, bs), x)
    got = mlp.dequantize_action(img, mlp.forward_int(img, mlp.quantize_input(img, x)))
    assert np.max(np.abs(got - ref)) < 2e-3  # rad, against a 0.1 rad range


def _write_raw_header(src, dst, text: str) -> None:
    with np.load(src, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files if k != "header"}
    np.savez(dst, header=np.frombuffer(text.encode(), dtype=np.uint8), **arrays)


MEANING_EDITS = [
    ("pos_frac", lambda h: h.update(pos_frac=8), None, "pos_frac"),
    ("threshold_m", lambda h: h.update(stop_sq=[4096 ** 2 * 4, 0], slow_sq=[4096 ** 2 * 4, 0]),
     None, "beyond"),
    ("clip_off", lambda h: h.update(action_limit=32767), None, "action_limit"),
    ("amax", lambda h: h.update(action_max_rad=0.2), None, "action_max_rad"),
    ("amax_int", lambda h: h.update(action_max_rad=10 ** 400), None, "number"),
    ("lut_frac", None, lambda a: a.update(lut=np.roll(a["lut"], 3)), "tanh table"),
    ("z_frac", lambda h: h.update(act_frac=[*h["act_frac"][:-1], h["act_frac"][-1] - 1]), None,
     None),
    ("fv_true", lambda h: h.update(format_version=True), None, "format_version"),
    ("fv_float", lambda h: h.update(format_version=1.0), None, "format_version"),
    ("fv_str", lambda h: h.update(format_version="1"), None, "format_version"),
    ("nan", lambda h: h.update(action_max_rad=float("nan")), None, None),
]


@pytest.mark.parametrize(("name", "mh", "ma", "needle"), MEANING_EDITS,
                         ids=[e[0] for e in MEANING_EDITS])
def test_images_refused_by_meaning(saved, tmp_path, name, mh, ma, needle):
    """Edits that keep the checksum valid but change what the image means."""
    p = tmp_path / f"{name}.npz"
    _rewrite(saved[1], p, mh, ma)
    msg = _assert_refused(p)
    if needle:
        assert needle in msg, msg


def _hint(a, value, dtype="<f8", which=slice(RESIDUAL_INDEX, RESIDUAL_INDEX + 6)):
    def edit(arrays, key):
        x = arrays[key].copy()
        x[which] = value
        arrays[key] = x.astype(dtype)
    return edit


RESIDUAL_EDITS = [
    # fields out of range or inconsistent with the shapes
    ("index_past", lambda h: h.update(residual_index=7), None, "residual_index"),
    ("index_neg", lambda h: h.update(residual_index=-1), None, "residual_index"),
    ("index_big", lambda h: h.update(residual_index=10 ** 6), None, "residual_index"),
    ("shift_big", lambda h: h.update(residual_shift=31), None, "residual_shift"),
    ("mul_zero", lambda h: h.update(residual_mul=0), None, "residual_mul"),
    ("mul_int16", lambda h: h.update(residual_mul=40000), None, "residual_mul"),
    ("mul_over_shift", lambda h: h.update(residual_mul=17, residual_shift=4), None,
     "residual_mul"),
    ("mul_float", lambda h: h.update(residual_mul=13107.0), None, "residual_mul"),
    ("gain_zero", lambda h: h.update(residual_gain=0.0), None, "residual_gain"),
    ("gain_big", lambda h: h.update(residual_gain=2.5), None, "residual_gain"),
    ("gain_str", lambda h: h.update(residual_gain="0.5"), None, "residual_gain"),
    # meaning: the conversion, the hint scaling and the table
    ("mul_wrong", lambda h: h.update(residual_mul=13109), None, "action format"),
    ("shift_wrong", lambda h: h.update(residual_shift=15), None, "action format"),
    ("hint_offset", None, lambda a: _hint(a, 5.0)(a, "input_offset"), "input_offset"),
    ("hint_scales", None, lambda a: _hint(a, 8192.0, which=slice(4, 5))(a, "input_scale"),
     "input_scale"),
    ("hint_coarse", None, lambda a: _hint(a, 1000.0)(a, "input_scale"), "input_scale"),
    ("gain_lut", lambda h: h.update(residual_gain=0.25), None, "tanh table"),
    # the version says whether the fields are there
    ("v1_with_fields", lambda h: h.update(format_version=1), None, "format_version"),
    ("v2_missing", lambda h: h.pop("residual_shift"), None, "residual_shift"),
    ("v3", lambda h: h.update(format_version=3), None, "format_version"),
]


@pytest.mark.parametrize(("name", "mh", "ma", "needle"), RESIDUAL_EDITS,
                         ids=[e[0] for e in RESIDUAL_EDITS])
def test_residual_images_refused_by_meaning(saved_residual, tmp_path, name, mh, ma, needle):
    """Edits of a residual image's fields that keep the checksum valid."""
    p = tmp_path / f"{name}.npz"
    _rewrite(saved_residual[1], p, mh, ma)
    msg = _assert_refused(p)
    assert needle in msg, msg


def test_plain_image_refuses_residual_fields(saved, tmp_path):
    """A version-1 file with a residual key (an old reader would drop the add): refused."""
    p = tmp_path / "v1res.npz"
    _rewrite(saved[1], p, lambda h: h.update(residual_index=3))
    assert "format_version" in _assert_refused(p)


def test_json_bombs_refused_before_parsing(saved, tmp_path):
    p = tmp_path / "deep.npz"
    _write_raw_header(saved[1], p, "[" * 20_000 + "]" * 20_000)
    assert "nests" in _assert_refused(p)
    _write_raw_header(saved[1], p, '{"format_version": ' + "9" * 5000 + "}")
    assert "number" in _assert_refused(p)
    _write_raw_header(saved[1], p, '{"a": "' + "x" * (1 << 17) + '"}')
    assert "exceeds" in _assert_refused(p)
    _write_raw_header(saved[1], p, '{"format_version": NaN}')
    assert "NaN" in _assert_refused(p)


@pytest.mark.parametrize("which", ["plain", "residual"])
def test_fuzz_500_mutants_one_line_refusals(saved, saved_residual, tmp_path, which):
    """Truncations, bit flips, deleted members and meaning edits: a one-line ImageError
    each (or, for a flip in zip metadata only, the same image); never another exception.
    The residual image's mutants also edit and delete its residual fields."""
    img, path, raw = saved if which == "plain" else saved_residual
    rng = np.random.default_rng(11)
    with np.load(path, allow_pickle=False) as z:
        header = json.loads(z["header"].tobytes())
        names = [k for k in z.files if k != "header"]
    mutants: list[tuple[str, callable]] = []
    for n in rng.choice(len(raw), size=150, replace=False):
        mutants.append((f"cut{n}", lambda p, n=n: p.write_bytes(raw[:n])))
    flips = zip(rng.choice(len(raw), size=300, replace=False), rng.integers(8, size=300),
                strict=True)
    for pos, bit in flips:
        def flip(p, pos=pos, bit=int(bit)):
            b = bytearray(raw)
            b[pos] ^= 1 << bit
            p.write_bytes(bytes(b))
        mutants.append((f"flip{pos}", flip))
    for key in sorted(header):
        if key != "sha256":
            mutants.append((f"del-{key}", lambda p, k=key: _rewrite(path, p, lambda h: h.pop(k))))
    for name in names:
        mutants.append((f"del-{name}", lambda p, k=name: _rewrite(path, p, None,
                                                                   lambda a: a.pop(k))))
    edits = {"pos_frac": [8, 16, -1, 2.5], "action_limit": [32767, 0, -5],
             "action_max_rad": [0.0, 1e308, -0.1, "0.1", [0.1]], "lut_bits": [4, 17, None],
             "n_spheres": [0, 65, True], "n_obstacles": [0, 2, 1000], "act_frac": [[], [12]],
             "slow_factor": [-1, 1 << 20], "stop_sq": [[1, 2, 3], [-1, 0], "x"],
             "format_version": [True, 1.0, 0, None], "layer_sizes": [[12], [12, 8, 8, 7],
                                                                      [12, -8, 8, 6]],
             "extra": [[1] * 3, {"a": {"b": {"c": {"d": {"e": {"f": {"g": {}}}}}}}}]}
    edits |= {"residual_index": [-1, 0, 2, 4, 7, 12, True, "3", None],
              "residual_gain": [0.0, -0.5, 0.25, 1.0, 1.0001, 1e308, "0.5", None, [0.5]],
              "residual_mul": [0, 1, 13106, 13108, 26214, 32767, 32768, -13107, 13107.0],
              "residual_shift": [-1, 0, 13, 15, 30, 31, 2.5, None]}
    for key, values in edits.items():
        for v in values:
            mutants.append((f"edit-{key}-{v!r}"[:60],
                            lambda p, k=key, v=v: _rewrite(path, p, lambda h: h.update({k: v}))))
    for name in names:
        for how in ("zeros", "max", "float"):
            def arr(a, k=name, how=how):
                x = a[k]
                a[k] = {"zeros": np.zeros_like(x), "max": np.full_like(x, np.iinfo(x.dtype).max)
                        if x.dtype.kind == "i" else x * 1e300, "float": x.astype("<f4")}[how]
            mutants.append((f"arr-{name}-{how}", lambda p, f=arr: _rewrite(path, p, None, f)))
    assert len(mutants) >= 500
    refused = same = 0
    for i, (name, make) in enumerate(mutants):
        p = tmp_path / f"m{i}.npz"
        make(p)
        try:
            back = load_image(p)
        except ImageError as exc:
            assert str(exc) and "\n" not in str(exc), name
            refused += 1
        else:
            same += 1
            # a harmless mutant: a zip-metadata flip, or an edit with no effect on the meaning
            # (an all-zero bias, say) that the loader rightly accepts
            assert back.layer_sizes == img.layer_sizes, name
            if name.startswith("edit-residual"):
                raise AssertionError(f"{name}: a residual field edit was accepted")
    print(f"\n{len(mutants)} mutants: {refused} refused with one line, {same} harmless")
    assert refused >= 0.8 * len(mutants)
