"""Renders of analytic scenes as a multi-view dataset (``kind: synthetic``): the sphere tracer's
Lambert-shaded views, the hit masks, and the scene's exact SDF as the ground truth.
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np
import torch
from torch import Tensor

from sdfrecon.config.errors import ConfigError
from sdfrecon.data.multiview import MultiViewDataset
from sdfrecon.data.scene_bounds import BOUND_MARGIN
from sdfrecon.geometry.camera import Camera


def render_synthetic_views(scene: Any, cameras: Sequence[Camera], opts: Any = None, name: str | None = None,
                           bound_margin: float = BOUND_MARGIN, supersample: int = 1) -> MultiViewDataset:
    """Render ``scene`` (a :class:`~sdfrecon.scenes.scene.Scene`) from ``cameras`` with the sphere
    tracer (``sdfrecon.render.surface.render_surface``) and return the views as a
    :class:`MultiViewDataset`: Lambert-shaded primitive colours on a white background under a fixed
    light (so the radiance does not depend on the view), masks from the hits, the scene's bounding
    sphere widened by ``bound_margin``, and ``gt_sdf`` the scene's exact SDF (world points (K, 3),
    numpy in → numpy float64 out, tensor in → tensor out). ``opts`` (``SurfaceRenderOptions``)
    overrides the shading. ``supersample`` k > 1 traces k×k rays a pixel (the camera at k× the
    size) and box-averages colour and hits: anti-aliased edges and soft coverage masks, as a
    camera integrates a pixel (one ray a pixel gives stair-stepped silhouettes that no smooth
    field reproduces, which then dominate a fit's PSNR)."""
    from sdfrecon.render.surface import SurfaceRenderOptions, render_surface

    if not cameras:
        raise ConfigError("camera.n_views", "no cameras to render")
    sizes = {(c.width, c.height) for c in cameras}
    if len(sizes) != 1:
        raise ConfigError("camera", f"all views must share one image size, got {sorted(sizes)}")
    if opts is None:
        opts = SurfaceRenderOptions(light_dir=(0.4, 0.3, 1.0), ambient=0.3)
    k = int(supersample)
    if isinstance(supersample, bool) or k != supersample or k < 1:
        raise ValueError(f"supersample must be an integer ≥ 1, got {supersample!r}")
    rgbs, masks = [], []
    for cam in cameras:  # (k = 1: the camera itself, and the pooling keeps every value)
        big = Camera(cam.width * k, cam.height * k, cam.fx * k, cam.fy * k, cam.cx * k, cam.cy * k, cam.c2w,
                     cam.distortion)
        out = render_surface(scene, big, opts)
        pooled = torch.nn.functional.avg_pool2d(
            torch.cat([out.rgb.float(), out.mask.float()[..., None]], -1).permute(2, 0, 1)[None], k)[0]
        rgbs.append(pooled[:3].permute(1, 2, 0))
        masks.append(pooled[3])

    def gt_sdf(x: Any) -> Any:
        if isinstance(x, Tensor):
            return scene.sdf(x.to(scene.device, torch.float32)).to(x.device)
        return scene.sdf(torch.as_tensor(np.asarray(x), dtype=torch.float32)).double().cpu().numpy()

    return MultiViewDataset(
        name=name or scene.name, images=torch.stack(rgbs).float(), cameras=list(cameras),
        names=[f"view_{i:03d}" for i in range(len(cameras))], bound_center=scene.bound_center,
        bound_radius=float(scene.bound_radius) * float(bound_margin), masks=torch.stack(masks),
        background=tuple(opts.background), gt_sdf=gt_sdf, source=f"scene:{scene.name}")
