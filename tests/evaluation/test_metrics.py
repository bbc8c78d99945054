"""Geometry metrics (sdfrecon/evaluation/metrics.py) on cases with known answers."""
from __future__ import annotations

import numpy as np
import pyvista as pv
import pytest

from sdfrecon.evaluation.metrics import surface_metrics
from sdfrecon.geometry.mesh import Mesh


def sphere_mesh(r: float) -> Mesh:
    p = pv.Sphere(radius=r, theta_resolution=160, phi_resolution=160).triangulate()
    return Mesh(np.asarray(p.points, float), p.faces.reshape(-1, 4)[:, 1:].astype(np.int64))


def test_mesh_against_itself_is_zero():
    m = sphere_mesh(1.0)
    gt, gtn = m.sample(5000, np.random.default_rng(1))
    res = surface_metrics(m, gt_points=gt, gt_normals=gtn, gt_mesh=m, held_out=gt, diagonal=m.bbox_diagonal(),
                          n_samples=5000)
    assert res["chamfer_l1"] < 1e-6
    assert res["fscore"] == 1.0
    assert res["held_out_distance"] < 1e-6
    assert res["normal_consistency"] > 0.98
    assert res["components"] == 1


def test_sphere_against_scaled_sphere_is_known():
    """Concentric spheres r and s·r are |s − 1|·r apart everywhere: Chamfer-L1 = |s − 1|·r,
    Chamfer-L2 = ((s − 1)·r)², and the F-score is 0 below that gap and 1 above it."""
    r, s = 1.0, 1.05
    gt = sphere_mesh(r)
    pred = sphere_mesh(r * s)
    pts, _ = gt.sample(5000, np.random.default_rng(2))
    diag = gt.bbox_diagonal()
    res = surface_metrics(pred, gt_points=pts, gt_mesh=gt, held_out=pts, diagonal=diag, tau_frac=0.01, n_samples=5000)
    gap = (s - 1) * r
    assert res["chamfer_l1"] == pytest.approx(gap, rel=0.01)
    assert res["chamfer_l2"] == pytest.approx(gap ** 2, rel=0.03)
    assert res["chamfer_l1_frac"] == pytest.approx(gap / diag, rel=0.01)
    assert res["fscore"] == 0.0  # τ = 1% of the diagonal (0.035) < gap (0.05)
    res2 = surface_metrics(pred, gt_points=pts, gt_mesh=gt, diagonal=diag, tau_frac=0.02, n_samples=5000)
    assert res2["fscore"] == 1.0  # τ = 0.069 > gap


def test_analytic_ground_truth():
    pred = sphere_mesh(1.02)
    gt_pts = sphere_mesh(1.0).sample(4000, np.random.default_rng(3))[0]
    res = surface_metrics(pred, gt_points=gt_pts, gt_sdf=lambda x: np.linalg.norm(x, axis=1) - 1.0,
                          diagonal=2 * np.sqrt(3), n_samples=4000)
    assert res["accuracy"] == pytest.approx(0.02, rel=0.02)
    assert res["completeness"] == pytest.approx(0.02, rel=0.05)


@pytest.mark.parametrize("scale", [1.03, 0.97])
def test_surface_bias_has_the_sign_of_the_offset(scale: float):
    """A sphere of radius s·r against the exact SDF of radius r: signed bias (s − 1)·r, > 0 for
    an inflated surface and < 0 for a shrunk one."""
    pred = sphere_mesh(scale)
    gt_pts = sphere_mesh(1.0).sample(2000, np.random.default_rng(4))[0]
    res = surface_metrics(pred, gt_points=gt_pts, gt_sdf=lambda x: np.linalg.norm(x, axis=1) - 1.0,
                          diagonal=2.0, n_samples=2000)
    assert res["surface_bias"] == pytest.approx(scale - 1.0, rel=0.02)
    assert res["surface_bias_frac"] == pytest.approx((scale - 1.0) / 2.0, rel=0.02)


def test_fscore_at_half_a_percent_is_reported_and_stricter():
    """surface_metrics also gives precision/recall/F-score at 0.5 % of the diagonal, from the same
    distances; the stricter threshold can only lower them (existing keys unchanged). A sphere
    0.025 out from the true one (diagonal 2√3: τ = 0.035, τ_05 = 0.017) passes 1 % and fails 0.5 %."""
    gt, pred = sphere_mesh(1.0), sphere_mesh(1.025)
    pts, nrm = gt.sample(3000, np.random.default_rng(0))
    res = surface_metrics(pred, gt_points=pts, gt_normals=nrm, gt_mesh=gt, diagonal=gt.bbox_diagonal(),
                          n_samples=3000)
    for k in ("precision", "recall", "fscore", "precision_05", "recall_05", "fscore_05", "tau_05"):
        assert k in res
    assert res["tau_05"] == pytest.approx(0.5 * res["tau"])
    assert res["fscore_05"] <= res["fscore"] and res["precision_05"] <= res["precision"]
    assert res["fscore"] > 0.95 and res["fscore_05"] < 0.05
