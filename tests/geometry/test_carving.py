"""Occupancy carving (sdfrecon/geometry/carving.py): what is outside, what stays enclosed, lookups, errors."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial import cKDTree

from sdfrecon.config.errors import ConfigError
from sdfrecon.geometry.carving import OutsideCarving


def _sphere_points(n: int = 6000, r: float = 0.5, hole: float = 0.0) -> np.ndarray:
    """Points on a sphere of radius r; with ``hole`` > 0, none within that angle (rad) of +z."""
    rng = np.random.default_rng(0)
    p = rng.normal(size=(n, 3))
    p = r * p / np.linalg.norm(p, axis=1, keepdims=True)
    return p[np.arccos(np.clip(p[:, 2] / r, -1, 1)) > hole] if hole else p


def test_a_closed_shell_keeps_its_interior_and_carves_the_rest():
    c = OutsideCarving(cKDTree(_sphere_points()), clearance=0.06, resolution=48)
    assert c.clearance_used == 0.06
    probe = torch.tensor([[0.0, 0.0, 0.0], [0.2, 0.1, 0.0], [0.8, 0.0, 0.0], [0.0, -0.9, 0.9], [2.0, 0.0, 0.0]])
    assert c.outside(probe).tolist() == [False, False, True, True, True]  # beyond the box: outside
    assert c.enclosed_fraction > 0.03  # the ball of radius 0.44 free inside
    assert 0.7 < c.outside_fraction < 0.95


def test_a_gap_wider_than_the_clearance_raises_it_until_the_interior_holds():
    """Through a gap wider than 2 × clearance the flood reaches the inside; the ladder sees an
    interior at a larger clearance and takes that one. A gap wider than the ladder's top leaks."""
    pts = _sphere_points(hole=0.3)  # a cap 0.3 across removed
    c = OutsideCarving(cKDTree(pts), clearance=0.06, resolution=48)
    assert c.clearance_used > 0.06 and c.enclosed_fraction > 0.01
    assert not c.outside(torch.zeros(1, 3)).any()
    wide = OutsideCarving(cKDTree(_sphere_points(hole=1.0)), clearance=0.03, resolution=48)  # 0.84 across
    assert wide.enclosed_fraction == 0.0 and wide.outside(torch.zeros(1, 3)).all()


def test_both_sides_of_a_thin_sheet_are_outside():
    g = np.linspace(-0.5, 0.5, 60)
    x, y = np.meshgrid(g, g)
    sheet = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], -1)
    c = OutsideCarving(cKDTree(sheet), clearance=0.05, resolution=40)
    assert c.outside(torch.tensor([[0.0, 0.0, 0.2], [0.0, 0.0, -0.2]])).all()
    assert not c.outside(torch.tensor([[0.0, 0.0, 0.0]])).any()  # on the data: within the clearance
    assert c.enclosed_fraction == 0.0


@pytest.mark.parametrize("kw, field", [({"clearance": 0.0}, "clearance"), ({"clearance": float("nan")}, "clearance"),
                                       ({"clearance": 0.1, "resolution": 4}, "resolution"),
                                       ({"clearance": 0.1, "resolution": 32.0}, "resolution")])
def test_bad_settings_name_their_key(kw, field):
    with pytest.raises(ConfigError, match=f"task.train.carve.{field}"):
        OutsideCarving(cKDTree(_sphere_points(200)), **kw)
