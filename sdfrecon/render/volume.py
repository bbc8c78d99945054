"""Volume compositing along rays, in log space: weights, transmittance, opacity, composites.

For R rays with S samples each, sample i of a ray covers an interval of length ``δᵢ`` in which the
density is ``σᵢ``. With optical depths ``τᵢ = σᵢ·δᵢ``::

    αᵢ = 1 − exp(−τᵢ)        = −expm1(−τᵢ)         (exact for small τ, no cancellation)
    Tᵢ = exp(−Σ_{j<i} τⱼ)                          (exclusive cumulative sum, in log space)
    wᵢ = Tᵢ·αᵢ,  opacity = 1 − exp(−Σ τ) = −expm1(−Σ τ)

Working with sums of τ rather than products of (1 − α) means no factor ever reaches 0 by rounding
before its time and nothing overflows: every exp has a non-positive argument. The weights telescope
to the opacity (Σ wᵢ = opacity up to rounding), so ``Σ wᵢ·cᵢ + (1 − opacity)·background`` is a
proper mixture. Everything here is independent of how samples were drawn (see ``samplers``) and
of what produced the densities (see ``sdfrecon.models.density``).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import torch
from torch import Tensor

from sdfrecon.geometry.camera import ray_sphere_interval

# Optical depths beyond this are all "opaque" (exp(−TAU_MAX) underflows in float32 and float64);
# clamping keeps an infinite last interval (δ = inf) or an enormous density from making inf·0.
TAU_MAX = 1e4
SIGMA_MAX = 1e20  # densities (world units⁻¹) and interval lengths (world units) are clamped to
DELTA_MAX = 1e10  # these: far beyond any real scene, and their product still fits in float32


@dataclass
class Compositing:
    """Per-sample ``weights`` (R, S), ``transmittance`` Tᵢ (R, S) (light reaching sample i),
    ``alpha`` αᵢ (R, S), per-ray ``opacity`` (R,) in [0, 1] and ``optical_depth`` (R,) Στ;
    all dimensionless."""

    weights: Tensor
    transmittance: Tensor
    alpha: Tensor
    opacity: Tensor
    optical_depth: Tensor | None = None  # (R,) Σ τ: −log(1 − opacity) without rounding at opacity ≈ 1


def sample_deltas(t: Tensor, near: Tensor, far: Tensor) -> Tensor:
    """Return the interval lengths (R, S) of sorted samples ``t`` (R, S) on rays clipped to
    ``[near, far]`` (R,): the boundaries between samples are the midpoints of neighbours, the first
    interval starts at ``near`` and the last ends at ``far`` (so the intervals tile [near, far] and
    sum to ``far − near`` exactly for any sampling). Distances in world units along the ray."""
    mids = 0.5 * (t[..., 1:] + t[..., :-1])
    edges = torch.cat([near[..., None].to(t), mids, far[..., None].to(t)], dim=-1)
    return (edges[..., 1:] - edges[..., :-1]).clamp_min(0.0)


def composite_weights(sigma: Tensor, deltas: Tensor) -> Compositing:
    """Return the :class:`Compositing` of densities ``sigma`` (R, S) (≥ 0; negatives count as 0)
    over intervals ``deltas`` (R, S) (≥ 0, may be inf for an unbounded last interval)."""
    # clamp both factors to finite ranges first, so 0·inf (an empty sample over an infinite last
    # interval) never makes a NaN, forwards or backwards
    tau = sigma.clamp(0.0, SIGMA_MAX) * deltas.clamp(0.0, DELTA_MAX)
    return composite_optical_depths(tau)


def composite_optical_depths(tau: Tensor) -> Compositing:
    """Return the :class:`Compositing` of per-interval optical depths ``tau`` (R, S) (≥ 0;
    clamped to ``TAU_MAX``), for densities defined per interval rather than per point (NeuS)."""
    tau = tau.clamp(0.0, TAU_MAX)
    # exclusive cumsum by shifting (not cumsum − τ, which can round below 0 or break monotonicity)
    acc = torch.cumsum(tau, dim=-1)
    log_t = torch.cat([torch.zeros_like(acc[..., :1]), acc[..., :-1]], dim=-1)
    transmittance = torch.exp(-log_t)
    alpha = -torch.expm1(-tau)
    weights = transmittance * alpha
    # rays without samples (S = 0) are empty; acc[..., 0] does not exist there, so their zeros
    # take the shape of the ray dimensions instead
    empty = acc.new_zeros(acc.shape[:-1])
    opacity = -torch.expm1(-acc[..., -1]) if acc.shape[-1] else empty
    depth = acc[..., -1] if acc.shape[-1] else empty
    return Compositing(weights, transmittance, alpha, opacity, depth)


def _background(background: Tensor | Sequence[float] | float | None, like: Tensor) -> Tensor:
    if background is None:
        return torch.zeros((), dtype=like.dtype, device=like.device)
    return torch.as_tensor(background, dtype=like.dtype, device=like.device)


def composite(weights: Tensor, values: Tensor, opacity: Tensor | None = None,
              background: Tensor | Sequence[float] | float | None = None) -> Tensor:
    """Return ``Σᵢ wᵢ·vᵢ + (1 − opacity)·background`` (R, C) for per-sample values (R, S, C);
    ``opacity`` defaults to Σ w. ``background`` is a C-vector, a scalar or per-ray (R, C)."""
    out = (weights[..., None] * values).sum(-2)
    if background is not None:
        op = weights.sum(-1) if opacity is None else opacity
        out = out + (1.0 - op)[..., None] * _background(background, out)
    return out


def composite_depth(weights: Tensor, t: Tensor, opacity: Tensor | None = None,
                    normalize: bool = True, eps: float = 1e-6) -> Tensor:
    """Return the expected termination distance (R,) along each ray (world units): ``Σ wᵢ·tᵢ``,
    divided by the opacity when ``normalize`` (the depth given that the ray stops; 0 where the
    opacity is below ``eps``)."""
    d = (weights * t).sum(-1)
    if not normalize:
        return d
    op = weights.sum(-1) if opacity is None else opacity
    return torch.where(op > eps, d / op.clamp_min(eps), torch.zeros_like(d))


def composite_normals(weights: Tensor, normals: Tensor, eps: float = 1e-8) -> Tensor:
    """Return unit composited normals (R, 3) (world coordinates) from per-sample normals (R, S, 3);
    rays with no weight get the zero vector."""
    n = (weights[..., None] * normals).sum(-2)
    norm = n.norm(dim=-1, keepdim=True)
    return torch.where(norm > eps, n / norm.clamp_min(eps), torch.zeros_like(n))


def terminated(transmittance: Tensor, threshold: float = 1e-4) -> Tensor:
    """Return the early-termination mask (R, S): True for samples the ray reaches with
    transmittance below ``threshold`` (their weight is below it too, so they can be skipped)."""
    return transmittance < threshold


def ray_sphere_near_far(origins: Tensor, directions: Tensor, center: Tensor | Sequence[float],
                        radius: float, min_near: float = 0.0) -> tuple[Tensor, Tensor, Tensor]:
    """Return ``(near, far, hit)`` (R,) for unit-direction rays (R, 3) inside a bounding sphere
    (world coordinates): the sphere's entry and exit distances, with ``near ≥ min_near``; rays that
    miss the sphere get ``near = far`` (an empty interval, so they composite to the background)."""
    c = torch.as_tensor(center, dtype=origins.dtype, device=origins.device)
    near, far, hit = ray_sphere_interval(origins, directions, c, float(radius))
    near = near.clamp_min(min_near)
    hit = hit & (far > near)
    far = torch.where(hit, far, near)
    return near, far, hit
