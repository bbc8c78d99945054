"""VolSDF density (sdfrecon/models/density.py): the Laplace CDF, parametrisation, numerical safety."""
from __future__ import annotations

import math

import pytest
import torch

from sdfrecon.config.errors import ConfigError
from sdfrecon.models.density import VolSDFDensity, laplace_cdf, volsdf_density


def reference_cdf(s: float, beta: float) -> float:
    """The writeup's two-branch formula, in Python floats (only safe for moderate s/β)."""
    return 0.5 * math.exp(s / beta) if s <= 0 else 1.0 - 0.5 * math.exp(-s / beta)


@pytest.mark.parametrize("beta", [0.01, 0.1, 1.0])
def test_laplace_cdf_matches_the_writeup(beta):
    s = torch.linspace(-5 * beta, 5 * beta, 41, dtype=torch.float64)
    got = laplace_cdf(s, beta)
    want = torch.tensor([reference_cdf(float(x), beta) for x in s], dtype=torch.float64)
    assert torch.allclose(got, want, atol=1e-12)
    assert float(laplace_cdf(torch.zeros(1), beta)) == 0.5
    assert torch.all(got[1:] >= got[:-1])  # a CDF: non-decreasing


def test_density_values():
    """σ = α/2 on the surface, → α deep inside, α/2·exp(−d/β) outside; α = 1/β when tied."""
    dens = VolSDFDensity(beta=0.1, learn_beta=False)
    assert float(dens.alpha) == pytest.approx(10.0)
    d = torch.tensor([0.0, -5.0, 0.3, 5.0])
    sigma = dens(d)
    assert sigma[0] == pytest.approx(5.0)
    assert sigma[1] == pytest.approx(10.0, rel=1e-6)
    assert sigma[2] == pytest.approx(5.0 * math.exp(-3.0), rel=1e-5)
    assert 0 <= float(sigma[3]) < 1e-20
    assert sigma.shape == d.shape
    fixed = VolSDFDensity(beta=0.1, alpha=3.0, learn_beta=False)
    assert float(fixed(torch.zeros(()))) == pytest.approx(1.5)


def test_derivative_is_the_laplace_pdf_even_at_the_surface():
    """dσ/dd = −α·ψβ(−d) with ψβ the Laplace density ½/β·exp(−|d|/β), at d = 0 too (Ψβ is C¹)."""
    beta, alpha = 0.1, 3.0
    d = torch.tensor([-0.2, 0.0, 0.15], dtype=torch.float64, requires_grad=True)
    (g,) = torch.autograd.grad(volsdf_density(d, alpha, beta).sum(), d)
    want = -alpha * 0.5 / beta * torch.exp(-d.detach().abs() / beta)
    assert torch.allclose(g, want, rtol=1e-10)


def test_density_keeps_shape_and_decreases_with_distance():
    dens = VolSDFDensity(beta=0.05)
    d = torch.linspace(-1, 1, 60).reshape(3, 4, 5)
    sigma = dens(d)
    assert sigma.shape == (3, 4, 5)
    flat = sigma.flatten()
    assert torch.all(flat[1:] <= flat[:-1])


BETAS = torch.logspace(-6, 1, 15)  # 1e-6 … 10
_mag = torch.logspace(-8, 4, 25)
DISTANCES = torch.cat([-_mag.flip(0), torch.zeros(1), _mag])  # ±1e-8 … ±1e4 and 0


def _check_finite_everywhere(sigma: torch.Tensor, grads: list[torch.Tensor]) -> None:
    assert torch.isfinite(sigma).all()
    assert (sigma >= 0).all()
    for g in grads:
        assert g is not None and torch.isfinite(g).all()


