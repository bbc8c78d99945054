"""COLMAP sparse models (sdfrecon/data/colmap.py): text and binary readers, world-to-camera
quaternions, the capture in a moved and scaled world, and one clear error per bad file."""
from __future__ import annotations

import struct

import numpy as np
import pytest
import torch
from PIL import Image

from sdfrecon.config.errors import ConfigError
from sdfrecon.data.colmap import _quaternion, load_colmap, read_model, write_model_binary, write_model_text
from tests.data.test_dtu import rotation, scene_views, similarity


def moved(ds, t):
    """The views' cameras in the world ``t`` (4×4 similarity) maps the scene into."""
    return ds.transformed(t).cameras


def write_capture(root, ds, t, fmt="txt", points=True, masks=False):
    cams = moved(ds, t)
    names = [f"img_{i:03d}.png" for i in range(len(ds))]
    (root / "images").mkdir(parents=True)
    for i, n in enumerate(names):
        Image.fromarray((ds.images[i].numpy() * 255 + 0.5).astype(np.uint8)).save(root / "images" / n)
        if masks:
            (root / "masks").mkdir(exist_ok=True)
            Image.fromarray((ds.masks[i].numpy() * 255 + 0.5).astype(np.uint8)).save(root / "masks" / n)
    g = np.random.default_rng(0)
    pts = g.normal(size=(300, 3))
    pts = (0.8 * pts / np.linalg.norm(pts, axis=1, keepdims=True)) @ t[:3, :3].T + t[:3, 3] if points else None
    (write_model_text if fmt == "txt" else write_model_binary)(root / "sparse" / "0", cams, names, pts)
    return cams


def test_quaternions_round_trip():
    for axis, ang in (((1, 0, 0), 0.0), ((0, 1, 0), 179.9), ((1, 2, 3), 250.0), ((0, 0, 1), 90.0)):
        r = rotation(axis, ang)
        from sdfrecon.data.colmap import ColmapImage

        m = ColmapImage(1, _quaternion(r), np.zeros(3), 1, "x").c2w("x")
        assert np.allclose(m[:3, :3], r.T, atol=1e-12)


@pytest.mark.parametrize("fmt", ["txt", "bin"])
def test_round_trip_in_a_moved_scaled_world(tmp_path, fmt):
    ds = scene_views()
    for c in ds.cameras:
        c.distortion = (-0.05, 0.01, 0.0005, -0.0002)
    t = similarity(s=7.0)
    cams = write_capture(tmp_path / "scene", ds, t, fmt, masks=True)
    back = load_colmap(tmp_path / "scene", size=None, masks_dir="masks", cache=False)
    assert f"({fmt}; bounds from points)" in back.source and back.holdout == [0]
    assert back.names == [f"img_{i:03d}" for i in range(6)]
    # the bounding sphere: the points' sphere (radius 0.8 in the scene) in COLMAP's world; training
    # happens where it is the unit sphere, world_from_scene maps back
    w = back.world_from_scene
    assert back.bound_radius == 1.0 and np.allclose(w[:3, 3], t[:3, 3], atol=0.3)
    assert 0.8 * 7.0 < w[0, 0] < 0.8 * 7.0 * 1.15 and np.allclose(w[:3, :3], w[0, 0] * np.eye(3))
    wt = torch.from_numpy(w)
    for c0, c1 in zip(cams, back.cameras):
        assert c1.distortion == pytest.approx(c0.distortion)
        o0, d0 = c0.rays(dtype=torch.float64)
        o1, d1 = c1.rays(dtype=torch.float64)
        assert torch.allclose(o0, o1 @ wt[:3, :3].T + wt[:3, 3], atol=1e-8) and torch.allclose(d0, d1, atol=1e-9)
    assert torch.allclose(back.masks, ds.masks)
    half = load_colmap(tmp_path / "scene", size=10, cache=False)
    assert half.images.shape == (6, 8, 10, 3) and half.masks is None


def test_without_points_the_cameras_bound_the_scene(tmp_path):
    ds = scene_views()
    write_capture(tmp_path / "scene", ds, similarity(s=2.0), points=False)
    (tmp_path / "scene" / "sparse" / "0").rename(tmp_path / "scene" / "sparse0")
    (tmp_path / "scene" / "sparse0").rename(tmp_path / "scene" / "sparse")  # a model straight in sparse/
    back = load_colmap(tmp_path / "scene", size=None, cache=False)
    assert "bounds from cameras" in back.source
    assert np.allclose(back.world_from_scene[:3, 3], similarity(s=2.0)[:3, 3], atol=1e-6)
    assert back.world_from_scene[0, 0] == pytest.approx(2.0 * 3.0 / 2.5)  # cameras 3 away, ratio 2.5


