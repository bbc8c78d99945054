"""Dropping the components the data does not support (sdfrecon/geometry/mesh_clean.py)."""
from __future__ import annotations

import numpy as np
import torch

from sdfrecon.geometry.mesh import Mesh
from sdfrecon.geometry.mesh_clean import drop_unsupported_components
from sdfrecon.geometry.meshing import extract_mesh


def _ball(center, radius: float, res: int = 24) -> Mesh:
    c = torch.tensor(center, dtype=torch.float32)
    lo, hi = tuple(float(v - 1.5 * radius) for v in c), tuple(float(v + 1.5 * radius) for v in c)
    return extract_mesh(lambda x: (x - c).norm(dim=-1) - radius, res, lo, hi)[0]


def _join(*meshes: Mesh) -> Mesh:
    offs = np.cumsum([0] + [m.n_vertices for m in meshes])[:-1]
    return Mesh(np.concatenate([m.vertices for m in meshes]), np.concatenate([m.faces + o for m, o in zip(meshes, offs)]))


def _on_sphere(center, radius: float, n: int, seed: int) -> np.ndarray:
    d = np.random.default_rng(seed).normal(size=(n, 3))
    return np.asarray(center) + radius * d / np.linalg.norm(d, axis=1, keepdims=True)


def test_a_speck_around_a_few_stray_points_goes_and_a_small_part_with_data_stays():
    body, part, speck, bare = _ball((0, 0, 0), 0.5), _ball((1.2, 0, 0), 0.1), _ball((0, 1.0, 0), 0.03), \
        _ball((0, -1.2, 0), 0.2)
    mesh = _join(body, part, speck, bare)
    assert mesh.n_components() == 4
    points = np.concatenate([_on_sphere((0, 0, 0), 0.5, 3000, 0), _on_sphere((1.2, 0, 0), 0.1, 40, 1),
                             _on_sphere((0, 1.0, 0), 0.03, 5, 2)])  # nothing near the bare ball
    kept, dropped = drop_unsupported_components(mesh, points, reach=0.02, min_points=16)
    assert dropped == 2 and kept.n_components() == 2
    assert kept.n_faces == body.n_faces + part.n_faces
    # a part supported by points just beyond the reach counts none of them
    far = _on_sphere((1.2, 0, 0), 0.13, 40, 1)
    kept, dropped = drop_unsupported_components(mesh, np.concatenate([points[:3000], far]), 0.02, 16)
    assert kept.n_faces == body.n_faces and dropped == 3


def test_the_filter_off_one_component_or_nothing_supported_leave_the_mesh():
    body, speck = _ball((0, 0, 0), 0.5), _ball((0, 1.0, 0), 0.03)
    two = _join(body, speck)
    pts = _on_sphere((0, 0, 0), 0.5, 500, 0)
    assert drop_unsupported_components(two, pts, 0.02, 0) == (two, 0)
    assert drop_unsupported_components(body, pts[:3], 0.02, 16) == (body, 0)  # one component: kept whatever
    assert drop_unsupported_components(two, pts + 5.0, 0.02, 16) == (two, 0)  # no support anywhere: left alone
