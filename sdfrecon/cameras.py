"""Pinhole cameras, look-at and orbit poses, the NeRF/Blender convention, and ray generation.

Conventions. Camera-to-world matrices (``c2w``, 4×4) are stored in the OpenCV convention: the
camera's +x points right in the image, +y down and +z forward (the viewing direction). The
NeRF/Blender (OpenGL) convention used by ``transforms_*.json`` has +x right, +y up and the camera
looking down −z; :func:`blender_to_opencv` and :func:`opencv_to_blender` convert between the two
(they flip the camera's y and z axes and are their own inverse). Pixel (u, v) has its centre at
(u + 0.5, v + 0.5); u grows to the right, v downwards.

Config. A ``camera`` node is read into :class:`CameraSettings` (one class per ``kind``, the
defaults of its YAML) and a scene's ``view`` node into :class:`ViewSettings`; both check every
value and refuse unknown keys, naming the key (``camera.fov_deg``, ``scene.view.width``).
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import InitVar, dataclass, fields
from typing import Any, Sequence

import torch
from torch import Tensor

from sdfrecon.config import to_plain
from sdfrecon.errors import ConfigError, require_known, set_frozen

_FLIP_YZ = torch.diag(torch.tensor([1.0, -1.0, -1.0, 1.0], dtype=torch.float64))
_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


def blender_to_opencv(c2w: Tensor) -> Tensor:
    """Return the OpenCV-convention camera-to-world matrix of a Blender/NeRF one (…×4×4)."""
    return c2w @ _FLIP_YZ.to(c2w)


def opencv_to_blender(c2w: Tensor) -> Tensor:
    """Return the Blender/NeRF-convention camera-to-world matrix of an OpenCV one (…×4×4)."""
    return c2w @ _FLIP_YZ.to(c2w)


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


def orbit_poses(n_views: int, radius: float, elevation_deg: float = 30.0, up: str = "z",
                target: Sequence[float] = (0.0, 0.0, 0.0), start_azimuth_deg: float = 0.0) -> Tensor:
    """Return ``n_views`` OpenCV camera-to-world matrices (n×4×4, float64) evenly spaced in azimuth
    on a ring of ``radius`` around ``target``, raised by ``elevation_deg`` towards ``up``."""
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


# -- from config --------------------------------------------------------------------------------

def _count(key: str, value: object) -> int:
    """``value`` if it is a positive integer (not a bool), else a ConfigError naming ``key``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ConfigError(key, f"must be a positive integer, got {value!r}")
    return value


def _real(key: str, value: object, positive: bool = False) -> float:
    """``value`` as a finite float (> 0 when ``positive``), not a bool; else a ConfigError."""
    ok = not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value) \
        and (value > 0 or not positive)
    if not ok:
        raise ConfigError(key, f"expected a finite {'positive ' if positive else ''}number, got {value!r}")
    return float(value)  # type: ignore[arg-type]


def _point(key: str, value: object) -> tuple[float, float, float]:
    """``value`` as three finite floats (a point in world units), else a ConfigError."""
    try:
        p = tuple(float(x) for x in value)  # type: ignore[union-attr]
        ok = len(p) == 3 and all(math.isfinite(x) for x in p) and not isinstance(value, (str, bool))
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ConfigError(key, f"expected three finite numbers, got {value!r}")
    return p  # type: ignore[return-value]


