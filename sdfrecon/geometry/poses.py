"""Camera poses: look-at matrices and the view sets the datasets and scenes use (a ring of
``orbit_poses``, Fibonacci spheres and bands, ``sphere_poses``), OpenCV camera-to-world matrices
(4×4, float64; see :mod:`sdfrecon.geometry.camera` for the conventions), and up axes by name.
"""
from __future__ import annotations

import math
from typing import Sequence

import torch
from torch import Tensor

from sdfrecon.config.errors import ConfigError

_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


def axis_vector(up: str | Sequence[float]) -> Tensor:
    """Return a unit float64 3-vector for an axis name (``x``, ``y``, ``z``, ``-z`` …) or a vector."""
    if isinstance(up, str):
        sign = -1.0 if up.startswith("-") else 1.0
        key = up.lstrip("+-").lower()
        if key not in _AXES:
            raise ConfigError("camera.up", f"unknown axis {up!r}; expected x, y, z (optionally signed)")
        v = torch.tensor(_AXES[key], dtype=torch.float64) * sign
    else:
        v = torch.as_tensor(list(up), dtype=torch.float64)
        if v.shape != (3,) or not torch.isfinite(v).all() or v.norm() == 0:
            raise ConfigError("camera.up", f"expected a non-zero 3-vector, got {list(up)!r}")
    return v / v.norm()


def look_at(eye: Sequence[float] | Tensor, target: Sequence[float] | Tensor = (0.0, 0.0, 0.0),
            up: str | Sequence[float] = "z") -> Tensor:
    """Return the OpenCV camera-to-world matrix (4×4, float64) of a camera at ``eye`` looking at
    ``target``, with the image's up direction as close to ``up`` as possible."""
    eye_t = torch.as_tensor(eye, dtype=torch.float64).reshape(3)
    target_t = torch.as_tensor(target, dtype=torch.float64).reshape(3)
    up_t = axis_vector(up) if isinstance(up, str) else axis_vector(list(map(float, up)))
    forward = target_t - eye_t
    if forward.norm() < 1e-12:
        raise ConfigError("camera", "eye and target coincide")
    forward = forward / forward.norm()
    right = torch.linalg.cross(forward, up_t)
    if right.norm() < 1e-9:  # looking along the up axis: pick any perpendicular right vector
        helper = torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64)
        if abs(float(forward @ helper)) > 0.9:
            helper = torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64)
        right = torch.linalg.cross(forward, helper)
    right = right / right.norm()
    down = torch.linalg.cross(forward, right)
    c2w = torch.eye(4, dtype=torch.float64)
    c2w[:3, 0], c2w[:3, 1], c2w[:3, 2], c2w[:3, 3] = right, down, forward, eye_t
    return c2w


def _up_frame(up: str | Sequence[float]) -> tuple[Tensor, Tensor, Tensor]:
    """Return an orthonormal frame ``(a, b, up)`` (float64 3-vectors): a and b span the plane
    perpendicular to the ``up`` axis (an axis name or a 3-vector; rings of cameras lie in it)."""
    up_v = axis_vector(up)
    helper = torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64)
    if abs(float(up_v @ helper)) > 0.9:
        helper = torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64)
    a = helper - (helper @ up_v) * up_v
    a = a / a.norm()
    return a, torch.linalg.cross(up_v, a), up_v


def orbit_poses(n_views: int, radius: float, elevation_deg: float = 30.0, up: str | Sequence[float] = "z",
                target: Sequence[float] = (0.0, 0.0, 0.0), start_azimuth_deg: float = 0.0) -> Tensor:
    """Return ``n_views`` OpenCV camera-to-world matrices (n×4×4, float64) evenly spaced in azimuth
    on a ring of ``radius`` around ``target``, raised by ``elevation_deg`` towards ``up`` (an axis
    name or a 3-vector)."""
    if int(n_views) < 1:
        raise ConfigError("camera.n_views", f"must be at least 1, got {n_views}")
    if not radius > 0:
        raise ConfigError("camera.radius", f"must be positive, got {radius}")
    a, b, up_v = _up_frame(up)
    tgt = torch.as_tensor(target, dtype=torch.float64)
    el = math.radians(elevation_deg)
    poses = []
    for i in range(int(n_views)):
        az = math.radians(start_azimuth_deg) + 2.0 * math.pi * i / int(n_views)
        eye = tgt + radius * (math.cos(el) * (math.cos(az) * a + math.sin(az) * b) + math.sin(el) * up_v)
        poses.append(look_at(eye, tgt, up_v.tolist()))
    return torch.stack(poses)


def fibonacci_poses(n_views: int, radius: float, min_elevation_deg: float = -90.0,
                    max_elevation_deg: float = 90.0, up: str | Sequence[float] = "z",
                    target: Sequence[float] = (0.0, 0.0, 0.0)) -> Tensor:
    """Return ``n_views`` OpenCV camera-to-world matrices (n×4×4, float64) on a Fibonacci spiral
    over the sphere of ``radius`` (world units) around ``target``, all looking at ``target`` with
    the image's up as close to ``up`` (an axis name or a 3-vector) as possible.

    Elevations are measured from the plane perpendicular to ``up`` (degrees, +90 along ``up``);
    the cameras are restricted to the band ``min_elevation_deg … max_elevation_deg`` (the whole
    sphere by default). View i sits at height ``z_i = z0 + (z1 − z0)·(i + ½)/n`` along ``up``
    (``z = sin(elevation)``: uniform in height is uniform in area) and azimuth ``i·π(3 − √5)``
    (the golden angle), so the spacing is near-equal-area and a fixed function of the arguments."""
    if isinstance(n_views, bool) or int(n_views) < 1:
        raise ConfigError("camera.n_views", f"must be at least 1, got {n_views}")
    if not radius > 0:
        raise ConfigError("camera.radius", f"must be positive, got {radius}")
    if not -90.0 <= min_elevation_deg <= max_elevation_deg <= 90.0:
        raise ConfigError("camera.min_elevation_deg", f"need -90 ≤ min ≤ max ≤ 90, got "
                          f"{min_elevation_deg}, {max_elevation_deg}")
    a, b, up_v = _up_frame(up)
    tgt = torch.as_tensor(target, dtype=torch.float64)
    z0, z1 = math.sin(math.radians(min_elevation_deg)), math.sin(math.radians(max_elevation_deg))
    golden = math.pi * (3.0 - math.sqrt(5.0))
    poses = []
    n = int(n_views)
    for i in range(n):
        z = z0 + (z1 - z0) * (i + 0.5) / n  # uniform in height = uniform in area on the band
        az = golden * i
        rho = math.sqrt(max(1.0 - z * z, 0.0))
        eye = tgt + radius * (rho * (math.cos(az) * a + math.sin(az) * b) + z * up_v)
        poses.append(look_at(eye, tgt, up_v.tolist()))
    return torch.stack(poses)


def sphere_poses(n_views: int, radius: float, min_elevation_deg: float = -10.0,
                 max_elevation_deg: float = 70.0, up: str = "z",
                 target: Sequence[float] = (0.0, 0.0, 0.0)) -> Tensor:
    """Return ``n_views`` OpenCV camera-to-world matrices (n×4×4, float64) spread evenly over the
    band of a sphere of ``radius`` around ``target`` between two elevations (a Fibonacci spiral:
    equal-area spacing, a fixed function of its arguments), all looking at ``target``: the
    :func:`fibonacci_poses` with a band from −10° to 70° by default."""
    return fibonacci_poses(n_views, radius, min_elevation_deg, max_elevation_deg, up, target)
