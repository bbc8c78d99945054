"""A fine correction on top of the SDF MLP: one dense grid of signed-distance offsets.

``model.sdf.residual_resolution = R > 0`` gives :class:`~sdfrecon.models.sdf_net.SDFNet` this term::

    d(x) = MLP(x) + trilinear(G, x)        G: R³ offsets (network units) on the vertices of [−1, 1]³

Why: the MLP is smooth at every scale at once, so where a thin part meets a large flat face (a
stool's leg under its seat) it cannot bend the zero level as sharply as the data does, and leaves
the part's SDF positive in a band under the face: the leg is cut off (README, *Where a leg meets a
plate*). A grid has local capacity: an offset at one vertex moves the field within one cell of it
and nowhere else. Dense feature grids (``model/sdf=grid``) have it too, but their decoder maps the
random features of cells no sample visits to arbitrary values (specks); this grid starts at zero
and a vertex moves only when a sample near it asks, so where no loss looks the network stays the
MLP's. Trilinear interpolation is continuous and differentiable twice almost everywhere
(``grid_sample``), so the eikonal and normal terms act on the sum.

What task=fit_points adds (README, *The grid of offsets*): only the vertices within
``task.train.residual_support`` cells of a data point move (:meth:`ResidualGrid.set_support`;
elsewhere the field is the MLP's, which closes unseen surface smoothly), and the offsets' mean
squared gradient (:meth:`ResidualGrid.roughness`) is a loss term, ``weights.residual``, so the
offsets follow the data's shape and not its noise.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn


class ResidualGrid(nn.Module):
    """``resolution``³ signed-distance offsets over [−1, 1]³, read trilinearly; zero at the start.

    Points outside the box read the border's offsets (``padding_mode="border"``)."""

    def __init__(self, resolution: int):
        super().__init__()
        if isinstance(resolution, bool) or not isinstance(resolution, int) or resolution < 2:
            raise ValueError(f"a residual grid needs at least 2 vertices per axis, got {resolution!r}")
        self.resolution = int(resolution)
        # (1, 1, D, H, W) = [z, y, x]: grid_sample reads (x, y, z) as (W, H, D)
        self.values = nn.Parameter(torch.zeros(1, 1, resolution, resolution, resolution))
        # 1 at the vertices that may move (set_support), 0 elsewhere: a buffer, so a checkpoint carries it
        self.register_buffer("support", torch.ones(1, 1, resolution, resolution, resolution))
        # False: the grid is off (zero, never read: no cost); a buffer too, mirrored in a Python bool
        # so a lookup needs no device sync
        self.register_buffer("on", torch.tensor(True))
        self._on = True

    @property
    def is_on(self) -> bool:
        """Whether the grid is read (:meth:`switch_off` turns it off)."""
        return self._on

    @torch.no_grad()
    def switch_off(self) -> None:
        """Drop the grid and stop reading it: the network is the MLP's alone (what task=fit_points
        does off a scan, ``task.train.scan.residual``). The offsets and the support become empty,
        so neither a checkpoint nor the optimiser carries them; build the optimiser after this."""
        self.values = nn.Parameter(self.values.new_zeros(0))
        self.support = self.support.new_zeros(0)
        self.on.fill_(False)
        self._on = False

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # a grid switched off was saved empty: become empty before loading it
        values = state_dict.get(prefix + "values")
        if values is not None and values.numel() == 0 and self.values.numel():
            self.values = nn.Parameter(self.values.new_zeros(0))
            self.support = self.support.new_zeros(0)
        state_dict.setdefault(prefix + "on", torch.tensor(values is None or values.numel() > 0))
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)
        self._on = bool(self.on)

    @torch.no_grad()
    def set_support(self, points: Tensor, cells: int) -> None:
        """Let only the vertices within ``cells`` cells (Chebyshev, per axis) of the data ``points``
        (N, 3), network units, move: away from the data the field stays the MLP's, which closes
        unseen surface smoothly, and no sample's eikonal or free-space term can raise a speck
        there. ``cells`` < 0: every vertex (the default)."""
        r = self.resolution
        if self.values.numel() == 0:
            raise RuntimeError("a residual grid switched off stays off (build a new network)")
        self.on.fill_(True)
        self._on = True
        if cells < 0:
            self.support.fill_(1.0)
            return
        idx = ((points.detach().clamp(-1.0, 1.0) + 1.0) * 0.5 * (r - 1)).round().long().to(self.support.device)
        near = torch.zeros(r, r, r, device=self.support.device)
        near[idx[:, 2], idx[:, 1], idx[:, 0]] = 1.0
        k = 2 * int(cells) + 1
        self.support.copy_(F.max_pool3d(near[None, None], k, stride=1, padding=int(cells)) if cells else near[None, None])

    def forward(self, x: Tensor) -> Tensor:
        """Offsets (N,) at normalised points (N, 3)."""
        if not self._on:
            return x.new_zeros(x.shape[0])
        return F.grid_sample(self.values * self.support, x.reshape(1, -1, 1, 1, 3), mode="bilinear",
                             padding_mode="border", align_corners=True).reshape(-1)

    def roughness(self) -> Tensor:
        """The mean over the moving vertices of the offsets' squared gradient (forward differences
        along each axis, unitless): 0 for a constant offset, large for a lump one cell wide; the
        fit's ``weights.residual`` term, so the offsets follow the data's shape and not its noise."""
        v = self.values * self.support
        h = self.cell_size()
        total = ((v[..., 1:] - v[..., :-1]) ** 2).sum() + ((v[..., 1:, :] - v[..., :-1, :]) ** 2).sum() + \
            ((v[:, :, 1:] - v[:, :, :-1]) ** 2).sum()
        return total / (h * h) / self.support.sum().clamp(min=1.0)

    def support_share(self) -> float:
        """The share of the vertices that may move."""
        return float(self.support.mean())

    def cell_size(self) -> float:
        """The vertex spacing (network units)."""
        return 2.0 / (self.resolution - 1)

    def grid_parameters(self) -> list[nn.Parameter]:
        """The offsets: the optimiser gives them ``model.sdf.lr_factor`` × the learning rate."""
        return [self.values]
