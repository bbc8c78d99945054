"""Pinhole cameras: intrinsics, an OpenCV camera-to-world pose, lens distortion, and ray generation.

Conventions. Camera-to-world matrices (``c2w``, 4×4) are stored in the OpenCV convention: the
camera's +x points right in the image, +y down and +z forward (the viewing direction). The
NeRF/Blender (OpenGL) convention used by ``transforms_*.json`` has +x right, +y up and the camera
looking down −z; :func:`blender_to_opencv` and :func:`opencv_to_blender` convert between the two
(they flip the camera's y and z axes and are their own inverse). Pixel (u, v) has its centre at
(u + 0.5, v + 0.5); u grows to the right, v downwards.

Poses (look-at, orbits, spheres of views) are made by :mod:`sdfrecon.geometry.poses`; a ``camera``
config node is read by :mod:`sdfrecon.geometry.camera_settings`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import torch
from torch import Tensor

from sdfrecon.config.errors import ConfigError

_FLIP_YZ = torch.diag(torch.tensor([1.0, -1.0, -1.0, 1.0], dtype=torch.float64))


def blender_to_opencv(c2w: Tensor) -> Tensor:
    """Return the OpenCV-convention camera-to-world matrix of a Blender/NeRF one (…×4×4)."""
    return c2w @ _FLIP_YZ.to(c2w)


def opencv_to_blender(c2w: Tensor) -> Tensor:
    """Return the Blender/NeRF-convention camera-to-world matrix of an OpenCV one (…×4×4)."""
    return c2w @ _FLIP_YZ.to(c2w)


@dataclass
class Camera:
    """A pinhole camera: intrinsics in pixels and an OpenCV camera-to-world pose (4×4), with
    optional lens distortion ``(k1, k2, p1, p2)`` of OpenCV's radial-tangential model (applied to
    normalised image coordinates, so it survives resizing); rays go through the distortion model."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    c2w: Tensor
    distortion: tuple[float, float, float, float] | None = None

    def __post_init__(self) -> None:
        if int(self.width) < 1 or int(self.height) < 1:
            raise ConfigError("camera.width/height", f"must be positive, got {self.width}×{self.height}")
        for name in ("fx", "fy"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"camera.{name}", f"focal length must be positive and finite, got {v}")
        self.c2w = torch.as_tensor(self.c2w, dtype=torch.float64)
        if self.c2w.shape != (4, 4):
            raise ConfigError("camera.c2w", f"expected a 4×4 matrix, got shape {tuple(self.c2w.shape)}")
        if not torch.isfinite(self.c2w).all():
            raise ConfigError("camera.c2w", "camera-to-world matrix contains NaN or Inf")
        if self.distortion is not None:
            d = tuple(float(v) for v in self.distortion)
            if len(d) != 4 or not all(math.isfinite(v) for v in d):
                raise ConfigError("camera.distortion", f"expected four finite numbers (k1, k2, p1, p2), got {d}")
            self.distortion = None if not any(d) else d  # type: ignore[assignment]

    @staticmethod
    def focal_from_fov(size: int, fov_deg: float) -> float:
        """Return the focal length in pixels of a field of view ``fov_deg`` across ``size`` pixels."""
        if not 0.0 < fov_deg < 180.0:
            raise ConfigError("camera.fov_deg", f"must be in (0, 180) degrees, got {fov_deg}")
        return 0.5 * size / math.tan(0.5 * math.radians(fov_deg))

    @classmethod
    def from_fov(cls, width: int, height: int, fov_deg: float, c2w: Tensor) -> "Camera":
        """Return a camera whose horizontal field of view is ``fov_deg`` (square pixels, centred)."""
        f = cls.focal_from_fov(width, fov_deg)
        return cls(int(width), int(height), f, f, width / 2.0, height / 2.0, c2w)

    @classmethod
    def from_focal(cls, width: int, height: int, focal: float, c2w: Tensor) -> "Camera":
        """Return a camera with focal length ``focal`` pixels (square pixels, centred)."""
        return cls(int(width), int(height), float(focal), float(focal), width / 2.0, height / 2.0, c2w)

    @classmethod
    def from_blender(cls, transform_matrix: Sequence[Sequence[float]] | Tensor, width: int,
                     height: int, camera_angle_x: float) -> "Camera":
        """Return the camera of a NeRF-synthetic frame: a Blender camera-to-world matrix and the
        horizontal field of view ``camera_angle_x`` in radians."""
        m = torch.as_tensor(transform_matrix, dtype=torch.float64)
        if m.shape != (4, 4):
            raise ConfigError("transform_matrix", f"expected 4×4, got shape {tuple(m.shape)}")
        if not torch.isfinite(m).all():
            raise ConfigError("transform_matrix", "contains NaN or Inf")
        return cls.from_fov(width, height, math.degrees(camera_angle_x), blender_to_opencv(m))

    @property
    def camera_angle_x(self) -> float:
        """Horizontal field of view in radians (the NeRF-synthetic ``camera_angle_x``)."""
        return 2.0 * math.atan(0.5 * self.width / self.fx)

    def blender_matrix(self) -> Tensor:
        """Return the pose as a Blender/NeRF camera-to-world matrix (4×4, float64)."""
        return opencv_to_blender(self.c2w)

    @property
    def center(self) -> Tensor:
        """Camera centre in world coordinates (3, float64)."""
        return self.c2w[:3, 3]

    def rays(self, device: torch.device | str = "cpu", dtype: torch.dtype = torch.float32
             ) -> tuple[Tensor, Tensor]:
        """Return ``(origins, directions)``, each (H·W, 3) in world coordinates, row-major over
        pixels (index v·W + u); directions have unit length."""
        u = torch.arange(self.width, dtype=torch.float64) + 0.5
        v = torch.arange(self.height, dtype=torch.float64) + 0.5
        vv, uu = torch.meshgrid(v, u, indexing="ij")
        x, y = (uu - self.cx) / self.fx, (vv - self.cy) / self.fy
        if self.distortion is not None:
            x, y = undistort(x, y, self.distortion)
        d_cam = torch.stack([x, y, torch.ones_like(uu)], dim=-1).reshape(-1, 3)
        d_world = d_cam @ self.c2w[:3, :3].T
        d_world = d_world / d_world.norm(dim=-1, keepdim=True)
        origins = self.center.expand_as(d_world)
        return (origins.to(device=device, dtype=dtype).contiguous(),
                d_world.to(device=device, dtype=dtype).contiguous())

    def project(self, points: Tensor) -> Tensor:
        """Return pixel coordinates (N, 2) of world points (N, 3); the inverse of :meth:`rays`."""
        w2c = torch.linalg.inv(self.c2w).to(points)
        p = points @ w2c[:3, :3].T + w2c[:3, 3]
        x, y = p[:, 0] / p[:, 2], p[:, 1] / p[:, 2]
        if self.distortion is not None:
            x, y = distort(x, y, self.distortion)
        return torch.stack([self.fx * x + self.cx, self.fy * y + self.cy], dim=-1)


