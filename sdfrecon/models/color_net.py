"""The colour network: a point (and optionally SDF features, the normal, the view direction) → RGB.

Default architecture (the reference writeup's): harmonic embedding 3 → 39, Linear 39 → 128 + ReLU,
four Linear 128 → 128 + ReLU, Linear 128 → 3 + Sigmoid. Optional inputs are concatenated to the
embedding before the first layer, in this order: SDF features (``n_features``, from
``SDFNet.forward_with_features``), the unit normal (3, ``use_normals``) and the embedded unit view
direction (``use_view_dirs``, ``view_frequencies`` harmonics; IDR/VolSDF's rendering network).

Points are in whatever coordinates the SDF network works in (its normalised box); normals and view
directions are unit vectors in the same frame.
"""
from __future__ import annotations

import inspect

from typing import Any

import torch
from torch import Tensor, nn

from sdfrecon.errors import ConfigError, require_int
from sdfrecon.models.embedding import HarmonicEmbedding


class ColorNet(nn.Module):
    """MLP radiance field: ``forward(points, normals=None, view_dirs=None, features=None)`` →
    RGB in (0, 1), shape (N, 3)."""

    def __init__(self, n_frequencies: int = 6, hidden: int = 128, n_layers: int = 5,
                 n_features: int = 0, use_normals: bool = False, use_view_dirs: bool = False,
                 view_frequencies: int = 4):
        super().__init__()
        hidden = require_int("model.color.hidden", hidden, 1)
        n_layers = require_int("model.color.n_layers", n_layers, 1)
        self.n_features = require_int("model.color.n_features", n_features, 0)
        for name, v in (("use_normals", use_normals), ("use_view_dirs", use_view_dirs)):
            if not isinstance(v, bool):
                raise ConfigError(f"model.color.{name}", f"must be true or false, got {v!r}")
        self.use_normals = use_normals
        self.use_view_dirs = use_view_dirs
        self.embedding = HarmonicEmbedding(n_frequencies)
        self.view_embedding = HarmonicEmbedding(view_frequencies) if use_view_dirs else None
        d_in = self.embedding.out_dim + self.n_features + (3 if use_normals else 0) + \
            (self.view_embedding.out_dim if self.view_embedding is not None else 0)
        self.in_dim = d_in
        self.layers = nn.ModuleList([nn.Linear(d_in if i == 0 else hidden, hidden) for i in range(n_layers)])
        self.head = nn.Linear(hidden, 3)
        self.act = nn.ReLU()

    @classmethod
    def features_of(cls, cfg: Any) -> int:
        """The SDF features a net built from the ``model.color`` mapping ``cfg`` takes: its
        ``n_features``, or the constructor's default when absent (the one default there is)."""
        n = cfg["n_features"] if "n_features" in cfg else \
            inspect.signature(cls.__init__).parameters["n_features"].default
        return require_int("model.color.n_features", n, 0)

    @classmethod
    def from_config(cls, cfg: Any, n_features: int | None = None) -> "ColorNet":
        """Build from a ``model.color`` mapping; unknown keys are an error. ``n_features``, when
        given, overrides the config's (it must match the SDF network's feature head)."""
        keys = {"n_frequencies", "hidden", "n_layers", "n_features", "use_normals", "use_view_dirs",
                "view_frequencies"}
        unknown = set(cfg) - keys - {"name"}
        if unknown:
            raise ConfigError("model.color", f"unknown option(s) {sorted(unknown)}; expected {sorted(keys)}")
        kw = {k: cfg[k] for k in keys if k in cfg}
        if n_features is not None:
            kw["n_features"] = n_features
        return cls(**kw)

    def forward(self, points: Tensor, normals: Tensor | None = None, view_dirs: Tensor | None = None,
                features: Tensor | None = None) -> Tensor:
        """Return RGB (N, 3) in (0, 1) at points (N, 3); the optional inputs the network was built
        with are required (N, 3 / N, 3 / N, n_features), the others are ignored."""
        parts = [self.embedding(points)]
        if self.n_features:
            if features is None or features.shape[-1] != self.n_features:
                got = None if features is None else tuple(features.shape)
                raise ValueError(f"ColorNet expects SDF features (N, {self.n_features}), got {got}")
            parts.append(features)
        if self.use_normals:
            if normals is None:
                raise ValueError("ColorNet was built with use_normals but got no normals")
            parts.append(normals)
        if self.view_embedding is not None:
            if view_dirs is None:
                raise ValueError("ColorNet was built with use_view_dirs but got no view directions")
            parts.append(self.view_embedding(view_dirs))
        h = torch.cat(parts, dim=-1) if len(parts) > 1 else parts[0]
        for lin in self.layers:
            h = self.act(lin(h))
        return torch.sigmoid(self.head(h))
