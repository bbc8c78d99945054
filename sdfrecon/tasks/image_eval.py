"""The evaluation side of an image fit (:class:`ImageEvaluation`, a base of
:class:`~sdfrecon.tasks.image_fitter.ImageFitter`): whole views rendered without gradients
(:class:`ViewRender`), PSNR and SSIM on the evaluation views, the level to mesh at, the mesh, and
its geometry metrics against the dataset's exact surface where it has one."""
from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor

from sdfrecon.config.settings_base import as_settings
from sdfrecon.evaluation.metrics import psnr, ssim, surface_metrics
from sdfrecon.geometry.camera import Camera
from sdfrecon.geometry.mesh import Mesh
from sdfrecon.geometry.meshing import MeshingError, extract_mesh
from sdfrecon.geometry.silhouette_level import SilhouetteLevel, silhouette_level
from sdfrecon.render.volume import ray_sphere_near_far
from sdfrecon.tasks.fit_settings import MetricsSettings
from sdfrecon.tasks.images_settings import ImageMeshSettings


@dataclass
class ViewRender:
    """A full rendered view: ``rgb`` (H, W, 3), ``depth`` (H, W) world units along the ray,
    ``normal`` (H, W, 3) world unit normals (zero where not computed), ``opacity`` (H, W)."""

    rgb: Tensor
    depth: Tensor
    normal: Tensor
    opacity: Tensor