@pytest.mark.parametrize("tied", [True, False])
def test_functional_form_finite_on_the_grid(tied):
    """Float32 values and gradients w.r.t. d and β stay finite for β ∈ [1e-6, 10], |d| ≤ 1e4."""
    beta = BETAS.clone().reshape(-1, 1).requires_grad_(True)
    d = DISTANCES.clone().reshape(1, -1).requires_grad_(True)
    alpha = 1.0 / beta if tied else torch.tensor(10.0)
    sigma = volsdf_density(d, alpha, beta)
    assert sigma.dtype == torch.float32 and sigma.shape == (len(BETAS), len(DISTANCES))
    # per-element derivatives: each σ depends on one (β, d) pair; sum over the grid
    gd, gb = torch.autograd.grad(sigma.sum(), (d, beta))
    _check_finite_everywhere(sigma, [gd, gb])
    # d σ / d d ≤ 0 everywhere (density falls with distance)
    assert (gd <= 0).all()


@pytest.mark.parametrize("learn_alpha", [False, True])
def test_module_finite_on_the_grid(learn_alpha):
    """The learnable module: gradients w.r.t. d and its raw parameters are finite for every β."""
    for b in BETAS.tolist():
        dens = VolSDFDensity(beta=b, alpha=5.0 if learn_alpha else None, learn_alpha=learn_alpha,
                             beta_min=1e-7)
        d = DISTANCES.clone().requires_grad_(True)
        sigma = dens(d)
        params = list(dens.parameters())
        grads = torch.autograd.grad(sigma.sum(), [d] + params)
        _check_finite_everywhere(sigma, list(grads))
        assert float(dens.beta.detach()) == pytest.approx(b, rel=1e-4)


def test_gradients_match_finite_differences():
    dens = VolSDFDensity(beta=0.2, alpha=4.0, learn_alpha=True).double()
    d = torch.linspace(-0.7, 0.7, 9, dtype=torch.float64).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda x: dens(x), (d,))
    raw_b = dens.raw_beta.detach().clone().requires_grad_(True)
    assert torch.autograd.gradcheck(
        lambda rb: volsdf_density(d.detach(), 4.0, dens.beta_min + torch.exp(rb)), (raw_b,))


def test_parameters_follow_the_options():
    assert len(list(VolSDFDensity(beta=0.1).parameters())) == 1  # β only, α = 1/β
    assert len(list(VolSDFDensity(beta=0.1, learn_beta=False).parameters())) == 0
    assert len(list(VolSDFDensity(beta=0.1, alpha=2.0, learn_alpha=True).parameters())) == 2
    dens = VolSDFDensity(beta=0.1)
    loss = dens(torch.tensor([0.05])).sum()
    loss.backward()
    assert dens.raw_beta.grad is not None and dens.raw_beta.grad.abs() > 0
    # a positive minimum: however negative the raw value, β ≥ beta_min
    with torch.no_grad():
        dens.raw_beta.fill_(-1e4)
    assert dens.beta.detach() >= torch.tensor(dens.beta_min) > 0
    assert torch.isfinite(dens(torch.tensor([1.0, -1.0]))).all()


def test_state_dict_round_trip():
    a = VolSDFDensity(beta=0.03, alpha=7.0, learn_alpha=True)
    b = VolSDFDensity(beta=0.5, alpha=1.0, learn_alpha=True)
    b.load_state_dict(a.state_dict())
    assert float(b.beta.detach()) == pytest.approx(0.03) and float(b.alpha.detach()) == pytest.approx(7.0)


def test_from_config():
    dens = VolSDFDensity.from_config({"name": "volsdf", "beta": 0.05, "alpha": 10.0, "learn_beta": False})
    assert float(dens.beta.detach()) == pytest.approx(0.05) and float(dens.alpha) == pytest.approx(10.0)
    assert VolSDFDensity.from_config({"beta": 0.05, "alpha": None}).tied_alpha


