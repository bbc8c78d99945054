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
start at small random values.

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

from sdfrecon.errors import ConfigError, require_int


class EncodedSDF(nn.Module):
    """The part the grid SDFs share: a feature encoding (subclasses define :meth:`encode`), a
    ReLU MLP on [features, x] and the sphere term. ``d(x) = ‖x‖ − r₀ + h₀(x)``, features ``h₁:(x)``;
    the head starts at zero for the distance, so the network starts as the sphere's SDF."""

    def _build_mlp(self, d_enc: int, hidden: int, n_layers: int, init_radius: float, n_features: int) -> None:
        require_int("model.sdf.hidden", hidden, 1)
        require_int("model.sdf.n_layers", n_layers, 1)
        if not init_radius > 0:
            raise ConfigError("model.sdf.init_radius", f"must be positive, got {init_radius!r}")
        self.init_radius = float(init_radius)
        self.n_features = int(n_features)
        d_in = d_enc + 3
        self.layers = nn.ModuleList([nn.Linear(d_in if i == 0 else hidden, hidden) for i in range(n_layers)])
        self.head = nn.Linear(hidden, 1 + self.n_features)
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)
        with torch.no_grad():  # features start as small random functions, not zero (they feed the colour net)
            nn.init.normal_(self.head.weight[1:], 0.0, 1.0 / hidden ** 0.5)

    def encode(self, x: Tensor) -> Tensor:  # pragma: no cover - every subclass overrides it
        raise NotImplementedError

    def forward_with_features(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Return (signed distances (N,), features (N, n_features)) at normalised points (N, 3)."""
        h = torch.cat([self.encode(x), x], dim=-1)
        for lin in self.layers:
            h = F.relu(lin(h))
        out = self.head(h)
        # sqrt(|x|² + ε): the norm's gradient is undefined at the origin
        r = torch.sqrt((x * x).sum(-1) + 1e-12)
        return r - self.init_radius + out[:, 0], out[:, 1:]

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

    def __init__(self, resolutions: Sequence[int] = (32, 64, 128), channels: int = 4,
                 hidden: int = 64, n_layers: int = 2, init_radius: float = 0.5,
                 init_std: float = 1e-2, n_features: int = 0, level_steps: Sequence[int] | None = None):
        super().__init__()
        res = [int(r) for r in resolutions]
        if not res or any(r < 2 for r in res):
            raise ConfigError("model.sdf.resolutions", f"need one or more resolutions ≥ 2, got {list(resolutions)}")
        steps = [0] * len(res) if level_steps is None else list(level_steps)
        if len(steps) != len(res) or any(isinstance(v, bool) or not isinstance(v, int) or v < 0 for v in steps):
            raise ConfigError("model.sdf.level_steps", f"need one integer ≥ 0 per resolution ({len(res)}), "
                              f"got {list(level_steps or [])}")
        if steps[0] != 0:
            raise ConfigError("model.sdf.level_steps", f"the first level must be used from step 0, got {steps[0]}")
        self.level_steps = steps
        # the training step the network is at (set by the fitter; a fresh network uses every level
        # whose step is 0); a buffer, so checkpoints carry it
        self.register_buffer("step", torch.tensor(0, dtype=torch.long))
        self._step = 0  # the same as a Python int: no device sync per lookup
        require_int("model.sdf.channels", channels, 1)
        self.resolutions = res
        self.grids = nn.ParameterList(
            [nn.Parameter(torch.randn(1, channels, r, r, r) * float(init_std)) for r in res])
        self._build_mlp(channels * len(res), hidden, n_layers, init_radius, n_features)

    @classmethod
    def from_config(cls, cfg: Any, n_features: int = 0) -> "GridSDF":
        """Build from a ``model.sdf`` mapping (``name: grid``; unknown keys are an error)."""
        keys = {"resolutions", "channels", "hidden", "n_layers", "init_radius", "init_std", "level_steps"}
        unknown = set(cfg) - keys - {"name", "lr_factor"}
        if unknown:
            raise ConfigError("model.sdf", f"unknown option(s) {sorted(unknown)}; expected {sorted(keys | {'lr_factor'})}")
        kw = {k: cfg[k] for k in keys if k in cfg}
        for k in ("resolutions", "level_steps"):
            if kw.get(k) is not None:
                kw[k] = list(kw[k])
        return cls(n_features=n_features, **kw)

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