class ImageEvaluation:
    """Rendering whole views, meshing and scoring for a fitter that has ``split`` (a
    :class:`~sdfrecon.data.split.ViewSplit`), ``field`` (a :class:`SurfaceField`), ``device`` and
    ``render(o, d, near, far, training, normals)`` (:class:`~sdfrecon.tasks.image_fitter.ImageFitter`)."""

    @torch.no_grad()
    def render_camera(self, cam: Camera, normals: bool = False) -> ViewRender:
        """Render a whole camera view (no gradients); see :class:`ViewRender`."""
        ds = self.split.full
        o, d = cam.rays(device=self.device)
        near, far, _ = ray_sphere_near_far(o, d, ds.bound_center, ds.bound_radius)
        self.field.eval()
        try:
            # normals take the SDF's spatial gradient; the renderer enables autograd for just that
            out = self.render(o, d, near, far, training=False, normals=normals)
        finally:
            self.field.train()
        h, w = cam.height, cam.width
        return ViewRender(out.rgb.detach().reshape(h, w, 3).clamp(0, 1).cpu(), out.depth.detach().reshape(h, w).cpu(),
                          out.normal.detach().reshape(h, w, 3).cpu(), out.opacity.detach().reshape(h, w).cpu())

    # -- evaluation ---------------------------------------------------------------------------
    def evaluate_views(self, n_views: int | None = None, normals: bool = False
                       ) -> tuple[dict[str, float], list[tuple[str, Tensor, ViewRender]]]:
        """Render the evaluation views (``n_views`` of them evenly spaced, all when None) and return
        (mean ``psnr``/``ssim`` and per-view lists, [(name, ground truth (H, W, 3), render)])."""
        ev = self.split.eval
        k = len(ev) if n_views is None else min(int(n_views), len(ev))
        ps, ss, renders = [], [], []
        t0 = time.perf_counter()
        for i in (len(ev) * j // k for j in range(k)):  # a test split's views follow a path: spread them
            out = self.render_camera(ev.cameras[i], normals=normals)
            gt = ev.images[i]
            ps.append(psnr(out.rgb, gt))
            ss.append(ssim(out.rgb, gt))
            renders.append((ev.names[i], gt, out))
        return {"psnr": float(np.mean(ps)), "ssim": float(np.mean(ss)), "psnr_views": ps, "ssim_views": ss,
                "eval_render_seconds": time.perf_counter() - t0, "eval_view_count": k}, renders

    def mesh_level(self, level: str | float) -> SilhouetteLevel:
        """The isosurface to mesh (world units): ``level`` itself when a number, else (``auto``)
        the level whose silhouettes best match the training views' masks
        (:func:`~sdfrecon.geometry.silhouette_level.silhouette_level`, at most 5% of the bounding radius
        from zero; the zero level when the views have no masks)."""
        if level != "auto":
            return SilhouetteLevel(float(level), reason="given")
        tr = self.split.train
        self.field.eval()
        try:
            return silhouette_level(self.field.sdf_only, tr.cameras, tr.masks, tr.near_far,
                                    limit=0.05 * self.split.full.bound_radius, device=self.device)
        finally:
            self.field.train()

    def mesh(self, resolution: int, mesh_cfg: ImageMeshSettings | Mapping[str, Any],
             level: SilhouetteLevel | None = None) -> tuple[Mesh, Any]:
        """Marching-cubes mesh of the SDF in the bounding sphere's cube (world coordinates;
        ``mesh_cfg``: the ``task.mesh`` settings, or a mapping of some of its keys) at ``level``
        (None: :meth:`mesh_level` of ``mesh_cfg.level``)."""
        ms = as_settings(ImageMeshSettings, mesh_cfg)
        if level is None:
            level = self.mesh_level(ms.level)
        c = self.split.full.bound_center.numpy()
        r = self.split.full.bound_radius * ms.box
        self.field.eval()
        try:
            return extract_mesh(self.field.sdf_only, resolution=resolution, lo=tuple(c - r), hi=tuple(c + r),
                                block=ms.block, skip_factor=ms.skip_factor, device=self.device,
                                largest_component=ms.largest_component, fill_cavities=ms.fill_cavities,
                                level=level.level)
        finally:
            self.field.train()

    def evaluate_geometry(self, resolution: int, mesh_cfg: ImageMeshSettings | Mapping[str, Any],
                          metrics_cfg: MetricsSettings | Mapping[str, Any], n_samples: int | None = None,
                          level: SilhouetteLevel | None = None) -> tuple[Mesh | None, dict[str, Any]]:
        """Mesh the SDF and, where the dataset has an exact surface, score it (Chamfer, F-score at
        1 % and 0.5 % of the diagonal, normal consistency; ``n_samples``: None, the metrics' own;
        ``mesh_cfg`` and ``metrics_cfg``: the settings, or mappings of some of their keys); a
        failed extraction is reported as ``mesh_error``. ``level``: the isosurface (None: that of
        ``mesh_cfg.level``, :meth:`mesh_level`), recorded as ``mesh_level`` with the silhouette
        agreement (``silhouette_error``, and ``silhouette_error_zero`` of the zero level). With a ground-truth mesh
        (``split.gt_mesh``) accuracy is the exact
        point-to-mesh distance and the diagonal is that of the mesh's bounding box; otherwise the
        diagonal is that of the ground-truth points' box."""
        metrics = as_settings(MetricsSettings, metrics_cfg)
        if level is None:
            level = self.mesh_level(as_settings(ImageMeshSettings, mesh_cfg).level)
        try:
            m, stats = self.mesh(resolution, mesh_cfg, level)
        except MeshingError as e:
            return None, {"mesh_error": str(e), **level.as_record()}
        res: dict[str, Any] = {"mesh_seconds": stats.seconds, "mesh_vertices": m.n_vertices,
                               "cavities_filled": stats.cavities_filled, **level.as_record()}
        s = self.split
        if s.gt_points is not None:
            gt_mesh = s.gt_mesh
            diag = (gt_mesh.bbox_diagonal() if gt_mesh is not None
                    else float(np.linalg.norm(s.gt_points.max(0) - s.gt_points.min(0))))
            res.update(surface_metrics(m, gt_points=s.gt_points, gt_normals=s.gt_normals,
                                       gt_mesh=gt_mesh, gt_sdf=s.full.gt_sdf, diagonal=diag,
                                       tau_frac=metrics.tau_frac, n_samples=int(n_samples or metrics.n_samples)))
        return m, res
