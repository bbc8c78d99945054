"""Float32 rendering against a float64 reference (sdfrecon/render/volume_renderer.py).

A small fixed model — an analytic sphere SDF (radius 0.5), colour ½ + ½·normal, and each density
of sdfrecon/models/density.py — is volume-rendered (64 coarse + 64 fine samples, no jitter) for
64 rays (centre, silhouette and misses) in float32 and in float64. Bound: colour, opacity, depth
(world units, scene radius 1) and normals agree to 1e-4, and the gradient of a loss w.r.t. the
density's learnable parameter to 1e-3 relative. (Measured: ≤ 4e-7 and 3e-5 relative for most
densities; 2.2e-5 and 7e-5 for unbiased NeuS at s = 100, whose SDF slopes are float32 finite
differences between neighbouring samples.)

The densities are sharp but resolved by the samples (β = 0.02 and 1e-3, s = 100 and 2000 for
unbiased NeuS, s = 100 for naive NeuS): a naive NeuS peak much narrower than the fine-sample
spacing makes the quadrature itself ill-conditioned in the sample positions, and float32 vs
float64 then differ by ~1e-3 through the importance samples; that is no rounding instability.
"""
from __future__ import annotations

from typing import Callable

import pytest
import torch
from torch import Tensor, nn

from sdfrecon.models.density import NeuSDensity, NeuSNaiveDensity, VolSDFDensity
from sdfrecon.render.volume import ray_sphere_near_far
from sdfrecon.render.settings import Rays, VolumeSettings
from sdfrecon.render.volume_renderer import VolumeRender, render_rays

BOUND = 1e-4  # on |rgb|, opacity, depth and normal differences, float32 vs float64
GRAD_RTOL = 1e-3  # on the density parameter's gradient
# 64 + 64 samples, no jitter, no skip but the colour net's (weights ≤ 1e-4)
SETTINGS = VolumeSettings().replace(n_coarse=64, n_fine=64, perturb=False, conservative=False, skip_opacity=0.0,
                                    stop_transmittance=0.0)

DENSITIES: dict[str, Callable[[], nn.Module]] = {
    "volsdf_beta0.02": lambda: VolSDFDensity(beta=0.02),
    "volsdf_beta1e-3": lambda: VolSDFDensity(beta=1e-3),
    "neus_s100": lambda: NeuSDensity(s=100.0),
    "neus_s2000": lambda: NeuSDensity(s=2000.0),
    "neus_naive_s100": lambda: NeuSNaiveDensity(s=100.0),
}


def sphere_sdf(p: Tensor) -> Tensor:
    """Signed distance to the sphere of radius 0.5 at the origin (in the points' dtype)."""
    return p.norm(dim=-1) - 0.5


def normal_colour(p: Tensor, n: Tensor | None, v: Tensor, f: Tensor | None) -> Tensor:
    """Colour ½ + ½·normal (smooth and view independent)."""
    assert n is not None
    return 0.5 + 0.5 * n


def _rays(dtype: torch.dtype) -> tuple[Tensor, Tensor]:
    """64 rays from (0.3, −0.2, 2) to an 8×8 grid of targets in [−0.8, 0.8]² × {0}: they cover
    the sphere, its silhouette and empty space; made in float64, then cast."""
    u = torch.linspace(-0.8, 0.8, 8, dtype=torch.float64)
    grid = torch.stack(torch.meshgrid(u, u, indexing="ij"), -1).reshape(-1, 2)
    target = torch.cat([grid, torch.zeros(len(grid), 1, dtype=torch.float64)], -1)
    o = torch.tensor([0.3, -0.2, 2.0], dtype=torch.float64).expand_as(target)
    d = torch.nn.functional.normalize(target - o, dim=-1)
    return o.to(dtype), d.to(dtype)


def _render(density: nn.Module, dtype: torch.dtype) -> VolumeRender:
    o, d = _rays(dtype)
    near, far, _ = ray_sphere_near_far(o, d, (0.0, 0.0, 0.0), 1.0)
    return render_rays(sphere_sdf, normal_colour, density, Rays(o, d, near, far), SETTINGS)


@pytest.mark.parametrize("name", sorted(DENSITIES))
def test_float32_render_matches_float64(name: str) -> None:
    """Colour, opacity, depth and normal of float32 within 1e-4 of float64; the reference is
    really float64 and the scene is seen (some rays opaque, some empty)."""
    density = DENSITIES[name]()
    with torch.no_grad():
        lo, hi = _render(density, torch.float32), _render(density, torch.float64)
    assert lo.rgb.dtype == torch.float32 and hi.rgb.dtype == torch.float64 and hi.t.dtype == torch.float64
    assert (hi.opacity > 0.99).any() and (hi.opacity < 0.01).any()
    pairs = ((lo.rgb, hi.rgb), (lo.opacity, hi.opacity), (lo.depth, hi.depth), (lo.normal, hi.normal))
    for x32, x64 in pairs:
        assert torch.isfinite(x32).all()
        assert float((x32.double() - x64).abs().max()) <= BOUND


@pytest.mark.parametrize("name", sorted(DENSITIES))
def test_float32_gradient_matches_float64(name: str) -> None:
    """The gradient of Σ(rgb + opacity + depth) w.r.t. the density's learnable raw parameter
    (log β or v with s = exp(10·v)) agrees between float32 and float64 renders to 1e-3."""
    density = DENSITIES[name]()
    (param,) = list(density.parameters())
    grads = []
    for dtype in (torch.float32, torch.float64):
        r = _render(density, dtype)
        (g,) = torch.autograd.grad(r.rgb.sum() + r.opacity.sum() + r.depth.sum(), param)
        assert torch.isfinite(g).all()
        grads.append(float(g))
    g32, g64 = grads
    assert g64 != 0.0
    assert abs(g32 - g64) <= GRAD_RTOL * abs(g64)
