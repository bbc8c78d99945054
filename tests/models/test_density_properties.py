"""Property tests (hypothesis) of the densities in sdfrecon/models/density.py over their whole
float32 range: β ∈ [1e-6, 10], s ∈ [1e-2, 1e6], d ∈ [−1e4, 1e4].

Checked: values and gradients (w.r.t. d and every learnable parameter) are finite; densities are
≥ 0, VolSDF's ≤ α, the logistic ones ≤ s/4; NeuS interval optical depths are ≥ 0 and finite.
"""
from __future__ import annotations

import math

import torch
from hypothesis import given
from hypothesis import strategies as st

from sdfrecon.models.density import (NeuSDensity, NeuSNaiveDensity, VolSDFDensity, density_from_config,
                                     laplace_cdf, volsdf_density)
from sdfrecon.render.volume import composite_optical_depths, sample_deltas

F32_ULP = 2.0 ** -23  # float32 relative rounding unit (machine epsilon)


def _log_uniform(lo: float, hi: float) -> st.SearchStrategy[float]:
    """Floats spread evenly over the decades of [lo, hi], endpoints included."""
    inner = st.floats(math.log10(lo), math.log10(hi)).map(lambda e: min(max(10.0 ** e, lo), hi))
    return st.one_of(st.sampled_from([lo, hi]), inner)


BETAS = _log_uniform(1e-6, 10.0)
SHARPNESS = _log_uniform(1e-2, 1e6)
# signed distances: uniform over the range, and signed magnitudes from 1e-30 to 1e4 (values near
# the surface, where the densities peak and their slopes are steepest), and exact zeros
_tiny_to_big = st.tuples(st.sampled_from([-1.0, 1.0]), st.floats(-30.0, 4.0)).map(
    lambda p: p[0] * 10.0 ** p[1])
DISTANCE = st.one_of(st.floats(-1e4, 1e4, width=32), _tiny_to_big, st.just(0.0))
DISTANCES = st.lists(DISTANCE, min_size=1, max_size=32)


def _d(values: list[float]) -> torch.Tensor:
    """Distances as a float32 leaf tensor that records gradients."""
    return torch.tensor(values, dtype=torch.float32).requires_grad_(True)


def _assert_finite_grads(out: torch.Tensor, inputs: list[torch.Tensor],
                         unused_ok: tuple[int, ...] = ()) -> list[torch.Tensor | None]:
    """Backpropagate ``out.sum()`` to ``inputs``; assert every gradient is finite and exists
    (except for the inputs at indices ``unused_ok``, which ``out`` may not depend on)."""
    grads = torch.autograd.grad(out.sum(), inputs, allow_unused=True)
    for i, g in enumerate(grads):
        if g is None and i in unused_ok:
            continue
        assert g is not None and torch.isfinite(g).all(), (i, g)
    return list(grads)


@st.composite
def volsdf_modules(draw: st.DrawFn) -> VolSDFDensity:
    """A VolSDFDensity as its constructor (or ``density_from_config``) allows: fixed or
    learnable β (then with ``beta_min`` 0 or 1e-7 < β), α tied to 1/β, fixed or learnable."""
    beta = draw(BETAS)
    learn_beta = draw(st.booleans())
    alpha_kind = draw(st.sampled_from(["tied", "fixed", "learned"]))
    alpha = None if alpha_kind == "tied" else draw(_log_uniform(1e-3, 1e6))
    beta_min = draw(st.sampled_from([0.0, 1e-7])) if learn_beta else 0.0
    cfg = {"name": "volsdf", "beta": beta, "alpha": alpha, "learn_beta": learn_beta,
           "learn_alpha": alpha_kind == "learned", "beta_min": beta_min}
    if draw(st.booleans()):
        dens = density_from_config(cfg)
    else:
        dens = VolSDFDensity(**{k: v for k, v in cfg.items() if k != "name"})
    assert isinstance(dens, VolSDFDensity)
    return dens