@pytest.mark.parametrize("cfg,field", [
    ({"gamma": 1.0}, "model.density"),
    ({"beta": 0.0}, "model.density.beta"),
    ({"beta": -1.0}, "model.density.beta"),
    ({"beta": float("nan")}, "model.density.beta"),
    ({"beta": 1e-7, "beta_min": 1e-6}, "model.density.beta"),
    ({"alpha": 0.0}, "model.density.alpha"),
    ({"learn_alpha": True}, "model.density.learn_alpha"),
    ({"learn_beta": "yes"}, "model.density.learn_beta"),
    ({"beta_min": -1.0}, "model.density.beta_min"),
])
def test_bad_config(cfg, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        VolSDFDensity.from_config(cfg)


# -- NeuS ------------------------------------------------------------------------------------------

from sdfrecon.models.density import NeuSDensity, NeuSNaiveDensity, density_from_config  # noqa: E402


@pytest.mark.parametrize("s", [1e-2, 1.0, 50.0, 1e3, 1e6])
def test_neus_naive_is_the_logistic_density_and_finite_at_extremes(s):
    dens = NeuSNaiveDensity(s=s, learn_s=True)
    d = torch.tensor([-1e4, -10.0, -1e-3, 0.0, 1e-3, 10.0, 1e4], requires_grad=True)
    sigma = dens(d)
    x = (s * d.detach()).double()
    exact = s * torch.exp(-x) / (1 + torch.exp(-x)) ** 2
    assert torch.allclose(sigma.double(), torch.nan_to_num(exact, nan=0.0), rtol=1e-4, atol=1e-30)
    assert float(dens(torch.zeros(1)).detach()) == pytest.approx(s / 4, rel=1e-5)
    sigma.sum().backward()
    assert torch.isfinite(d.grad).all() and torch.isfinite(dens.raw_s.grad)


@pytest.mark.parametrize("s", [1e-2, 1.0, 50.0, 1e3, 1e6])
def test_neus_interval_optical_depth_finite_at_extremes(s):
    dens = NeuSDensity(s=s)
    d = torch.tensor([[1e4, 5.0, 1e-3, -1e-3, -5.0, -1e4]], requires_grad=True)
    t = torch.linspace(0.0, 1.0, 6)[None]
    tau = dens.interval_optical_depth(d, t, torch.full_like(t, 0.2))
    assert torch.isfinite(tau).all() and (tau >= 0).all()
    tau.sum().backward()
    assert torch.isfinite(d.grad).all() and torch.isfinite(dens.raw_s.grad)


def test_neus_is_unbiased_on_a_plane():
    """A ray meeting the plane z = 0 at normal incidence: NeuS's weights peak on the surface, so
    the expected depth is the exact one (to a fraction of the sample spacing), and the ray is
    opaque; the naive density's depth error is larger."""
    from sdfrecon.render.settings import Rays, VolumeSettings
    from sdfrecon.render.volume_renderer import render_rays

    o, v = torch.tensor([[0.0, 0.0, 1.0]]), torch.tensor([[0.0, 0.0, -1.0]])
    near, far = torch.tensor([0.0]), torch.tensor([2.0])
    red = lambda p, n, dirs, f: torch.tensor([[1.0, 0.0, 0.0]]).expand(p.shape[0], 3)  # noqa: E731
    s = VolumeSettings().replace(n_coarse=64, n_fine=64, perturb=False, conservative=False, normals=False,
                                 skip_opacity=0.0, stop_transmittance=0.0)
    with torch.no_grad():
        out = render_rays(lambda p: p[..., 2], red, NeuSDensity(s=200.0, learn_s=False), Rays(o, v, near, far), s)
        naive = render_rays(lambda p: p[..., 2], red, NeuSNaiveDensity(s=200.0, learn_s=False),
                            Rays(o, v, near, far), s)
    assert out.opacity.item() > 0.999
    assert abs(out.depth.item() - 1.0) < 2e-3
    assert abs(naive.depth.item() - 1.0) > abs(out.depth.item() - 1.0)


def test_density_from_config():
    assert isinstance(density_from_config({"name": "neus", "s": 10.0}), NeuSDensity)
    assert isinstance(density_from_config({"name": "neus_naive", "s": 10.0, "learn_s": False}), NeuSNaiveDensity)
    with pytest.raises(ConfigError, match="model.density.name"):
        density_from_config({"name": "plenoxel"})
    with pytest.raises(ConfigError, match="model.density.s"):
        density_from_config({"name": "neus", "s": 0.0})
    with pytest.raises(ConfigError, match="model.density"):
        density_from_config({"name": "neus", "beta": 0.1})
