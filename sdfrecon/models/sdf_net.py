"""The SDF network: coordinates → signed distance (and optional features for a colour net).

Two configurations (``conf/model/sdf``):

* ``assignment`` — the reference writeup's: embedding 3 → 39, Linear 39 → 128 + ReLU, four
  Linear 128 → 128 + ReLU, Linear 128 → 1 (a linear head, so distances can be negative).
* ``geometric`` — softplus(β = 100) activations, geometric initialisation (the network starts
  as the SDF of a sphere of radius ``init_radius``; Atzmon & Lipman, SAL), optional skip
  connection re-injecting the embedding, and embedding weights initialised at zero so high
  frequencies enter only as training needs them.

Either may add a fine grid of offsets (``residual_resolution``, :mod:`sdfrecon.models.residual_grid`):
``d(x) = MLP(x) + trilinear(G, x)``, G zero at the start, so the start is the MLP's.
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import torch
from torch import Tensor, nn

from sdfrecon.models.embedding import HarmonicEmbedding
from sdfrecon.models.residual_grid import ResidualGrid
from sdfrecon.models.settings import MlpSdfSettings


class SDFNet(nn.Module):
    """MLP SDF in the network's normalised coordinates ([-1, 1]³)."""

    def __init__(self, n_frequencies: int = MlpSdfSettings.n_frequencies, hidden: int = MlpSdfSettings.hidden,
                 n_layers: int = MlpSdfSettings.n_layers, activation: str = MlpSdfSettings.activation,
                 softplus_beta: float = MlpSdfSettings.softplus_beta, init: str = MlpSdfSettings.init,
                 init_radius: float = MlpSdfSettings.init_radius, skips: Sequence[int] = MlpSdfSettings.skips,
                 n_features: int = 0, residual_resolution: int = MlpSdfSettings.residual_resolution):
        super().__init__()
        cfg = MlpSdfSettings(n_frequencies=n_frequencies, hidden=hidden, n_layers=n_layers, activation=activation,
                             softplus_beta=softplus_beta, init=init, init_radius=init_radius,
                             skips=tuple(skips) if isinstance(skips, (list, tuple)) else skips,
                             residual_resolution=residual_resolution)
        n_frequencies, hidden, n_layers, skips = cfg.n_frequencies, cfg.hidden, cfg.n_layers, cfg.skips
        self.embedding = HarmonicEmbedding(n_frequencies, key="model.sdf.n_frequencies")
        self.skips = skips
        self.n_features = int(n_features)
        d_in = self.embedding.out_dim
        layers = []
        for i in range(int(n_layers)):
            fan_in = d_in if i == 0 else hidden + (d_in if i in skips else 0)
            layers.append(nn.Linear(fan_in, hidden))
        self.layers = nn.ModuleList(layers)
        self.head = nn.Linear(hidden, 1 + self.n_features)
        self.act: nn.Module = nn.ReLU() if cfg.activation == "relu" else nn.Softplus(beta=cfg.softplus_beta)
        if cfg.init == "geometric":
            self._geometric_init(cfg.init_radius)
        # local capacity the MLP lacks (a thin part under a large face); None: the MLP alone
        self.residual = ResidualGrid(cfg.residual_resolution) if cfg.residual_resolution else None

    @classmethod
    def from_config(cls, cfg: Any, n_features: int = 0) -> "SDFNet":
        """Build from a ``model.sdf`` node (a dict, DictConfig or :class:`MlpSdfSettings`; unknown
        keys are an error) with a feature head of ``n_features``."""
        s = cfg if isinstance(cfg, MlpSdfSettings) else MlpSdfSettings.from_config(cfg)
        return cls(s.n_frequencies, s.hidden, s.n_layers, s.activation, s.softplus_beta, s.init, s.init_radius,
                   s.skips, n_features=n_features, residual_resolution=s.residual_resolution)

    @torch.no_grad()
    def _geometric_init(self, radius: float) -> None:
        d_in = self.embedding.out_dim
        for i, lin in enumerate(self.layers):
            out = lin.out_features
            nn.init.normal_(lin.weight, 0.0, math.sqrt(2.0) / math.sqrt(out))
            nn.init.zeros_(lin.bias)
            if i == 0 and d_in > 3:
                lin.weight[:, 3:] = 0.0  # harmonics start silent: the init is the sphere's SDF
            if i in self.skips and d_in > 3:
                lin.weight[:, -(d_in - 3):] = 0.0  # the re-injected harmonics start silent too
        nn.init.normal_(self.head.weight, math.sqrt(math.pi) / math.sqrt(self.head.in_features), 1e-4)
        nn.init.constant_(self.head.bias, -radius)
        if self.n_features:
            nn.init.normal_(self.head.weight[1:], 0.0, 1.0 / math.sqrt(self.head.in_features))
            nn.init.zeros_(self.head.bias[1:])

    def forward_with_features(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Return (signed distances (N,), features (N, n_features)) at normalised points (N, 3)."""
        e = self.embedding(x)
        h = e
        for i, lin in enumerate(self.layers):
            if i in self.skips:
                h = torch.cat([h, e], dim=-1) / math.sqrt(2.0)
            h = self.act(lin(h))
        out = self.head(h)
        d = out[..., 0] if self.residual is None else out[..., 0] + self.residual(x.reshape(-1, 3)).reshape(x.shape[:-1])
        return d, out[..., 1:]

    def forward(self, x: Tensor) -> Tensor:
        """Return signed distances (N,) at normalised points (N, 3)."""
        return self.forward_with_features(x)[0]

    def sdf_and_gradient(self, x: Tensor, create_graph: bool = True) -> tuple[Tensor, Tensor]:
        """Return (distances (N,), spatial gradients (N, 3)) at points (N, 3), differentiable in the
        parameters when ``create_graph`` (for the eikonal loss)."""
        with torch.enable_grad():
            x = x if x.requires_grad else x.detach().requires_grad_(True)
            d = self.forward(x)
            (g,) = torch.autograd.grad(d, x, torch.ones_like(d), create_graph=create_graph)
        return d, g
