"""Harmonic embedding (sdfrecon/models/embedding.py): widths, values, gradients."""
from __future__ import annotations

import pytest
import torch

from sdfrecon.config.errors import ConfigError
from sdfrecon.models.embedding import HarmonicEmbedding


def test_reference_width_is_39():
    """The reference writeup's embedding maps 3 → 39 with 6 frequencies."""
    emb = HarmonicEmbedding(6)
    assert emb.out_dim == 39
    assert emb(torch.zeros(5, 3)).shape == (5, 39)


def test_zero_frequencies_is_identity():
    x = torch.randn(7, 3)
    emb = HarmonicEmbedding(0)
    assert emb.out_dim == 3
    assert torch.equal(emb(x), x)


def test_values_are_sin_cos_of_powers_of_two():
    x = torch.tensor([[0.3, -0.7, 1.1]])
    e = HarmonicEmbedding(3)(x)[0]
    assert torch.allclose(e[:3], x[0])
    for k in range(3):
        assert torch.allclose(e[3 + 3 * k: 6 + 3 * k], torch.sin(2.0 ** k * x[0]), atol=1e-6)
        assert torch.allclose(e[12 + 3 * k: 15 + 3 * k], torch.cos(2.0 ** k * x[0]), atol=1e-6)


def test_gradient_matches_finite_differences():
    emb = HarmonicEmbedding(4).double()
    emb.freqs = emb.freqs.double()
    x = torch.randn(4, 3, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda t: emb(t), (x,), eps=1e-6, atol=1e-5)


def test_large_coordinates_stay_finite():
    x = torch.tensor([[1e4, -1e4, 3e3]])
    assert torch.isfinite(HarmonicEmbedding(6)(x)).all()


@pytest.mark.parametrize("n", [-1, 2.5, True])
def test_bad_frequency_count(n):
    with pytest.raises(ConfigError, match="n_frequencies"):
        HarmonicEmbedding(n)
