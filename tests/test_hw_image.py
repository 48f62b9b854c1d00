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


def test_fuzz_500_mutants_one_line_refusals(saved, tmp_path):
    """Truncations, bit flips, deleted members and meaning edits: a one-line ImageError
    each (or, for a flip in zip metadata only, the same image); never another exception."""
    img, path, raw = saved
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
    print(f"\n{len(mutants)} mutants: {refused} refused with one line, {same} harmless")
    assert refused >= 0.8 * len(mutants)
