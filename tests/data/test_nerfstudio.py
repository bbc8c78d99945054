"""nerfstudio captures (sdfrecon/data/nerfstudio.py), lens distortion (sdfrecon/geometry/camera.py) and
scene bounds (sdfrecon/data/scene_bounds.py): round trips through a moved and scaled world, and one
clear error per bad field."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from sdfrecon.config.errors import ConfigError
from sdfrecon.data.nerfstudio import load_nerfstudio, write_nerfstudio
from sdfrecon.data.scene_bounds import bounds_from_cameras, bounds_from_points, resolve_bounds
from sdfrecon.geometry.camera import Camera, distort, undistort
from sdfrecon.geometry.poses import fibonacci_poses
from tests.data.test_dtu import scene_views, similarity


def test_distortion_round_trips_and_rays_match_projection():
    g = torch.Generator().manual_seed(1)
    x, y = (torch.rand(2, 500, generator=g, dtype=torch.float64) - 0.5) * 1.2
    k = (-0.21, 0.05, 1e-3, -2e-3)
    xd, yd = distort(x, y, k)
    xu, yu = undistort(xd, yd, k)
    assert torch.allclose(xu, x, atol=1e-10) and torch.allclose(yu, y, atol=1e-10)
    cam = Camera(40, 30, 35.0, 36.0, 20.5, 14.0, fibonacci_poses(1, 3.0)[0], distortion=k)
    o, d = cam.rays(dtype=torch.float64)
    uv = cam.project(o + 2.0 * d)
    v, u = torch.meshgrid(torch.arange(30.0) + 0.5, torch.arange(40.0) + 0.5, indexing="ij")
    assert torch.allclose(uv, torch.stack([u.reshape(-1), v.reshape(-1)], -1).double(), atol=1e-8)
    assert Camera(4, 4, 1.0, 1.0, 2.0, 2.0, torch.eye(4), distortion=(0, 0, 0, 0)).distortion is None
    with pytest.raises(ConfigError, match="camera.distortion"):
        Camera(4, 4, 1.0, 1.0, 2.0, 2.0, torch.eye(4), distortion=(float("nan"), 0, 0, 0))


def test_bounds_from_points_and_cameras():
    target = np.array([1.0, 2.0, 3.0])
    poses = fibonacci_poses(30, 4.0, target=tuple(target)).numpy()
    c, r = bounds_from_cameras(poses)
    assert np.allclose(c, target, atol=1e-9) and r == pytest.approx(4.0 / 2.5)
    g = np.random.default_rng(0)
    pts = g.normal(size=(5000, 3))
    pts = 0.7 * pts / np.linalg.norm(pts, axis=1, keepdims=True) + target
    pts[:20] += 100.0  # stray points do not inflate the sphere
    c, r = bounds_from_points(pts)
    assert np.allclose(c, target, atol=0.02) and 0.7 < r < 0.7 * 1.15
    with pytest.raises(ValueError, match="parallel"):
        bounds_from_cameras(np.stack([np.eye(4)] * 3))
    assert resolve_bounds([0, 0, 0], 2.0, None, poses, 2.5, "x")[2] == "config"
    with pytest.raises(ConfigError, match="dataset.bound_radius"):
        resolve_bounds(None, -1.0, None, poses, 2.5, "x")


def test_bounds_from_points_do_not_depend_on_the_worlds_rotation():
    """An SfM world's axes are arbitrary: a ground square with an object on it, rotated and moved,
    gets the same sphere moved with it (a box along the world's axes would centre it lower)."""
    from scipy.spatial.transform import Rotation

    g = np.random.default_rng(1)
    ground = np.c_[g.uniform(-1.4, 1.4, 4000), np.full(4000, -0.7), g.uniform(-1.4, 1.4, 4000)]
    blob = g.normal(size=(1500, 3)) * [0.3, 0.6, 0.5]
    pts = np.concatenate([ground, blob])
    c0, r0 = bounds_from_points(pts)
    for seed in range(3):
        rot = Rotation.random(random_state=seed).as_matrix()
        t = g.normal(size=3) * 5
        c, r = bounds_from_points(pts @ rot.T + t)
        assert r == pytest.approx(r0, rel=1e-4)
        np.testing.assert_allclose(c, rot @ c0 + t, atol=1e-4)


@pytest.mark.parametrize("masks_as", ["mask", "alpha"])
def test_round_trip_through_applied_transform(tmp_path, masks_as):
    ds = scene_views()
    a = similarity(s=0.4, shift=(-3.0, 1.0, 2.0))
    write_nerfstudio(tmp_path / "cap", ds, applied_transform=a, masks_as=masks_as)
    back = load_nerfstudio(tmp_path / "cap", size=None, cache=False, bound_radius=1.0)
    assert np.allclose(back.world_from_scene, np.linalg.inv(a))  # a unit sphere: only applied undone
    assert back.holdout == [0] and len(back) == 6 and back.names[0] == "frame_00000"
    for c0, c1 in zip(ds.cameras, back.cameras):  # OpenGL axes on disk, OpenCV in memory
        o0, d0 = c0.rays(dtype=torch.float64)
        o1, d1 = c1.rays(dtype=torch.float64)
        assert torch.allclose(o1, o0, atol=1e-9) and torch.allclose(d1, d0, atol=1e-9)
    assert (back.images - ds.images).abs().max() <= 0.5 / 255 + 1e-6
    assert torch.allclose(back.masks, ds.masks)
    # bounds from the cameras: they look at the scene's centre, 3 away (ratio 2.5)
    auto = load_nerfstudio(tmp_path / "cap", size=None, cache=False)
    assert "bounds from cameras" in auto.source and auto.bound_radius == 1.0
    assert np.allclose(auto.world_from_scene, np.linalg.inv(a) @ np.diag([1.2, 1.2, 1.2, 1.0]), atol=1e-9)


def test_resize_distortion_and_sparse_points(tmp_path):
    import pyvista as pv

    ds = scene_views()
    for c in ds.cameras:
        c.distortion = (-0.1, 0.02, 0.0, 0.001)
    root = write_nerfstudio(tmp_path / "cap", ds)
    pts = np.random.default_rng(0).uniform(-0.5, 0.5, size=(400, 3)) + [0.2, 0.0, 0.0]
    pv.PolyData(pts).save(str(root / "sparse_pc.ply"))
    meta = json.loads((root / "transforms.json").read_text())
    meta["ply_file_path"] = "sparse_pc.ply"
    (root / "transforms.json").write_text(json.dumps(meta))
    half = load_nerfstudio(root, size=10, cache_dir=tmp_path / "cache")
    assert half.images.shape == (6, 8, 10, 3)
    assert half.cameras[0].distortion == pytest.approx((-0.1, 0.02, 0.0, 0.001))
    assert half.cameras[0].fx == pytest.approx(ds.cameras[0].fx / 2)
    assert "bounds from points" in half.source and abs(half.world_from_scene[0, 3] - 0.2) < 0.05
    again = load_nerfstudio(root, size=10, cache_dir=tmp_path / "cache")
    assert torch.equal(again.images, half.images)


def _edit(tmp_path, fn):
    root = write_nerfstudio(tmp_path / "cap", scene_views(n=3))
    meta = json.loads((root / "transforms.json").read_text())
    fn(root, meta)
    (root / "transforms.json").write_text(json.dumps(meta))
    return root


@pytest.mark.parametrize("fn,match", [
    (lambda r, m: m.pop("fl_x"), r"frames\[0\].fl_x: missing"),
    (lambda r, m: m.__setitem__("camera_model", "FISHEYE"), r"camera_model: 'FISHEYE' is not supported"),
    (lambda r, m: m["frames"][1].__setitem__("transform_matrix", [[float("nan")] * 4] * 4), r"frames\[1\].transform_matrix: contains NaN"),
    (lambda r, m: m["frames"][1].__setitem__("transform_matrix", [[1, 2], [3, 4]]), r"frames\[1\].transform_matrix: expected 4×4"),
    (lambda r, m: m["frames"][2].__setitem__("file_path", "images/missing.png"), r"frames\[2\].file_path: image not found"),
    (lambda r, m: m["frames"][0].pop("mask_path"), r"1 of 3 frames have no mask"),
    (lambda r, m: m.__setitem__("w", 21), r"frames\[0\].file_path: .*20×16 but 21×16 was expected"),
    (lambda r, m: m["frames"][1].__setitem__("w", 40), r"w/h: all frames must share one image size"),
    (lambda r, m: m.__setitem__("k3", 0.1), r"k3: is 0.1"),
    (lambda r, m: m.__setitem__("applied_transform", np.diag([1.0, 2.0, 1.0, 1.0])[:3].tolist()), r"applied_transform: expected a similarity"),
    (lambda r, m: m.__setitem__("frames", []), r"frames: no frames"),
])
def test_bad_fields_get_one_clear_error(tmp_path, fn, match):
    root = _edit(tmp_path, fn)
    with pytest.raises(ConfigError, match=match) as e:
        load_nerfstudio(root, size=None, cache=False)
    assert "transforms.json" in str(e.value) and "\n" not in str(e.value)


def test_written_sparse_points_bound_the_scene(tmp_path):
    from sdfrecon.data.nerfstudio import load_nerfstudio, write_nerfstudio
    from tests.data.test_dtu import scene_views

    pts = np.random.default_rng(1).normal(size=(500, 3)) * 0.3 + np.array([0.5, -0.2, 0.1])
    write_nerfstudio(tmp_path / "ns", scene_views(), points=pts)
    meta = json.loads((tmp_path / "ns" / "transforms.json").read_text())
    assert meta["ply_file_path"] == "sparse_pc.ply"
    back = load_nerfstudio(tmp_path / "ns", size=None, cache=False)
    centre, radius = bounds_from_points(pts)  # the loader's own robust bounds, from the written points
    assert np.allclose(back.world_from_scene[:3, 3], centre, atol=1e-5)
    assert np.cbrt(np.linalg.det(back.world_from_scene[:3, :3])) == pytest.approx(radius, rel=1e-5)
