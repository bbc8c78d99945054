"""A hybrid SDF on a multi-resolution hash encoding + a small MLP (``model/sdf=hashgrid``).

Instant-NGP's encoding (Müller et al. 2022) in pure PyTorch, so it runs on a CPU and a GPU
alike. For points x in the network's box [-1, 1]³::

    N_l   = floor(N_min · b^l),  b = (N_max / N_min)^(1 / (L − 1))      (vertices per axis, level l)
    f(x)  = concat over levels l of trilinear(T_l, x)                    (T_l: a table of F features)
    h     = MLP([f(x), x])                                               (ReLU hidden layers)
    d(x)  = ‖x‖ − r₀ + h₀(x)       features(x) = h₁:(x)

A level whose N_l³ vertices fit in its table indexes them directly (no collisions); a finer one
hashes a vertex (i, j, k) to (i·1 ⊕ j·2654435761 ⊕ k·805459861) mod T, the paper's hash, and
lets the gradients sort out the collisions. As in :mod:`sdfrecon.models.grid_sdf` the MLP's last
layer starts at zero, so the network starts as the SDF of a sphere of radius ``init_radius`` (the
MLP, the sphere term and the gradients are :class:`~sdfrecon.models.grid_sdf.EncodedSDF`'s).

Whether it pays on a CPU is what ``make bench-volsdf`` (the ``hashgrid`` setting) measures: a
table lookup is a gather and its backward a scatter-add of 8·L rows per point, where the dense
grids' ``grid_sample`` does 8 reads per level in one fused kernel; see BENCHMARKS.md.
"""
from __future__ import annotations

import math
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from sdfrecon.config.settings_base import as_settings
from sdfrecon.models.grid_sdf import EncodedSDF
from sdfrecon.models.settings import HashGridSdfSettings

# Instant-NGP's hash primes (the first is 1: the x coordinate keeps its cache coherence)
_PRIMES = (1, 2654435761, 805459861)
# the 8 corners of a cell as (dx, dy, dz) offsets, in binary order
_CORNERS = torch.tensor([[(c >> 2) & 1, (c >> 1) & 1, c & 1] for c in range(8)], dtype=torch.long)


class HashGridSDF(EncodedSDF):
    """Multi-resolution hash-grid SDF in the network's normalised coordinates ([-1, 1]³)."""

    def __init__(self, n_levels: int = HashGridSdfSettings.n_levels,
                 n_features_per_level: int = HashGridSdfSettings.n_features_per_level,
                 log2_table_size: int = HashGridSdfSettings.log2_table_size,
                 base_resolution: int = HashGridSdfSettings.base_resolution,
                 max_resolution: int = HashGridSdfSettings.max_resolution, hidden: int = HashGridSdfSettings.hidden,
                 n_layers: int = HashGridSdfSettings.n_layers, init_radius: float = HashGridSdfSettings.init_radius,
                 init_std: float = HashGridSdfSettings.init_std, n_features: int = 0):
        super().__init__()
        HashGridSdfSettings(n_levels=n_levels, n_features_per_level=n_features_per_level,  # checks, naming keys
                            log2_table_size=log2_table_size, base_resolution=base_resolution,
                            max_resolution=max_resolution, hidden=hidden, n_layers=n_layers,
                            init_radius=init_radius, init_std=init_std)
        growth = math.exp((math.log(max_resolution) - math.log(base_resolution)) / max(n_levels - 1, 1))
        self.resolutions = [int(math.floor(base_resolution * growth ** level)) for level in range(n_levels)]
        cap = 2 ** int(log2_table_size)
        # a level is dense (direct indexing) when its vertices fit its table: no collisions there
        self.table_sizes = [min(cap, r ** 3) for r in self.resolutions]
        self.hashed = [r ** 3 > cap for r in self.resolutions]
        self.tables = nn.ParameterList(
            [nn.Parameter((torch.rand(t, n_features_per_level) * 2 - 1) * float(init_std)) for t in self.table_sizes])
        self._build_mlp(n_features_per_level * n_levels, hidden, n_layers, init_radius, n_features)

    @classmethod
    def from_config(cls, cfg: Any, n_features: int = 0) -> "HashGridSDF":
        """Build from a ``model.sdf`` node (``name: hashgrid``; a dict, DictConfig or
        :class:`HashGridSdfSettings`; unknown keys are an error) with a feature head of ``n_features``."""
        s = as_settings(HashGridSdfSettings, cfg)
        return cls(s.n_levels, s.n_features_per_level, s.log2_table_size, s.base_resolution, s.max_resolution,
                   s.hidden, s.n_layers, s.init_radius, s.init_std, n_features)

    def cell_size(self) -> float:
        """The finest level's vertex spacing (network units), the finite-difference step of
        numerical gradients."""
        return 2.0 / (max(self.resolutions) - 1)

    def grid_parameters(self) -> list[nn.Parameter]:
        """The tables (they want a larger learning rate than the MLP, as the dense grids do)."""
        return list(self.tables)

    def encode(self, x: Tensor) -> Tensor:
        """Return the concatenated trilinear features (N, levels·F) at points (N, 3) in [-1, 1]³
        (points outside are clamped to the box, like the dense grids' border padding)."""
        u = ((x.clamp(-1.0, 1.0) + 1.0) * 0.5)  # [0, 1]³
        corners = _CORNERS.to(x.device)
        feats = []
        for res, size, hashed, table in zip(self.resolutions, self.table_sizes, self.hashed, self.tables):
            p = u * (res - 1)  # vertex coordinates; the last cell's upper corner is vertex res−1
            p0 = p.detach().floor().clamp(0, res - 2)
            f = p - p0  # (N, 3) position inside the cell, differentiable in x (eikonal)
            i = p0.long()[:, None, :] + corners[None]  # (N, 8, 3) corner vertices
            if hashed:
                idx = (i[..., 0] * _PRIMES[0]) ^ (i[..., 1] * _PRIMES[1]) ^ (i[..., 2] * _PRIMES[2])
                idx = idx % size
            else:
                idx = (i[..., 0] * res + i[..., 1]) * res + i[..., 2]
            c = corners.to(x.dtype)[None]  # (1, 8, 3): weight f where the offset is 1, 1 − f where 0
            w = (c * f[:, None, :] + (1 - c) * (1 - f[:, None, :])).prod(dim=-1)  # (N, 8)
            vals = F.embedding(idx, table)  # (N, 8, F)
            feats.append((w[..., None] * vals).sum(dim=1))
        return torch.cat(feats, dim=-1)
