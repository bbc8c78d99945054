"""Simulated depth scans (sdfrecon/data/scan_capture.py) and ``dataset=scan``'s file
(sdfrecon/data/scan_dataset.py): points on the surface seen from their sensors, noise along the
ray, grazing returns lost, the file cached and read back."""
from __future__ import annotations

import numpy as np
import pytest

from sdfrecon.config.errors import ConfigError
from sdfrecon.data.mesh_views import bounding_sphere, mesh_view_cameras
from sdfrecon.data.points import load_point_cloud
from sdfrecon.data.scan_capture import _locator, main, simulate_scan
from sdfrecon.data.scan_io import read_scan
from sdfrecon.geometry.mesh import Mesh


def sphere(r: float = 1.0, res: int = 60) -> Mesh:
    import pyvista as pv

    s = pv.Sphere(radius=r, theta_resolution=res, phi_resolution=res).triangulate()
    return Mesh(np.asarray(s.points, np.float64), np.asarray(s.faces).reshape(-1, 4)[:, 1:].astype(np.int64))


def cams(mesh: Mesh, n: int = 4, size: int = 48, **kw):
    c, h = bounding_sphere(mesh)
    return mesh_view_cameras({"n_views": n, "width": size, "height": size, **kw}, c, h)


def exact_distance(mesh: Mesh, pts: np.ndarray) -> np.ndarray:
    import vtk

    loc = _locator(mesh)
    cp, ci, si, d2 = [0.0, 0.0, 0.0], vtk.reference(0), vtk.reference(0), vtk.reference(0.0)
    out = []
    for p in pts:
        loc.FindClosestPoint(p, cp, ci, si, d2)
        out.append(float(d2) ** 0.5)
    return np.asarray(out)


def test_noise_free_points_lie_on_the_mesh_and_face_their_sensor():
    m = sphere()
    cs = cams(m)
    scan, stats = simulate_scan(m, cs, noise=0.0)
    assert stats.points == len(scan.points) > 1000 and len(stats.points_per_view) == 4
    assert exact_distance(m, scan.points[::7]).max() < 1e-6
    centres = {tuple(np.round(c.center.numpy(), 9)) for c in cs}
    assert {tuple(np.round(o, 9)) for o in np.unique(scan.origins, axis=0)} == centres
    # only what the sensors see: on a sphere the outward normal (= the point) faces the sensor
    n = scan.points / np.linalg.norm(scan.points, axis=1, keepdims=True)
    assert ((n * (scan.origins - scan.points)).sum(1) > 0).all()
    assert scan.normals is None


def test_noise_is_along_the_ray_with_the_given_spread():
    m = sphere()
    cs = cams(m, n=3)
    clean, _ = simulate_scan(m, cs, noise=0.0, max_incidence_deg=90.0)
    noisy, _ = simulate_scan(m, cs, noise=0.005, seed=3, max_incidence_deg=90.0)
    assert len(clean.points) == len(noisy.points)
    d = noisy.points - clean.points
    ray = clean.points - clean.origins
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    along = (d * ray).sum(1)
    assert np.abs(d - along[:, None] * ray).max() < 1e-9            # no error across the ray
    diag = m.bbox_diagonal()
    assert 0.9 < along.std() / (0.005 * diag) < 1.1 and abs(along.mean()) < 0.2 * 0.005 * diag
    again, _ = simulate_scan(m, cs, noise=0.005, seed=3, max_incidence_deg=90.0)
    assert np.array_equal(again.points, noisy.points)               # the seed fixes the noise


def test_grazing_returns_are_lost_beyond_the_incidence_limit():
    m = sphere()
    cs = cams(m, n=2)
    all_, s90 = simulate_scan(m, cs, noise=0.0, max_incidence_deg=90.0)
    some, s45 = simulate_scan(m, cs, noise=0.0, max_incidence_deg=45.0)
    assert s90.grazing_dropped == 0 and s45.grazing_dropped > 0
    assert len(some.points) + s45.grazing_dropped == len(all_.points)
    n = some.points / np.linalg.norm(some.points, axis=1, keepdims=True)
    ray = some.points - some.origins
    cos = -(n * ray).sum(1) / np.linalg.norm(ray, axis=1)
    assert cos.min() > np.cos(np.radians(45.0)) - 0.05               # (a facet's normal, not the sphere's)


def test_the_upper_hemisphere_sees_nothing_underneath():
    m = sphere()
    upper, _ = simulate_scan(m, cams(m, n=6, min_elevation_deg=20.0), noise=0.0)
    whole, _ = simulate_scan(m, cams(m, n=6), noise=0.0)
    # z-up: from 23° and up at 5.2 radii a sensor sees down to about −56°; the bottom cap never
    assert upper.points[:, 2].min() > -0.9 and whole.points[:, 2].min() < -0.95


def test_the_command_line_writes_a_scan_file(tmp_path):
    out = tmp_path / "plane.ply"
    main(["procedural:plane", str(out), "--views", "2", "--size", "32", "--noise", "0"])
    scan = read_scan(out)
    assert len(scan.points) > 100 and scan.origins is not None


def scan_cfg(tmp_path, **kw):
    return {"kind": "scan", "name": "plane", "path": "procedural:plane", "camera": {"n_views": 3, "width": 32,
            "height": 32}, "cache_dir": str(tmp_path), "n_held_out": 500, **kw}


def test_dataset_scan_writes_the_file_once_and_reads_it_back(tmp_path):
    cloud = load_point_cloud(scan_cfg(tmp_path), seed=0)
    files = sorted(tmp_path.glob("plane-*.ply"))
    assert len(files) == 1 and cloud.source == str(files[0])
    assert cloud.origins is not None and cloud.origins.shape == cloud.points.shape and cloud.normals is None
    assert cloud.gt_mesh is not None and cloud.held_out.shape == (500, 3)
    mtime = files[0].stat().st_mtime_ns
    again = load_point_cloud(scan_cfg(tmp_path), seed=0)
    assert files[0].stat().st_mtime_ns == mtime and np.allclose(again.points, cloud.points)
    other = load_point_cloud(scan_cfg(tmp_path), seed=1)          # another noise draw: another file
    assert len(list(tmp_path.glob("plane-*.ply"))) == 2 and not np.allclose(other.points, cloud.points)


def test_dataset_scan_without_origins_as_bare_xyz(tmp_path):
    cloud = load_point_cloud(scan_cfg(tmp_path, origins=False, format="xyz"), seed=0)
    assert cloud.origins is None and cloud.source.endswith(".xyz")
    assert np.loadtxt(cloud.source).shape[1] == 3


@pytest.mark.parametrize("key,value,field", [("format", "las", "dataset.format"), ("noise", -0.1, "dataset.noise"),
                                             ("max_incidence_deg", 0.0, "dataset.max_incidence_deg"),
                                             ("camera", {"n_views": 0}, "dataset.camera.n_views")])
def test_dataset_scan_refuses_bad_settings(tmp_path, key, value, field):
    with pytest.raises(ConfigError) as e:
        load_point_cloud(scan_cfg(tmp_path, **{key: value}), seed=0)
    assert e.value.field == field