@given(DISTANCES, BETAS)
def test_laplace_cdf_is_a_finite_cdf(s_values: list[float], beta: float) -> None:
    """Ψβ(s) ∈ [0, 1] (0 and 1 by underflow only), non-decreasing in s, Ψβ(s) + Ψβ(−s) = 1;
    gradients w.r.t. s and β finite, dΨ/ds ≥ 0."""
    s = _d(sorted(s_values))
    b = torch.tensor(beta, dtype=torch.float32, requires_grad=True)
    psi = laplace_cdf(s, b)
    assert torch.isfinite(psi).all()
    assert ((psi >= 0) & (psi <= 1)).all()
    assert (psi[1:] >= psi[:-1]).all()
    assert torch.allclose(psi + laplace_cdf(-s.detach(), b.detach()), torch.ones_like(psi), atol=1e-6)
    gs, _ = _assert_finite_grads(psi, [s, b])
    assert (gs >= 0).all()


@given(DISTANCES, BETAS, st.one_of(st.none(), _log_uniform(1e-3, 1e6)))
def test_volsdf_density_function_is_bounded_and_finite(d_values: list[float], beta: float,
                                                       alpha: float | None) -> None:
    """``volsdf_density(d, α, β)`` with tensor β (α = 1/β when None): 0 ≤ σ ≤ α, finite, and
    finite gradients w.r.t. d and β (and α), with dσ/dd ≤ 0."""
    d = _d(d_values)
    b = torch.tensor(beta, dtype=torch.float32, requires_grad=True)
    a = 1.0 / b if alpha is None else torch.tensor(alpha, dtype=torch.float32, requires_grad=True)
    sigma = volsdf_density(d, a, b)
    assert torch.isfinite(sigma).all()
    assert (sigma >= 0).all() and (sigma <= a.detach()).all()
    inputs = [d, b] if alpha is None else [d, b, a]
    gd = _assert_finite_grads(sigma, inputs)[0]
    assert (gd <= 0).all()


@given(volsdf_modules(), DISTANCES)
def test_volsdf_module_is_bounded_and_finite(dens: VolSDFDensity, d_values: list[float]) -> None:
    """The module, however built: 0 ≤ σ ≤ α, finite, shape kept; gradients w.r.t. d and its raw
    learnable parameters (log-parametrised β, α) finite."""
    d = _d(d_values)
    sigma = dens(d)
    assert sigma.shape == d.shape and sigma.dtype == torch.float32
    assert torch.isfinite(sigma).all()
    alpha = dens.alpha.detach()
    assert torch.isfinite(alpha) and alpha > 0
    assert (sigma >= 0).all() and (sigma <= alpha).all()
    _assert_finite_grads(sigma, [d, *dens.parameters()])


@given(SHARPNESS, st.booleans(), DISTANCES)
def test_neus_naive_density_is_bounded_symmetric_and_finite(s: float, learn_s: bool,
                                                            d_values: list[float]) -> None:
    """Naive NeuS σ_s(d): finite, ≥ 0, ≤ s/4 (up to one float32 rounding of the product of two
    sigmoids, which may land 1 ulp above 1/4 at d ≈ 0), even in d; gradients w.r.t. d and
    the raw sharpness v (s = exp(10·v)) finite."""
    dens = density_from_config({"name": "neus_naive", "s": s, "learn_s": learn_s})
    assert isinstance(dens, NeuSNaiveDensity)
    d = _d(d_values)
    sigma = dens(d)
    assert torch.isfinite(sigma).all()
    peak = dens.s.detach() / 4
    assert (sigma >= 0).all() and (sigma <= peak * (1 + 2 * F32_ULP)).all()
    # even up to rounding: s·Φ(x)·Φ(−x) is evaluated left to right, so σ(−d) rounds differently
    assert torch.allclose(sigma, dens(-d), rtol=4 * F32_ULP, atol=0.0)
    _assert_finite_grads(sigma, [d, *dens.parameters()])


