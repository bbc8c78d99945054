"""Cleaning an extracted mesh for export (``task=export``'s ``task.clean``): what no training
camera sees, components far smaller than the largest or that almost no data point supports, and decimation to a face budget. Each
function returns a new :class:`~sdfrecon.geometry.mesh.Mesh` (its coordinates unchanged) and
leaves the input alone."""
from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from sdfrecon.geometry.mesh import Mesh


def visible_vertices(vertices: np.ndarray, cameras: Sequence, center: Sequence[float], radius: float,
                     chunk: int = 1 << 18) -> np.ndarray:
    """Which ``vertices`` (V, 3, world units) a camera of ``cameras`` (:class:`~sdfrecon.geometry.camera.Camera`,
    OpenCV convention: +z forward) sees: in front of it and projected inside its image
    (``[0, width) × [0, height)`` pixels), and within the bounding sphere of ``center`` and
    ``radius``. Occlusion is not tested: a floater outside every frustum, or beyond the bounding
    sphere that bounds every training ray, is what no image can have made. Returns (V,) bool."""
    v = np.asarray(vertices, dtype=np.float64)
    seen = np.zeros(len(v), dtype=bool)
    inside = np.linalg.norm(v - np.asarray(center, dtype=np.float64), axis=1) <= float(radius) * (1 + 1e-6)
    for cam in cameras:
        w2c = torch.linalg.inv(cam.c2w.double()).numpy()
        for s in range(0, len(v), chunk):
            p = v[s:s + chunk] @ w2c[:3, :3].T + w2c[:3, 3]
            front = p[:, 2] > 1e-9
            uv = cam.project(torch.from_numpy(v[s:s + chunk])).numpy()
            seen[s:s + chunk] |= front & (uv[:, 0] >= 0) & (uv[:, 0] < cam.width) & \
                (uv[:, 1] >= 0) & (uv[:, 1] < cam.height)
    return seen & inside


def drop_unseen(mesh: Mesh, cameras: Sequence, center: Sequence[float], radius: float) -> Mesh:
    """``mesh`` less its faces none of whose vertices :func:`visible_vertices` sees (a face with one
    seen vertex stays, so the cut never opens the seen surface)."""
    if mesh.n_faces == 0:
        return mesh
    seen = visible_vertices(mesh.vertices, cameras, center, radius)
    return mesh.subset_faces(seen[mesh.faces].any(1))


def drop_small_components(mesh: Mesh, min_frac: float) -> tuple[Mesh, int]:
    """``mesh`` less the connected components whose area is below ``min_frac`` × the largest
    component's, and how many were dropped (0 < ``min_frac`` ≤ 1; 0: the mesh as it is)."""
    if min_frac <= 0 or mesh.n_faces == 0:
        return mesh, 0
    n, face_label = mesh.component_labels()  # a label per face
    if n <= 1:
        return mesh, 0
    area = np.bincount(face_label, weights=mesh.face_areas(), minlength=n)
    keep = area >= float(min_frac) * area.max()
    return mesh.subset_faces(keep[face_label]), int(n - keep.sum())


def drop_unsupported_components(mesh: Mesh, points: np.ndarray, reach: float, min_points: int) -> tuple[Mesh, int]:
    """``mesh`` less the connected components that fewer than ``min_points`` of the data ``points``
    (P, 3, the mesh's units) support, and how many were dropped. A point supports the component
    of its nearest vertex when that vertex is within ``reach``: a speck the fit raised around a few
    stray returns has a handful, any surface the data defines has many (``min_points`` ≤ 0: the
    mesh as it is). A component no point is near (a surface closed where nothing was seen, apart
    from the rest) counts none: it goes too, unless it is the only one."""
    if min_points <= 0 or mesh.n_faces == 0:
        return mesh, 0
    n, face_label = mesh.component_labels()
    if n <= 1:
        return mesh, 0
    from scipy.spatial import cKDTree

    vertex_label = np.zeros(mesh.n_vertices, dtype=np.int64)
    vertex_label[mesh.faces.reshape(-1)] = np.repeat(face_label, 3)
    d, nearest = cKDTree(mesh.vertices).query(np.asarray(points, dtype=np.float64), workers=-1)
    support = np.bincount(vertex_label[nearest[d <= float(reach)]], minlength=n)
    keep = support >= int(min_points)
    if not keep.any():  # nothing is supported: leave the mesh to the metrics rather than return none
        return mesh, 0
    return mesh.subset_faces(keep[face_label]), int(n - keep.sum())


def decimate(mesh: Mesh, n_faces: int) -> Mesh:
    """``mesh`` decimated to about ``n_faces`` triangles by VTK's quadric decimation (pyvista's
    ``decimate``, which reaches the budget where ``decimate_pro`` with topology kept stops short);
    vertex normals recomputed from the faces, colours dropped (re-colour the result). A mesh
    already within the budget is returned as it is."""
    if mesh.n_faces <= n_faces:
        return mesh
    poly = Mesh(mesh.vertices, mesh.faces).to_pyvista()
    out = poly.decimate(1.0 - n_faces / mesh.n_faces).triangulate().clean()
    faces = np.asarray(out.faces).reshape(-1, 4)[:, 1:].astype(np.int64)
    m = Mesh(np.asarray(out.points, dtype=np.float64), faces)
    return Mesh(m.vertices, m.faces, _outward(m, mesh).vertex_normals())


def _outward(m: Mesh, like: Mesh) -> Mesh:
    """``m`` with its winding flipped if its faces point to the other side of ``like``'s: the sign
    of Σ (face centre − centroid) · face normal (positive for an outward-wound closed surface)."""
    def side(x: Mesh) -> float:
        return float(((x.vertices[x.faces].mean(1) - x.vertices.mean(0)) * x.face_normals()).sum())

    if side(m) * side(like) < 0:
        return Mesh(m.vertices, m.faces[:, ::-1].copy())
    return m
