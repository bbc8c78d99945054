"""The colour network: a point (and optionally SDF features, the normal, the view direction) → RGB.

Default architecture (the reference writeup's): harmonic embedding 3 → 39, Linear 39 → 128 + ReLU,
four Linear 128 → 128 + ReLU, Linear 128 → 3 + Sigmoid. Optional inputs are concatenated to the
embedding before the first layer, in this order: the triplane's features (3·``plane_channels``,
below), SDF features (``n_features``, from
``SDFNet.forward_with_features``), the unit normal (3, ``use_normals``) and the embedded unit view
direction (``use_view_dirs``, ``view_frequencies`` harmonics; IDR/VolSDF's rendering network).

With ``view_encoding: sh`` the view direction is not an input of the MLP: the head writes, per
point, a base colour logit and the coefficients of a degree-``sh_degree`` real spherical-harmonic
expansion (:mod:`sdfrecon.models.spherical_harmonics`, degrees 1 … L), and the colour is
``sigmoid(base + Σ c_lm·Y_lm(d))``. The view dependence at a point is then a smooth, low-order
function of the direction (Plenoxels, 3D Gaussian splatting): enough for highlights, too little to
paint onto a wrong surface what the true one would show from each side (the parallax of a fin
behind a filled web), so the images keep pressing on the geometry. The coefficients' rows of the
head start at zero: a fit starts view-independent and grows the view dependence the images need.

With ``view_init: zero`` the first layer's weights on the embedded direction start at zero (as the
sh head's coefficient rows do): the colour starts view-independent whatever ``view_weight`` is, and
the direction's weights then grow by the gradient alone (scaled by ``view_weight``). With PyTorch's
random start, the weights on the direction get no gradient while ``view_weight`` is 0, so a ramp
lets their random start in as it rises.

``view_weight`` (a buffer, saved with the weights; 1 unless a fit's ``task.train.view_ramp`` holds
it lower) scales the view dependence: the embedded direction (harmonic) or the expansion (sh). At 0
the colour is a function of the point alone, so early in a fit every view must agree on a surface
point's colour, and the images carve what a view-dependent colour could paint over.

Optionally (``plane_resolution`` > 0) the point also reads a **triplane**: three axis-aligned
feature planes P_xy, P_xz, P_yz of C channels on R² vertices over the box's [-1, 1]², read
bilinearly at the point's projections and concatenated (3C inputs). They give
the colour the detail of a fine grid for a fraction of its cost (EG3D, TensoRF): on a CPU a 512²
triplane lookup and its backward cost about a seventh of a 128³ grid's (its gradient is 3·R²·C
floats to zero, not R³·C), and they leave the SDF's geometry to the SDF's own grids. They learn at
the grids' rate (:meth:`grid_parameters`); points outside the box read the planes' borders.

Points are in whatever coordinates the SDF network works in (its normalised box); normals and view
directions are unit vectors in the same frame.
"""
from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from sdfrecon.config.settings_base import as_settings
from sdfrecon.models.embedding import HarmonicEmbedding
from sdfrecon.models.spherical_harmonics import sh_basis, sh_count
from sdfrecon.models.settings import ColorSettings


