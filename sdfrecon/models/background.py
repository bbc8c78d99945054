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

from sdfrecon.errors import ConfigError
from sdfrecon.models.embedding import HarmonicEmbedding

KINDS = ("auto", "constant", "directional")


class DirectionalBackground(nn.Module):
    """``forward(directions (R, 3) unit, world) -> rgb (R, 3) in (0, 1)``: a small MLP of the
    harmonic embedding of the direction (``n_frequencies`` octaves, ``n_layers`` ReLU layers of
    ``hidden``), its output bias set so it starts as ``init_color``."""

    def __init__(self, n_frequencies: int = 4, hidden: int = 32, n_layers: int = 2,
                 init_color: tuple[float, float, float] = (0.5, 0.5, 0.5)):
        super().__init__()
        self.embed = HarmonicEmbedding(n_frequencies, 3)
        dims = [self.embed.out_dim] + [hidden] * n_layers
        self.layers = nn.ModuleList([nn.Linear(a, b) for a, b in zip(dims[:-1], dims[1:])])
        self.head = nn.Linear(dims[-1], 3)
        with torch.no_grad():
            c = torch.as_tensor(init_color, dtype=torch.float32).clamp(0.02, 0.98)
            self.head.weight.mul_(0.1)
            self.head.bias.copy_(torch.log(c / (1 - c)))

    @classmethod
    def from_config(cls, cfg: Any, init_color: Any = (0.5, 0.5, 0.5)) -> "DirectionalBackground":
        """Build from ``model.background`` (``n_frequencies``, ``hidden``, ``n_layers``)."""
        vals = {}
        for k, default, lo in (("n_frequencies", 4, 0), ("hidden", 32, 1), ("n_layers", 2, 0)):
            v = cfg.get(k, default)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ConfigError(f"model.background.{k}", f"must be an integer ≥ {lo}, got {v!r}")
            vals[k] = v
        return cls(vals["n_frequencies"], vals["hidden"], vals["n_layers"], tuple(float(c) for c in init_color))

    def forward(self, directions: Tensor) -> Tensor:
        h = self.embed(directions)
        for layer in self.layers:
            h = torch.relu(layer(h))
        return torch.sigmoid(self.head(h))


def background_kind(cfg: Any, has_masks: bool) -> str:
    """The background a dataset gets: ``model.background.kind``, with ``auto`` → ``directional``
    exactly when the dataset has no masks."""
    kind = (cfg or {}).get("kind", "auto")
    if kind not in KINDS:
        raise ConfigError("model.background.kind", f"expected one of {KINDS}, got {kind!r}")
    if kind == "auto":
        return "constant" if has_masks else "directional"
    return str(kind)
