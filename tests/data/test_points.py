"""Point-cloud datasets (sdfrecon/data/points.py): loaders, splits, normalisation, bad input."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sdfrecon.config.errors import ConfigError
from sdfrecon.data.points import Normalization, estimate_normals, estimate_normals_and_planarity, load_point_cloud, read_points

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
BUNNY = SHARED / "bunny_pointcloud.npz"
COW = SHARED / "cow.obj"


def sphere_points(n: int = 200, r: float = 1.0) -> np.ndarray:
    v = np.random.default_rng(0).normal(size=(n, 3))
    return r * v / np.linalg.norm(v, axis=1, keepdims=True)


@pytest.mark.skipif(not BUNNY.is_file(), reason="shared bunny data not present")
def test_bunny_alternate_split():
    pc = load_point_cloud({"kind": "bunny", "name": "bunny", "path": str(BUNNY), "key": "verts"})
    raw = np.load(BUNNY)["verts"]
    assert len(pc.points) == 5000 and len(pc.held_out) == 5000
    assert np.allclose(pc.points, raw[::2]) and np.allclose(pc.held_out, raw[1::2])
    assert pc.normals is None and pc.gt_mesh is None


@pytest.mark.skipif(not COW.is_file(), reason="shared cow mesh not present")
def test_mesh_dataset_samples_surface_with_normals():
    pc = load_point_cloud({"kind": "mesh", "name": "cow", "path": str(COW), "n_points": 1000, "n_held_out": 500})
    assert pc.points.shape == (1000, 3) and pc.normals.shape == (1000, 3) and pc.held_out.shape == (500, 3)
    assert pc.gt_mesh is not None and pc.gt_mesh.n_faces == 5856
    from sdfrecon.geometry.mesh import point_to_mesh_distance
    assert point_to_mesh_distance(pc.points[:200], pc.gt_mesh).max() < 1e-6


def test_scene_dataset_points_on_surface(scene_yaml):
    pc = load_point_cloud({"kind": "scene", "name": "torus", "n_points": 300, "n_held_out": 100}, scene_yaml("torus"))
    x, y, z = pc.points.T
    d = np.sqrt((np.sqrt(x ** 2 + y ** 2) - 1.0) ** 2 + z ** 2) - 0.25
    assert np.abs(d).max() < 1e-4
    assert np.abs(pc.gt_sdf(pc.held_out)).max() < 1e-4
    assert np.allclose(np.linalg.norm(pc.normals, axis=1), 1.0, atol=1e-4)


@pytest.mark.parametrize("suffix", [".npy", ".npz", ".xyz", ".ply"])
def test_point_formats_round_trip(tmp_path, suffix):
    pts = sphere_points(100)
    nrm = pts.copy()
    path = tmp_path / f"cloud{suffix}"
    if suffix == ".npy":
        np.save(path, np.hstack([pts, nrm]))
    elif suffix == ".npz":
        np.savez(path, points=pts, normals=nrm)
    elif suffix == ".xyz":
        np.savetxt(path, np.hstack([pts, nrm]))
    else:
        import pyvista as pv
        cloud = pv.PolyData(pts)
        cloud.point_data["Normals"] = nrm.astype(np.float32)  # VTK writes only float normals
        cloud.save(str(path))
    p, n = read_points(path)
    assert np.allclose(p, pts, atol=1e-6)
    assert n is not None and np.allclose(n, nrm, atol=1e-6)


def test_normalization_round_trip():
    pts = sphere_points(50) * 3 + 7
    norm = Normalization.fit(pts, 0.8)
    x = norm.to_net(pts)
    assert np.abs(x).max() == pytest.approx(0.8)
    assert np.allclose(norm.to_original(x), pts)


@pytest.mark.parametrize("make,match", [
    (lambda p: np.save(p.with_suffix(".npy"), np.zeros((0, 3))), "empty"),
    (lambda p: np.save(p.with_suffix(".npy"), np.full((50, 3), np.nan)), "NaN"),
    (lambda p: np.save(p.with_suffix(".npy"), sphere_points(5)), "at least"),
    (lambda p: np.save(p.with_suffix(".npy"), np.zeros((50, 2))), "shape"),
    (lambda p: np.save(p.with_suffix(".npy"), np.zeros(50)), "shape"),
])
def test_bad_point_files(tmp_path, make, match):
    base = tmp_path / "bad"
    make(base)
    path = base.with_suffix(".npy")
    with pytest.raises(ConfigError, match=match) as e:
        load_point_cloud({"kind": "points", "path": str(path)})
    assert "bad.npy" in str(e.value)


def test_missing_file_and_wrong_key(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_point_cloud({"kind": "points", "path": str(tmp_path / "nope.npy")})
    np.savez(tmp_path / "k.npz", stuff=sphere_points(50))
    with pytest.raises(ConfigError, match=r"holds \['stuff'\]"):
        load_point_cloud({"kind": "bunny", "path": str(tmp_path / "k.npz"), "key": "verts"})
    (tmp_path / "t.txt").write_text("1 2 3\n4 5 oops\n")
    with pytest.raises(ConfigError, match="t.txt"):
        load_point_cloud({"kind": "points", "path": str(tmp_path / "t.txt")})
    with pytest.raises(ConfigError, match="dataset.kind"):
        load_point_cloud({"kind": "blob"})


def test_estimated_normals_are_the_surface_normals_up_to_sign():
    """On a sphere sampled densely, PCA normals of 16 neighbours are radial to within a degree."""
    v = np.random.default_rng(1).normal(size=(4000, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    n = estimate_normals(v * 2.0 + 1.0, k=16)
    assert n.shape == (4000, 3) and n.dtype == np.float32
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-5)
    assert np.abs((n * v).sum(1)).min() > 0.99


def test_planarity_tells_a_surface_from_a_line_of_points():
    """A sphere's neighbourhoods are planar (1 − λ₀/λ₁ near 1); a rod thinner than the noise is a line,
    whose least-variance direction is any around it: its planarity is low (its normal is not to be
    trusted); the normals are :func:`estimate_normals`'s."""
    rng = np.random.default_rng(2)
    v = rng.normal(size=(4000, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    n, planar = estimate_normals_and_planarity(v, k=16)
    assert planar.shape == (4000,) and planar.dtype == np.float32
    assert np.allclose(n, estimate_normals(v, k=16)) and (planar > 0.9).mean() > 0.99
    t = np.linspace(0.0, 1.0, 400)
    rod = np.stack([t, rng.normal(0.0, 0.003, 400), rng.normal(0.0, 0.003, 400)], axis=1)  # noise > radius
    _, p_rod = estimate_normals_and_planarity(rod, k=16)
    assert (p_rod < 0.9).mean() > 0.95         # below the scan fit's default threshold (task.train.scan)
