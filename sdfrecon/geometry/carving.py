"""Occupancy carving from a point cloud: the free space that is certainly outside the shape.

A raw scan (no normals) does not say which side of its surface is inside. Early in a fit the
SDF is a blob around everything, and where parts are thin (the legs of a stool, the struts of a
frame) the surface can settle as a film *between* them: the region enclosed by the film stays
"inside", and no local, sign-agnostic term removes it, because removing it means flipping the
sign of a whole region. Carving gives that region its sign.

Voxels of a ``resolution``³ grid over the network's box [-1, 1]³ whose centre is farther than
``clearance`` from every data point are *free*; the free voxels connected (6-neighbourhood) to the
box's boundary are **outside**: a path leads from them to infinity that never passes within
``clearance`` of the data, so no surface of the scanned object encloses them — unless the scan
has a gap wider than about 2 × ``clearance``, through which the flood would leak (random samples
leave gaps of a few spacings: the cow and the hex nut leak at 3 spacings, not at 5). A closed
object's interior is free too but never reached, so it keeps no label. As a guard against leaks
the clearance is raised (up to 3.4×) while a larger one finds an interior this one does not.
A scan seen from one side leaks at any clearance (its unseen side is one gap); ``blocked`` (the
voxels hidden from every sensor, :func:`sdfrecon.geometry.visibility.hidden_voxels`) are walls
the flood does not pass.

:meth:`OutsideCarving.outside` looks up samples (N, 3) in network coordinates; the free-space term
then asks f ≥ δ − margin there (signed) instead of |f| ≥ δ − margin.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from scipy import ndimage
from scipy.spatial import cKDTree
from torch import Tensor

from sdfrecon.config.errors import ConfigError
from sdfrecon.geometry.visibility import hidden_voxels, opposite_pairs, ray_hits, voxel_centres


#: what becomes of the free-space bound in the walls within the clearance (:func:`scan_carving`)
NEAR_WALLS = ("lifted", "bounded", "shadow", "layer")


@dataclass
class OutsideCarving:
    """The outside voxels of a point cloud in the box [-1, 1]³ (network units).

    ``tree``: a k-d tree over the points (network units); ``clearance``: the free voxels' minimum
    distance to the data (network units, > 0); ``resolution``: voxels per axis (≥ 8); ``blocked``:
    (R, R, R) bool voxels the flood does not enter (None: none); ``unbounded``: (R, R, R) bool
    voxels where the free-space term sets no bound unless the flood reached them (None: none);
    ``shadow``: (R, R, R) bool hidden voxels that are not walls (None: none), the open shadow of a
    plate, where the outside's bound may be capped (:meth:`in_shadow`)."""

    tree: cKDTree
    clearance: float
    resolution: int = 64
    blocked: np.ndarray | None = field(default=None, repr=False)  # (R, R, R) bool: voxels the flood may not enter
    unbounded: np.ndarray | None = field(default=None, repr=False)  # (R, R, R) bool: where no free-space bound holds
    shadow: np.ndarray | None = field(default=None, repr=False)     # (R, R, R) bool: hidden, not walled
    clearance_used: float = field(init=False)              # the ladder's choice (see __post_init__)
    grid: np.ndarray = field(init=False, repr=False)      # (R, R, R) bool, True outside
    free: np.ndarray = field(init=False, repr=False)      # (R, R, R) bool, True beyond the clearance
    _grid_t: Tensor | None = field(init=False, default=None, repr=False)
    _unbounded_t: Tensor | None = field(init=False, default=None, repr=False)
    _shadow_t: Tensor | None = field(init=False, default=None, repr=False)

    def __post_init__(self) -> None:
        if isinstance(self.resolution, bool) or not isinstance(self.resolution, int) or self.resolution < 8:
            raise ConfigError("task.train.carve.resolution", f"must be an integer ≥ 8, got {self.resolution!r}")
        if not (isinstance(self.clearance, (int, float)) and self.clearance > 0 and np.isfinite(self.clearance)):
            raise ConfigError("task.train.carve.clearance", f"must be a positive distance (network units), got {self.clearance!r}")
        r = self.resolution
        if self.blocked is not None and self.blocked.shape != (r, r, r):
            raise ValueError(f"blocked voxels: shape {self.blocked.shape}, the grid is {(r, r, r)}")
        centres = voxel_centres(r)
        # A leak shows as an interior that appears at a larger clearance but not at this one (the
        # interior can only shrink as the clearance grows): take the smallest clearance of the
        # ladder c·1.5^k whose enclosed volume no larger one exceeds.
        ladder = [self._carve(centres, self.clearance * 1.5 ** k) for k in range(self.LADDER)]
        enclosed = [float((free & ~out).mean()) for free, out in ladder]
        k = next(i for i in range(len(ladder)) if enclosed[i] >= 0.9 * max(enclosed[i:]))
        self.free, self.grid = ladder[k]
        self.clearance_used = self.clearance * 1.5 ** k

    #: clearances tried: the given one and up to 1.5³ = 3.4 times it
    LADDER = 4

    def _carve(self, centres: np.ndarray, clearance: float) -> tuple[np.ndarray, np.ndarray]:
        """(free, outside) voxels (R, R, R) bool at this clearance."""
        r = self.resolution
        # only "within the clearance or not" matters: a bounded query stops early far from the data
        delta = self.tree.query(centres, distance_upper_bound=clearance, workers=-1)[0].reshape(r, r, r)
        free = ~np.isfinite(delta)
        labels, _ = ndimage.label(free if self.blocked is None else free & ~self.blocked)
        faces = np.concatenate([labels[[0, -1]].ravel(), labels[:, [0, -1]].ravel(), labels[:, :, [0, -1]].ravel()])
        return free, np.isin(labels, np.unique(faces[faces > 0]))

    @property
    def enclosed_fraction(self) -> float:
        """The fraction of the box that is free but not reached from the boundary (a closed
        object's interior)."""
        return float((self.free & ~self.grid).mean())

    @property
    def outside_fraction(self) -> float:
        """The fraction of the box carved as outside."""
        return float(self.grid.mean())

    def unbound(self, x: Tensor) -> Tensor:
        """Whether each sample x (N, 3), network units, lies in an ``unbounded`` voxel the grid does
        not call outside: (N,) bool, all False without ``unbounded``."""
        if self.unbounded is None:
            return torch.zeros(len(x), dtype=torch.bool, device=x.device)
        if self._unbounded_t is None or self._unbounded_t.device != x.device:
            self._unbounded_t = torch.as_tensor(self.unbounded, device=x.device)
        return in_voxels(self._unbounded_t, x) & ~self.outside(x)

    def hidden_terms(self, x: Tensor, shadow_cap: float | None) -> dict[str, Tensor | None]:
        """The free-space term's ``unknown`` at samples x (N, 3) (:meth:`unbound`; None without
        ``unbounded``) and its ``cap``: ``shadow_cap`` (network units) in the open shadow
        (:meth:`in_shadow`), inf elsewhere (None: no cap)."""
        return {"unknown": None if self.unbounded is None else self.unbound(x),
                "cap": None if self.shadow is None or shadow_cap is None else
                torch.where(self.in_shadow(x), shadow_cap, torch.inf)}

    def in_shadow(self, x: Tensor) -> Tensor:
        """Whether each sample x (N, 3), network units, lies in a ``shadow`` voxel: hidden from every
        sensor but not walled (N,) bool, all False without ``shadow``. The nearest *data* there may
        be far while an unseen surface is near (the fins under a flange): only the sign is sure."""
        if self.shadow is None:
            return torch.zeros(len(x), dtype=torch.bool, device=x.device)
        if self._shadow_t is None or self._shadow_t.device != x.device:
            self._shadow_t = torch.as_tensor(self.shadow, device=x.device)
        return in_voxels(self._shadow_t, x) & ~((x.detach().abs() > 1).any(-1))

    def outside(self, x: Tensor) -> Tensor:
        """Whether each sample x (N, 3), network units, lies in an outside voxel: (N,) bool (points
        beyond the box count as outside)."""
        if self._grid_t is None or self._grid_t.device != x.device:
            self._grid_t = torch.as_tensor(self.grid, device=x.device)
        return in_voxels(self._grid_t, x)