@given(SHARPNESS, st.booleans(), DISTANCES)
def test_neus_forward_is_the_logistic_density(s: float, learn_s: bool, d_values: list[float]) -> None:
    """NeuSDensity's forward (for plots) equals the naive logistic density of the same s, with
    finite gradients."""
    dens = NeuSDensity(s=s, learn_s=learn_s)
    d = _d(d_values)
    sigma = dens(d)
    assert torch.equal(sigma, NeuSNaiveDensity(s=s, learn_s=learn_s)(d))
    _assert_finite_grads(sigma, [d, *dens.parameters()])


@st.composite
def neus_intervals(draw: st.DrawFn) -> tuple[list[list[float]], list[list[float]], list[list[float]] | None]:
    """(d, t, deltas) for R ≤ 3 rays of S ≤ 12 samples: SDF values anywhere in [−1e4, 1e4],
    sorted sample distances in [0, 1e4] (ties allowed); deltas None (then the tiling of
    ``sample_deltas``) or arbitrary non-negative lengths, possibly 0 or inf."""
    r = draw(st.integers(1, 3))
    s = draw(st.integers(1, 12))
    d = [draw(st.lists(DISTANCE, min_size=s, max_size=s)) for _ in range(r)]
    t = [sorted(draw(st.lists(st.floats(0.0, 1e4, width=32), min_size=s, max_size=s))) for _ in range(r)]
    length = st.one_of(st.floats(0.0, 1e4, width=32), st.just(math.inf), st.just(0.0))
    deltas = None
    if draw(st.booleans()):
        deltas = [draw(st.lists(length, min_size=s, max_size=s)) for _ in range(r)]
    return d, t, deltas


# max_slope up to 1e6 (default 1e3): far beyond ~1e20 the half-interval 0.5·δ·slope overflows
@given(SHARPNESS, st.booleans(), _log_uniform(1e-3, 1e6), neus_intervals())
def test_neus_interval_optical_depths_are_non_negative_and_finite(
        s: float, learn_s: bool, max_slope: float,
        case: tuple[list[list[float]], list[list[float]], list[list[float]] | None]) -> None:
    """τ ≥ 0 and finite for any SDF values, sorted samples and interval lengths (inf included);
    gradients w.r.t. d, t and the raw sharpness finite; the composited opacity lies in [0, 1]."""
    dens = density_from_config({"name": "neus", "s": s, "learn_s": learn_s, "max_slope": max_slope})
    assert isinstance(dens, NeuSDensity)
    d_values, t_values, delta_values = case
    d = torch.tensor(d_values, dtype=torch.float32, requires_grad=True)
    t = torch.tensor(t_values, dtype=torch.float32, requires_grad=True)
    if delta_values is None:
        near, far = t.detach()[:, 0], t.detach()[:, -1] + 1.0
        deltas = sample_deltas(t.detach(), near, far)
    else:
        deltas = torch.tensor(delta_values, dtype=torch.float32)
    tau = dens.interval_optical_depth(d, t, deltas)
    assert tau.shape == d.shape
    assert torch.isfinite(tau).all() and (tau >= 0).all()
    # t only enters through the slopes between neighbours: unused for a single sample
    _assert_finite_grads(tau, [d, t, *dens.parameters()], unused_ok=(1,))
    comp = composite_optical_depths(tau)
    assert ((comp.opacity >= 0) & (comp.opacity <= 1)).all()
    assert torch.isfinite(comp.weights).all()


@given(SHARPNESS, st.lists(DISTANCE, min_size=1, max_size=16),
       st.lists(st.floats(0.0, 1e4, width=32), min_size=16, max_size=16))
def test_neus_ray_moving_away_accrues_no_opacity(s: float, d_values: list[float],
                                                 t_values: list[float]) -> None:
    """Along a ray whose SDF never decreases (it leaves every surface) the slope is clamped to
    0 and every interval's optical depth is exactly 0."""
    n = len(d_values)
    d = torch.tensor(sorted(d_values), dtype=torch.float32)[None]
    t = torch.tensor(sorted(t_values[:n]), dtype=torch.float32)[None]
    tau = NeuSDensity(s=s).interval_optical_depth(d, t, torch.ones_like(t))
    assert torch.equal(tau, torch.zeros_like(tau))
