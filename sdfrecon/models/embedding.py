"""Harmonic (Fourier-feature) embedding of coordinates."""
from __future__ import annotations

import torch
from torch import Tensor, nn

from sdfrecon.config.errors import ConfigError


class HarmonicEmbedding(nn.Module):
    """``x ↦ [x, sin(2^k x), cos(2^k x) for k < n]``, sin and cos grouped per frequency.

    Output width ``d·(1 + 2n)`` for ``d``-dimensional input (the reference writeup's 3 → 39 for
    n = 6); ``n = 0`` passes the coordinates through unchanged.
    """

    def __init__(self, n_frequencies: int = 6, in_dim: int = 3, include_input: bool = True,
                 key: str = "n_frequencies"):
        """``key``: the config key ``n_frequencies`` comes from (``model.color.view_frequencies``, …),
        which a bad value's error names."""
        super().__init__()
        if isinstance(n_frequencies, bool) or not isinstance(n_frequencies, int) or n_frequencies < 0:
            raise ConfigError(key, f"must be a non-negative integer, got {n_frequencies!r}")
        if n_frequencies == 0 and not include_input:
            raise ConfigError(key, "with no frequencies the input must be included")
        self.n_frequencies = n_frequencies
        self.in_dim = in_dim
        self.include_input = include_input
        self.register_buffer("freqs", 2.0 ** torch.arange(n_frequencies, dtype=torch.float32), persistent=False)

    @property
    def out_dim(self) -> int:
        """Width of the embedding."""
        return self.in_dim * (2 * self.n_frequencies + int(self.include_input))

    def forward(self, x: Tensor) -> Tensor:
        """Embed ``x`` (…, d) → (…, out_dim); the input comes first when included."""
        parts = [x] if self.include_input else []
        if self.n_frequencies:
            xf = (x[..., None, :] * self.freqs[:, None]).flatten(-2)  # (…, n·d), frequency-major
            parts += [torch.sin(xf), torch.cos(xf)]
        return torch.cat(parts, dim=-1)
