"""Sample distances along rays: stratified samples and hierarchical (importance) samples.

Samples are distances ``t`` (R, S) along unit-direction rays, sorted, in world units, inside each
ray's ``[near, far]``. Nothing here looks at a field: importance sampling takes the weights of a
previous pass (``sdfrecon.render.volume``), NeRF style (Mildenhall et al., 2020, ``sample_pdf``).

Determinism: with ``perturb=False`` every sampler is a fixed function of its inputs (stratified →
bin midpoints, inverse-CDF → evenly spaced quantiles); with ``perturb=True`` the jitter comes from
``generator`` (a ``torch.Generator`` on the rays' device) when given, else torch's global RNG.
"""
from __future__ import annotations

from typing import Callable

import torch
from torch import Tensor

from sdfrecon.config.errors import ConfigError


def _count(n: int, field: str, minimum: int = 1) -> int:
    if isinstance(n, bool) or int(n) != n or int(n) < minimum:
        raise ConfigError(field, f"must be an integer ≥ {minimum}, got {n!r}")
    return int(n)


def _uniform(shape: tuple[int, ...], like: Tensor, generator: torch.Generator | None) -> Tensor:
    return torch.rand(shape, generator=generator, device=like.device, dtype=like.dtype)


def stratified_samples(near: Tensor, far: Tensor, n_samples: int, perturb: bool = False,
                       generator: torch.Generator | None = None) -> Tensor:
    """Return ``n_samples`` sorted distances (R, n) per ray in ``[near, far]`` (R,): one per equal
    bin, at the bin's midpoint (``perturb=False``) or uniformly inside it (``perturb=True``)."""
    n = _count(n_samples, "renderer.n_coarse")
    near = near.float() if not near.is_floating_point() else near
    far = far.to(near)
    if perturb:
        u = _uniform((near.shape[0], n), near, generator)
    else:
        u = torch.full((near.shape[0], n), 0.5, dtype=near.dtype, device=near.device)
    s = (torch.arange(n, dtype=near.dtype, device=near.device) + u) / n  # ∈ [0, 1), increasing
    return near[:, None] + (far - near)[:, None] * s


def sample_pdf(bins: Tensor, weights: Tensor, n_samples: int, perturb: bool = False,
               generator: torch.Generator | None = None) -> Tensor:
    """Draw ``n_samples`` distances (R, n), sorted, from the piecewise-constant density that puts
    mass ``weights`` (R, B) uniformly on the bins with edges ``bins`` (R, B + 1, increasing), by
    inverse-CDF sampling. Quantiles are evenly spaced (``perturb=False``: (k + ½)/n) or uniform
    random. Rays whose weights are all zero (or not finite) sample the bins' total range uniformly.
    No gradient flows into the weights or bins (sampling positions are not learned)."""
    n = _count(n_samples, "renderer.n_fine")
    bins, weights = bins.detach(), weights.detach()
    if bins.shape[-1] != weights.shape[-1] + 1:
        raise ValueError(f"bins (…, {bins.shape[-1]}) must have one more edge than weights (…, {weights.shape[-1]})")
    w = torch.nan_to_num(weights, nan=0.0, posinf=0.0).clamp_min(0.0)
    total = w.sum(-1, keepdim=True)
    widths = (bins[..., 1:] - bins[..., :-1]).clamp_min(0.0)
    # fallback for empty rays: mass proportional to bin width, i.e. uniform in distance
    width_total = widths.sum(-1, keepdim=True)
    uniform = torch.where(width_total > 0, widths / width_total.clamp_min(1e-30),
                          torch.full_like(widths, 1.0 / widths.shape[-1]))
    pdf = torch.where(total > 1e-20, w / total.clamp_min(1e-20), uniform)
    cdf = torch.cumsum(pdf, -1)
    cdf = torch.cat([torch.zeros_like(cdf[..., :1]), cdf[..., :-1], torch.ones_like(cdf[..., :1])], -1)
    cdf = torch.minimum(cdf, torch.ones_like(cdf))  # rounding may push partial sums past 1
    if perturb:
        u = torch.sort(_uniform((w.shape[0], n), w, generator), dim=-1).values
    else:
        u = ((torch.arange(n, dtype=w.dtype, device=w.device) + 0.5) / n).expand(w.shape[0], n)
    u = u.contiguous()
    idx = torch.searchsorted(cdf.contiguous(), u, right=True)
    below = (idx - 1).clamp(0, w.shape[-1] - 1)  # the bin whose CDF interval holds u
    c0, c1 = cdf.gather(-1, below), cdf.gather(-1, below + 1)
    b0, b1 = bins.gather(-1, below), bins.gather(-1, below + 1)
    denom = c1 - c0
    frac = torch.where(denom > 1e-12, (u - c0) / denom.clamp_min(1e-12), torch.full_like(u, 0.5))
    t = b0 + frac.clamp(0.0, 1.0) * (b1 - b0)
    return torch.sort(t, dim=-1).values


