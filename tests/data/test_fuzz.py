"""Loaders fuzzed with malformed input (hypothesis): NeRF-synthetic transforms JSON with values of
the wrong type or NaN in camera matrices, truncated PNGs, point files of any shape and content, and
scene configs with wrong values. Each either loads or raises a ConfigError whose message names
the file or the field; never another exception, never a hang. (``make stress`` runs these with
many more examples: HYPOTHESIS_PROFILE=stress.)"""
from __future__ import annotations

import copy
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sdfrecon.config.errors import ConfigError
from sdfrecon.data.nerf_synthetic import load_nerf_synthetic
from sdfrecon.data.points import read_points
from sdfrecon.scenes.build import build_scene
from tests.conftest import load_scene_yaml
from tests.data.test_multiview import make_blender

FUZZ = settings(suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

# JSON values of every kind, NaN and infinities included
junk = st.recursive(
    st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=5), inner, max_size=3),
    max_leaves=12)


@pytest.fixture(scope="module")
def blender(tmp_path_factory) -> tuple[Path, dict]:
    root = tmp_path_factory.mktemp("fuzz-blender")
    make_blender(root, n=2, size=8)
    return root, json.loads((root / "transforms_train.json").read_text())


def _fresh(tmp: Path, src: Path, name: str) -> Path:
    dst = tmp / name
    if dst.exists():
        shutil.rmtree(dst)
    shutil.copytree(src, dst)
    return dst


PATHS = [("camera_angle_x",), ("frames",), ("frames", 0), ("frames", 1, "file_path"),
         ("frames", 0, "transform_matrix"), ("frames", 1, "transform_matrix", 2),
         ("frames", 0, "transform_matrix", 1, 3), ("frames", 1, "transform_matrix", 0, 0)]


def _set(meta: dict, path: tuple, value) -> dict:
    m = copy.deepcopy(meta)
    node = m
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return m


@FUZZ
@given(where=st.sampled_from(PATHS), value=junk, drop=st.booleans())
def test_transforms_json_with_wrong_values(blender, tmp_path, where, value, drop):
    src, meta = blender
    root = _fresh(tmp_path, src, "ds")
    m = _set(meta, where, value)
    if drop:  # or leave the field out altogether
        node = m
        for k in where[:-1]:
            node = node[k]
        if isinstance(node, dict):
            node.pop(where[-1], None)
    # json.dumps writes NaN/Infinity, which Python's reader accepts: the loader must check values
    (root / "transforms_train.json").write_text(json.dumps(m))
    try:
        ds = load_nerf_synthetic(root, size=None, cache=False)
    except ConfigError as e:
        assert "transforms_train.json" in str(e) or "dataset." in str(e), str(e)
        return
    # accepted: then everything it built is finite
    for cam in ds.cameras:
        assert np.isfinite(cam.c2w.numpy()).all() and math.isfinite(cam.fx) and cam.fx > 0
    assert ds.images.isfinite().all()


@FUZZ
@given(text=st.text(max_size=40) | st.sampled_from(["", "{", "[]", "null", '{"frames": []}', "\x00\xff"]))
def test_transforms_file_that_is_not_a_scene(blender, tmp_path, text):
    src, _ = blender
    root = _fresh(tmp_path, src, "ds2")
    (root / "transforms_train.json").write_text(text, encoding="utf-8", errors="surrogateescape")
    with pytest.raises(ConfigError, match="transforms_train.json"):
        load_nerf_synthetic(root, size=None, cache=False)


@FUZZ
@given(frac=st.floats(0.0, 0.99), frame=st.integers(0, 1))
def test_truncated_png_names_the_frame(blender, tmp_path, frac, frame):
    src, _ = blender
    root = _fresh(tmp_path, src, "ds3")
    png = root / "train" / f"r_{frame}.png"
    data = png.read_bytes()
    png.write_bytes(data[: int(frac * len(data))])
    with pytest.raises(ConfigError, match=rf"frames\[{frame}\]\.file_path"):
        load_nerf_synthetic(root, size=None, cache=False)


@FUZZ
@given(shape=st.lists(st.integers(0, 7), min_size=0, max_size=3),
       fill=st.sampled_from(["normal", "nan", "inf", "zeros"]), suffix=st.sampled_from([".npy", ".npz", ".xyz"]))
def test_point_files_of_any_shape(tmp_path, shape, fill, suffix):
    rng = np.random.default_rng(len(shape))
    arr = rng.normal(size=shape)
    if fill == "nan" and arr.size:
        arr.flat[rng.integers(arr.size)] = np.nan
    elif fill == "inf" and arr.size:
        arr.flat[0] = np.inf
    elif fill == "zeros":
        arr = np.zeros(shape)
    p = tmp_path / f"cloud{suffix}"
    if suffix == ".npy":
        np.save(p, arr)
    elif suffix == ".npz":
        np.savez(p, points=arr)
    else:
        p.write_text("\n".join(" ".join(str(v) for v in np.atleast_1d(row)) for row in np.atleast_2d(arr))
                     if arr.ndim else str(arr))
    try:
        pts, normals = read_points(p)
    except ConfigError as e:
        assert str(p) in str(e), str(e)
        return
    assert pts.ndim == 2 and pts.shape[1] == 3 and len(pts) > 0 and np.isfinite(pts).all()


@FUZZ
@given(data=st.binary(max_size=200), suffix=st.sampled_from([".npy", ".npz", ".ply", ".xyz"]))
def test_point_files_with_garbage_bytes(tmp_path, data, suffix):
    p = tmp_path / f"garbage{suffix}"
    p.write_bytes(data)
    try:
        pts, _ = read_points(p)
    except ConfigError as e:
        assert str(p) in str(e), str(e)
        return
    assert pts.shape[1] == 3 and np.isfinite(pts).all()


SCENE_FIELDS = ["radius", "center", "color", "type", "major_radius", "minor_radius", "objects", "bounds"]


@FUZZ
@given(field=st.sampled_from(SCENE_FIELDS), value=junk, index=st.integers(0, 2))
def test_scene_configs_with_wrong_values(field, value, index):
    cfg = load_scene_yaml("complex")
    node = cfg
    objs = cfg.get("objects") or []
    if field not in ("objects", "bounds") and objs:
        node = objs[index % len(objs)]
    node[field] = value
    try:
        scene = build_scene(cfg)
    except ConfigError as e:
        assert str(e).startswith("scene"), str(e)
        return
    import torch

    d = scene.sdf(torch.zeros(4, 3))
    assert d.shape == (4,)