def in_voxels(grid: Tensor, x: Tensor) -> Tensor:
    """Whether each sample x (N, 3), network units, lies in a True voxel of ``grid`` (R, R, R)
    bool over [-1, 1]³: (N,) bool (points beyond the box count as True: outside)."""
    r = grid.shape[0]
    idx = torch.floor((x.detach() + 1.0) * (r / 2.0)).long()
    inside_box = ((idx >= 0) & (idx < r)).all(-1)
    idx = idx.clamp(0, r - 1)
    return torch.where(inside_box, grid[idx[:, 0], idx[:, 1], idx[:, 2]], torch.ones_like(inside_box))


def scan_carving(tree: cKDTree, clearance: float, resolution: int, rays: Any | None, spacing: float, reach: float,
                 *, block_hidden: bool = True, unknown_pixels: int = 4, hidden_erode: int = 0,
                 hidden_enclosed: float = 0.5, hidden_pairs: int = 0, bound_depth: float = 0.0,
                 near_walls: str = "lifted",
                 carve_rays: bool = True, want_crossed: bool = False) -> tuple[OutsideCarving, np.ndarray | None]:
    """The carving of a point cloud, with what a scan's view rays (``rays``: a
    :class:`~sdfrecon.geometry.view_rays.ViewRays`, or None) add: with ``block_hidden``, the voxels
    hidden from every sensor wall the flood (:func:`~sdfrecon.geometry.visibility.hidden_voxels`,
    a centre hidden when more than half a voxel's diagonal and ``reach`` behind the seen depth;
    kept where at least ``hidden_enclosed`` of its rays meet the voxels within ``clearance`` (at
    least a voxel) of the data through hidden ones, :func:`~sdfrecon.geometry.visibility.enclosure`,
    and where at least ``hidden_pairs`` of its 13 lines meet them both ways
    (:func:`~sdfrecon.geometry.visibility.opposite_pairs`; 0: no such condition); then eroded
    ``hidden_erode`` voxels; those of them whose centre lies within ``bound_depth`` of the data get
    no free-space bound, :meth:`OutsideCarving.unbound`: 0 none, inf all; of the
    walls within the clearance, where a plate's unseen underside lies, ``near_walls``: ``lifted``
    all of them too, ``bounded`` none, ``shadow`` only those next to a wall beyond the clearance
    that is not in the *layer* over a plate's open shadow (walls next to the outside, within a
    voxel of the clearance; 6-neighbours), and that layer keeps the bound too; ``layer``: lifted
    in all of them, only that layer keeps the bound); with
    ``carve_rays``, the free voxels a segment crosses are outside whether or not the flood reached
    them. The carving's ``shadow`` holds the hidden voxels left unwalled (a plate's open shadow).
    Returns the carving and the free voxels
    the segments cross (R, R, R) bool (None without rays, or neither ``carve_rays`` nor
    ``want_crossed``). Distances in network units."""
    walls = unbounded = None
    if rays is not None and block_hidden:
        centres = voxel_centres(resolution)
        walls = hidden_voxels(rays.points, rays.origins, resolution, spacing, 3 ** 0.5 / resolution + reach,
                              unknown_pixels=unknown_pixels, centres=centres)
        hidden = None if walls is None else walls.copy()
        near_r = max(clearance, 2.0 / resolution)
        depth_r = bound_depth if 0 < bound_depth < np.inf else 0.0
        enclose = hidden_enclosed > 0 or hidden_pairs > 0
        if walls is not None and (enclose or depth_r > 0 or near_walls != "lifted"):
            # one bounded query serves both radii (inf beyond the larger)
            dist = tree.query(centres, distance_upper_bound=max(near_r, depth_r), workers=-1)[0].reshape(walls.shape)
        if walls is not None and enclose:
            # a plate's shadow is enclosed from one side only: the flood may run under it
            hits = ray_hits(dist <= near_r, walls & (dist > near_r))
            if hidden_enclosed > 0:
                walls &= hits.mean(0, dtype=np.float32) >= hidden_enclosed
            if hidden_pairs > 0:
                # a solid's seen sides face each other across its inside; the wedge under a sloping
                # plate or beside a body is met from one side only
                walls &= opposite_pairs(hits) >= hidden_pairs
        if walls is not None and hidden_erode:
            walls = ndimage.binary_erosion(walls, iterations=hidden_erode)
        if walls is not None and bound_depth > 0:
            # near the data a wall is the unseen side of a seen surface (a plate's underside): no bound
            # says where it lies; deep inside, the bound keeps that side from caving in
            unbounded = walls & (dist <= depth_r) if depth_r > 0 else walls.copy()
            if near_walls == "bounded":
                # within the clearance the unsigned bound keeps the surface near the data: lifted,
                # a plate's underside may sit anywhere in the band (a slab)
                unbounded &= dist > near_r
    carving = OutsideCarving(tree, clearance, resolution, walls, unbounded,
                             None if walls is None else hidden & ~walls)
    crossed = carving.free & rays.crossed(resolution) if rays is not None and (carve_rays or want_crossed) else None
    if crossed is not None and carve_rays:
        carving.grid |= crossed
    if unbounded is not None and near_walls in ("shadow", "layer"):
        # one voxel under a seen face a plate and a solid look alike, and the layer of walls just
        # under a wide plate sees the plate's band sideways: that layer (next to the outside, within
        # a voxel of the band) keeps the bound; with shadow the band keeps it too, except next to the
        # other walls
        band = dist <= near_r
        layer = walls & ~band & (dist <= near_r + 2.0 / resolution) & ndimage.binary_dilation(carving.grid)
        carving.unbounded = unbounded & ~layer
        if near_walls == "shadow":
            carving.unbounded &= ~band | ndimage.binary_dilation(walls & ~band & ~layer)
    return carving, crossed
