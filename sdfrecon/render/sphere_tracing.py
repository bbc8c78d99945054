"""Sphere tracing of a signed distance field.

The reference writeup's algorithm with its intended update (the writeup's ``t*d`` is a typo)::

    t ← near;  p ← o + t·direction
    repeat max_iters times:
        d ← f(p);  stop (hit) if |d| < ε;  stop (miss) if t > far
        t ← t + |d|;  p ← o + t·direction

The step is ``|d|``: from outside a surface this is the usual step ``d``; a ray that starts inside
a shape (d < 0) marches forwards to where it leaves the shape instead of backwards behind its
origin. A step never exceeds the distance to the nearest surface, so no surface is jumped over.

Compaction: only the rays still marching are evaluated at each iteration, so the cost follows the
active rays. ``compact=False`` evaluates every ray at every iteration (the brute-force reference).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch
from torch import Tensor


SDF = Callable[[Tensor], Tensor]


@dataclass
class TraceResult:
    """Per-ray results (N rays): ``depth`` — distance t along the unit direction from the ray
    origin (world units; ``far`` where missed), ``hit`` — mask |d| < ε, ``points`` — o + t·dir
    (world coordinates), ``distance`` — the SDF at the final point, ``iterations`` — SDF
    evaluations spent on the ray (int32)."""

    depth: Tensor
    hit: Tensor
    points: Tensor
    distance: Tensor
    iterations: Tensor

    @property
    def hit_rate(self) -> float:
        """Fraction of rays that hit a surface."""
        return float(self.hit.float().mean()) if self.hit.numel() else 0.0


def sphere_trace(sdf: SDF, origins: Tensor, directions: Tensor, near: Tensor, far: Tensor,
                 eps: float = 1e-5, max_iters: int = 128, compact: bool = True,
                 active: Tensor | None = None) -> TraceResult:
    """Sphere-trace rays ``origins + t·directions`` (N×3, unit directions) for t in [near, far].

    ``sdf`` maps world points (M, 3) to signed distances (M,). ``active`` (N, bool) marks the rays
    to trace (e.g. those meeting the scene's bounding sphere); the others are misses. Returns a
    :class:`TraceResult`.
    """
    if isinstance(max_iters, bool) or int(max_iters) != max_iters or int(max_iters) <= 0:
        raise ValueError(f"max_iters must be a positive integer, got {max_iters!r}")  # (renderer.max_iters: its settings)
    if not eps > 0:
        raise ValueError(f"eps must be positive, got {eps!r}")
    n = origins.shape[0]
    dev = origins.device
    t = near.clone().to(origins.dtype)
    dist = torch.full((n,), float("inf"), device=dev, dtype=origins.dtype)
    hit = torch.zeros(n, dtype=torch.bool, device=dev)
    iters = torch.zeros(n, dtype=torch.int32, device=dev)
    alive = (near <= far) if active is None else (active & (near <= far))

    if compact:
        idx = alive.nonzero().squeeze(-1)
        o, d, tt, ff = origins[idx], directions[idx], t[idx], far[idx]
        for _ in range(int(max_iters)):
            if idx.numel() == 0:
                break
            dd = sdf(o + tt[:, None] * d)
            iters[idx] += 1
            done_hit = dd.abs() < eps
            dist[idx] = dd
            hit[idx] = done_hit
            tt = tt + torch.where(done_hit, 0.0, dd.abs())
            t[idx] = tt
            keep = ~done_hit & (tt <= ff)
            if not bool(keep.all()):
                idx, o, d, tt, ff = idx[keep], o[keep], d[keep], tt[keep], ff[keep]
    else:
        running = alive.clone()
        for _ in range(int(max_iters)):
            dd = sdf(origins + t[:, None] * directions)
            iters += running.int()
            dist = torch.where(running, dd, dist)
            newly = running & (dd.abs() < eps)
            hit |= newly
            running = running & ~newly
            t = torch.where(running, t + dd.abs(), t)
            running = running & (t <= far)

    hit &= alive
    depth = torch.where(hit, t, far)
    return TraceResult(depth, hit, origins + depth[:, None] * directions, dist, iters)
