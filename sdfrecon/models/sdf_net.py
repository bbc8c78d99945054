"""The SDF network: coordinates → signed distance (and optional features for a colour net).

Two configurations (``conf/model/sdf``):

* ``assignment`` — the reference writeup's: embedding 3 → 39, Linear 39 → 128 + ReLU, four
  Linear 128 → 128 + ReLU, Linear 128 → 1 (a linear head, so distances can be negative).
* ``geometric`` — softplus(β = 100) activations, geometric initialisation (the network starts
  as the SDF of a sphere of radius ``init_radius``; Atzmon & Lipman, SAL), optional skip
  connection re-injecting the embedding, and embedding weights initialised at zero so high
  frequencies enter only as training needs them.
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import torch
from torch import Tensor, nn

from sdfrecon.errors import ConfigError
from sdfrecon.models.embedding import HarmonicEmbedding

ACTIVATIONS = ("relu", "softplus")


class SDFNet(nn.Module):
    """MLP SDF in the network's normalised coordinates ([-1, 1]³)."""

    def __init__(self, n_frequencies: int = 6, hidden: int = 128, n_layers: int = 5,
                 activation: str = "relu", softplus_beta: float = 100.0, init: str = "default",
                 init_radius: float = 0.5, skips: Sequence[int] = (), n_features: int = 0):
        super().__init__()
        if activation not in ACTIVATIONS:
            raise ConfigError("model.sdf.activation", f"expected one of {ACTIVATIONS}, got {activation!r}")
        if init not in ("default", "geometric"):
            raise ConfigError("model.sdf.init", f"expected default or geometric, got {init!r}")
        if int(n_layers) < 1 or int(hidden) < 1:
            raise ConfigError("model.sdf", f"n_layers and hidden must be positive, got {n_layers}, {hidden}")
        skips = tuple(int(s) for s in skips)
        for s in skips:
            if not 0 < s < n_layers:
                raise ConfigError("model.sdf.skips", f"skip layer {s} must lie in 1..{n_layers - 1}")
        self.embedding = HarmonicEmbedding(int(n_frequencies))
        self.skips = skips
        self.n_features = int(n_features)
        d_in = self.embedding.out_dim
        layers = []
        for i in range(int(n_layers)):
            fan_in = d_in if i == 0 else hidden + (d_in if i in skips else 0)
            layers.append(nn.Linear(fan_in, hidden))
        self.layers = nn.ModuleList(layers)
        self.head = nn.Linear(hidden, 1 + self.n_features)
        self.act: nn.Module = nn.ReLU() if activation == "relu" else nn.Softplus(beta=softplus_beta)
        if init == "geometric":
            self._geometric_init(init_radius)

    @classmethod
    def from_config(cls, cfg: Any, n_features: int = 0) -> "SDFNet":
        """Build from a ``model.sdf`` config mapping (unknown keys are an error)."""
        keys = {"n_frequencies", "hidden", "n_layers", "activation", "softplus_beta", "init",
                "init_radius", "skips"}
        unknown = set(cfg) - keys - {"name"}
        if unknown:
            raise ConfigError("model.sdf", f"unknown option(s) {sorted(unknown)}; expected {sorted(keys)}")
        kw = {k: cfg[k] for k in keys if k in cfg}
        if "skips" in kw:
            kw["skips"] = list(kw["skips"] or [])
        return cls(n_features=n_features, **kw)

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
        return out[..., 0], out[..., 1:]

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
