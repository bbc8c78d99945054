"""SDF primitives as batched kernels over packed parameter vectors.

Each primitive type has a fixed-width parameter vector and a kernel ``f(points, params)`` that
broadcasts: ``points`` (…, 3) and ``params`` (…, P) give distances (…) in world units. Batching
all primitives of one type into one tensor lets a scene of hundreds of primitives be evaluated
with a handful of tensor operations, and lets the culling grid gather per-point candidates.

Oriented primitives store a frame: centre ``c`` (3) and rotation ``R`` (3×3, row-major, local →
world), so a world point ``p`` is ``R^T (p − c)`` in local coordinates. All distances are exact
Euclidean SDFs (1-Lipschitz), which the sphere tracer and the culling bounds rely on.

Layouts (P):
    sphere  [c, radius]                       (4)
    box     [c, R, half_x, half_y, half_z]    (15)
    torus   [c, R, major, minor]              (14)  ring in the local xy-plane
    link    [c, R, half_length, major, minor] (15)  torus elongated along local y (a chain link)
    capsule [a, b, radius]                    (7)   segment a–b swept by a sphere
    plane   [normal, offset]                  (4)   points with normal·p = offset; bounded by none
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import torch
from torch import Tensor

# tiny added under square roots so gradients stay finite on symmetry axes (bias ~1e-10)
_SQRT_EPS = 1e-20


def _norm(x: Tensor) -> Tensor:
    return torch.sqrt((x * x).sum(-1) + _SQRT_EPS)


def _hypot(a: Tensor, b: Tensor) -> Tensor:
    return torch.sqrt(a * a + b * b + _SQRT_EPS)


def _to_local(points: Tensor, params: Tensor) -> Tensor:
    """World points (…, 3) → local coordinates (…, 3) of frames packed in ``params[..., :12]``."""
    q = points - params[..., 0:3]
    rot = params[..., 3:12].unflatten(-1, (3, 3))
    return (q.unsqueeze(-1) * rot).sum(-2)  # q_j R_ji = (R^T q)_i


def sdf_sphere(points: Tensor, params: Tensor) -> Tensor:
    """Distance to spheres ``[c, radius]``."""
    return _norm(points - params[..., 0:3]) - params[..., 3]


def sdf_box(points: Tensor, params: Tensor) -> Tensor:
    """Distance to oriented boxes ``[c, R, half extents]``."""
    q = _to_local(points, params).abs() - params[..., 12:15]
    outside = _norm(q.clamp_min(0.0))
    inside = q.amax(-1).clamp_max(0.0)
    return outside + inside


def sdf_torus(points: Tensor, params: Tensor) -> Tensor:
    """Distance to tori ``[c, R, major, minor]`` whose ring lies in the local xy-plane."""
    p = _to_local(points, params)
    ring = _hypot(p[..., 0], p[..., 1]) - params[..., 12]
    return _hypot(ring, p[..., 2]) - params[..., 13]


def sdf_link(points: Tensor, params: Tensor) -> Tensor:
    """Distance to chain links ``[c, R, half_length, major, minor]``: a torus in the local xy-plane
    cut along x = 0 and stretched by ``2·half_length`` along y."""
    p = _to_local(points, params)
    y = (p[..., 1].abs() - params[..., 12]).clamp_min(0.0)
    ring = _hypot(p[..., 0], y) - params[..., 13]
    return _hypot(ring, p[..., 2]) - params[..., 14]


def sdf_capsule(points: Tensor, params: Tensor) -> Tensor:
    """Distance to capsules ``[a, b, radius]``."""
    a, b = params[..., 0:3], params[..., 3:6]
    pa, ba = points - a, b - a
    h = ((pa * ba).sum(-1) / (ba * ba).sum(-1).clamp_min(1e-30)).clamp(0.0, 1.0)
    return _norm(pa - ba * h.unsqueeze(-1)) - params[..., 6]


def sdf_plane(points: Tensor, params: Tensor) -> Tensor:
    """Signed distance to planes ``[normal, offset]`` (normal of unit length), positive on the
    side the normal points to."""
    return (points * params[..., 0:3]).sum(-1) - params[..., 3]


@dataclass(frozen=True)
class PrimitiveType:
    """A primitive type: its kernel, parameter width and the names of its config fields."""

    name: str
    kernel: Callable[[Tensor, Tensor], Tensor]
    width: int


PRIMITIVE_TYPES: dict[str, PrimitiveType] = {
    t.name: t for t in (
        PrimitiveType("sphere", sdf_sphere, 4),
        PrimitiveType("box", sdf_box, 15),
        PrimitiveType("torus", sdf_torus, 14),
        PrimitiveType("link", sdf_link, 15),
        PrimitiveType("capsule", sdf_capsule, 7),
        PrimitiveType("plane", sdf_plane, 4),
    )
}


@dataclass
class Primitive:
    """One primitive: its type, packed parameters (float64, world coordinates) and RGB colour."""

    type: str
    params: Tensor
    color: tuple[float, float, float] = (0.8, 0.8, 0.8)
    name: str = ""
    bound_center: Tensor | None = field(default=None, repr=False)
    bound_radius: float = math.inf

    def sdf(self, points: Tensor) -> Tensor:
        """Return signed distances (N,) of world points (N, 3) to this primitive."""
        return PRIMITIVE_TYPES[self.type].kernel(points, self.params.to(points))

    @property
    def bounded(self) -> bool:
        """Whether the primitive has a finite bounding sphere (every type but the plane)."""
        return math.isfinite(self.bound_radius)


def _frame(center: Tensor, rot: Tensor) -> list[float]:
    return center.tolist() + rot.reshape(-1).tolist()


def make_sphere(center: Tensor, radius: float) -> tuple[Tensor, Tensor, float]:
    """Return (params, bounding centre, bounding radius) of a sphere."""
    return torch.tensor(center.tolist() + [radius], dtype=torch.float64), center, float(radius)


def make_box(center: Tensor, rot: Tensor, half: Tensor) -> tuple[Tensor, Tensor, float]:
    """Return (params, bounding centre, bounding radius) of an oriented box."""
    return (torch.tensor(_frame(center, rot) + half.tolist(), dtype=torch.float64), center,
            float(half.norm()))


def make_torus(center: Tensor, rot: Tensor, major: float, minor: float) -> tuple[Tensor, Tensor, float]:
    """Return (params, bounding centre, bounding radius) of a torus."""
    return (torch.tensor(_frame(center, rot) + [major, minor], dtype=torch.float64), center,
            float(major + minor))


def make_link(center: Tensor, rot: Tensor, half_length: float, major: float, minor: float
              ) -> tuple[Tensor, Tensor, float]:
    """Return (params, bounding centre, bounding radius) of a chain link."""
    return (torch.tensor(_frame(center, rot) + [half_length, major, minor], dtype=torch.float64),
            center, float(math.hypot(half_length + major, 0.0) + minor))


def make_capsule(a: Tensor, b: Tensor, radius: float) -> tuple[Tensor, Tensor, float]:
    """Return (params, bounding centre, bounding radius) of a capsule."""
    return (torch.tensor(a.tolist() + b.tolist() + [radius], dtype=torch.float64), (a + b) / 2,
            float((b - a).norm() / 2 + radius))


def make_plane(normal: Tensor, offset: float) -> tuple[Tensor, Tensor | None, float]:
    """Return (params, None, inf) of a plane; the normal is normalised."""
    n = normal / normal.norm()
    return torch.tensor(n.tolist() + [offset], dtype=torch.float64), None, math.inf