def test_text_and_binary_readers_agree(tmp_path):
    ds = scene_views(n=3)
    for fmt in ("txt", "bin"):
        write_capture(tmp_path / fmt, ds, similarity(), fmt)
    a, b = read_model(tmp_path / "txt" / "sparse" / "0"), read_model(tmp_path / "bin" / "sparse" / "0")
    assert a[3] == "txt" and b[3] == "bin"
    assert [c.model for c in a[0].values()] == [c.model for c in b[0].values()] == ["OPENCV"] * 3
    for i in a[1]:
        assert a[1][i].name == b[1][i].name and np.allclose(a[1][i].qvec, b[1][i].qvec)
    assert np.allclose(a[2], b[2])


def _broken_text(tmp_path, edit):
    write_capture(tmp_path / "s", scene_views(n=3), similarity())
    sp = tmp_path / "s" / "sparse" / "0"
    edit(sp)
    return tmp_path / "s"


def _sub(name, old, new):
    def edit(sp):
        p = sp / name
        p.write_text(p.read_text().replace(old, new, 1))
    return edit


@pytest.mark.parametrize("edit,match", [
    (_sub("cameras.txt", "OPENCV", "FOV"), r"cameras.txt: camera 1: model FOV is not supported"),
    (_sub("cameras.txt", "1 OPENCV 20 16 ", "1 OPENCV 20 16 x"), r"cameras.txt: line 2: expected CAMERA_ID"),
    (_sub("images.txt", " 2 img_001.png", " 9 img_001.png"), r"uses camera 9, which .*cameras.txt does not define"),
    (_sub("images.txt", "img_002.png", "missing.png"), r"dataset.images_dir: image not found: .*missing.png"),
    (lambda sp: (sp / "images.txt").unlink(), r"dataset.sparse_dir: .*no cameras.bin/images.bin"),
    (_sub("points3D.txt", "1 ", "1 nan nope "), r"points3D.txt: line 1"),
])
def test_bad_text_models_get_one_clear_error(tmp_path, edit, match):
    root = _broken_text(tmp_path, edit)
    with pytest.raises(ConfigError, match=match) as e:
        load_colmap(root, size=None, cache=False)
    assert "\n" not in str(e.value)


def test_truncated_and_lying_binary_files(tmp_path):
    write_capture(tmp_path / "s", scene_views(n=3), similarity(), "bin")
    sp = tmp_path / "s" / "sparse" / "0"
    data = (sp / "images.bin").read_bytes()
    (sp / "images.bin").write_bytes(data[:-30])
    with pytest.raises(ConfigError, match=r"images.bin: truncated"):
        load_colmap(tmp_path / "s", cache=False)
    (sp / "images.bin").write_bytes(struct.pack("<Q", 10 ** 9) + data[8:])
    with pytest.raises(ConfigError, match=r"images.bin: says it holds 1000000000 records"):
        load_colmap(tmp_path / "s", cache=False)
    cams = (sp / "cameras.bin").read_bytes()
    (sp / "images.bin").write_bytes(data)
    (sp / "cameras.bin").write_bytes(cams[:8] + struct.pack("<ii", 1, 42) + cams[16:])
    with pytest.raises(ConfigError, match=r"cameras.bin: camera 1: unknown model id 42"):
        load_colmap(tmp_path / "s", cache=False)


def test_write_colmap_round_trips_rgba_views_and_bounds_from_points(tmp_path):
    """write_colmap (the library's writer) is load_colmap's inverse: RGBA images whose alpha is
    the coverage, the poses in the moved world, and the bounds from its points3D."""
    from sdfrecon.data.colmap import load_colmap, write_colmap

    ds = scene_views()
    t = similarity(s=4.0)
    pts = np.random.default_rng(0).normal(size=(400, 3))
    pts = 0.8 * pts / np.linalg.norm(pts, axis=1, keepdims=True)
    write_colmap(tmp_path / "cap", ds, t, points=pts)
    back = load_colmap(tmp_path / "cap", size=None, cache=False)
    assert back.masks is not None and torch.equal(back.masks, ds.masks)
    assert (back.images - ds.images).abs().max() <= 1.5 / 255
    w = back.world_from_scene
    assert np.allclose(w[:3, :3] / np.cbrt(np.linalg.det(w[:3, :3])), np.eye(3))  # COLMAP's world is the moved one
    centre = w[:3, 3]
    assert np.linalg.norm(centre - t[:3, 3]) < 0.1 * 4.0  # the points' centre, in the moved world
    for a, b in zip(ds.transformed(t).cameras, back.cameras):
        assert np.allclose((w @ b.c2w.numpy())[:3, 3], a.c2w[:3, 3].numpy(), atol=1e-6)


def test_small_images_are_not_enlarged(tmp_path):
    from sdfrecon.data.colmap import load_colmap

    write_capture(tmp_path / "cap", scene_views(), similarity(s=2.0))
    back = load_colmap(tmp_path / "cap", size=128, cache=False)  # the views are 20 px wide
    assert (back.width, back.height) == (20, 16) and back.cameras[0].fx == pytest.approx(23.0)
