"""Meshes (sdfrecon/mesh.py): sampling, connectivity, PLY output, point-to-mesh distance."""
from __future__ import annotations

import numpy as np
import pyvista as pv
import pytest

from sdfrecon.mesh import Mesh, load_mesh, point_to_mesh_distance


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
