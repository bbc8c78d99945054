"""Property tests (hypothesis) of volume compositing (sdfrecon/render/volume.py) at extreme inputs.

Extends ``test_volume.py::test_invariants`` (one ray, σ ≤ 1e6, δ ≤ 10) to several rays, densities
from 0 over 1e30 to float32's max and inf, and intervals from 0 to 1e10 and inf (documented as
allowed for the last interval, and clamped anywhere): weights and transmittance in [0, 1],
transmittance non-increasing, Σw = opacity ≤ 1, and finite gradients; plus the interval tiling of
``sample_deltas`` and the mixtures of ``composite``, ``composite_depth`` and ``composite_normals``.
"""
from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from sdfrecon.render.volume import (DELTA_MAX, TAU_MAX, composite, composite_depth, composite_normals,
                                    composite_optical_depths, composite_weights, sample_deltas)

F32_MAX = float(torch.finfo(torch.float32).max)
SUM_EPS = 1e-5  # float32 rounding of Σw vs opacity over ≤ 48 samples


def _magnitudes(lo_exp: float, hi_exp: float) -> st.SearchStrategy[float]:
    """Positive floats spread over the decades 10^lo_exp … 10^hi_exp."""
    return st.floats(lo_exp, hi_exp).map(lambda e: 10.0 ** e)


SIGMA = st.one_of(st.floats(0.0, 1e6, width=32), _magnitudes(-30, 30),
                  st.sampled_from([0.0, 1e30, F32_MAX, math.inf]))
DELTA = st.one_of(st.floats(0.0, 10.0, width=32), _magnitudes(-30, 10), st.sampled_from([0.0, math.inf]))


@st.composite
def rays(draw: st.DrawFn, value: st.SearchStrategy[float], max_rays: int = 4,
         max_samples: int = 48) -> torch.Tensor:
    """A float32 (R, S) tensor with R ≤ max_rays and 1 ≤ S ≤ max_samples."""
    r = draw(st.integers(1, max_rays))
    s = draw(st.integers(1, max_samples))
    rows = [draw(st.lists(value, min_size=s, max_size=s)) for _ in range(r)]
    return torch.tensor(rows, dtype=torch.float32)


@st.composite
def sigma_deltas(draw: st.DrawFn) -> tuple[torch.Tensor, torch.Tensor]:
    """Densities (R, S) ≥ 0 (inf included) and interval lengths (R, S) ≥ 0 (inf included)."""
    sigma = draw(rays(SIGMA))
    s = sigma.shape[1]
    deltas = torch.tensor([draw(st.lists(DELTA, min_size=s, max_size=s)) for _ in range(sigma.shape[0])],
                          dtype=torch.float32)
    return sigma, deltas


def _check_compositing(comp) -> None:
    """The invariants every Compositing must satisfy."""
    for x in (comp.weights, comp.transmittance, comp.alpha, comp.opacity):
        assert torch.isfinite(x).all()
        assert ((x >= 0) & (x <= 1)).all()
    assert torch.isfinite(comp.optical_depth).all() and (comp.optical_depth >= 0).all()
    wsum = comp.weights.sum(-1)
    assert (wsum <= 1 + SUM_EPS).all()
    assert torch.allclose(wsum, comp.opacity, atol=SUM_EPS, rtol=0.0)
    assert torch.allclose(comp.opacity, -torch.expm1(-comp.optical_depth))
    tr = comp.transmittance
    assert (tr[:, 0] == 1).all()
    assert (tr[:, 1:] <= tr[:, :-1]).all()
    assert torch.allclose(comp.weights, tr * comp.alpha)


@given(sigma_deltas())
def test_weights_and_transmittance_invariants(case: tuple[torch.Tensor, torch.Tensor]) -> None:
    """For densities 0 … inf and intervals 0 … inf: weights, α, T and opacity in [0, 1],
    T₀ = 1 and non-increasing, Σw = opacity ≤ 1 + 1e-5, w = T·α, opacity = 1 − exp(−Στ)."""
    sigma, deltas = case
    _check_compositing(composite_weights(sigma, deltas))


@given(sigma_deltas())
def test_compositing_gradients_are_finite(case: tuple[torch.Tensor, torch.Tensor]) -> None:
    """Gradients of weights, transmittance, α, opacity and optical depth w.r.t. the densities
    and the interval lengths are finite, whatever the (clamped) extremes."""
    sigma, deltas = (x.clone().requires_grad_(True) for x in case)
    comp = composite_weights(sigma, deltas)
    c = torch.rand_like(comp.weights)
    loss = ((comp.weights * c).sum() + comp.transmittance.sum() + comp.alpha.sum()
            + comp.opacity.sum() + comp.optical_depth.clamp_max(1e4).sum())
    for g in torch.autograd.grad(loss, (sigma, deltas)):
        assert torch.isfinite(g).all()


