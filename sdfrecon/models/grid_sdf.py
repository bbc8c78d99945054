"""A hybrid SDF: dense multi-resolution feature grids + a small MLP (``model/sdf=grid``).

Dense grids, not hashed ones: on a CPU, a trilinear lookup in a dense grid through
``torch.nn.functional.grid_sample`` is a few times faster per point, forward and backward, than
the reference MLP's 128-wide layers, and a grid learns detail in far fewer steps than an MLP
must spend to represent it (Plenoxels, DVGO, Instant-NGP). Layout, for points x in the
network's box [-1, 1]³::

    f(x)  = concat over levels l of trilinear(G_l, x)       (G_l: C channels on R_l³ vertices)
    h     = MLP([f(x), x])                                   (ReLU hidden layers)
    d(x)  = ‖x‖ − r₀ + h₀(x)       features(x) = h₁:(x)

The MLP's last layer starts at zero, so the network starts as the exact SDF of a sphere of radius
``init_radius`` (VolSDF's geometric initialisation, for a grid) whatever the grids hold; the grids
start at small random values. A fit may give the network a **prior** instead of the sphere
(:meth:`EncodedSDF.set_prior`): a fixed grid of signed distances (the masks' visual hull,
:mod:`sdfrecon.data.visual_hull`) read trilinearly, ``d(x) = prior(x) + h₀(x)``; it is a buffer,
so a checkpoint carries it.

Coarse to fine (``level_steps``): level l joins at training step ``level_steps[l]``; before, its
features are zero and its grid is neither read nor given a gradient. The finest grid costs more
than the rest of a step together on a CPU (a 128³×4 grid is 32 MiB: every lookup a cache miss,
and a dense gradient to zero, accumulate and step with Adam), while early in training the
coarse levels learn as fast per step without it (make bench-volsdf); the fitter tells the
network its step (:meth:`set_step`), and the step is a buffer, so a checkpoint restores it.

Everything is differentiable twice (eikonal losses), and points outside the box read the grids'
border values (``padding_mode="border"``).
"""
from __future__ import annotations

from typing import Any, Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from sdfrecon.config.settings_base import as_settings
from sdfrecon.models.settings import GridSdfSettings


def _seq(values: Any) -> Any:
    """A list or tuple as a tuple (what the settings hold); anything else as given, for its check."""
    return tuple(values) if isinstance(values, (list, tuple)) else values


