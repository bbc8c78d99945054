"""Per-vertex error of a reconstructed mesh against its ground truth, written at evaluation time.

The results service colours a mesh by it (a colour bar in % of the diagonal) and shows the
ground truth as an overlay; users can read both with NumPy or any mesh tool. For a mesh artifact
``<stem>.ply`` of a run, :func:`write_mesh_error` writes beside it:

* ``<stem>_error.npy`` -- float32 (V,): the unsigned distance from each vertex of ``<stem>.ply``
  (same order) to the ground-truth surface, as a *fraction of the ground truth's bounding-box
  diagonal* (the metrics' ``*_frac`` unit; a similarity such as a loader's world transform leaves
  it unchanged). Artifact kind ``vertex_error``.
* ``gt_<stem>.ply`` -- the ground truth in the coordinates of ``<stem>.ply``: the ground-truth
  mesh, else the zero level set of an analytic SDF (marching cubes), else the ground-truth points
  (at most :data:`MAX_GT_POINTS`, a PLY without faces). Artifact kind ``gt_mesh``.

and merges ``vertex_error`` into the summary: ``{"mesh", "file", "gt_mesh", "to", "median",
"p95", "max"}`` (the three numbers are fractions of the diagonal; ``to`` says what the distance
is measured to: ``mesh`` (exact point-to-triangle), ``sdf`` (|exact SDF|) or ``points`` (the
nearest ground-truth point, an over-estimate by up to the points' spacing)).
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from sdfrecon.geometry.mesh import Mesh, point_to_mesh_distance
from sdfrecon.records.atomic import atomic_file
from sdfrecon.records.runs import RunRecord

MAX_GT_POINTS = 100_000   # a points-only ground truth is subsampled to this many for the overlay
GT_SURFACE_RESOLUTION = 128  # marching-cubes grid of an analytic ground truth's overlay (per axis)
KINDS = ("mesh", "sdf", "points")


@dataclass
class GroundTruth:
    """What a dataset knows of the true surface, in the coordinates of the mesh being scored:
    a mesh, an exact SDF (points (K, 3) → signed distances (K,), NumPy in and out) and/or
    surface points (K, 3). The most exact one present is used (mesh, then SDF, then points)."""

    mesh: Mesh | None = None
    sdf: Callable[[np.ndarray], Any] | None = None
    points: np.ndarray | None = None

    @property
    def kind(self) -> str | None:
        """``mesh``, ``sdf`` or ``points``: what distances are measured to (None: no ground truth)."""
        if self.mesh is not None and self.mesh.n_faces:
            return "mesh"
        if self.sdf is not None:
            return "sdf"
        if self.points is not None and len(self.points):
            return "points"
        return None


def vertex_distances(vertices: np.ndarray, gt: GroundTruth, chunk: int = 65536) -> np.ndarray:
    """Return the unsigned distance (V,) float64 from each of ``vertices`` (V, 3) to the ground
    truth, in the vertices' units. Raises ValueError when ``gt`` holds no ground truth."""
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    kind = gt.kind
    if kind is None:
        raise ValueError("mesh error: no ground truth (no mesh, SDF or points)")
    if len(v) == 0:
        return np.zeros(0)
    if kind == "mesh":
        return point_to_mesh_distance(v, gt.mesh)  # type: ignore[arg-type]
    if kind == "sdf":
        sdf = gt.sdf
        assert sdf is not None
        out = np.empty(len(v))
        for s in range(0, len(v), chunk):  # an SDF backed by torch: bounded memory per call
            out[s:s + chunk] = np.abs(np.asarray(sdf(v[s:s + chunk]), dtype=np.float64).reshape(-1))
        return out
    from scipy.spatial import cKDTree

    d, _ = cKDTree(np.asarray(gt.points, dtype=np.float64)).query(v, workers=-1)
    return np.asarray(d, dtype=np.float64)