@given(rays(st.one_of(st.floats(0.0, 1e5, width=32), _magnitudes(-30, 30),
                      st.sampled_from([0.0, F32_MAX, math.inf]))))
def test_optical_depth_compositing_invariants(tau: torch.Tensor) -> None:
    """``composite_optical_depths`` (NeuS's path): the same invariants for optical depths from 0
    to inf, and finite gradients w.r.t. them."""
    tau = tau.requires_grad_(True)
    comp = composite_optical_depths(tau)
    _check_compositing(comp)
    (g,) = torch.autograd.grad(comp.weights.sum() + comp.opacity.sum() + comp.transmittance.sum(), tau)
    assert torch.isfinite(g).all()


@given(sigma_deltas(), st.data())
def test_negative_densities_count_as_empty(case: tuple[torch.Tensor, torch.Tensor],
                                           data: st.DataObject) -> None:
    """Negating some densities gives exactly the compositing of those densities set to 0."""
    sigma, deltas = case
    flip = torch.tensor(data.draw(st.lists(st.booleans(), min_size=sigma.numel(), max_size=sigma.numel())))
    flip = flip.reshape(sigma.shape)
    a = composite_weights(torch.where(flip, -sigma, sigma), deltas)
    b = composite_weights(torch.where(flip, 0.0, sigma), deltas)
    assert torch.equal(a.weights, b.weights) and torch.equal(a.opacity, b.opacity)


@given(rays(st.one_of(st.floats(0.0, 100.0, width=32), _magnitudes(-6, 3)), max_samples=16),
       st.floats(1e-3, 1.0), st.integers(2, 4))
