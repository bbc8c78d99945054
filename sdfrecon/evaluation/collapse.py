"""The collapse rule of ``task=fit_images``: what tells a fit that learnt nothing from one that did.

A fit has collapsed when any of these holds (thresholds in ``task.eval``):

* its held-out PSNR is below the empty scene's (the background everywhere) + ``collapse_margin_db``;
* no mesh could be extracted (the SDF has no zero crossing in the box);
* the mesh is a speck: its bounding-box diagonal is below ``collapse_min_extent`` × the bounding
  sphere's diameter, or, where the dataset has an exact surface, its coarse recall (the share of
  the true surface's points within ``collapse_recall_tau_frac`` (10%) of the diagonal of the mesh)
  is below ``collapse_min_recall``.

The recall is taken at a coarse tolerance on purpose: the F-score's recall at 1% of the diagonal
is 0 for a sphere fitted for 80 steps to 24×24 images (held-out PSNR 23.8 dB against the empty
scene's 8.9) whose surface still sits 4% of the diagonal inside the true one: unconverged, not
collapsed. A speck or a blob away from the object has no recall at 10% either.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sdfrecon.geometry.mesh import Mesh, point_to_mesh_distance

# what to try when a fit collapses, in the order worth trying
COLLAPSE_HINTS = (
    "model.sdf.init_radius (start from a sphere holding the scene, e.g. 0.9)",
    "a lower task.train.lr (e.g. ÷3 or ÷10)",
    "more steps (task.train.steps)",
    "a mask term (task.train.weights.mask=0.01) where the images have alpha or hit masks",
    "renderer.occupancy.enabled=false (a grid built from a bad early SDF can hide the surface)",
)


@dataclass
class CollapseRule:
    """The thresholds of the collapse rule (``task.eval``'s ``collapse_*`` keys, read and checked
    by :class:`~sdfrecon.tasks.images_settings.ImageEvalSettings`, whose defaults are these)."""

    margin_db: float = 1.0
    min_extent: float = 0.1
    min_recall: float = 0.05
    recall_tau_frac: float = 0.1
    recall_points: int = 20000  # true-surface points the recall is measured on (at most)

    def coarse_recall(self, mesh: Mesh, gt_points: np.ndarray) -> float:
        """The share of the true surface's points (at most ``recall_points`` of them, a fixed
        subset) within ``recall_tau_frac`` × their bounding-box diagonal of ``mesh``."""
        g = np.asarray(gt_points, dtype=np.float64)
        if len(g) == 0:
            raise ValueError("no true-surface points to measure recall on")
        if len(g) > self.recall_points:
            g = g[np.random.default_rng(0).choice(len(g), self.recall_points, replace=False)]
        diag = float(np.linalg.norm(np.asarray(gt_points).max(0) - np.asarray(gt_points).min(0)))
        return float((point_to_mesh_distance(g, mesh) < self.recall_tau_frac * diag).mean())

    def reasons(self, psnr: float, psnr_empty: float, mesh: Mesh | None, mesh_error: str | None,
                bound_radius: float, recall: float | None = None) -> list[str]:
        """Return why the fit collapsed, one sentence per broken criterion (empty: it did not).
        ``recall`` is :meth:`coarse_recall`'s, where the dataset has an exact surface."""
        out = []
        if not psnr >= psnr_empty + self.margin_db:  # NaN counts as collapsed
            out.append(f"held-out PSNR {psnr:.2f} dB is no better than the empty scene's "
                       f"{psnr_empty:.2f} dB (+{self.margin_db:g} dB margin)")
        if mesh is None or mesh.n_faces == 0:
            out.append(f"no mesh could be extracted ({mesh_error or 'no faces'})")
        else:
            diameter = 2.0 * float(bound_radius)
            extent = mesh.bbox_diagonal()
            if extent < self.min_extent * diameter:
                out.append(f"the mesh is a speck: its bounding-box diagonal {extent:.4g} is under "
                           f"{self.min_extent:g} × the bounding sphere's diameter {diameter:.4g}")
            if recall is not None and recall < self.min_recall:
                out.append(f"the mesh misses the true surface: {100 * recall:.1f}% of the true surface lies "
                           f"within {100 * self.recall_tau_frac:g}% of its diagonal of the mesh (under "
                           f"{100 * self.min_recall:g}%)")
        return out


def collapse_message(reasons: list[str], density_values: dict[str, float], occupied: float | None,
                     steps: int, mesh: Mesh | None = None, failing: bool = True) -> str:
    """The CollapseError message (a warning when not ``failing``): what happened, with the
    figures (the density's β or s, the occupancy grid's occupied share, the mesh's size), and
    what to try."""
    figures = [f"{k} {v:.4g}" for k, v in density_values.items()]
    if occupied is not None:
        figures.append(f"occupied cells {100 * occupied:.1f}%")
    if mesh is not None:
        figures.append(f"mesh {mesh.n_vertices} vertices spanning {mesh.bbox_diagonal():.4g}")
    return (f"the fit collapsed after {steps} steps: " + "; ".join(reasons)
            + (f" ({', '.join(figures)})" if figures else "") + ". Try: " + "; ".join(COLLAPSE_HINTS)
            + (". (task.eval.fail_on_collapse=false records such a run as completed.)" if failing else "."))
