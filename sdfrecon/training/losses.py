"""Losses for fitting SDFs. Each returns a scalar tensor (mean over its points)."""
from __future__ import annotations

from typing import Callable

import torch
from torch import Tensor


def surface_loss(d: Tensor) -> Tensor:
    """Mean |f(p)| on points that lie on the surface."""
    return d.abs().mean()


def eikonal_loss(grad: Tensor) -> Tensor:
    """Mean (‖∇f‖ − 1)²: an SDF has unit gradient norm everywhere."""
    return ((grad.norm(dim=-1) - 1.0) ** 2).mean()


def off_surface_loss(d: Tensor, scale: float = 100.0) -> Tensor:
    """Mean exp(−scale·|f|) on points off the surface (the assignment's term, scale 100): pushes
    spurious zero crossings away from free space."""
    return torch.exp(-scale * d.abs()).mean()


def free_space_loss(d: Tensor, data_distance: Tensor, margin: float, outside: Tensor | None = None, *,
                    cap: float | Tensor | None = None, outside_only: bool = False, unknown: Tensor | None = None) -> Tensor:
    """Mean relu(δ(x) − margin − |f(x)|) at points x with distance δ(x) to the nearest data point.

    The surface passes within about the sampling spacing of the data, so a point farther than
    ``margin`` from every data point is at least δ − margin from the surface: |f| below that is
    surface (or a near-surface) where there is no data, the bulge that wraps thin parts in a blob.
    Sign-agnostic, so it holds for raw scans without normals; zero on a correct SDF. Where
    ``outside`` (N,) bool says a point is known to lie outside the shape (occupancy carving,
    :mod:`sdfrecon.geometry.carving`) the bound is signed, relu(δ − margin − f): a region wrongly left
    inside (a film between thin parts) is pushed to flip sign, which |f| cannot ask.

    ``cap``: the bound is at most this (δ − margin is too much where the nearest surface is one the
    data missed), a number or one per point (N,) (inf: uncapped there); ``outside_only``: no bound
    where ``outside`` is False (the mean still over all N);
    ``unknown`` (N,) bool: no bound there either (space no sensor saw, where the data's distance
    says nothing about the surface's)."""
    bound = data_distance - margin
    if isinstance(cap, Tensor):
        bound = torch.minimum(bound, cap)
    elif cap is not None:
        bound = bound.clamp_max(cap)
    f = d.abs() if outside is None else torch.where(outside, d, d.abs())
    per = torch.relu(bound - f)
    if outside_only and outside is not None:
        per = per * outside
    if unknown is not None:
        per = per * ~unknown
    return per.mean()



def behind_plate_loss(model: Callable[[Tensor], Tensor], points: Tensor, normals: Tensor, thickness: Tensor,
                      reach: float, n: int) -> Tensor:
    """The outside's free-space bound (:func:`free_space_loss`, signed, no margin) on ``n`` samples
    p − n·t behind random points p of known thickness h (``points`` (M, 3), ``normals`` (M, 3),
    ``thickness`` (M,): network units, finite; :mod:`sdfrecon.geometry.rim_thickness`), t uniform
    in h + [0, 4·reach): past a plate's underside along −n lies the outside, and the SDF there must
    rise with the depth past it, at half the eikonal's rate so the noise in h costs little."""
    k = torch.randint(0, len(points), (n,), device=points.device)
    h = thickness[k]
    t = h + torch.rand_like(h) * 4.0 * reach
    d = model(points[k] - normals[k] * t[:, None])
    return free_space_loss(d, 0.5 * (t - h), 0.0, torch.ones_like(h, dtype=torch.bool))

def unsigned_distance_loss(d: Tensor, data_distance: Tensor) -> Tensor:
    """Mean | |f(x)| − δ(x) | at points near the data, δ their distance to the nearest data point:
    sign-agnostic distance regression (SAL, Atzmon & Lipman 2020), which tightens the surface
    around thin parts of a raw scan where the surface term alone lets it balloon."""
    return (d.abs() - data_distance).abs().mean()


def normal_loss(grad: Tensor, normals: Tensor, oriented: bool = True, weight: Tensor | None = None) -> Tensor:
    """Mean 1 − cos(∇f, n) at surface points with known unit normals; with ``oriented=False``
    1 − |cos| (normals known up to sign, e.g. estimated from the points). ``weight`` (N,): the
    weighted mean instead (0 where a normal is not trusted; all zero: 0)."""
    g = grad / grad.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    c = (g * normals).sum(-1)
    per = 1.0 - (c if oriented else c.abs())
    if weight is None:
        return per.mean()
    return (per * weight).sum() / weight.sum().clamp_min(1.0)


# the six axis offsets of central differences, in the order +x, −x, +y, −y, +z, −z
_AXES = torch.tensor([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=torch.float32)


def finite_differences(sdf, x: Tensor, h: float, laplacian: bool = False
                       ) -> tuple[Tensor, Tensor | None]:
    """Central-difference gradient (N, 3) of ``sdf`` (points (M, 3) → distances (M,)) at points
    ``x`` (N, 3), step ``h`` (the points' units), and with ``laplacian`` also Δf (N,) from the same
    six samples plus the centre (else None); differentiable in the network's parameters.

    Neuralangelo's numerical gradients: a step of one grid cell spreads each sample's gradient
    over the cells around it (autograd's reaches only the 8 vertices of its own cell), so the
    eikonal term constrains the grid between the points it sees and a grid-cell-sized bump
    costs; Δf penalises curvature at the same scale."""
    offs = _AXES.to(x) * float(h)
    pts = (x[:, None, :] + offs[None]).reshape(-1, 3)
    if laplacian:
        pts = torch.cat([pts, x])
    d = sdf(pts).reshape(-1)
    d6 = d[: 6 * x.shape[0]].reshape(-1, 3, 2)
    grad = (d6[..., 0] - d6[..., 1]) / (2.0 * float(h))
    lap = None
    if laplacian:
        d0 = d[6 * x.shape[0]:]
        lap = (d6.sum(-1) - 2.0 * d0[:, None]).sum(-1) / float(h) ** 2
    return grad, lap


def curvature_loss(lap: Tensor) -> Tensor:
    """Mean |Δf| (Neuralangelo's mean-curvature term): for an SDF, Δf is twice the mean
    curvature of its level set, so flat faces cost nothing and bumps do."""
    return lap.abs().mean()