def test_splitting_intervals_keeps_opacity(sigma: torch.Tensor, delta: float, k: int) -> None:
    """Cutting every interval into k equal pieces of the same density leaves the opacity and
    total optical depth unchanged, and the pieces' weights add up to the whole interval's."""
    deltas = torch.full_like(sigma, delta)
    whole = composite_weights(sigma, deltas)
    parts = composite_weights(sigma.repeat_interleave(k, -1), (deltas / k).repeat_interleave(k, -1))
    assert torch.allclose(parts.opacity, whole.opacity, rtol=1e-5, atol=1e-6)
    assert torch.allclose(parts.optical_depth, whole.optical_depth, rtol=1e-5, atol=1e-6)
    merged = parts.weights.unflatten(-1, (-1, k)).sum(-1)
    assert torch.allclose(merged, whole.weights, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("n_rays", [1, 3])
def test_rays_without_samples_are_empty(n_rays: int) -> None:
    """Rays with no samples (S = 0) composite to nothing: opacity 0, weights of shape (R, 0)."""
    comp = composite_weights(torch.zeros(n_rays, 0), torch.zeros(n_rays, 0))
    assert comp.weights.shape == (n_rays, 0) and comp.transmittance.shape == (n_rays, 0)
    assert torch.equal(comp.opacity, torch.zeros(n_rays))
    assert torch.equal(comp.optical_depth, torch.zeros(n_rays))


@st.composite
def ray_samples(draw: st.DrawFn, infinite_far: bool = False
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(t (R, S), near (R,), far (R,)): sorted float32 samples inside [near, far], with
    near ∈ [−1e3, 1e3] and far − near ∈ [0, 1e3] (far = inf when ``infinite_far``)."""
    r = draw(st.integers(1, 3))
    s = draw(st.integers(1, 32))
    near = torch.tensor(draw(st.lists(st.floats(-1e3, 1e3, width=32), min_size=r, max_size=r)))
    length = torch.tensor(draw(st.lists(st.floats(0.0, 1e3, width=32), min_size=r, max_size=r)))
    far = near + length
    u = torch.tensor(draw(st.lists(st.lists(st.floats(0.0, 1.0), min_size=s, max_size=s),
                                   min_size=r, max_size=r)))
    t = (near[:, None] + u * length[:, None]).sort(-1).values
    t = torch.minimum(torch.maximum(t, near[:, None]), far[:, None])  # rounding may leave [near, far]
    if infinite_far:
        far = torch.full_like(far, math.inf)
    return t, near, far


@given(ray_samples())
def test_sample_deltas_tile_the_ray(case: tuple[torch.Tensor, torch.Tensor, torch.Tensor]) -> None:
    """Interval lengths are finite, ≥ 0, one per sample, and sum to far − near (up to one
    float32 rounding of the largest edge per interval)."""
    t, near, far = case
    deltas = sample_deltas(t, near, far)
    assert deltas.shape == t.shape
    assert torch.isfinite(deltas).all() and (deltas >= 0).all()
    scale = torch.maximum(near.abs(), far.abs()).clamp_min(1.0)
    tol = t.shape[1] * 2.0 ** -23 * scale
    assert ((deltas.sum(-1) - (far - near)).abs() <= tol).all()


@given(ray_samples(infinite_far=True),
       st.one_of(st.floats(0.0, 1e3, width=32), _magnitudes(-30, 3), st.just(1e-6)))
def test_unbounded_last_interval_composites_safely(case: tuple[torch.Tensor, torch.Tensor, torch.Tensor],
                                                  sigma: float) -> None:
    """With far = inf only the last interval is infinite, and compositing constant densities
    over it stays valid: opacity 0 when σ = 0, and 1 when σ·DELTA_MAX ≥ TAU_MAX (the infinite
    length is clamped to DELTA_MAX, so a density below 1e-6 sees a long but finite interval)."""
    t, near, far = case
    deltas = sample_deltas(t, near, far)
    assert torch.isinf(deltas[:, -1]).all() and torch.isfinite(deltas[:, :-1]).all()
    comp = composite_weights(torch.full_like(t, sigma), deltas)
    _check_compositing(comp)
    if sigma == 0 or sigma * DELTA_MAX >= TAU_MAX:
        assert torch.equal(comp.opacity, torch.full_like(comp.opacity, 1.0 if sigma > 0 else 0.0))
    else:
        assert (comp.optical_depth >= sigma * DELTA_MAX * (1 - 1e-6)).all()


@given(sigma_deltas(), st.data())
def test_colour_composite_is_a_mixture(case: tuple[torch.Tensor, torch.Tensor], data: st.DataObject) -> None:
    """``composite`` of colours and a background in [0, 1] lies in [0, 1]; a constant colour c
    everywhere (samples and background) composites to c; gradients finite."""
    sigma, deltas = (x.clone().requires_grad_(True) for x in case)
    comp = composite_weights(sigma, deltas)
    r, s = sigma.shape
    values = torch.rand(r, s, 3, requires_grad=True)
    bg = torch.tensor(data.draw(st.lists(st.floats(0.0, 1.0), min_size=3, max_size=3)))
    rgb = composite(comp.weights, values, comp.opacity, bg)
    assert torch.isfinite(rgb).all() and ((rgb >= 0) & (rgb <= 1 + SUM_EPS)).all()
    c = data.draw(st.floats(0.0, 1.0))
    flat = composite(comp.weights.detach(), torch.full((r, s, 3), c), comp.opacity.detach(), c)
    assert torch.allclose(flat, torch.full_like(flat, c), atol=SUM_EPS)
    for g in torch.autograd.grad(rgb.sum(), (sigma, deltas, values)):
        assert torch.isfinite(g).all()


@given(sigma_deltas(), st.floats(0.0, 1e4, width=32), st.floats(0.0, 1e3, width=32))
def test_depth_lies_between_the_samples(case: tuple[torch.Tensor, torch.Tensor], t0: float,
                                        spacing: float) -> None:
    """Normalised depth lies in [t_min, t_max] (relative 1e-4) where the opacity exceeds eps and
    is 0 elsewhere; unnormalised depth is in [0, t_max·(1 + 1e-5)]; gradients finite."""
    sigma, deltas = (x.clone().requires_grad_(True) for x in case)
    r, s = sigma.shape
    t = (t0 + spacing * torch.arange(s, dtype=torch.float32)).expand(r, s).clone().requires_grad_(True)
    comp = composite_weights(sigma, deltas)
    depth = composite_depth(comp.weights, t, comp.opacity)
    raw = composite_depth(comp.weights, t, normalize=False)
    t_min, t_max = t.detach()[:, 0], t.detach()[:, -1]
    assert torch.isfinite(depth).all() and torch.isfinite(raw).all()
    seen = comp.opacity > 1e-6
    assert (depth[~seen] == 0).all()
    assert (depth[seen] >= t_min[seen] * (1 - 1e-4)).all()
    assert (depth[seen] <= t_max[seen] * (1 + 1e-4)).all()
    assert ((raw >= 0) & (raw <= t_max * (1 + SUM_EPS))).all()
    for g in torch.autograd.grad(depth.sum() + raw.sum(), (sigma, deltas, t)):
        assert torch.isfinite(g).all()


@given(sigma_deltas())
def test_composited_normals_are_unit_or_zero(case: tuple[torch.Tensor, torch.Tensor]) -> None:
    """Composited normals have norm 1 (rays with weight) or are exactly 0 (no weight), and have
    finite gradients w.r.t. weights and per-sample normals, zero weights included."""
    sigma, deltas = case
    w = composite_weights(sigma, deltas).weights.clone().requires_grad_(True)
    normals = torch.nn.functional.normalize(torch.randn(*w.shape, 3), dim=-1).requires_grad_(True)
    n = composite_normals(w, normals)
    norm = n.detach().norm(dim=-1)
    assert torch.isfinite(n).all()
    assert ((norm == 0) | ((norm - 1).abs() < 1e-5)).all()
    for g in torch.autograd.grad(n.sum(), (w, normals)):
        assert torch.isfinite(g).all()