def sample_bins(t: Tensor, near: Tensor, far: Tensor) -> Tensor:
    """Return the bin edges (R, S + 1) of sorted samples ``t`` (R, S): ``near``, the midpoints
    between neighbours, ``far`` (the intervals ``volume.sample_deltas`` measures)."""
    mids = 0.5 * (t[..., 1:] + t[..., :-1])
    return torch.cat([near[..., None].to(t), mids, far[..., None].to(t)], dim=-1)


def dilate_weights(weights: Tensor) -> Tensor:
    """Return ``max(w[i−1], w[i], w[i+1])`` per bin (R, S) (mip-NeRF's blur). A sharp density (an
    SDF density with small β) can sit just before the bin that gets its weight; spreading the
    weight to the neighbours makes the fine samples cover both."""
    w = weights.detach()
    pad = torch.nn.functional.pad(w[:, None, :], (1, 1), value=0.0)
    return torch.nn.functional.max_pool1d(pad, 3, stride=1)[:, 0, :]


def importance_samples(t: Tensor, weights: Tensor, near: Tensor, far: Tensor, n_fine: int,
                       perturb: bool = False, generator: torch.Generator | None = None,
                       dilate: bool = False) -> Tensor:
    """Return ``n_fine`` samples (R, n_fine) drawn where the coarse samples ``t`` (R, S) carry
    weight (``weights`` (R, S), e.g. from ``volume.composite_weights``), inside [near, far];
    ``dilate`` first spreads each weight to the neighbouring bins (:func:`dilate_weights`)."""
    w = dilate_weights(weights) if dilate else weights
    return sample_pdf(sample_bins(t.detach(), near, far), w, n_fine, perturb, generator)


def merge_samples(*ts: Tensor) -> Tensor:
    """Return the union of sample sets (each (R, Sₖ)) as one sorted (R, ΣSₖ) tensor."""
    return torch.sort(torch.cat(ts, dim=-1), dim=-1).values


def hierarchical_samples(near: Tensor, far: Tensor, weights_fn: Callable[[Tensor], Tensor],
                         n_coarse: int, n_fine: int, perturb: bool = False,
                         generator: torch.Generator | None = None, dilate: bool = False
                         ) -> tuple[Tensor, Tensor]:
    """Two-pass sampling: stratified coarse samples, ``weights_fn(t_coarse) -> weights (R, S)``,
    then ``n_fine`` importance samples merged in. Returns ``(t_coarse (R, n_coarse), t_all
    (R, n_coarse + n_fine))``, both sorted; ``n_fine = 0`` returns the coarse samples twice."""
    t_c = stratified_samples(near, far, n_coarse, perturb, generator)
    if _count(n_fine, "renderer.n_fine", minimum=0) == 0:
        return t_c, t_c
    with torch.no_grad():
        w = weights_fn(t_c)
    t_f = importance_samples(t_c, w, near, far, n_fine, perturb, generator, dilate)
    return t_c, merge_samples(t_c, t_f)
