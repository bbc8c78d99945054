"""Property tests (hypothesis) of the harmonic embedding (sdfrecon/models/embedding.py) at large
coordinates: |x| from 0 over 1e4 up to 1e30 (float32), up to 10 frequencies (2⁹·1e30 is still
far below float32's max, so no product overflows).

Checked: outputs finite, sin/cos parts in [−1, 1] and equal to float64 sin/cos of the same float32
arguments, the input part passed through exactly, sin² + cos² = 1, and finite gradients.
"""
from __future__ import annotations

import torch
from hypothesis import given
from hypothesis import strategies as st

from sdfrecon.models.embedding import HarmonicEmbedding

COORD = st.one_of(
    st.floats(-1e4, 1e4, width=32),
    st.tuples(st.sampled_from([-1.0, 1.0]), st.floats(-30.0, 30.0)).map(lambda p: p[0] * 10.0 ** p[1]),
    st.sampled_from([0.0, 1e4, -1e4, 1e30, -1e30]),
)


@st.composite
def points(draw: st.DrawFn) -> torch.Tensor:
    """A float32 (N, d) batch, N ≤ 8, d ∈ {1, 2, 3}, coordinates from COORD."""
    n = draw(st.integers(1, 8))
    d = draw(st.integers(1, 3))
    return torch.tensor([draw(st.lists(COORD, min_size=d, max_size=d)) for _ in range(n)],
                        dtype=torch.float32)


def _parts(emb: HarmonicEmbedding, out: torch.Tensor
           ) -> tuple[torch.Tensor | None, torch.Tensor, torch.Tensor]:
    """Split an embedding (N, out_dim) into (input or None, sin (N, n·d), cos (N, n·d))."""
    k = emb.in_dim if emb.include_input else 0
    m = emb.n_frequencies * emb.in_dim
    return (out[:, :k] if k else None), out[:, k:k + m], out[:, k + m:k + 2 * m]


@given(points(), st.integers(1, 10), st.booleans())
def test_large_coordinates_give_bounded_finite_features(x: torch.Tensor, n: int, include_input: bool) -> None:
    """Outputs are finite with the documented width; the sin/cos features lie in [−1, 1], match
    float64 sin/cos of the (exact) float32 arguments 2^k·x to 1e-6, and sin² + cos² = 1."""
    emb = HarmonicEmbedding(n, in_dim=x.shape[1], include_input=include_input)
    out = emb(x)
    assert out.shape == (x.shape[0], emb.out_dim) and torch.isfinite(out).all()
    inp, s, c = _parts(emb, out)
    if inp is not None:
        assert torch.equal(inp, x)
    assert ((s.abs() <= 1) & (c.abs() <= 1)).all()
    # 2^k·x is exact in float32 (a power of two times x, no overflow here)
    args = (x[:, None, :].double() * emb.freqs.double()[:, None]).flatten(-2)
    assert torch.allclose(s.double(), torch.sin(args), atol=1e-6, rtol=0.0)
    assert torch.allclose(c.double(), torch.cos(args), atol=1e-6, rtol=0.0)
    assert torch.allclose(s * s + c * c, torch.ones_like(s), atol=1e-5)


@given(points(), st.integers(0, 10))
def test_gradients_are_finite_and_bounded(x: torch.Tensor, n: int) -> None:
    """Gradients w.r.t. x are finite and bounded by the derivative's bound 1 + 2·Σ 2^k
    (a sum of ones from the input part and |2^k cos|, |2^k sin| ≤ 2^k per feature)."""
    emb = HarmonicEmbedding(n, in_dim=x.shape[1])
    x = x.clone().requires_grad_(True)
    (g,) = torch.autograd.grad(emb(x).sum(), x)
    assert torch.isfinite(g).all()
    assert (g.abs() <= 1 + 2 * (2.0 ** n - 1) + 1e-3).all()
