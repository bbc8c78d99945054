"""Environments at infinity behind a dataset's object (``dataset.environment``): :func:`sky`, a
textured background the same from every camera position, composited behind the views through
their coverage masks (:func:`with_environment`).
"""
from __future__ import annotations

from typing import Callable

import torch
from torch import Tensor

from sdfrecon.config.errors import ConfigError
from sdfrecon.data.multiview import MultiViewDataset


def sky(d: Tensor) -> Tensor:
    """A textured environment at infinity: smooth colour bands of the unit direction ``d`` (…, 3)
    → RGB (…, 3) in [0.15, 0.85], the same from every camera position (multi-view consistent)."""
    x, y, z = d.unbind(-1)
    return 0.5 + 0.35 * torch.stack([torch.sin(3.0 * x + 1.0) * torch.cos(2.0 * y),
                                     torch.sin(4.0 * y + 2.0 * z),
                                     torch.cos(5.0 * z - x)], -1)


ENVIRONMENTS: dict[str, Callable[[Tensor], Tensor]] = {"sky": sky}


def with_environment(ds: MultiViewDataset, env: Callable[[Tensor], Tensor]) -> MultiViewDataset:
    """``ds`` with its background replaced by ``env`` of each pixel's ray direction, blended
    through the coverage masks (which ``ds`` must have)."""
    if ds.masks is None:
        raise ConfigError("dataset.environment", "needs the views' coverage masks to composite behind the object")
    imgs = []
    for i, cam in enumerate(ds.cameras):
        _, d = cam.rays(dtype=torch.float64)
        bg = env(d).float().reshape(cam.height, cam.width, 3)
        m = ds.masks[i][..., None]
        bgc = torch.as_tensor(ds.background, dtype=torch.float32)
        fg = ds.images[i] - (1 - m) * bgc  # the object's share of each pixel
        imgs.append((fg + (1 - m) * bg).clamp(0, 1))
    out = ds.subset(range(len(ds)))
    out.images = torch.stack(imgs)
    return out
