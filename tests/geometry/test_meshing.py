"""Marching cubes (sdfrecon/geometry/meshing.py): accuracy, block skipping, errors, components."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from sdfrecon.config.errors import ConfigError
from sdfrecon.geometry.meshing import MeshingError, extract_mesh, part_thickness, resolution_for


def sphere(r: float = 0.6, c=(0.0, 0.0, 0.0)):
    c = torch.tensor(c)
    return lambda x: (x - c).norm(dim=-1) - r


def test_sphere_vertices_lie_on_the_sphere():
    mesh, stats = extract_mesh(sphere(0.6), resolution=64)
    r = np.linalg.norm(mesh.vertices, axis=1)
    assert np.abs(r - 0.6).max() < 2e-3
    assert mesh.n_components() == 1
    # outward normals and winding
    assert (np.einsum("ij,ij->i", mesh.normals, mesh.vertices / r[:, None]) > 0.99).all()
    assert (np.einsum("ij,ij->i", mesh.face_normals(), mesh.vertices[mesh.faces].mean(1)) > 0).all()


def test_block_skipping_changes_nothing_and_skips_most():
    """Skipping blocks no surface can cross gives the same mesh as evaluating every voxel."""
    fast, s_fast = extract_mesh(sphere(0.5), resolution=96, block=8, skip_factor=1.0)
    full, s_full = extract_mesh(sphere(0.5), resolution=96, block=8, skip_factor=1e9)
    assert s_full.evaluated_fraction == 1.0
    assert s_fast.evaluated_fraction < 0.35
    assert fast.n_faces == full.n_faces
    assert np.allclose(np.sort(fast.vertices, axis=0), np.sort(full.vertices, axis=0), atol=1e-6)


def test_no_zero_crossing_is_a_clear_error():
    with pytest.raises(MeshingError, match="no surface"):
        extract_mesh(lambda x: x.norm(dim=-1) + 1.0, resolution=32)
    with pytest.raises(MeshingError, match="no surface"):
        extract_mesh(lambda x: -torch.ones(x.shape[0]), resolution=32)


def test_largest_component():
    two = lambda x: torch.minimum(sphere(0.3, (-0.5, 0, 0))(x), sphere(0.15, (0.5, 0, 0))(x))
    mesh, _ = extract_mesh(two, resolution=64)
    assert mesh.n_components() == 2
    big, _ = extract_mesh(two, resolution=64, largest_component=True)
    assert big.n_components() == 1
    assert big.vertices[:, 0].max() < 0


def test_fill_cavities_makes_closed_bubbles_solid_and_keeps_separate_parts():
    """A solid ball with two closed bubbles inside meshes as one sphere with ``fill_cavities``;
    two separate balls (both open to the outside) stay two; a field with no outside is left be."""
    ball, b1, b2 = sphere(0.6), sphere(0.15, (0.2, 0, 0)), sphere(0.1, (-0.25, 0.1, 0))
    bubbly = lambda x: torch.maximum(ball(x), -torch.minimum(b1(x), b2(x)))
    raw, s_raw = extract_mesh(bubbly, resolution=64)
    assert raw.n_components() == 3 and s_raw.cavities_filled == 0
    solid, s = extract_mesh(bubbly, resolution=64, fill_cavities=True)
    assert solid.n_components() == 1 and s.cavities_filled == 2
    assert np.abs(np.linalg.norm(solid.vertices, axis=1) - 0.6).max() < 2e-3
    two = lambda x: torch.minimum(sphere(0.3, (-0.5, 0, 0))(x), sphere(0.15, (0.5, 0, 0))(x))
    kept, s_two = extract_mesh(two, resolution=64, fill_cavities=True)
    assert kept.n_components() == 2 and s_two.cavities_filled == 0
    # inside out (positive only within a ball): no positive region touches the box, nothing filled
    inverted, s_inv = extract_mesh(lambda x: -ball(x), resolution=64, fill_cavities=True)
    assert inverted.n_components() == 1 and s_inv.cavities_filled == 0


@pytest.mark.parametrize("kw,field", [({"resolution": 4}, "resolution"), ({"skip_factor": 0.5}, "skip_factor"),
                                      ({"lo": (1, 1, 1), "hi": (0, 0, 0)}, "box")])
def test_bad_settings(kw, field):
    with pytest.raises(ConfigError, match=field):
        extract_mesh(sphere(), **kw)


def _plate(half_thickness: float):
    """The exact SDF of a 1 × 1 plate, ``2·half_thickness`` thick in z."""
    h = torch.tensor([0.5, 0.5, half_thickness])

    def sdf(x):
        q = x.abs() - h
        return q.clamp_min(0).norm(dim=-1) + q.max(-1).values.clamp_max(0)
    return sdf


def test_part_thickness_measures_a_plate_and_calls_a_ball_thick():
    g = torch.Generator().manual_seed(0)
    p = torch.rand(500, 3, generator=g) * 0.8 - 0.4
    p[:, 2] = 0.01 * torch.sign(torch.randn(500, generator=g))  # on both faces of a plate 0.02 thick
    t = part_thickness(_plate(0.01), p, max_depth=0.2)
    assert np.allclose(t, 0.02, atol=1e-4)
    q = torch.randn(300, 3, generator=g)
    q = 0.3 * q / q.norm(dim=-1, keepdim=True)
    assert np.isinf(part_thickness(lambda x: x.norm(dim=-1) - 0.3, q, max_depth=0.2)).all()  # deeper than the probe
    off = torch.full((4, 3), 0.9)  # far outside: no interior behind it
    assert np.isnan(part_thickness(lambda x: x.norm(dim=-1) - 0.3, off, max_depth=0.2)).all()


def test_resolution_for_puts_cells_across_the_thinnest_part():
    assert resolution_for(0.02, (-1,) * 3, (1,) * 3, 3, base=256, max_resolution=512) == 301
    assert resolution_for(0.2, (-1,) * 3, (1,) * 3, 3, base=256, max_resolution=512) == 256   # never below base
    assert resolution_for(1e-4, (-1,) * 3, (1,) * 3, 3, base=256, max_resolution=512) == 512  # capped
    assert resolution_for(float("inf"), (-1,) * 3, (1,) * 3, 3, base=256, max_resolution=512) == 256


def test_a_plate_thinner_than_a_cell_needs_the_raised_resolution():
    """A plate 0.012 thick falls between the grid points of 64³ over [-0.6, 0.6]³ (cell 0.019): no
    surface at all. At the resolution :func:`resolution_for` picks for it, both faces are whole."""
    sdf, lo, hi = _plate(0.006), (-0.6,) * 3, (0.6,) * 3
    with pytest.raises(MeshingError):
        extract_mesh(sdf, resolution=64, lo=lo, hi=hi)
    res = resolution_for(0.012, lo, hi, 3, base=64, max_resolution=512)
    assert res == 301
    fine, _ = extract_mesh(sdf, resolution=res, lo=lo, hi=hi)
    v, f = fine.vertices, fine.faces
    area = 0.5 * float(np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1).sum())
    assert area == pytest.approx(2.0 + 4 * 0.012, rel=0.02)
    assert fine.n_components() == 1
