"""Render a camera view of an SDF scene by sphere tracing: colour, depth, normals, mask."""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from sdfrecon.config.device import synchronize
from sdfrecon.config.errors import ConfigError, require_flags
from sdfrecon.geometry.camera import Camera, ray_sphere_interval
from sdfrecon.render.shading import SHADINGS, shade
from sdfrecon.render.sphere_tracing import TraceResult, sphere_trace
from sdfrecon.scenes.scene import Scene


def _triple(value: Any, field: str) -> tuple[float, float, float]:
    """Validate a 3-vector of finite numbers; return it as a tuple of floats."""
    try:
        vals = [float(x) for x in value]
        ok = len(vals) == 3 and all(math.isfinite(v) for v in vals) and \
            not any(isinstance(x, bool) for x in value)
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ConfigError(field, f"expected three finite numbers, got {value!r}")
    return tuple(vals)  # type: ignore[return-value]


@dataclass
class SurfaceRenderOptions:
    """Settings of the sphere-tracing renderer (see ``conf/renderer/sphere_tracer.yaml``)."""

    eps: float = 1e-5
    max_iters: int = 128
    compaction: bool = True
    culling: bool = True
    cull_grid: int = 32
    normals: str = "autograd"
    shading: str = "lambert"
    ambient: float = 0.25
    light_dir: tuple[float, float, float] | None = (0.5, -0.4, 1.0)  # None: headlight
    background: tuple[float, float, float] = (1.0, 1.0, 1.0)
    color: bool = True  # False: geometry only (depth, mask, iterations); skips normals and shading

    def __post_init__(self) -> None:
        mi = self.max_iters
        if isinstance(mi, bool) or not isinstance(mi, int) or mi <= 0:
            raise ConfigError("renderer.max_iters", f"must be a positive integer, got {mi!r}")
        eps = self.eps
        if isinstance(eps, bool) or not isinstance(eps, (int, float)) or not (0 < eps < math.inf):
            raise ConfigError("renderer.eps", f"must be a positive finite number, got {eps!r}")
        require_flags(self, "renderer.")
        if self.normals not in ("autograd", "central"):
            raise ConfigError("renderer.normals", f"expected autograd or central, got {self.normals!r}")
        if self.shading not in SHADINGS:
            raise ConfigError("renderer.shading", f"expected one of {SHADINGS}, got {self.shading!r}")
        if isinstance(self.cull_grid, bool) or not isinstance(self.cull_grid, int) or self.cull_grid < 1:
            raise ConfigError("renderer.cull_grid", f"must be a positive integer, got {self.cull_grid!r}")
        amb = self.ambient
        if isinstance(amb, bool) or not isinstance(amb, (int, float)) or not 0.0 <= amb <= 1.0:
            raise ConfigError("renderer.ambient", f"must be a number in [0, 1], got {amb!r}")
        self.background = _triple(self.background, "renderer.background")
        if not all(0.0 <= c <= 1.0 for c in self.background):
            raise ConfigError("renderer.background", f"RGB components must lie in [0, 1], got {self.background!r}")
        if self.light_dir is not None:
            self.light_dir = _triple(self.light_dir, "renderer.light_dir")
            if math.hypot(*self.light_dir) == 0:
                raise ConfigError("renderer.light_dir", "must be a non-zero direction")

    @classmethod
    def from_config(cls, cfg: Any) -> "SurfaceRenderOptions":
        """Build options from a mapping, ignoring keys that are not options (e.g. ``name``)."""
        keys = cls.__dataclass_fields__.keys()
        kw = {k: cfg[k] for k in keys if k in cfg and cfg[k] is not None}
        unknown = set(cfg) - set(keys) - {"name"}
        if unknown:
            raise ConfigError("renderer", f"unknown option(s) {sorted(unknown)}; expected {sorted(keys)}")
        return cls(**kw)


@dataclass
class SurfaceRender:
    """One rendered view. Images are (H, W, C) tensors on the CPU: ``rgb`` in [0, 1], ``depth``
    (distance along each pixel's ray, world units, 0 where missed), ``normal`` (world, unit),
    ``mask`` (bool), ``iterations`` (int32); ``trace`` keeps the per-ray result; ``seconds`` is
    the wall time of tracing and shading."""

    rgb: Tensor | None
    depth: Tensor
    normal: Tensor | None
    mask: Tensor
    iterations: Tensor
    trace: TraceResult
    seconds: float


def trace_camera(scene: Scene, camera: Camera, opts: SurfaceRenderOptions) -> tuple[TraceResult, Tensor]:
    """Trace the rays of ``camera`` through ``scene``; return the result and the ray directions."""
    o, d = camera.rays(device=scene.device)
    near, far, inside = ray_sphere_interval(o, d, scene.bound_center.float(), scene.bound_radius)
    if opts.culling and scene.grid is None and len(scene) > 1:
        scene.build_grid(opts.cull_grid)
    def field(p: Tensor) -> Tensor:
        return scene.sdf(p, cull=opts.culling)
    res = sphere_trace(field, o, d, near, far, eps=opts.eps, max_iters=opts.max_iters,
                       compact=opts.compaction, active=inside)
    return res, d


def render_surface(scene: Scene, camera: Camera, opts: SurfaceRenderOptions) -> SurfaceRender:
    """Sphere-trace and shade one view of ``scene``; see :class:`SurfaceRender` for the outputs."""
    synchronize(scene.device)
    t0 = time.perf_counter()
    res, dirs = trace_camera(scene, camera, opts)
    h, w = camera.height, camera.width
    rgb = normal = None
    if opts.color:
        idx = res.hit.nonzero().squeeze(-1)
        bg = torch.tensor(opts.background, dtype=torch.float32, device=scene.device)
        rgb_flat = bg.expand(h * w, 3).clone()
        n_flat = torch.zeros(h * w, 3, device=scene.device)
        if idx.numel():
            pts = res.points[idx]
            n = scene.normals(pts, method=opts.normals, cull=opts.culling)
            _, prim = scene.query(pts, cull=opts.culling)
            light = torch.tensor(opts.light_dir, device=scene.device) if opts.light_dir else None
            rgb_flat[idx] = shade(opts.shading, n, dirs[idx], scene.colors[prim], pts, light,
                                  opts.ambient, (scene.bound_center, scene.bound_radius))
            n_flat[idx] = n
        rgb, normal = rgb_flat.reshape(h, w, 3).cpu(), n_flat.reshape(h, w, 3).cpu()
    synchronize(scene.device)
    seconds = time.perf_counter() - t0
    depth = torch.where(res.hit, res.depth, 0.0).reshape(h, w).cpu()
    return SurfaceRender(rgb, depth, normal, res.hit.reshape(h, w).cpu(),
                         res.iterations.reshape(h, w).cpu(), res, seconds)
