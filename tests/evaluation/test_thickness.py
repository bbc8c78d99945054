"""The plates' thickness against the truth (sdfrecon/evaluation/thickness.py)."""
from __future__ import annotations

import numpy as np

from sdfrecon.evaluation.thickness import PlateProbe
from sdfrecon.geometry.mesh import Mesh


def box(lo, hi) -> Mesh:
    import pyvista as pv

    b = pv.Box(bounds=(lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]), level=8).triangulate()
    return Mesh(np.asarray(b.points, np.float64), np.asarray(b.faces).reshape(-1, 4)[:, 1:].astype(np.int64))


T = 0.02  # a 2 × 2 plate 0.02 thick: 0.7% of its diagonal


def test_a_plate_measured_against_itself_is_one_and_a_slab_is_thicker():
    truth = box((-1, -1, 0), (1, 1, T))
    probe = PlateProbe(truth, n_probe=400)
    assert probe.plate_fraction > 0.9 and np.allclose(probe.thickness, T, rtol=1e-3)
    same = probe.measure(truth)
    assert abs(same["plate_thickness_ratio"] - 1.0) < 1e-3 and same["plates_lost"] == 0.0
    slab = probe.measure(box((-1, -1, -T), (1, 1, 2 * T)))        # inflated to 3× about the same plate
    assert abs(slab["plate_thickness_ratio"] - 3.0) < 0.01


def test_a_lost_plate_and_a_shape_without_plates():
    truth = box((-1, -1, 0), (1, 1, T))
    lost = PlateProbe(truth, n_probe=200).measure(box((3, 3, 3), (4, 4, 4)))
    assert lost["plates_lost"] == 1.0 and lost["plate_thickness_ratio"] is None
    cube = PlateProbe(box((-1, -1, -1), (1, 1, 1)), n_probe=200)
    assert cube.plate_fraction == 0.0 and cube.measure(cube.truth)["plate_thickness_ratio"] is None
