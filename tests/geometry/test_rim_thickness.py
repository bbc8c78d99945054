"""A plate's thickness read off its rim (sdfrecon/geometry/rim_thickness.py): a plate and a block
scanned from above, the estimate against the true thickness, none on the block."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from sdfrecon.geometry.rim_thickness import rim_thickness
from sdfrecon.geometry.view_rays import ViewRays
from sdfrecon.data.points import estimate_normals_and_planarity
from tests.geometry.test_visibility import ABOVE, _scans

PLATE = (np.array([-0.8, -0.8, 0.40]), np.array([0.0, -0.1, 0.415]))  # 0.015 thick (~4 spacings), free-standing
BLOCK = (np.array([0.2, 0.1, -0.3]), np.array([0.7, 0.7, 0.2]))       # a solid


@pytest.fixture(scope="module")
def scan():
    p, o = _scans([PLATE, BLOCK], ABOVE)
    sp = float(np.median(cKDTree(p).query(p, k=2)[0][:, 1]))
    n, planar = estimate_normals_and_planarity(p, 16)
    n = ViewRays(p, o, 3 * sp).orient(n)
    return p, n, planar >= 0.9, sp


def _on(p, box, pad=0.0):
    lo, hi = box
    return ((p >= lo - pad) & (p <= hi + pad)).all(1)


def test_a_plates_top_gets_its_thickness_and_a_solids_top_none(scan):
    p, n, trusted, sp = scan
    h = rim_thickness(p, n, trusted, noise=1e-4, spacing=sp)
    top_plate = trusted & _on(p, PLATE) & (np.abs(p[:, 2] - 0.415) < 1e-6) & (n[:, 2] > 0.9)
    top_block = trusted & _on(p, BLOCK) & (np.abs(p[:, 2] - 0.2) < 1e-6) & (n[:, 2] > 0.9)
    est = h[top_plate]
    assert np.isfinite(est).mean() > 0.2                               # within 20 spacings of its rims
    assert np.median(est[np.isfinite(est)]) == pytest.approx(0.015, rel=0.3)
    assert np.isfinite(h[top_block]).mean() < 0.02                     # its sides run on: open rims
    assert not np.isfinite(h[~trusted]).any()


def test_no_trusted_point_or_no_rim_gives_none():
    p = np.random.default_rng(1).random((200, 3))
    n = np.tile([0.0, 0.0, 1.0], (200, 1))
    assert np.isinf(rim_thickness(p, n, np.zeros(200, bool), 1e-3, 0.01)).all()
    flat = np.column_stack([p[:, :2], np.zeros(200)])                   # one face, no edge face anywhere
    assert np.isinf(rim_thickness(flat, n, np.ones(200, bool), 1e-3, 0.05)).all()