class ColorNet(nn.Module):
    """MLP radiance field: ``forward(points, normals=None, view_dirs=None, features=None)`` →
    RGB in (0, 1), shape (N, 3)."""

    def __init__(self, n_frequencies: int = ColorSettings.n_frequencies, hidden: int = ColorSettings.hidden,
                 n_layers: int = ColorSettings.n_layers, n_features: int = ColorSettings.n_features,
                 use_normals: bool = ColorSettings.use_normals, use_view_dirs: bool = ColorSettings.use_view_dirs,
                 view_frequencies: int = ColorSettings.view_frequencies,
                 plane_resolution: int = ColorSettings.plane_resolution,
                 plane_channels: int = ColorSettings.plane_channels,
                 plane_init_std: float = ColorSettings.plane_init_std,
                 view_encoding: str = ColorSettings.view_encoding, sh_degree: int = ColorSettings.sh_degree,
                 view_init: str = ColorSettings.view_init):
        super().__init__()
        ColorSettings(n_frequencies=n_frequencies, hidden=hidden, n_layers=n_layers, n_features=n_features,
                      use_normals=use_normals, use_view_dirs=use_view_dirs, view_frequencies=view_frequencies,
                      plane_resolution=plane_resolution, plane_channels=plane_channels,
                      plane_init_std=plane_init_std, view_encoding=view_encoding,
                      sh_degree=sh_degree, view_init=view_init)  # checks every value, naming its key
        self.n_features = n_features
        self.use_normals = use_normals
        self.use_view_dirs = use_view_dirs
        self.embedding = HarmonicEmbedding(n_frequencies, key="model.color.n_frequencies")
        self.view_embedding = HarmonicEmbedding(view_frequencies, key="model.color.view_frequencies") \
            if use_view_dirs and view_encoding == "harmonic" else None
        # degree-L spherical-harmonic view dependence: the head's (L+1)² − 1 coefficients per channel
        self.sh_degree = sh_degree if use_view_dirs and view_encoding == "sh" else 0
        if use_view_dirs:
            self.register_buffer("view_weight", torch.ones(()))
        # the triplane (3, C, R, R): planes xy, xz, yz, each indexed [channel, second axis, first axis]
        self.planes = nn.Parameter(torch.randn(3, plane_channels, plane_resolution, plane_resolution)
                                   * float(plane_init_std)) if plane_resolution else None
        n_plane = 3 * plane_channels if plane_resolution else 0
        d_in = self.embedding.out_dim + n_plane + self.n_features + (3 if use_normals else 0) + \
            (self.view_embedding.out_dim if self.view_embedding is not None else 0)
        self.in_dim = d_in
        self.layers = nn.ModuleList([nn.Linear(d_in if i == 0 else hidden, hidden) for i in range(n_layers)])
        self.n_sh = sh_count(self.sh_degree) - 1 if self.sh_degree else 0
        if self.view_embedding is not None and view_init == "zero":
            with torch.no_grad():  # the direction's columns: the embedding comes last in the input
                self.layers[0].weight[:, d_in - self.view_embedding.out_dim:].zero_()
        self.head = nn.Linear(hidden, 3 * (1 + self.n_sh))
        if self.n_sh:
            with torch.no_grad():  # the view dependence starts at zero
                self.head.weight[3:].zero_()
                self.head.bias[3:].zero_()
        self.act = nn.ReLU()

    @classmethod
    def features_of(cls, cfg: Any) -> int:
        """The SDF features a net built from the ``model.color`` node ``cfg`` takes (its
        ``n_features``; absent: :class:`ColorSettings`' default)."""
        return as_settings(ColorSettings, cfg).n_features

    @classmethod
    def from_config(cls, cfg: Any, n_features: int | None = None) -> "ColorNet":
        """Build from a ``model.color`` node (a dict, DictConfig or :class:`ColorSettings`; unknown
        keys are an error). ``n_features``, when given, overrides the node's (it must match the
        SDF network's feature head)."""
        s = as_settings(ColorSettings, cfg)
        return cls(s.n_frequencies, s.hidden, s.n_layers, s.n_features if n_features is None else n_features,
                   s.use_normals, s.use_view_dirs, s.view_frequencies, s.plane_resolution, s.plane_channels,
                   s.plane_init_std, s.view_encoding, s.sh_degree, s.view_init)

    def _load_from_state_dict(self, state_dict: dict, prefix: str, *args: Any, **kwargs: Any) -> None:
        # weights saved before the view weight existed had the full view dependence
        if self.use_view_dirs:
            state_dict.setdefault(prefix + "view_weight", torch.ones(()))
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def set_view_weight(self, weight: float) -> None:
        """Scale the view dependence by ``weight`` in [0, 1] (no view directions: nothing to do)."""
        if self.use_view_dirs:
            self.view_weight.fill_(float(weight))

    def grid_parameters(self) -> list[nn.Parameter]:
        """The triplane, if any (it learns at the grids' rate: :func:`sdfrecon.models.sdf.param_groups`)."""
        return [] if self.planes is None else [self.planes]

    def plane_features(self, points: Tensor) -> Tensor:
        """The triplane's features (N, 3C) at points (N, 3) of the box: planes xy, xz, yz in turn,
        C channels each, read bilinearly (beyond [-1, 1]: the border)."""
        uv = torch.stack([points[:, [0, 1]], points[:, [0, 2]], points[:, [1, 2]]])  # (3, N, 2)
        f = F.grid_sample(self.planes, uv.unsqueeze(2), mode="bilinear", padding_mode="border",
                          align_corners=True)  # (3, C, N, 1)
        return f.squeeze(-1).permute(2, 0, 1).reshape(points.shape[0], -1)

    def forward(self, points: Tensor, normals: Tensor | None = None, view_dirs: Tensor | None = None,
                features: Tensor | None = None) -> Tensor:
        """Return RGB (N, 3) in (0, 1) at points (N, 3); the optional inputs the network was built
        with are required (N, 3 / N, 3 / N, n_features), the others are ignored."""
        parts = [self.embedding(points)]
        if self.planes is not None:
            parts.append(self.plane_features(points))
        if self.n_features:
            if features is None or features.shape[-1] != self.n_features:
                got = None if features is None else tuple(features.shape)
                raise ValueError(f"ColorNet expects SDF features (N, {self.n_features}), got {got}")
            parts.append(features)
        if self.use_normals:
            if normals is None:
                raise ValueError("ColorNet was built with use_normals but got no normals")
            parts.append(normals)
        if self.use_view_dirs and view_dirs is None:
            raise ValueError("ColorNet was built with use_view_dirs but got no view directions")
        if self.view_embedding is not None:
            parts.append(self.view_embedding(view_dirs) * self.view_weight)
        h = torch.cat(parts, dim=-1) if len(parts) > 1 else parts[0]
        for lin in self.layers:
            h = self.act(lin(h))
        out = self.head(h)
        if not self.n_sh:
            return torch.sigmoid(out)
        coef = out[:, 3:].reshape(-1, 3, self.n_sh)  # (N, 3, K): per channel, degrees 1 … L
        y = sh_basis(view_dirs, self.sh_degree, key="model.color.sh_degree")[:, 1:]  # (N, K)
        return torch.sigmoid(out[:, :3] + (coef * y[:, None, :]).sum(-1) * self.view_weight)
