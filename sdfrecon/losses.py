"""Losses for fitting SDFs. Each returns a scalar tensor (mean over its points)."""
from __future__ import annotations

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


def normal_loss(grad: Tensor, normals: Tensor) -> Tensor:
    """Mean 1 − cos(∇f, n) at surface points with known unit normals."""
    g = grad / grad.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    return (1.0 - (g * normals).sum(-1)).mean()