class EncodedSDF(nn.Module):
    """The part the grid SDFs share: a feature encoding (subclasses define :meth:`encode`), a
    ReLU MLP on [features, x] and the sphere term. ``d(x) = ‖x‖ − r₀ + h₀(x)``, features ``h₁:(x)``;
    the head starts at zero for the distance, so the network starts as the sphere's SDF."""

    def _build_mlp(self, d_enc: int, hidden: int, n_layers: int, init_radius: float, n_features: int) -> None:
        self.init_radius = float(init_radius)
        self.n_features = int(n_features)
        # the start shape's signed distance (1, 1, R, R, R) over [-1, 1]³, or empty: the sphere
        self.register_buffer("prior", torch.zeros(0))
        d_in = d_enc + 3
        self.layers = nn.ModuleList([nn.Linear(d_in if i == 0 else hidden, hidden) for i in range(n_layers)])
        self.head = nn.Linear(hidden, 1 + self.n_features)
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)
        with torch.no_grad():  # features start as small random functions, not zero (they feed the colour net)
            nn.init.normal_(self.head.weight[1:], 0.0, 1.0 / hidden ** 0.5)

    def encode(self, x: Tensor) -> Tensor:  # pragma: no cover - every subclass overrides it
        raise NotImplementedError

    def set_prior(self, distance: Tensor | None) -> None:
        """Start from ``distance`` (R, R, R): signed distances (network units, negative inside) at
        the vertices of [−1, 1]³ indexed along (x, y, z), in place of the sphere; None: the sphere."""
        if distance is None:
            self.prior = self.prior.new_zeros(0)
            return
        d = torch.as_tensor(distance, dtype=torch.float32)
        if d.dim() != 3 or len(set(d.shape)) != 1 or d.shape[0] < 2 or not torch.isfinite(d).all():
            raise ValueError(f"a prior is a finite (R, R, R) grid, got shape {tuple(d.shape)}")
        # grid_sample reads a (1, C, D, H, W) volume at (x, y, z) → (W, H, D): store it as [z, y, x]
        self.prior = d.permute(2, 1, 0).contiguous().reshape(1, 1, *d.shape).to(self.prior.device)

    @property
    def has_prior(self) -> bool:
        return self.prior.numel() > 0

    def base_distance(self, x: Tensor) -> Tensor:
        """The start shape's signed distance (N,) at network points (N, 3): the prior (beyond the
        box, its border value plus the distance to the box) or the sphere ``‖x‖ − r₀``."""
        if not self.has_prior:
            # sqrt(|x|² + ε): the norm's gradient is undefined at the origin
            return torch.sqrt((x * x).sum(-1) + 1e-12) - self.init_radius
        xc = x.clamp(-1.0, 1.0)
        d = F.grid_sample(self.prior, xc.reshape(1, -1, 1, 1, 3), mode="bilinear", padding_mode="border",
                          align_corners=True).reshape(-1)
        beyond = x - xc
        return d + torch.sqrt((beyond * beyond).sum(-1) + 1e-12) - 1e-6

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # the prior's size is the checkpoint's (a network built from its config alone has none);
        # checkpoints from before priors started from the sphere
        key = prefix + "prior"
        if key in state_dict:
            self.prior = self.prior.new_zeros(state_dict[key].shape)
        else:
            state_dict[key] = self.prior.new_zeros(0)
            self.prior = self.prior.new_zeros(0)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def forward_with_features(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Return (signed distances (N,), features (N, n_features)) at normalised points (N, 3)."""
        h = torch.cat([self.encode(x), x], dim=-1)
        for lin in self.layers:
            h = F.relu(lin(h))
        out = self.head(h)
        return self.base_distance(x) + out[:, 0], out[:, 1:]

    def forward(self, x: Tensor) -> Tensor:
        """Return signed distances (N,) at normalised points (N, 3)."""
        return self.forward_with_features(x)[0]

    def sdf_and_gradient(self, x: Tensor, create_graph: bool = True) -> tuple[Tensor, Tensor]:
        """Return (distances (N,), spatial gradients (N, 3)), differentiable in the parameters
        when ``create_graph`` (for the eikonal loss)."""
        with torch.enable_grad():
            x = x if x.requires_grad else x.detach().requires_grad_(True)
            d = self.forward(x)
            (g,) = torch.autograd.grad(d, x, torch.ones_like(d), create_graph=create_graph)
        return d, g


class GridSDF(EncodedSDF):
    """Multi-resolution dense-grid SDF in the network's normalised coordinates ([-1, 1]³)."""

    def __init__(self, resolutions: Sequence[int] = GridSdfSettings.resolutions,
                 channels: int = GridSdfSettings.channels, hidden: int = GridSdfSettings.hidden,
                 n_layers: int = GridSdfSettings.n_layers, init_radius: float = GridSdfSettings.init_radius,
                 init_std: float = GridSdfSettings.init_std, n_features: int = 0,
                 level_steps: Sequence[int] | None = None):
        """``level_steps`` None: every level from step 0 (the YAML's default schedule is
        :class:`GridSdfSettings`', which :meth:`from_config` applies)."""
        super().__init__()
        checked = GridSdfSettings(resolutions=_seq(resolutions), channels=channels, hidden=hidden, n_layers=n_layers,
                                  init_radius=init_radius, init_std=init_std, level_steps=_seq(level_steps))
        res, steps = list(checked.resolutions), list(checked.level_steps)  # type: ignore[arg-type]
        self.level_steps = steps
        # the training step the network is at (set by the fitter; a fresh network uses every level
        # whose step is 0); a buffer, so checkpoints carry it
        self.register_buffer("step", torch.tensor(0, dtype=torch.long))
        self._step = 0  # the same as a Python int: no device sync per lookup
        self.resolutions = res
        self.grids = nn.ParameterList(
            [nn.Parameter(torch.randn(1, channels, r, r, r) * float(init_std)) for r in res])
        self._build_mlp(channels * len(res), hidden, n_layers, init_radius, n_features)

    @classmethod
    def from_config(cls, cfg: Any, n_features: int = 0) -> "GridSDF":
        """Build from a ``model.sdf`` node (``name: grid``; a dict, DictConfig or
        :class:`GridSdfSettings`; unknown keys are an error) with a feature head of ``n_features``."""
        s = as_settings(GridSdfSettings, cfg)
        return cls(s.resolutions, s.channels, s.hidden, s.n_layers, s.init_radius, s.init_std, n_features,
                   s.level_steps)

    def set_step(self, step: int) -> None:
        """Tell the network the training step it is at (which levels it uses)."""
        self._step = int(step)
        self.step.fill_(self._step)

    def active_levels(self) -> list[bool]:
        """Which levels the network reads at its current step."""
        return [self._step >= k for k in self.level_steps]

    def cell_size(self) -> float:
        """The vertex spacing of the finest level in use (network units: the box is [−1, 1]³),
        the finite-difference step of numerical gradients (it shrinks as levels join)."""
        return 2.0 / (max(r for r, on in zip(self.resolutions, self.active_levels()) if on) - 1)

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # checkpoints from before coarse-to-fine had no step: their networks used every level
        state_dict.setdefault(prefix + "step", torch.tensor(max(self.level_steps), dtype=torch.long))
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)
        self._step = int(self.step)

    def grid_parameters(self) -> list[nn.Parameter]:
        """The grids (they usually want a larger learning rate than the MLP)."""
        return list(self.grids)

    def encode(self, x: Tensor) -> Tensor:
        """Return the concatenated trilinear grid features (N, channels·levels) at points (N, 3)
        (zeros for the levels not yet in use)."""
        # grid_sample indexes (x, y, z) → (W, H, D) of a (1, C, D, H, W) volume
        g = x.reshape(1, -1, 1, 1, 3)
        feats = [F.grid_sample(grid, g, mode="bilinear", padding_mode="border", align_corners=True)
                 .reshape(grid.shape[1], -1) if on else x.new_zeros(grid.shape[1], x.shape[0])
                 for grid, on in zip(self.grids, self.active_levels())]
        return torch.cat(feats, dim=0).t()
