"""Per-vertex mesh error and the ground-truth overlay (sdfrecon/evaluation/mesh_error.py) on cases with known
answers: concentric spheres are (s − 1)·r apart at every vertex, whatever the ground truth is."""
from __future__ import annotations

import json

import numpy as np
import pyvista as pv
import pytest

from sdfrecon.evaluation.mesh_error import GroundTruth, read_mesh_error, vertex_distances, write_mesh_error
from sdfrecon.geometry.mesh import Mesh, load_mesh
from sdfrecon.records.runs import RunRecord, read_record


def sphere_mesh(r: float, res: int = 64) -> Mesh:
    p = pv.Sphere(radius=r, theta_resolution=res, phi_resolution=res).triangulate()
    return Mesh(np.asarray(p.points, float), p.faces.reshape(-1, 4)[:, 1:].astype(np.int64))


def sphere_sdf(x: np.ndarray) -> np.ndarray:
    return np.linalg.norm(x, axis=-1) - 1.0


@pytest.fixture
def record(tmp_path) -> RunRecord:
    return RunRecord.create(tmp_path / "run", task="fit_points", runs_root=tmp_path)


def test_distances_to_each_kind_of_ground_truth():
    pred = sphere_mesh(1.05)
    gt = sphere_mesh(1.0, res=160)
    exact = vertex_distances(pred.vertices, GroundTruth(sdf=sphere_sdf))
    assert exact == pytest.approx(np.full(pred.n_vertices, 0.05), abs=1e-6)  # pyvista stores float32
    to_mesh = vertex_distances(pred.vertices, GroundTruth(mesh=gt, sdf=sphere_sdf))  # the mesh wins
    assert to_mesh == pytest.approx(exact, abs=1e-3)  # a 160² sphere's facets are < 1e-3 off
    pts, _ = gt.sample(20000, np.random.default_rng(0))
    to_points = vertex_distances(pred.vertices, GroundTruth(points=pts))
    assert (to_points >= 0.05 - 1e-3).all() and np.median(to_points) < 0.07  # nearest point: ≥ the gap
    with pytest.raises(ValueError, match="no ground truth"):
        vertex_distances(pred.vertices, GroundTruth())


def test_write_mesh_error_writes_the_files_and_the_record(record):
    pred = sphere_mesh(1.05)
    pred.save_ply(record.dir / "mesh.ply")
    record.add_artifact("mesh.ply", "mesh")
    diag = 2 * np.sqrt(3.0)  # a unit sphere's bounding-box diagonal
    shift = np.eye(4)
    shift[:3, :3] *= 2.0
    shift[:3, 3] = (1.0, 0.0, 0.0)
    entry = write_mesh_error(record, pred, GroundTruth(sdf=sphere_sdf, points=sphere_mesh(1.0).vertices), diag,
                             "mesh.ply", to_saved=shift)
    assert entry is not None and entry["to"] == "sdf"
    err = read_mesh_error(record.dir / "mesh_error.npy", pred.n_vertices)
    assert err == pytest.approx(np.full(pred.n_vertices, 0.05 / diag), rel=1e-5)  # a fraction of the diagonal
    assert entry["p95"] == pytest.approx(0.05 / diag, rel=1e-5)
    rec = read_record(record.dir)
    kinds = {a["path"]: a["kind"] for a in rec["artifacts"]}
    assert kinds == {"mesh.ply": "mesh", "mesh_error.npy": "vertex_error", "gt_mesh.ply": "gt_mesh"}
    assert rec["summary"]["vertex_error"]["file"] == "mesh_error.npy"
    json.dumps(rec)  # plain JSON
    gt = load_mesh(record.dir / "gt_mesh.ply")  # the analytic sphere meshed, then moved like the saved mesh
    r = np.linalg.norm(gt.vertices - (1.0, 0.0, 0.0), axis=1)
    assert gt.n_faces > 1000 and r == pytest.approx(np.full(len(r), 2.0), abs=0.02)


def test_points_only_ground_truth_is_a_point_cloud_overlay(record):
    pred = sphere_mesh(1.02)
    pts = sphere_mesh(1.0, res=100).vertices
    entry = write_mesh_error(record, pred, GroundTruth(points=pts), 2.0)
    assert entry["to"] == "points"
    import trimesh
    cloud = trimesh.load(record.dir / "gt_mesh.ply", process=False)
    assert len(cloud.vertices) == len(pts) and not len(getattr(cloud, "faces", []))


def test_no_ground_truth_writes_nothing_and_bad_input_is_refused(record):
    assert write_mesh_error(record, sphere_mesh(1.0), GroundTruth(), 1.0) is None
    assert not (record.dir / "mesh_error.npy").exists()
    with pytest.raises(ValueError, match="diagonal"):
        write_mesh_error(record, sphere_mesh(1.0), GroundTruth(sdf=sphere_sdf), 0.0)
    np.save(record.dir / "bad.npy", np.zeros((3, 2)))
    with pytest.raises(ValueError, match="float32"):
        read_mesh_error(record.dir / "bad.npy")
    np.save(record.dir / "short.npy", np.zeros(3, np.float32))
    with pytest.raises(ValueError, match="3 values for a mesh of 5"):
        read_mesh_error(record.dir / "short.npy", 5)
