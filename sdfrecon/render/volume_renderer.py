"""Volume rendering of an SDF field: hierarchical samples, VolSDF-style density, compositing.

``render_rays`` takes the fields as callables (nerfacc style), so the same code renders an
analytic scene, a neural SDF or anything else:

* ``sdf_fn(points (M, 3)) -> distances (M,)`` or ``(distances (M,), features (M, F))``;
* ``color_fn(points (M, 3), normals (M, 3), view_dirs (M, 3), features (M, F) | None) -> rgb (M, 3)``;
* ``density(distances) -> sigma`` (e.g. :class:`sdfrecon.models.density.VolSDFDensity`).

All coordinates are the rays' (world coordinates unless the caller maps them). Rays are processed
``chunk`` at a time, so memory is bounded by ``chunk·(n_coarse + n_fine)`` samples whatever the
number of rays. The colour network only runs on samples whose weight exceeds
``weight_threshold``: the others contribute less than that to the pixel and get colour 0.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import torch
from torch import Tensor

from sdfrecon.errors import ConfigError
from sdfrecon.render.samplers import hierarchical_samples
from sdfrecon.render.volume import (composite, composite_depth, composite_normals,
                                    composite_weights, sample_deltas)

SdfFn = Callable[[Tensor], "Tensor | tuple[Tensor, Tensor]"]
ColorFn = Callable[[Tensor, Tensor, Tensor, "Tensor | None"], Tensor]
DensityFn = Callable[[Tensor], Tensor]


@dataclass
class VolumeRender:
    """Per-ray results for R rays: ``rgb`` (R, 3) composited over the background, ``depth`` (R,)
    expected distance along the ray given that it stops (world units; 0 where opacity ≈ 0),
    ``normal`` (R, 3) composited unit normal (world; zero where empty), ``opacity`` (R,) in
    [0, 1]; per sample: ``t`` (R, S) distances, ``weights`` (R, S) and ``grad_norm`` (R, S) the
    norm of the SDF gradient (for an eikonal loss); ``color_evals`` counts colour-net points."""

    rgb: Tensor
    depth: Tensor
    normal: Tensor
    opacity: Tensor
    t: Tensor
    weights: Tensor
    grad_norm: Tensor
    color_evals: int = 0


def _split(out: "Tensor | tuple[Tensor, Tensor]") -> tuple[Tensor, Tensor | None]:
    if isinstance(out, tuple):
        return out[0].reshape(-1), out[1]
    return out.reshape(-1), None


def _sdf_with_gradient(sdf_fn: SdfFn, pts: Tensor, create_graph: bool
                       ) -> tuple[Tensor, Tensor | None, Tensor]:
    """Return (distances (M,), features or None, spatial gradients (M, 3)) at points (M, 3)."""
    with torch.enable_grad():
        x = pts.detach().requires_grad_(True)
        d, feat = _split(sdf_fn(x))
        (g,) = torch.autograd.grad(d, x, torch.ones_like(d), create_graph=create_graph)
    if not create_graph:
        d, g = d.detach(), g.detach()
        feat = None if feat is None else feat.detach()
    return d, feat, g


def _render_chunk(sdf_fn: SdfFn, color_fn: ColorFn, density: DensityFn, o: Tensor, v: Tensor,
                  near: Tensor, far: Tensor, n_coarse: int, n_fine: int, bg: Tensor, perturb: bool,
                  generator: torch.Generator | None, weight_threshold: float) -> VolumeRender:
    def coarse_weights(t: Tensor) -> Tensor:
        d, _ = _split(sdf_fn((o[:, None, :] + t[..., None] * v[:, None, :]).reshape(-1, 3)))
        sigma = density(d).reshape(t.shape)
        return composite_weights(sigma, sample_deltas(t, near, far)).weights

    _, t = hierarchical_samples(near, far, coarse_weights, n_coarse, n_fine, perturb, generator,
                                dilate=True)
    r, s = t.shape
    pts = (o[:, None, :] + t[..., None] * v[:, None, :]).reshape(-1, 3)
    training = torch.is_grad_enabled()
    d, feat, grad = _sdf_with_gradient(sdf_fn, pts, create_graph=training)
    grad_norm = grad.norm(dim=-1)
    normals = grad / grad_norm[:, None].clamp_min(1e-8)
    comp = composite_weights(density(d).reshape(r, s), sample_deltas(t, near, far))
    w = comp.weights
    # colour only where it can matter: weights are known before the colour network runs
    keep = (w.detach().reshape(-1) > weight_threshold).nonzero().squeeze(-1)
    rgb_s = torch.zeros(r * s, 3, dtype=pts.dtype, device=pts.device)
    if keep.numel():
        dirs = v[:, None, :].expand(r, s, 3).reshape(-1, 3)
        c = color_fn(pts[keep], normals[keep], dirs[keep], None if feat is None else feat[keep])
        rgb_s = rgb_s.index_put((keep,), c.to(rgb_s.dtype))
    rgb = composite(w, rgb_s.reshape(r, s, 3), comp.opacity, bg)
    depth = composite_depth(w, t, comp.opacity)
    normal = composite_normals(w, normals.reshape(r, s, 3))
    return VolumeRender(rgb, depth, normal, comp.opacity, t, w, grad_norm.reshape(r, s), int(keep.numel()))


def render_rays(sdf_fn: SdfFn, color_fn: ColorFn, density: DensityFn, origins: Tensor,
                directions: Tensor, near: Tensor, far: Tensor, n_coarse: int = 64, n_fine: int = 64,
                chunk: int = 4096, background: Sequence[float] | Tensor = (1.0, 1.0, 1.0),
                perturb: bool = False, generator: torch.Generator | None = None,
                weight_threshold: float = 1e-4) -> VolumeRender:
    """Volume-render rays ``origins + t·directions`` (R, 3; unit directions) over ``[near, far]``
    (R,) (e.g. from ``volume.ray_sphere_near_far``); see :class:`VolumeRender` for the outputs.

    Under ``torch.no_grad()`` nothing keeps a graph (evaluation); with gradients enabled the
    outputs are differentiable in the fields' parameters, normals included (double backward).
    The coarse pass only places samples and never keeps a graph.
    """
    if isinstance(chunk, bool) or int(chunk) != chunk or int(chunk) < 1:
        raise ConfigError("renderer.chunk", f"must be a positive integer, got {chunk!r}")
    if not 0.0 <= float(weight_threshold) < 1.0:
        raise ConfigError("renderer.weight_threshold", f"must lie in [0, 1), got {weight_threshold!r}")
    bg = torch.as_tensor(background, dtype=origins.dtype, device=origins.device)
    parts = [_render_chunk(sdf_fn, color_fn, density, origins[i:i + chunk], directions[i:i + chunk],
                           near[i:i + chunk], far[i:i + chunk], n_coarse, n_fine, bg, perturb,
                           generator, float(weight_threshold))
             for i in range(0, origins.shape[0], int(chunk))]
    if not parts:
        raise ValueError("render_rays: no rays given")
    if len(parts) == 1:
        return parts[0]
    cat = lambda name: torch.cat([getattr(p, name) for p in parts])  # noqa: E731
    return VolumeRender(cat("rgb"), cat("depth"), cat("normal"), cat("opacity"), cat("t"),
                        cat("weights"), cat("grad_norm"), sum(p.color_evals for p in parts))
