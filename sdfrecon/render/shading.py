"""Shading of sphere-traced hits: Lambertian with primitive colours, "rainbow" and normal maps."""
from __future__ import annotations

import torch
from torch import Tensor


SHADINGS = ("lambert", "rainbow", "normals")


def shade(mode: str, normals: Tensor, directions: Tensor, albedo: Tensor | None = None,
          points: Tensor | None = None, light_dir: Tensor | None = None, ambient: float = 0.25,
          bounds: tuple[Tensor, float] | None = None) -> Tensor:
    """Return RGB in [0, 1] (N, 3) for hits with unit ``normals`` (N, 3) seen along ``directions``.

    * ``lambert``: ``albedo · (ambient + (1 − ambient)·max(0, n·l))``; the light ``l`` is
      ``light_dir`` (towards the light, world coordinates), or a headlight along −direction.
    * ``rainbow``: the reference writeup's colouring — albedo from the hit position inside the
      scene's bounding sphere (``bounds`` = centre, radius), lit as above.
    * ``normals``: the normal mapped from [−1, 1] to [0, 1].
    """
    if mode == "normals":
        return (normals * 0.5 + 0.5).clamp(0.0, 1.0)
    if mode not in SHADINGS:
        raise ValueError(f"unknown shading {mode!r}; expected one of {SHADINGS}")
    if light_dir is None:
        light = -directions
    else:
        light = (light_dir / light_dir.norm()).to(normals).expand_as(normals)
    lam = (normals * light).sum(-1, keepdim=True).clamp_min(0.0)
    if mode == "rainbow":
        if points is None or bounds is None:
            raise ValueError("rainbow shading needs hit points and scene bounds")
        c, r = bounds
        albedo = ((points - c.to(points)) / (2 * r) + 0.5).clamp(0.0, 1.0)
    if albedo is None:
        albedo = torch.full_like(normals, 0.8)
    return (albedo * (ambient + (1.0 - ambient) * lam)).clamp(0.0, 1.0)