def distort(x: Tensor, y: Tensor, k: Sequence[float]) -> tuple[Tensor, Tensor]:
    """OpenCV's radial-tangential model on normalised image coordinates (z = 1):
    ``x' = x·(1 + k1 r² + k2 r⁴) + 2 p1 x y + p2 (r² + 2x²)``, likewise for y."""
    k1, k2, p1, p2 = k
    r2 = x * x + y * y
    radial = 1.0 + k1 * r2 + k2 * r2 * r2
    return (x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y)


def undistort(xd: Tensor, yd: Tensor, k: Sequence[float], iters: int = 30) -> tuple[Tensor, Tensor]:
    """Invert :func:`distort` by fixed-point iteration (as OpenCV's ``undistortPoints``, with
    more iterations; float64 in, float64 out): exact to ~1e-12 for the moderate distortion of
    real lenses inside the image."""
    k1, k2, p1, p2 = k
    x, y = xd.clone(), yd.clone()
    for _ in range(iters):
        r2 = x * x + y * y
        radial = 1.0 + k1 * r2 + k2 * r2 * r2
        dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        x, y = (xd - dx) / radial, (yd - dy) / radial
    return x, y


def ray_sphere_interval(origins: Tensor, directions: Tensor, center: Tensor, radius: float
                        ) -> tuple[Tensor, Tensor, Tensor]:
    """Intersect unit-direction rays with a sphere. Return ``(near, far, hit)``: distances along the
    ray of the entry and exit points (near clamped at 0 for rays starting inside) and a mask of the
    rays that meet the sphere in front of their origin."""
    oc = origins - center.to(origins)
    b = (oc * directions).sum(-1)
    # disc = r² − (squared distance from the centre to the ray), from the perpendicular part of
    # oc: equal to b² − (|oc|² − r²) for unit directions, but that form cancels catastrophically
    # for an origin far from a small sphere (float32 error ~ulp(|oc|²)/(2r) in √disc: 4e-5 for
    # r = 0.05 seen from 6), which put `near` inside a sphere the bound coincides with, and the
    # sphere tracer, starting there with d < −eps, marched through the object and missed it
    perp = oc - b[..., None] * directions
    disc = radius * radius - (perp * perp).sum(-1)
    hit = disc >= 0
    sq = torch.sqrt(disc.clamp_min(0))
    near = (-b - sq).clamp_min(0)
    far = -b + sq
    hit = hit & (far > 0)
    return near, far, hit