def gt_surface(gt: GroundTruth, lo: np.ndarray, hi: np.ndarray,
               resolution: int = GT_SURFACE_RESOLUTION, seed: int = 0) -> Mesh:
    """Return the ground truth as a mesh for the overlay: the mesh itself; an analytic SDF's zero
    level set in the box [lo, hi] (3-vectors) by marching cubes at ``resolution`` per axis; or
    the points (subsampled to :data:`MAX_GT_POINTS`) as a mesh without faces."""
    kind = gt.kind
    if kind == "mesh":
        return gt.mesh  # type: ignore[return-value]
    if kind == "sdf":
        import torch

        from sdfrecon.geometry.meshing import extract_mesh

        exact = gt.sdf
        assert exact is not None

        def sdf(x: torch.Tensor) -> torch.Tensor:  # marching cubes hands torch points; the SDF takes NumPy
            return torch.as_tensor(np.asarray(exact(x.double().numpy()), dtype=np.float32).reshape(-1))

        m, _ = extract_mesh(sdf, resolution=resolution, lo=tuple(lo), hi=tuple(hi), skip_factor=1.0)
        return m
    if kind == "points":
        p = np.asarray(gt.points, dtype=np.float64)
        if len(p) > MAX_GT_POINTS:
            p = p[np.random.default_rng(seed).choice(len(p), MAX_GT_POINTS, replace=False)]
        return Mesh(p, np.zeros((0, 3), dtype=np.int64))
    raise ValueError("mesh error: no ground truth (no mesh, SDF or points)")


def save_npy(path: str | os.PathLike, array: np.ndarray) -> Path:
    """Write ``array`` as a ``.npy`` file atomically (a reader never sees half a file)."""
    path = Path(path)
    with atomic_file(path) as f:
        np.save(f, array, allow_pickle=False)
    return path


def write_mesh_error(record: RunRecord, mesh: Mesh, gt: GroundTruth, diagonal: float,
                     mesh_path: str = "mesh.ply", to_saved: np.ndarray | None = None) -> dict[str, Any] | None:
    """Write ``<stem>_error.npy`` and ``gt_<stem>.ply`` for the mesh saved at ``mesh_path`` (relative
    to the run directory) and list them in ``record`` (artifacts and ``summary.vertex_error``).

    ``mesh`` and ``gt`` are in the coordinates the metrics were computed in; ``to_saved`` is the
    4×4 similarity from them to the saved mesh's coordinates (None: the same), applied to the
    overlay. ``diagonal`` (> 0, the same units as ``mesh``) is the ground truth's bounding-box
    diagonal. Returns the summary entry, or None (nothing written) when there is no ground truth
    or the mesh has no vertices.
    """
    if not (isinstance(diagonal, (int, float)) and np.isfinite(diagonal) and diagonal > 0):
        raise ValueError(f"mesh error: the diagonal must be a positive number, got {diagonal!r}")
    if gt.kind is None or mesh.n_vertices == 0:
        return None
    out_dir = Path(record.dir)
    rel = Path(mesh_path)
    err_rel = rel.with_name(f"{rel.stem}_error.npy")
    gt_rel = rel.with_name(f"gt_{rel.stem}.ply")
    frac = (vertex_distances(mesh.vertices, gt) / float(diagonal)).astype(np.float32)
    save_npy(out_dir / err_rel, frac)
    record.add_artifact(err_rel, "vertex_error",
                        f"distance of each vertex of {rel.as_posix()} to the ground truth ({gt.kind}), "
                        "fraction of its bounding-box diagonal")
    pad = 0.05 * float(diagonal)
    src = gt.points if gt.points is not None and len(gt.points) else mesh.vertices
    lo, hi = np.min(src, axis=0) - pad, np.max(src, axis=0) + pad
    surface = gt_surface(gt, lo, hi)
    if to_saved is not None:
        surface = surface.similarity(to_saved)
    surface.save_ply(out_dir / gt_rel)
    record.add_artifact(gt_rel, "gt_mesh", f"ground truth of {rel.as_posix()} ({gt.kind})")
    entry = {"mesh": rel.as_posix(), "file": err_rel.as_posix(), "gt_mesh": gt_rel.as_posix(), "to": gt.kind,
             "median": float(np.median(frac)), "p95": float(np.percentile(frac, 95)), "max": float(frac.max())}
    record.update_summary(vertex_error=entry)
    return entry


def read_mesh_error(path: str | os.PathLike, n_vertices: int | None = None) -> np.ndarray:
    """Read a ``<stem>_error.npy`` (float32 (V,)); with ``n_vertices``, check it matches the mesh.
    Raises ValueError for a file of another shape or type."""
    a = np.load(path, allow_pickle=False)
    if a.ndim != 1 or a.dtype != np.float32:
        raise ValueError(f"{path}: expected float32 (V,), got {a.dtype} {a.shape}")
    if n_vertices is not None and len(a) != n_vertices:
        raise ValueError(f"{path}: {len(a)} values for a mesh of {n_vertices} vertices")
    return a