@dataclass(frozen=True)
class ViewSettings:
    """A scene's default views (the ``scene.view`` node, which ``conf/camera/*.yaml`` and
    ``conf/dataset/synthetic.yaml`` interpolate): ``n_views`` cameras of ``width × height`` pixels
    with horizontal field of view ``fov_deg`` (degrees), on a ring of ``radius`` (world units)
    around ``target`` at ``elevation_deg`` (degrees above the plane perpendicular to ``up``, an
    axis name such as ``z`` or ``-y``, or a 3-vector). Defaults: ``conf/scene/torus.yaml``, the
    default scene. ``where`` is the node's key in errors (``scene.view.width``, ...)."""

    width: int = 256
    height: int = 256
    fov_deg: float = 60.0
    radius: float = 3.0
    elevation_deg: float = 30.0
    up: str | tuple[float, float, float] = "z"
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    n_views: int = 36
    where: InitVar[str] = "scene.view"

    def __post_init__(self, where: str) -> None:
        for name in ("width", "height", "n_views"):
            _count(f"{where}.{name}", getattr(self, name))
        fov = _real(f"{where}.fov_deg", self.fov_deg)
        if not 0.0 < fov < 180.0:
            raise ConfigError(f"{where}.fov_deg", f"must be in (0, 180) degrees, got {self.fov_deg!r}")
        set_frozen(self, "fov_deg", fov)
        set_frozen(self, "radius", _real(f"{where}.radius", self.radius, positive=True))
        set_frozen(self, "elevation_deg", _real(f"{where}.elevation_deg", self.elevation_deg))
        try:  # an axis name stays a name (the pose functions take either)
            axis_vector(self.up if isinstance(self.up, str) else list(self.up))
        except (ConfigError, TypeError, ValueError, RuntimeError):
            raise ConfigError(f"{where}.up", f"expected an axis name (x, y, z, optionally signed) or a "
                              f"non-zero 3-vector, got {self.up!r}") from None
        if not isinstance(self.up, str):
            set_frozen(self, "up", _point(f"{where}.up", self.up))
        set_frozen(self, "target", _point(f"{where}.target", self.target))

    @classmethod
    def from_config(cls, cfg: Any, where: str = "scene.view") -> "ViewSettings":
        """Build from a ``scene.view`` node (a dict or DictConfig); missing keys take the defaults,
        unknown keys are refused."""
        return cls(**_mapping(where, cfg, cls), where=where)


CAMERA_KINDS = ("orbit", "sphere", "fibonacci", "look_at")


@dataclass(frozen=True)
class CameraSettings(ViewSettings):
    """A ``camera`` node: ``kind`` picks the poses, the view fields (:class:`ViewSettings`) and
    ``focal`` (pixels; set, it wins over ``fov_deg``) the intrinsics.

    ``orbit``: ``n_views`` on a ring (``radius``, ``elevation_deg``, starting at
    ``start_azimuth_deg``); ``sphere`` and ``fibonacci``: a Fibonacci spiral over the band
    ``min_elevation_deg … max_elevation_deg`` (:func:`fibonacci_poses`); ``look_at``: one camera
    at ``eye``. Every kind takes every key (the ones its poses do not use are checked and
    ignored), so a kind can be switched on the command line. This class is the ``orbit`` kind with
    the defaults of ``conf/camera/orbit.yaml`` (its view from the default scene, ``torus``); the
    other kinds' classes (:data:`CAMERA_SETTINGS`) override the defaults their own YAML sets."""

    kind: str = "orbit"
    start_azimuth_deg: float = 0.0
    min_elevation_deg: float = -90.0
    max_elevation_deg: float = 90.0
    eye: tuple[float, float, float] = (3.0, 0.0, 1.5)
    focal: float | None = None
    where: InitVar[str] = "camera"

    def __post_init__(self, where: str) -> None:
        if self.kind != type(self).kind:  # (the class attribute: the kind's default)
            raise ConfigError(f"{where}.kind", f"expected {type(self).kind!r}, got {self.kind!r}")
        super().__post_init__(where)
        for name in ("start_azimuth_deg", "min_elevation_deg", "max_elevation_deg"):
            set_frozen(self, name, _real(f"{where}.{name}", getattr(self, name)))
        if not -90.0 <= self.min_elevation_deg <= self.max_elevation_deg <= 90.0:
            raise ConfigError(f"{where}.min_elevation_deg", f"need -90 ≤ min_elevation_deg ≤ max_elevation_deg "
                              f"≤ 90, got {self.min_elevation_deg}, {self.max_elevation_deg}")
        set_frozen(self, "eye", _point(f"{where}.eye", self.eye))
        if self.focal is not None:
            set_frozen(self, "focal", _real(f"{where}.focal", self.focal, positive=True))

    @classmethod
    def from_config(cls, cfg: Any, where: str = "camera") -> "CameraSettings":
        """Build from a ``camera`` node (a dict or DictConfig): the class of its ``kind`` (this
        class's kind when the node has none); missing keys take that kind's defaults, unknown keys
        are refused, errors name ``<where>.<key>``."""
        node = _mapping(where, cfg, CameraSettings)
        kind = node.get("kind", cls.kind)
        if not isinstance(kind, str) or kind not in CAMERA_SETTINGS:
            raise ConfigError(f"{where}.kind", f"unknown camera kind {kind!r}; expected orbit, sphere, "
                              "fibonacci or look_at")
        return CAMERA_SETTINGS[kind](**node, where=where)

    def poses(self) -> Tensor:
        """The camera-to-world matrices (n×4×4, float64, OpenCV axes) of this kind."""
        if self.kind == "orbit":
            return orbit_poses(self.n_views, self.radius, self.elevation_deg, self.up, list(self.target),
                               self.start_azimuth_deg)  # type: ignore[arg-type]
        if self.kind == "look_at":
            return look_at(list(self.eye), list(self.target), self.up)[None]
        return fibonacci_poses(self.n_views, self.radius, self.min_elevation_deg, self.max_elevation_deg,
                               self.up, list(self.target))


