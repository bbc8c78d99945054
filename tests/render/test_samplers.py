"""Ray samplers (sdfrecon/render/samplers.py): stratified and hierarchical importance sampling."""
from __future__ import annotations

import pytest
import torch

from sdfrecon.config.errors import ConfigError
from sdfrecon.render.samplers import (dilate_weights, hierarchical_samples, importance_samples,
                                      merge_samples, sample_bins, sample_pdf, stratified_samples)


def _rays(r: int = 5) -> tuple[torch.Tensor, torch.Tensor]:
    near = torch.linspace(0.5, 1.5, r)
    return near, near + torch.linspace(1.0, 3.0, r)


def _sorted_inside(t: torch.Tensor, near: torch.Tensor, far: torch.Tensor) -> bool:
    return bool((t[:, 1:] >= t[:, :-1]).all() and (t >= near[:, None] - 1e-6).all()
                and (t <= far[:, None] + 1e-6).all())


def test_stratified_midpoints_when_not_perturbed():
    near, far = _rays()
    t = stratified_samples(near, far, 8)
    assert t.shape == (5, 8) and t.dtype == torch.float32
    want = near[:, None] + (far - near)[:, None] * (torch.arange(8) + 0.5) / 8
    assert torch.allclose(t, want)
    assert torch.equal(t, stratified_samples(near, far, 8))


def test_stratified_perturbed_one_sample_per_bin_and_seeded():
    near, far = _rays()
    g1, g2, g3 = (torch.Generator().manual_seed(s) for s in (1, 1, 2))
    a, b, c = (stratified_samples(near, far, 16, perturb=True, generator=g) for g in (g1, g2, g3))
    assert torch.equal(a, b) and not torch.equal(a, c)
    assert _sorted_inside(a, near, far)
    bins = ((a - near[:, None]) / (far - near)[:, None] * 16).floor()
    assert torch.equal(bins, torch.arange(16.0).expand(5, 16))


def test_single_peak_concentrates_importance_samples():
    """All the weight in one bin: every fine sample falls inside that bin."""
    r, b = 4, 32
    bins = torch.linspace(0.0, 4.0, b + 1).expand(r, b + 1)
    w = torch.zeros(r, b)
    peak = torch.tensor([3, 10, 20, 31])
    w[torch.arange(r), peak] = 0.9
    for perturb in (False, True):
        t = sample_pdf(bins, w, 64, perturb=perturb, generator=torch.Generator().manual_seed(0))
        lo, hi = bins[0, peak][:, None], bins[0, peak + 1][:, None]
        inside = ((t >= lo) & (t <= hi)).float().mean()
        assert inside == 1.0
        assert (t[:, 1:] >= t[:, :-1]).all()


def test_importance_follows_the_weights():
    """Weights 1 : 3 on two halves: about a quarter of the samples fall in the first."""
    bins = torch.tensor([[0.0, 1.0, 2.0]])
    t = sample_pdf(bins, torch.tensor([[1.0, 3.0]]), 400)
    assert float((t < 1.0).float().mean()) == pytest.approx(0.25, abs=0.01)
    tr = sample_pdf(bins, torch.tensor([[1.0, 3.0]]), 4000, perturb=True,
                    generator=torch.Generator().manual_seed(3))
    assert float((tr < 1.0).float().mean()) == pytest.approx(0.25, abs=0.03)
    # deterministic quantiles are uniform within a bin
    inner = t[t < 1.0]
    assert torch.allclose(inner, (torch.arange(100) + 0.5) / 100, atol=1e-5)


@pytest.mark.parametrize("bad", [0.0, float("nan"), float("inf")])
def test_empty_or_invalid_weights_fall_back_to_uniform(bad):
    bins = torch.linspace(1.0, 3.0, 9).expand(2, 9)
    w = torch.full((2, 8), bad)
    t = sample_pdf(bins, w, 16)
    assert torch.isfinite(t).all()
    assert torch.allclose(t, 1.0 + 2.0 * (torch.arange(16) + 0.5) / 16, atol=1e-5)


def test_zero_length_rays():
    """Rays with near = far (bounding-sphere misses) sample that single point, no NaN."""
    near = far = torch.tensor([2.0, 2.0])
    t_c, t = hierarchical_samples(near, far, lambda t: torch.zeros_like(t), 8, 8)
    assert torch.isfinite(t).all() and torch.all(t == 2.0) and t.shape == (2, 16)


def test_hierarchical_samples_count_order_and_range():
    near, far = _rays()
    calls = []

    def weights_fn(t):
        calls.append(t.shape)
        return torch.exp(-((t - (near[:, None] + 0.3)) / 0.05) ** 2)  # a peak 0.3 past near

    t_c, t = hierarchical_samples(near, far, weights_fn, 32, 48)
    assert calls == [(5, 32)]
    assert t_c.shape == (5, 32) and t.shape == (5, 80)
    assert _sorted_inside(t, near, far)
    # the coarse samples are all there
    assert all(torch.isin(t_c[i], t[i]).all() for i in range(5))
    # most fine samples sit near the peak
    close = ((t - (near[:, None] + 0.3)).abs() < 0.15).sum(-1)
    assert (close >= 40).all()


def test_importance_and_merge_are_deterministic_given_a_generator():
    near, far = _rays()
    t_c = stratified_samples(near, far, 16)
    w = torch.rand(5, 16)
    f1 = importance_samples(t_c, w, near, far, 24, perturb=True, generator=torch.Generator().manual_seed(7))
    f2 = importance_samples(t_c, w, near, far, 24, perturb=True, generator=torch.Generator().manual_seed(7))
    assert torch.equal(f1, f2) and _sorted_inside(f1, near, far)
    m = merge_samples(t_c, f1)
    assert m.shape == (5, 40) and (m[:, 1:] >= m[:, :-1]).all()


def test_sample_bins_and_dilation():
    near, far = torch.tensor([0.0]), torch.tensor([4.0])
    t = torch.tensor([[0.5, 1.5, 3.5]])
    assert torch.allclose(sample_bins(t, near, far), torch.tensor([[0.0, 1.0, 2.5, 4.0]]))
    w = torch.tensor([[0.0, 0.0, 1.0, 0.0, 0.5]])
    assert torch.equal(dilate_weights(w), torch.tensor([[0.0, 1.0, 1.0, 1.0, 0.5]]))


def test_no_gradient_through_sample_positions():
    w = torch.rand(2, 8, requires_grad=True)
    bins = torch.linspace(0, 1, 9).expand(2, 9)
    t = sample_pdf(bins, w, 4)
    assert not t.requires_grad


@pytest.mark.parametrize("n", [0, -3, 2.5, True])
def test_bad_sample_counts(n):
    near, far = _rays()
    with pytest.raises(ConfigError, match="renderer.n_"):
        stratified_samples(near, far, n)
    with pytest.raises(ConfigError, match="renderer.n_fine"):
        sample_pdf(torch.linspace(0, 1, 3)[None], torch.ones(1, 2), n)
