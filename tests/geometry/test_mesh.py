"""Meshes (sdfrecon/geometry/mesh.py): sampling, connectivity, PLY output, point-to-mesh distance."""
from __future__ import annotations

import numpy as np
import pyvista as pv
import pytest

from sdfrecon.geometry.mesh import Mesh, load_mesh, point_to_mesh_distance


def _from_pv(poly) -> Mesh:
    poly = poly.triangulate()
    return Mesh(np.asarray(poly.points, float), poly.faces.reshape(-1, 4)[:, 1:].astype(np.int64))


def test_cube_area_and_sampling():
    m = _from_pv(pv.Cube())
    assert m.area() == pytest.approx(6.0)
    pts, nrm = m.sample(5000, np.random.default_rng(0))
    assert np.abs(pts).max() <= 0.5 + 1e-9
    # every sample lies on a face: one coordinate at ±0.5
    assert np.allclose(np.abs(pts).max(1), 0.5)
    assert np.allclose(np.linalg.norm(nrm, axis=1), 1.0)


def test_components_and_largest():
    a = pv.Sphere(radius=1.0, theta_resolution=16, phi_resolution=16)
    b = pv.Sphere(radius=0.3, center=(5, 0, 0), theta_resolution=8, phi_resolution=8)
    m = _from_pv(a.merge(b))
    assert m.n_components() == 2
    big = m.largest_component()
    assert big.n_components() == 1
    assert np.linalg.norm(big.vertices, axis=1).max() == pytest.approx(1.0, abs=1e-6)


def test_ply_round_trip(tmp_path):
    m = _from_pv(pv.Sphere())
    m.normals = np.tile([0.0, 0.0, 1.0], (m.n_vertices, 1))
    path = m.save_ply(tmp_path / "m.ply")
    back = load_mesh(path)
    assert back.n_faces == m.n_faces and back.n_vertices == m.n_vertices
    assert np.allclose(back.vertices, m.vertices, atol=1e-6)
    assert "Normals" in pv.read(str(path)).point_data
    assert not list(tmp_path.glob(".*tmp"))


def test_ply_round_trip_without_colours_has_none(tmp_path):
    m = _from_pv(pv.Sphere())
    path = m.save_ply(tmp_path / "m.ply")
    assert b"red" not in path.read_bytes().split(b"end_header")[0]
    assert load_mesh(path).colors is None


def test_ply_round_trip_with_colours(tmp_path):
    m = _from_pv(pv.Sphere())
    rng = np.random.default_rng(0)
    m.colors = rng.integers(0, 256, (m.n_vertices, 3), dtype=np.uint8)
    m.normals = m.vertex_normals()
    path = m.save_ply(tmp_path / "m.ply")
    header = path.read_bytes().split(b"end_header")[0].decode()
    assert "property uchar red\nproperty uchar green\nproperty uchar blue" in header
    assert header.index("property float nz") < header.index("property uchar red")
    back = load_mesh(path)
    assert np.allclose(back.vertices, m.vertices, atol=1e-6) and np.array_equal(back.faces, m.faces)
    assert back.colors is not None and back.colors.dtype == np.uint8
    assert np.array_equal(back.colors, m.colors)
    assert not list(tmp_path.glob(".*tmp"))


def test_colours_follow_their_vertices_through_subsets_and_transforms():
    a = pv.Sphere(radius=1.0, theta_resolution=16, phi_resolution=16)
    b = pv.Sphere(radius=0.3, center=(5, 0, 0), theta_resolution=8, phi_resolution=8)
    m = _from_pv(a.merge(b))
    # colour = a function of position, so a vertex's colour can be checked wherever it goes
    m.colors = np.where(m.vertices[:, :1] > 2.0, [0, 0, 255], [255, 0, 0]).astype(np.uint8)
    big = m.largest_component()
    assert big.colors is not None and big.n_vertices < m.n_vertices
    assert (big.colors == [255, 0, 0]).all()
    moved = big.transformed(2.0, np.array([1.0, 0.0, 0.0]))
    assert moved.colors is big.colors
    keep = m.vertices[m.faces].mean(1)[:, 0] > 2.0
    small = m.subset_faces(keep)
    assert (small.colors == [0, 0, 255]).all() and small.n_vertices == int((m.vertices[:, 0] > 2.0).sum())


def test_bad_colours_are_refused():
    m = _from_pv(pv.Cube())
    with pytest.raises(ValueError, match=r"\(V, 3\)"):
        Mesh(m.vertices, m.faces, colors=np.zeros((m.n_vertices, 4), np.uint8))
    with pytest.raises(ValueError, match="uint8"):
        Mesh(m.vertices, m.faces, colors=np.full((m.n_vertices, 3), 0.5))
    with pytest.raises(ValueError, match="0-255"):
        Mesh(m.vertices, m.faces, colors=np.full((m.n_vertices, 3), 300))
    ok = Mesh(m.vertices, m.faces, colors=np.full((m.n_vertices, 3), 200, dtype=np.int64))
    assert ok.colors.dtype == np.uint8 and (ok.colors == 200).all()


def test_vertex_normals_without_stored_normals_point_outward():
    m = _from_pv(pv.Sphere(radius=1.0, theta_resolution=32, phi_resolution=32))
    n = m.vertex_normals()
    used = np.unique(m.faces)
    radial = m.vertices[used] / np.linalg.norm(m.vertices[used], axis=1, keepdims=True)
    assert np.allclose(np.linalg.norm(n[used], axis=1), 1.0)
    assert (np.einsum("ij,ij->i", n[used], radial) > 0.95).all()


def test_point_to_mesh_distance_sphere():
    m = _from_pv(pv.Sphere(radius=1.0, theta_resolution=128, phi_resolution=128))
    pts = np.array([[2.0, 0, 0], [0, 0, 0.5], [0, 3.0, 0]])
    d = point_to_mesh_distance(pts, m)
    assert d == pytest.approx([1.0, 0.5, 2.0], abs=2e-3)


def test_load_mesh_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        load_mesh(tmp_path / "nope.obj")
    bad = tmp_path / "bad.ply"
    bad.write_bytes(b"ply\nformat garbage\n")
    with pytest.raises(ValueError, match="bad.ply"):
        load_mesh(bad)
