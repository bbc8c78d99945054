"""How thick a reconstruction makes the true shape's thin plates.

A thin plate (a wing, a fin, a seat) inflated into a slab can still score a small Chamfer
distance: the slab's faces lie within a plate's thickness of the truth. :class:`PlateProbe` finds
the plates of a ground-truth mesh once — points sampled on it whose inward ray along −normal
leaves the solid again within ``max_frac`` of the diagonal — and measures any other mesh along
the same lines: a line through the probe point along the normal, from ``span`` true thicknesses
outside to as far inside, and the reconstruction's thickness there is the length between its
first and last crossing of the line. The ratio to the true thickness is 1 for a faithful plate,
≫ 1 for a slab, and a line with fewer than two crossings is a plate lost (a hole).

Intersections are exact, by VTK's OBB tree over each mesh's triangles.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sdfrecon.geometry.mesh import Mesh


def _obb(mesh: Mesh):
    import vtk

    from sdfrecon.data.mesh_views import _poly
    from sdfrecon.data.settings import MeshRenderOptions

    tree = vtk.vtkOBBTree()
    tree.SetDataSet(_poly(mesh, MeshRenderOptions()))
    tree.BuildLocator()
    return tree


def _crossings(tree, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Parameters in [0, 1] along segment a → b where it crosses the tree's mesh, sorted."""
    import vtk

    pts = vtk.vtkPoints()
    tree.IntersectWithLine(a.tolist(), b.tolist(), pts, None)
    if pts.GetNumberOfPoints() == 0:
        return np.zeros(0)
    x = np.array([pts.GetPoint(i) for i in range(pts.GetNumberOfPoints())])
    ab = b - a
    return np.sort((x - a) @ ab / max(float(ab @ ab), 1e-300))


@dataclass
class PlateProbe:
    """The plates of ``truth`` (world units): up to ``n_probe`` surface points (sampled with
    ``seed``) whose true thickness along their normal is under ``max_frac`` of the diagonal."""

    truth: Mesh
    max_frac: float = 0.02
    n_probe: int = 3000
    seed: int = 0
    span: float = 3.0
    points: np.ndarray = field(init=False, repr=False)     # (P, 3) probe points on plates
    normals: np.ndarray = field(init=False, repr=False)    # (P, 3) outward unit normals
    thickness: np.ndarray = field(init=False, repr=False)  # (P,) true thickness

    def __post_init__(self) -> None:
        diag = self.truth.bbox_diagonal()
        p, n = self.truth.sample(self.n_probe, np.random.default_rng(self.seed))
        n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        tree = _obb(self.truth)
        reach = self.max_frac * diag
        keep, thick = [], []
        for i in range(len(p)):
            a, b = p[i] - n[i] * 1e-6 * diag, p[i] - n[i] * reach  # start just inside, march inward
            t = _crossings(tree, a, b)
            if len(t):
                keep.append(i)
                thick.append(t[0] * reach + 1e-6 * diag)
        idx = np.asarray(keep, dtype=np.int64)
        self.points, self.normals, self.thickness = p[idx], n[idx], np.asarray(thick, dtype=np.float64)

    #: the least share of the surface that makes plates worth reporting
    MIN_PLATE_FRACTION = 0.02

    @property
    def plate_fraction(self) -> float:
        """The share of the truth's surface that is plate (probes kept of those sampled)."""
        return len(self.points) / max(self.n_probe, 1)

    def measure(self, mesh: Mesh) -> dict[str, float | None]:
        """``plate_thickness_ratio`` (median over the probes of reconstructed / true thickness),
        its 90th percentile ``plate_thickness_p90`` and ``plates_lost`` (the share of probes with
        fewer than two crossings); all None when the truth has no plates (under
        :attr:`MIN_PLATE_FRACTION` of its surface: a few probes through a narrow gap or a tip
        are not plates)."""
        if self.plate_fraction < self.MIN_PLATE_FRACTION or mesh.n_faces == 0:
            return {"plate_thickness_ratio": None, "plate_thickness_p90": None, "plates_lost": None}
        tree = _obb(mesh)
        ratios, lost = [], 0
        for p, n, th in zip(self.points, self.normals, self.thickness):
            ext = self.span * th
            a, b = p + n * ext, p - n * (th + ext)  # from outside the top, through, past the bottom
            t = _crossings(tree, a, b)
            if len(t) < 2:
                lost += 1
                continue
            ratios.append((t[-1] - t[0]) * float(np.linalg.norm(b - a)) / th)
        r = np.asarray(ratios)
        return {"plate_thickness_ratio": float(np.median(r)) if len(r) else None,
                "plate_thickness_p90": float(np.percentile(r, 90)) if len(r) else None,
                "plates_lost": lost / len(self.points)}