@dataclass(frozen=True)
class SphereCameraSettings(CameraSettings):
    """``kind: sphere``, with the defaults of ``conf/dataset/synthetic.yaml``'s camera block: 50
    views of 64² over the band −20° … 75°."""

    kind: str = "sphere"
    n_views: int = 50
    width: int = 64
    height: int = 64
    min_elevation_deg: float = -20.0
    max_elevation_deg: float = 75.0


@dataclass(frozen=True)
class FibonacciCameraSettings(CameraSettings):
    """``kind: fibonacci``: the whole view sphere unless a band is given (no YAML sets it)."""

    kind: str = "fibonacci"


@dataclass(frozen=True)
class LookAtCameraSettings(CameraSettings):
    """``kind: look_at``: one camera at ``eye`` (``conf/camera/look_at.yaml``)."""

    kind: str = "look_at"


#: each camera kind's settings class
CAMERA_SETTINGS: dict[str, type[CameraSettings]] = {
    "orbit": CameraSettings, "sphere": SphereCameraSettings, "fibonacci": FibonacciCameraSettings,
    "look_at": LookAtCameraSettings}


def _mapping(where: str, cfg: Any, cls: type) -> dict[str, Any]:
    """``cfg`` (a dict or DictConfig) as a plain dict whose keys are all fields of ``cls``."""
    cfg = to_plain(cfg)
    if not isinstance(cfg, Mapping):
        raise ConfigError(where, f"expected a mapping, got {cfg!r}")
    require_known(where, cfg, [f.name for f in fields(cls)])
    return dict(cfg)


def cameras_from_config(cfg: Any) -> list[Camera]:
    """Return the cameras a ``camera`` node describes (a dict, a DictConfig or
    :class:`CameraSettings`; see there for the kinds). Intrinsics come from ``focal`` (pixels)
    when set, else from ``fov_deg`` (horizontal); errors name ``camera.<key>``."""
    s = cfg if isinstance(cfg, CameraSettings) else CameraSettings.from_config(cfg)
    if s.focal is not None:
        return [Camera.from_focal(s.width, s.height, s.focal, p) for p in s.poses()]
    return [Camera.from_fov(s.width, s.height, s.fov_deg, p) for p in s.poses()]
