"""An occupancy grid over the scene's cube: which cells can hold density, so the volume renderer
evaluates the SDF only there and rays that cross no such cell cost nothing.

A cell of side ``h`` whose centre has distance ``d`` can hold a surface only if ``d`` is at most
``L·h·√3/2`` (its half diagonal, ``L`` the SDF's Lipschitz bound: 1 for an exact SDF, a little
more for a network trained with an eikonal loss). The renderers' densities are negligible
further out than a few β (VolSDF's σ ∝ e^(−d/β)) or a few 1/s (NeuS's logistic), so a cell is
kept when

    d(centre) ≤ L·h·√3/2 + band,    band = k·β  or  k/s  (k = ``band_scale``, default 10: e^(−10))

Cells inside the solid (d < 0) are kept: their density is high, but they are reached only after
a surface cell, where the light has mostly stopped. The skipped density is therefore below
``α·e^(−k)`` everywhere, which bounds the change of any pixel (tested against a full render).

Pure PyTorch (no CUDA kernels): the grid is a (G, G, G) bool tensor on the renderer's device; a
query is one floor and one gather per point. In training the grid is rebuilt every
``update_every`` steps from the current SDF (no gradients), after a dilation by ``dilate`` cells
so that the surface may move between updates. The grid owns that schedule, as nerfacc's
estimators do: the trainer calls :meth:`OccupancyGrid.update_every_n_steps` each step, and the
step of the last rebuild is part of the grid's state (an exact resume sees the same grid).
"""
from __future__ import annotations

import math
from typing import Callable, Sequence

import torch
import torch.nn.functional as F
from torch import Tensor

from sdfrecon.config.errors import ConfigError


def density_band(density: object, band_scale: float = 10.0) -> float:
    """Return the distance (the density's own units: world for VolSDF's β and NeuS's 1/s) beyond
    which ``density`` (VolSDF, NeuS, naive NeuS) is negligible: ``band_scale·β`` or ``band_scale/s``."""
    vals = getattr(density, "log_values", lambda: {})()
    if "beta" in vals:
        return float(band_scale) * float(vals["beta"])
    if "s" in vals:
        return float(band_scale) / float(vals["s"])
    raise ConfigError("renderer.occupancy", f"no width known for density {type(density).__name__}")


class OccupancyGrid:
    """A ``resolution³`` boolean grid over the cube ``[center − radius, center + radius]³``
    (world coordinates), all cells occupied until the first :meth:`update`; rebuilt every
    ``update_every`` training steps by :meth:`update_every_n_steps`."""

    def __init__(self, center: Sequence[float] | Tensor, radius: float, resolution: int = 64,
                 lipschitz: float = 1.5, dilate: int = 1, device: torch.device | str = "cpu",
                 never_starve: bool = True, update_every: int = 16):
        if isinstance(resolution, bool) or not isinstance(resolution, int) or not 4 <= resolution <= 512:
            raise ValueError(f"resolution must be an integer in [4, 512], got {resolution!r}")
        if not (isinstance(lipschitz, (int, float)) and lipschitz >= 1.0 and math.isfinite(lipschitz)):
            raise ValueError(f"lipschitz must be a number ≥ 1, got {lipschitz!r}")
        if isinstance(dilate, bool) or not isinstance(dilate, int) or dilate < 0:
            raise ValueError(f"dilate must be an integer ≥ 0, got {dilate!r}")
        if isinstance(update_every, bool) or not isinstance(update_every, int) or update_every < 1:
            raise ValueError(f"update_every must be an integer ≥ 1, got {update_every!r}")
        self.update_every = update_every
        self.last_step = -1  # the training step of the last rebuild (-1: none yet)
        # training rays whose target shows a surface but whose kept cells hold almost no opacity
        # are evaluated everywhere (the renderer reads this): see render/volume_renderer.py
        self.never_starve = bool(never_starve)
        self.device = torch.device(device)
        self.center = torch.as_tensor(center, dtype=torch.float32, device=self.device).reshape(3)
        self.radius = float(radius)
        self.resolution = resolution
        self.lipschitz = float(lipschitz)
        self.dilate = dilate
        self.cell = 2.0 * self.radius / resolution
        self.lo = self.center - self.radius
        self.occupied = torch.ones((resolution,) * 3, dtype=torch.bool, device=self.device)
        self.updates = 0

    def cell_centers(self) -> Tensor:
        """Return the (G³, 3) world coordinates of the cell centres, x slowest (matches ``occupied``)."""
        g = self.resolution
        ax = self.lo[None, :] + (torch.arange(g, device=self.device, dtype=torch.float32)[:, None] + 0.5) * self.cell
        x, y, z = torch.meshgrid(ax[:, 0], ax[:, 1], ax[:, 2], indexing="ij")
        return torch.stack([x, y, z], -1).reshape(-1, 3)

    @torch.no_grad()
    def update(self, sdf_fn: Callable[[Tensor], "Tensor | tuple[Tensor, Tensor]"], band: float,
               chunk: int = 1 << 16) -> float:
        """Rebuild the grid from ``sdf_fn`` (world points (M, 3) → distances (M,) or (distances,
        features)) with density width ``band`` (see :func:`density_band`); return the occupied
        fraction."""
        pts = self.cell_centers()
        d = torch.empty(pts.shape[0], device=self.device)
        for i in range(0, pts.shape[0], chunk):
            out = sdf_fn(pts[i:i + chunk])
            d[i:i + chunk] = (out[0] if isinstance(out, tuple) else out).reshape(-1).to(d)
        limit = self.lipschitz * self.cell * math.sqrt(3.0) / 2.0 + float(band)
        occ = ~(d > limit)  # a NaN distance keeps its cell: never skip what cannot be judged
        occ = occ.reshape((self.resolution,) * 3)
        if self.dilate:
            k = 2 * self.dilate + 1
            occ = F.max_pool3d(occ[None, None].float(), k, stride=1, padding=self.dilate)[0, 0] > 0
        self.occupied = occ
        self.updates += 1
        return self.fraction()

    def update_every_n_steps(self, step: int, sdf_fn: Callable[[Tensor], "Tensor | tuple[Tensor, Tensor]"],
                             band: float, force: bool = False) -> bool:
        """At training step ``step``: rebuild the grid (:meth:`update`) if it never was, if
        ``update_every`` steps have passed since the last rebuild, or if ``force``; return
        whether it did."""
        if not (force or self.last_step < 0 or step - self.last_step >= self.update_every):
            return False
        self.update(sdf_fn, band)
        self.last_step = int(step)
        return True

    def fraction(self) -> float:
        """The occupied share of the cells."""
        return float(self.occupied.float().mean())

    def query(self, points: Tensor) -> Tensor:
        """Return (M,) bool: whether each world point (M, 3) lies in an occupied cell (points
        outside the cube are not)."""
        idx = torch.floor((points.to(self.lo) - self.lo) / self.cell).long()
        inside = ((idx >= 0) & (idx < self.resolution)).all(-1)
        idx = idx.clamp(0, self.resolution - 1)
        g = self.resolution
        flat = (idx[:, 0] * g + idx[:, 1]) * g + idx[:, 2]
        return self.occupied.reshape(-1)[flat] & inside

    def __call__(self, points: Tensor) -> Tensor:
        return self.query(points)

    def state_dict(self) -> dict:
        return {"occupied": self.occupied.cpu(), "updates": self.updates, "last_step": self.last_step}

    def load_state_dict(self, state: dict) -> None:
        self.occupied = state["occupied"].to(self.device)
        self.updates = int(state.get("updates", 0))
        self.last_step = int(state.get("last_step", self.last_step))
