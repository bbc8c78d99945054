"""Scenes: CSG composition of primitives, bounds, and the culling grid that skips far primitives.

A :class:`Scene` is the union of its top-level *items*: primitives, or CSG nodes (union,
intersection, difference, smooth union) of primitives. Top-level primitives are batched by type,
so evaluating a scene costs a few tensor operations however many primitives it holds.

Culling. With a grid over the scene's bounding cube, each cell keeps the items that can be the
nearest one anywhere in the cell. Every item's SDF is 1-Lipschitz, so with ``h`` the half-diagonal
of a cell, centre ``c``, and ``m = min_k d_k(c)``, an item ``j`` with ``d_j(c) > m + 2h`` is farther
than some other item at every point of the cell and cannot change the minimum. Evaluating only the
candidates therefore returns the *same* distance as evaluating all items, for a small fraction of
the work in many-primitive scenes.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Union

import torch
from torch import Tensor

from sdfrecon.config.errors import ConfigError
from sdfrecon.scenes.primitives import PRIMITIVE_TYPES, Primitive

CSG_OPS = ("union", "intersection", "difference", "smooth_union")


@dataclass
class Node:
    """A CSG node over primitives or other nodes. ``k`` is the smooth-union blend radius."""

    op: str
    children: list["Item"]
    k: float = 0.0

    def __post_init__(self) -> None:
        if self.op not in CSG_OPS:
            raise ConfigError("op", f"unknown operation {self.op!r}; expected one of {CSG_OPS}")
        if self.op == "difference" and len(self.children) != 2:
            raise ConfigError("op", "difference takes exactly two children (a minus b)")
        if not self.children:
            raise ConfigError("children", f"{self.op} needs at least one child")

    def primitives(self) -> list[Primitive]:
        """Return the primitives below this node, depth first."""
        out: list[Primitive] = []
        for c in self.children:
            out.extend(c.primitives() if isinstance(c, Node) else [c])
        return out

    def query(self, points: Tensor, ids: dict[int, int]) -> tuple[Tensor, Tensor]:
        """Return (distance (N,), global primitive id (N,)) at world points (N, 3)."""
        ds, idx = [], []
        for c in self.children:
            if isinstance(c, Node):
                d, i = c.query(points, ids)
            else:
                d = c.sdf(points)
                i = torch.full_like(d, ids[id(c)], dtype=torch.long)
            ds.append(d)
            idx.append(i)
        d, i = torch.stack(ds, -1), torch.stack(idx, -1)
        if self.op == "union":
            dm, am = d.min(-1)
            return dm, i.gather(-1, am.unsqueeze(-1)).squeeze(-1)
        if self.op == "intersection":
            dm, am = d.max(-1)
            return dm, i.gather(-1, am.unsqueeze(-1)).squeeze(-1)
        if self.op == "difference":
            a, b = d[..., 0], -d[..., 1]
            return torch.maximum(a, b), torch.where(a >= b, i[..., 0], i[..., 1])
        # smooth union, folded left: polynomial smooth minimum (bounded below by min − k/4)
        acc, acc_i = d[..., 0], i[..., 0]
        k = max(float(self.k), 1e-12)
        for j in range(1, d.shape[-1]):
            b = d[..., j]
            h = (0.5 + 0.5 * (b - acc) / k).clamp(0.0, 1.0)
            acc_i = torch.where(h > 0.5, acc_i, i[..., j])
            acc = torch.lerp(b, acc, h) - k * h * (1.0 - h)
        return acc, acc_i

    def bound(self) -> tuple[Tensor | None, float]:
        """Return a bounding sphere (centre, radius) of the node; radius inf when unbounded."""
        bounds = [c.bound() if isinstance(c, Node) else (c.bound_center, c.bound_radius)
                  for c in self.children]
        if self.op == "intersection":
            finite = [b for b in bounds if math.isfinite(b[1])]
            return min(finite, key=lambda b: b[1]) if finite else (None, math.inf)
        if self.op == "difference":
            return bounds[0]
        c, r = enclosing_sphere(bounds)
        return c, r + (self.k if self.op == "smooth_union" else 0.0)


Item = Union[Primitive, Node]


def enclosing_sphere(bounds: list[tuple[Tensor | None, float]]) -> tuple[Tensor | None, float]:
    """Return a sphere (centre, radius) enclosing the given spheres (inf if any is unbounded)."""
    if not bounds or any(not math.isfinite(r) for _, r in bounds):
        return None, math.inf
    centers = torch.stack([c for c, _ in bounds])
    radii = torch.tensor([r for _, r in bounds], dtype=torch.float64)
    lo = (centers - radii[:, None]).amin(0)
    hi = (centers + radii[:, None]).amax(0)
    center = (lo + hi) / 2
    radius = float(((centers - center).norm(dim=-1) + radii).max())
    return center, radius


@dataclass
class _Group:
    """Top-level primitives of one type, batched: params (M, P), global ids (M,)."""

    type: str
    params: Tensor
    ids: Tensor


@dataclass
class CullingGrid:
    """Per-cell candidate lists over the cube ``[lo, lo + G·cell]³``.

    ``tables[g]`` is (G³, K_g) local indices into group g (−1 pads), ``node_mask`` is (G³, n_nodes).
    """

    lo: Tensor
    cell: float
    resolution: int
    tables: list[Tensor]
    node_mask: Tensor
    mean_candidates: float = 0.0


class Scene:
    """A union of primitives and CSG nodes with colours, a bounding sphere and optional culling.

    All evaluation happens in world coordinates on ``self.device`` in float32.
    """

    def __init__(self, items: list[Item], name: str = "scene", bound_center: Tensor | None = None,
                 bound_radius: float | None = None, device: torch.device | str = "cpu"):
        if not items:
            raise ConfigError("scene.objects", "the scene has no primitives; add at least one")
        self.name = name
        self.items = items
        self.device = torch.device(device)
        # global ids follow the order of the items, a node's primitives depth first
        self.primitives: list[Primitive] = []
        for it in items:
            self.primitives.extend(it.primitives() if isinstance(it, Node) else [it])
        self._ids = {id(p): i for i, p in enumerate(self.primitives)}
        self.colors = torch.tensor([p.color for p in self.primitives], dtype=torch.float32,
                                   device=self.device)
        self.type_of = [p.type for p in self.primitives]
        self.nodes = [it for it in items if isinstance(it, Node)]
        self.groups: list[_Group] = []
        for t in PRIMITIVE_TYPES:
            members = [p for p in items if isinstance(p, Primitive) and p.type == t]
            if members:
                self.groups.append(_Group(
                    t, torch.stack([p.params for p in members]).to(self.device, torch.float32),
                    torch.tensor([self._ids[id(p)] for p in members], device=self.device)))
        if bound_radius is None:
            c, r = enclosing_sphere([it.bound() if isinstance(it, Node) else
                                     (it.bound_center, it.bound_radius) for it in items])
            if not math.isfinite(r):
                raise ConfigError("scene.bounds", "the scene is unbounded (it has a plane); set "
                                  "scene.bounds.radius (and center) to the region to render")
            bound_center, bound_radius = c, r
        if not (bound_radius > 0 and math.isfinite(bound_radius)):
            raise ConfigError("scene.bounds.radius", f"must be positive and finite, got {bound_radius}")
        self.bound_center = torch.as_tensor(
            bound_center if bound_center is not None else [0.0, 0.0, 0.0], dtype=torch.float64)
        self.bound_radius = float(bound_radius)
        self.grid: CullingGrid | None = None

    # -- counts -------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.primitives)

    def counts(self) -> dict[str, int]:
        """Return the number of primitives of each type."""
        out: dict[str, int] = {}
        for t in self.type_of:
            out[t] = out.get(t, 0) + 1
        return out

    # -- evaluation -----------------------------------------------------------------------------
    def _query_all(self, points: Tensor) -> tuple[Tensor, Tensor]:
        """Evaluate every item at every point: (distance (N,), primitive id (N,))."""
        best = torch.full(points.shape[:1], math.inf, device=points.device, dtype=points.dtype)
        best_id = torch.zeros(points.shape[:1], dtype=torch.long, device=points.device)
        for g in self.groups:
            d = PRIMITIVE_TYPES[g.type].kernel(points[:, None, :], g.params[None])
            dm, am = d.min(-1)
            take = dm < best
            best = torch.where(take, dm, best)
            best_id = torch.where(take, g.ids[am], best_id)
        for node in self.nodes:
            dm, im = node.query(points, self._ids)
            take = dm < best
            best, best_id = torch.where(take, dm, best), torch.where(take, im, best_id)
        return best, best_id

    def _query_culled(self, points: Tensor) -> tuple[Tensor, Tensor]:
        grid = self.grid
        assert grid is not None
        g_res = grid.resolution
        ijk = torch.floor((points - grid.lo) / grid.cell).long()
        inside = ((ijk >= 0) & (ijk < g_res)).all(-1)
        if not bool(inside.all()):
            # points outside the grid (beyond the bounds, about to leave): evaluate everything
            d = torch.empty(points.shape[:1], device=points.device, dtype=points.dtype)
            i = torch.empty(points.shape[:1], device=points.device, dtype=torch.long)
            sel = inside.nonzero().squeeze(-1)
            out = (~inside).nonzero().squeeze(-1)
            if sel.numel():
                d[sel], i[sel] = self._query_culled(points[sel])
            d[out], i[out] = self._query_all(points[out])
            return d, i
        cell = (ijk[:, 0] * g_res + ijk[:, 1]) * g_res + ijk[:, 2]
        best = torch.full(points.shape[:1], math.inf, device=points.device, dtype=points.dtype)
        best_id = torch.zeros(points.shape[:1], dtype=torch.long, device=points.device)
        for g, table in zip(self.groups, grid.tables):
            cand = table[cell]  # (N, K)
            d = PRIMITIVE_TYPES[g.type].kernel(points[:, None, :], g.params[cand.clamp_min(0)])
            d = torch.where(cand >= 0, d, math.inf)
            dm, am = d.min(-1)
            take = dm < best
            best = torch.where(take, dm, best)
            best_id = torch.where(take, g.ids[cand.gather(1, am[:, None]).squeeze(1).clamp_min(0)],
                                  best_id)
        for n, node in enumerate(self.nodes):
            use = grid.node_mask[cell, n]
            if bool(use.any()):
                dm, im = node.query(points, self._ids)
                take = use & (dm < best)
                best, best_id = torch.where(take, dm, best), torch.where(take, im, best_id)
        return best, best_id

    def query(self, points: Tensor, cull: bool = True, chunk: int = 65536) -> tuple[Tensor, Tensor]:
        """Return ``(distance, primitive_id)`` at world points (N, 3): signed distances (N,) in world
        units and the global index (N,) of the nearest primitive (for colours). ``cull`` uses the
        culling grid (built on first use) and gives the same distances as ``cull=False``."""
        points = points.to(device=self.device, dtype=torch.float32)
        if cull and self.grid is None and len(self.primitives) > 1:
            self.build_grid()
        fn = self._query_culled if (cull and self.grid is not None) else self._query_all
        if points.shape[0] <= chunk:
            return fn(points)
        parts = [fn(points[s:s + chunk]) for s in range(0, points.shape[0], chunk)]
        return torch.cat([p[0] for p in parts]), torch.cat([p[1] for p in parts])

    def sdf(self, points: Tensor, cull: bool = True) -> Tensor:
        """Return signed distances (N,) in world units at world points (N, 3)."""
        return self.query(points, cull=cull)[0]

    __call__ = sdf

    def normals(self, points: Tensor, method: str = "autograd", cull: bool = True,
                h: float = 1e-4) -> Tensor:
        """Return unit outward normals (N, 3) at world points (N, 3): the SDF gradient, by autograd
        (exact) or by central differences with step ``h``."""
        points = points.to(device=self.device, dtype=torch.float32)
        if method == "autograd":
            with torch.enable_grad():
                p = points.detach().requires_grad_(True)
                (g,) = torch.autograd.grad(self.sdf(p, cull=cull).sum(), p)
        elif method == "central":
            offs = torch.eye(3, device=self.device) * h
            pts = torch.cat([points + o for o in offs] + [points - o for o in offs])
            d = self.sdf(pts, cull=cull).reshape(6, -1)
            g = torch.stack([d[0] - d[3], d[1] - d[4], d[2] - d[5]], -1) / (2 * h)
        else:
            raise ValueError(f"unknown normals method {method!r}; expected autograd or central")
        return g / g.norm(dim=-1, keepdim=True).clamp_min(1e-12)

    # -- culling --------------------------------------------------------------------------------
    def build_grid(self, resolution: int = 32) -> CullingGrid:
        """Build (and keep) the culling grid over the bounding sphere's cube; return it."""
        if int(resolution) < 1:
            raise ValueError(f"resolution must be a positive integer, got {resolution}")
        res = int(resolution)
        r = self.bound_radius * 1.001 + 1e-6
        lo = (self.bound_center - r).to(self.device, torch.float32)
        cell = 2.0 * r / res
        ax = (torch.arange(res, device=self.device, dtype=torch.float32) + 0.5) * cell
        gi, gj, gk = torch.meshgrid(ax, ax, ax, indexing="ij")
        centers = torch.stack([gi, gj, gk], -1).reshape(-1, 3) + lo
        per_item: list[Tensor] = []  # distances (G³, M_g) per group, then (G³,) per node
        for g in self.groups:
            per_item.append(torch.cat([PRIMITIVE_TYPES[g.type].kernel(
                centers[s:s + 4096, None, :], g.params[None]) for s in range(0, len(centers), 4096)]))
        node_d = [node.query(centers, self._ids)[0][:, None] for node in self.nodes]
        dmin = torch.cat(per_item + node_d, dim=1).amin(1, keepdim=True)
        # margin: 2 half-diagonals, widened slightly for float32 rounding of cell assignment
        slack = 2.0 * (math.sqrt(3.0) / 2.0 * cell) * 1.001 + 1e-5
        tables, total = [], 0.0
        for d in per_item:
            mask = d <= dmin + slack
            k = max(int(mask.sum(1).max()), 1)
            order = torch.argsort((~mask).to(torch.int8), dim=1, stable=True)[:, :k]
            valid = mask.gather(1, order)
            tables.append(torch.where(valid, order, -1))
            total += float(mask.sum(1).float().mean())
        node_mask = (torch.cat(node_d, 1) <= dmin + slack) if node_d else \
            torch.zeros(len(centers), 0, dtype=torch.bool, device=self.device)
        total += float(node_mask.sum(1).float().mean()) if node_d else 0.0
        self.grid = CullingGrid(lo, cell, res, tables, node_mask, total)
        return self.grid
