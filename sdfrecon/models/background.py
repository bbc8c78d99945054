"""What a ray sees when it leaves the bounding sphere: a constant colour, or a colour learned as a
function of the ray's direction (``model.background.kind``).

Masked datasets (the Blender scenes, VTK and tracer renders, masked DTU) composite onto a known
constant, so the field alone must explain every pixel. A capture without masks (COLMAP,
nerfstudio, raw DTU) shows a room or a landscape behind the object; with a constant background the
field would grow geometry at the sphere's edge to paint it. :class:`DirectionalBackground`
treats everything beyond the sphere as infinitely far (an environment map, as NeRF++'s outer
field does at its limit): RGB = sigmoid(MLP(harmonic(d))) of the unit direction ``d`` (world
axes), which is consistent across views by construction and cannot depend on where a camera
stands. ``auto`` (the default) picks it exactly when the dataset has no masks.
"""
from __future__ import annotations

from typing import Any

import torch
from torch import Tensor, nn

from sdfrecon.models.embedding import HarmonicEmbedding
from sdfrecon.models.settings import BackgroundSettings


class DirectionalBackground(nn.Module):
    """``forward(directions (R, 3) unit, world) -> rgb (R, 3) in (0, 1)``: a small MLP of the
    harmonic embedding of the direction (``n_frequencies`` octaves, ``n_layers`` ReLU layers of
    ``hidden``), its output bias set so it starts as ``init_color``."""

    def __init__(self, n_frequencies: int = BackgroundSettings.n_frequencies, hidden: int = BackgroundSettings.hidden,
                 n_layers: int = BackgroundSettings.n_layers,
                 init_color: tuple[float, float, float] = (0.5, 0.5, 0.5)):
        super().__init__()
        BackgroundSettings(n_frequencies=n_frequencies, hidden=hidden, n_layers=n_layers)  # checks, naming keys
        self.embed = HarmonicEmbedding(n_frequencies, 3, key="model.background.n_frequencies")
        dims = [self.embed.out_dim] + [hidden] * n_layers
        self.layers = nn.ModuleList([nn.Linear(a, b) for a, b in zip(dims[:-1], dims[1:])])
        self.head = nn.Linear(dims[-1], 3)
        with torch.no_grad():
            c = torch.as_tensor(init_color, dtype=torch.float32).clamp(0.02, 0.98)
            self.head.weight.mul_(0.1)
            self.head.bias.copy_(torch.log(c / (1 - c)))

    @classmethod
    def from_config(cls, cfg: Any, init_color: Any = (0.5, 0.5, 0.5)) -> "DirectionalBackground":
        """Build from ``model.background`` (a dict, DictConfig or :class:`BackgroundSettings`:
        ``n_frequencies``, ``hidden``, ``n_layers``), starting as ``init_color``."""
        s = BackgroundSettings.from_config(cfg)
        return cls(s.n_frequencies, s.hidden, s.n_layers, tuple(float(c) for c in init_color))

    def forward(self, directions: Tensor) -> Tensor:
        h = self.embed(directions)
        for layer in self.layers:
            h = torch.relu(layer(h))
        return torch.sigmoid(self.head(h))


def background_kind(cfg: Any, has_masks: bool) -> str:
    """The background a dataset gets from ``model.background`` (null: the defaults):
    :meth:`BackgroundSettings.kind_for`."""
    return BackgroundSettings.from_config(cfg).kind_for(has_masks)
