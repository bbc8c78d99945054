"""Marching cubes (sdfrecon/meshing.py): accuracy, block skipping, errors, components."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from sdfrecon.errors import ConfigError
from sdfrecon.meshing import MeshingError, extract_mesh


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


@pytest.mark.parametrize("kw,field", [({"resolution": 4}, "resolution"), ({"skip_factor": 0.5}, "skip_factor"),
                                      ({"lo": (1, 1, 1), "hi": (0, 0, 0)}, "box")])
def test_bad_settings(kw, field):
    with pytest.raises(ConfigError, match=field):
        extract_mesh(sphere(), **kw)
