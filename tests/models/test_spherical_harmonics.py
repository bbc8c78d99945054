"""Real spherical harmonics (sdfrecon/models/spherical_harmonics.py): orthonormal, in the documented order."""
from __future__ import annotations

import math

import pytest
import torch

from sdfrecon.config.errors import ConfigError
from sdfrecon.models.spherical_harmonics import MAX_DEGREE, sh_basis, sh_count


def _fibonacci_sphere(n: int) -> torch.Tensor:
    i = torch.arange(n, dtype=torch.float64) + 0.5
    z = 1 - 2 * i / n
    phi = math.pi * (3 - math.sqrt(5)) * i
    r = torch.sqrt(1 - z * z)
    return torch.stack([r * torch.cos(phi), r * torch.sin(phi), z], dim=-1)


@pytest.mark.parametrize("degree", range(MAX_DEGREE + 1))
def test_the_basis_is_orthonormal_over_the_sphere(degree: int) -> None:
    """∫ Y_i Y_j dω = δ_ij, by an equal-area quadrature of 40,000 directions."""
    d = _fibonacci_sphere(40_000)
    y = sh_basis(d, degree)
    assert y.shape == (40_000, sh_count(degree)) == (40_000, (degree + 1) ** 2)
    gram = 4 * math.pi * (y.T @ y) / len(d)
    torch.testing.assert_close(gram, torch.eye(sh_count(degree), dtype=torch.float64), atol=2e-3, rtol=0)


def test_the_order_is_by_degree_then_m() -> None:
    """(0, 0), (1, −1) ∝ −y, (1, 0) ∝ z, (1, 1) ∝ −x; degree 2's m = 0 term ∝ 3z² − 1."""
    y = sh_basis(torch.tensor([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]), 2)
    c0, c1 = 0.5 / math.sqrt(math.pi), math.sqrt(3 / (4 * math.pi))
    torch.testing.assert_close(y[:, 0], torch.full((3,), c0))
    torch.testing.assert_close(y[0, 1:4], torch.tensor([0.0, c1, 0.0]))
    torch.testing.assert_close(y[1, 1:4], torch.tensor([0.0, 0.0, -c1]))
    torch.testing.assert_close(y[2, 1:4], torch.tensor([-c1, 0.0, 0.0]))
    c20 = 0.25 * math.sqrt(5 / math.pi)
    torch.testing.assert_close(y[:, 6], torch.tensor([2 * c20, -c20, -c20]))
    # a degree's values are the same whatever the highest degree asked for
    torch.testing.assert_close(sh_basis(torch.eye(3), 3)[:, :9], sh_basis(torch.eye(3), 2))


@pytest.mark.parametrize("degree", [-1, 4, 1.5, True])
def test_a_bad_degree_names_its_key(degree) -> None:
    with pytest.raises(ConfigError, match=r"model\.color\.sh_degree"):
        sh_basis(torch.zeros(2, 3), degree, key="model.color.sh_degree")
