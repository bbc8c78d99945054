"""Multi-view images of a triangle mesh, rendered off-screen by VTK (pyvista), with exact cameras.

:func:`render_mesh_views` renders a :class:`~sdfrecon.geometry.mesh.Mesh` from
:class:`~sdfrecon.geometry.camera.Camera` poses into a :class:`~sdfrecon.data.multiview.MultiViewDataset`
whose pixels line up exactly with :meth:`Camera.rays` (tested against analytic ray–sphere coverage).

Shading. Phong (``ambient``, ``diffuse``, ``specular``, ``specular_power``) under two directional
lights fixed in the world (VTK *scene lights*, the same in every view; they do not move with the
camera): a key light from ``light_dir`` and a weaker fill light from the opposite side, both given
in the frame ``(a, b, up)`` of the ``up`` axis so a y-up mesh is lit like a z-up one. The specular
term makes the radiance view-dependent, on purpose. Surfaces take the material ``color`` or the
mesh's vertex colours (``Mesh.colors``, 8-bit RGB) when it has them and ``vertex_colors`` is on; ``smooth_shading=False`` (the default)
shades every triangle flat so flat faces look flat.

Cameras. A camera (OpenCV convention: +x right, +y down, +z forward; pixel centres at
``(u + ½, v + ½)``) becomes a VTK camera at the same centre looking along its +z, with view-up
−y and vertical view angle ``2·atan(H / (2·fy))``; VTK's perspective projection has its principal
point at the image centre and square pixels, so ``cx = W/2``, ``cy = H/2`` and ``fx = fy`` are
required (a clear :class:`ConfigError` otherwise). Near/far planes bracket the mesh's bounding
sphere. VTK's images start at the bottom row; pyvista's screenshot and depth readers flip them
to the top-row-first order of :meth:`Camera.rays`.

Textured meshes. :func:`render_textured_views` draws a mesh with UVs and a texture unlit (each
pixel the filtered texel: a texture baked with its shading in it, as ``task=export`` writes one)
through the same cameras, supersampling and compositing, to score an export against a dataset's views.

Anti-aliasing and soft masks. Each view is rendered with multisampling off at ``supersample``
(s, default 3) times its size; the high-resolution coverage is where the depth buffer holds
geometry (pyvista's ``get_image_depth`` gives NaN on the background), the colour is composited
onto ``background`` there, and both are box-averaged over s×s blocks: the stored mask is the
share of each pixel's s² sub-samples the mesh covers, and the image is ``mask·colour + (1 −
mask)·background``, the same supersampling the analytic coverage of :meth:`Camera.rays` at s× size
gives.

Cache. Renders are cached as ``.npz`` (``cache_dir``, default ``~/.cache/sdfrecon/multiview``)
under a SHA-256 key of the mesh's vertex, face and colour bytes, every render option, every
camera (size, intrinsics, pose) and the VTK version; written atomically.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from sdfrecon.config.errors import ConfigError
from sdfrecon.data.image_cache import DEFAULT_CACHE_DIR
from sdfrecon.data.kinds import _vec3, as_settings
from sdfrecon.data.multiview import MultiViewDataset
from sdfrecon.data.scene_bounds import BOUND_MARGIN
from sdfrecon.data.settings import MeshCameraSettings, MeshRenderOptions, MeshViewsSettings
from sdfrecon.geometry.camera import Camera
from sdfrecon.geometry.mesh import Mesh
from sdfrecon.geometry.poses import _up_frame, fibonacci_poses, orbit_poses
from sdfrecon.records.atomic import atomic_file

CACHE_VERSION = 1


# -- cameras --------------------------------------------------------------------------------------

def bounding_sphere(mesh: Mesh) -> tuple[np.ndarray, float]:
    """Return the centre (3,) of the mesh's axis-aligned bounding box and half its diagonal."""
    lo, hi = mesh.vertices.min(0), mesh.vertices.max(0)
    return (lo + hi) / 2.0, float(np.linalg.norm(hi - lo)) / 2.0


def mesh_view_cameras(cam_cfg: Any, center: Sequence[float], half_diagonal: float,
                      up: Sequence[float] | str = (0.0, 0.0, 1.0), field_prefix: str = "dataset.camera"
                      ) -> list[Camera]:
    """Return the cameras of a ``dataset.camera`` block (a dict, DictConfig or
    :class:`~sdfrecon.data.settings.MeshCameraSettings`, which lists the keys and their defaults)
    around a mesh's bounding sphere (centre ``center``, radius ``half_diagonal``, world units),
    all looking at the centre from distance ``radius_factor × half_diagonal`` with horizontal
    field of view ``fov_deg`` over ``width × height`` pixels: ``kind: fibonacci`` on a Fibonacci
    spiral (:func:`~sdfrecon.geometry.poses.fibonacci_poses`) within the elevation band (degrees from the
    plane perpendicular to ``up``), ``kind: ring`` evenly in azimuth at ``elevation_deg``. Errors
    name the field under ``field_prefix``."""
    s = cam_cfg if isinstance(cam_cfg, MeshCameraSettings) else MeshCameraSettings.from_config(cam_cfg, field_prefix)
    if not half_diagonal > 0:
        raise ConfigError("dataset.path", "the mesh has an empty bounding box")
    up_v = list(_vec3(up, "dataset.up"))
    dist = s.radius_factor * float(half_diagonal)
    tgt = [float(c) for c in center]
    if s.kind == "fibonacci":
        poses = fibonacci_poses(s.n_views, dist, s.min_elevation_deg, s.max_elevation_deg, up_v, tgt)
    else:
        poses = orbit_poses(s.n_views, dist, s.elevation_deg, up_v, tgt, s.start_azimuth_deg)  # type: ignore[arg-type]
    return [Camera.from_fov(s.width, s.height, s.fov_deg, p) for p in poses]


def _check_camera(cam: Camera, i: int, field_prefix: str) -> None:
    """Raise unless VTK's camera model can reproduce ``cam`` exactly (see the module docstring)."""
    if abs(cam.cx - cam.width / 2.0) > 1e-6 * cam.width or abs(cam.cy - cam.height / 2.0) > 1e-6 * cam.height:
        raise ConfigError(f"{field_prefix}.cx/cy", f"view {i}: principal point ({cam.cx:g}, {cam.cy:g}) is "
                          f"not the image centre ({cam.width / 2:g}, {cam.height / 2:g}); the VTK renderer "
                          "needs a centred principal point")
    if abs(cam.fx - cam.fy) > 1e-6 * cam.fy:
        raise ConfigError(f"{field_prefix}.fx/fy", f"view {i}: fx = {cam.fx:g} ≠ fy = {cam.fy:g}; the VTK "
                          "renderer needs square pixels")
    r = cam.c2w[:3, :3].double()
    if not torch.allclose(r.T @ r, torch.eye(3, dtype=torch.float64), atol=1e-6) or float(torch.det(r)) < 0:
        raise ConfigError(f"{field_prefix}.c2w", f"view {i}: the rotation is not orthonormal and "
                          "right-handed")


# -- rendering ------------------------------------------------------------------------------------

def _poly(mesh: Mesh, opts: MeshRenderOptions):
    """The pyvista PolyData to draw: no normals for flat shading (VTK then shades per triangle),
    the mesh's own normals (or none, pyvista computes them) for smooth shading; vertex colours as
    uint8 ``rgb`` point data when used."""
    import pyvista as pv

    faces = np.hstack([np.full((mesh.n_faces, 1), 3, dtype=np.int64), mesh.faces]).reshape(-1)
    poly = pv.PolyData(np.asarray(mesh.vertices, dtype=np.float64), faces)
    if opts.smooth_shading and mesh.normals is not None:
        poly.point_data["Normals"] = np.asarray(mesh.normals, dtype=np.float32)
        poly.point_data.active_normals_name = "Normals"
    colors = mesh.colors
    if opts.vertex_colors and colors is not None:
        c = np.asarray(colors)[:, :3]
        if c.dtype != np.uint8:  # Mesh keeps uint8 RGB; accept floats in [0, 1] too
            c = np.rint(np.clip(c.astype(np.float64) * (255.0 if c.max(initial=0) <= 1.0 else 1.0), 0, 255))
        poly.point_data["rgb"] = c.astype(np.uint8)
    return poly


def _lights(pv: Any, center: np.ndarray, radius: float, opts: MeshRenderOptions) -> list:
    """The key and fill directional lights, fixed in world coordinates (VTK scene lights)."""
    a, b, up = (t.numpy() for t in _up_frame(list(opts.up)))
    k = np.asarray(opts.light_dir)
    key = k[0] * a + k[1] * b + k[2] * up
    key /= np.linalg.norm(key)
    fill = -key  # straight opposite the key: views from below are not lit by the ambient term alone
    out = []
    for d, intensity in ((key, 1.0), (fill, opts.fill_intensity)):
        if intensity <= 0:
            continue
        out.append(pv.Light(position=tuple(center + 10.0 * radius * d), focal_point=tuple(center),
                            light_type="scene light", intensity=float(intensity), positional=False))
    return out


def _block_mean(a: np.ndarray, s: int) -> np.ndarray:
    """Box-average an (H·s, W·s[, C]) array over s×s blocks → (H, W[, C])."""
    if s == 1:
        return a
    h, w = a.shape[0] // s, a.shape[1] // s
    return a.reshape(h, s, w, s, *a.shape[2:]).mean(axis=(1, 3))


def _render_arrays(mesh: Mesh, cameras: Sequence[Camera], opts: MeshRenderOptions, center: np.ndarray,
                   radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Render every camera; return images (N, H, W, 3) and coverage masks (N, H, W), float32."""
    from sdfrecon.render.viz import _pyvista

    pv = _pyvista()
    pl = _plotter(pv, cameras[0], opts.supersample, opts.background)
    try:
        for light in _lights(pv, center, radius, opts):
            pl.add_light(light)
        poly = _poly(mesh, opts)
        kw: dict[str, Any] = dict(ambient=opts.ambient, diffuse=opts.diffuse, specular=opts.specular,
                                  specular_power=opts.specular_power, smooth_shading=opts.smooth_shading,
                                  show_scalar_bar=False, lighting=True)
        if "rgb" in poly.point_data:
            kw.update(scalars="rgb", rgb=True)
        else:
            kw.update(color=tuple(opts.color))
        pl.add_mesh(poly, **kw)
        return _shoot(pl, cameras, center, radius, opts.supersample, opts.background)
    finally:
        pl.close()


def _plotter(pv: Any, cam0: Camera, s: int, background: Sequence[float]) -> Any:
    """An off-screen plotter of ``s``× the cameras' size, no lights, multisampling off (binary
    sub-samples: coverage comes from our own averaging), on ``background``."""
    pl = pv.Plotter(off_screen=True, window_size=[cam0.width * s, cam0.height * s], lighting="none")
    pl.ren_win.SetMultiSamples(0)
    pl.disable_anti_aliasing()
    pl.set_background(tuple(background))
    return pl


def _shoot(pl: Any, cameras: Sequence[Camera], center: np.ndarray, radius: float, s: int,
           background: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """Render what ``pl`` holds from every camera (the OpenCV → VTK conversion of the module
    docstring; near/far bracket the sphere ``center``, ``radius``) at ``s``× and box-average:
    images (N, H, W, 3) composited on ``background`` and coverage masks (N, H, W), float32."""
    hs, ws = cameras[0].height * s, cameras[0].width * s
    bg = np.asarray(background, np.float32)
    imgs, masks = [], []
    for cam in cameras:
        c2w = cam.c2w.double().numpy()
        pos, down, fwd = c2w[:3, 3], c2w[:3, 1], c2w[:3, 2]
        dist = float(np.linalg.norm(center - pos))
        focus = pos + fwd * max(float(np.dot(center - pos, fwd)), 1e-3 * max(dist, 1e-9))
        pl.camera_position = [tuple(pos), tuple(focus), tuple(-down)]
        pl.camera.view_angle = math.degrees(2.0 * math.atan(0.5 * cam.height / cam.fy))
        near = max(dist - 1.02 * radius, 1e-4 * max(dist, radius))
        pl.camera.clipping_range = (near, dist + 1.02 * radius)
        pl.render()  # screenshot() alone reuses the last rendered frame (first frame: it renders)
        rgb = np.asarray(pl.screenshot(return_img=True))[..., :3].astype(np.float32) / 255.0
        depth = np.asarray(pl.get_image_depth(fill_value=np.nan, reset_camera_clipping_range=False))
        if rgb.shape[:2] != (hs, ws) or depth.shape[:2] != (hs, ws):
            raise RuntimeError(f"VTK returned a {rgb.shape[1]}×{rgb.shape[0]} image for a "
                               f"{ws}×{hs} window")
        cov = np.isfinite(depth).astype(np.float32)
        rgb = rgb * cov[..., None] + bg * (1.0 - cov[..., None])
        imgs.append(_block_mean(rgb, s))
        masks.append(_block_mean(cov, s))
    return np.clip(np.stack(imgs), 0.0, 1.0).astype(np.float32), np.stack(masks).astype(np.float32)


def render_textured_views(vertices: np.ndarray, faces: np.ndarray, uv: np.ndarray, texture: np.ndarray,
                          cameras: Sequence[Camera], background: Sequence[float] = (1.0, 1.0, 1.0),
                          supersample: int = 3, field_prefix: str = "cameras") -> tuple[np.ndarray, np.ndarray]:
    """Render a textured mesh unlit (each pixel the bilinearly filtered texel: a texture baked
    with its shading in it) from ``cameras`` with VTK, pixel-aligned with :meth:`Camera.rays` as
    :func:`render_mesh_views` (the same camera conversion, supersampling and compositing on
    ``background``). ``vertices`` (V, 3) in the cameras' world, ``faces`` (F, 3), ``uv`` (V, 2) with
    v up ((0, 0) the image's bottom-left: glTF/OBJ as trimesh reads them), ``texture`` (S, T, 3)
    uint8, rows top first. Returns images (N, H, W, 3) and coverage masks (N, H, W), float32 in
    [0, 1]. Cameras must share one size, a centred principal point and square pixels (a
    :class:`ConfigError` naming ``<field_prefix>`` otherwise)."""
    from sdfrecon.render.viz import _pyvista

    if not cameras:
        raise ConfigError(field_prefix, "no cameras to render")
    if len({(c.width, c.height) for c in cameras}) != 1:
        raise ConfigError(field_prefix, "all views must share one image size")
    for i, c in enumerate(cameras):
        _check_camera(c, i, field_prefix)
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if not len(f):
        raise ValueError("render_textured_views: the mesh has no triangles")
    lo, hi = v.min(0), v.max(0)
    center, half = (lo + hi) / 2.0, max(float(np.linalg.norm(hi - lo)) / 2.0, 1e-9)
    pv = _pyvista()
    pl = _plotter(pv, cameras[0], supersample, background)
    try:
        poly = pv.PolyData(v, np.hstack([np.full((len(f), 1), 3, dtype=np.int64), f]).reshape(-1))
        poly.active_texture_coordinates = np.asarray(uv, dtype=np.float32)
        # (pyvista turns an array's rows, top first, to VTK's bottom-first origin itself)
        tex = pv.Texture(np.ascontiguousarray(np.asarray(texture, dtype=np.uint8)[..., :3]))
        tex.interpolate = True
        # lighting off: the colour is the texel's times white, no shading added on top
        pl.add_mesh(poly, texture=tex, color="white", lighting=False, show_scalar_bar=False)
        return _shoot(pl, cameras, center, half, supersample, background)
    finally:
        pl.close()


def _cache_key(mesh: Mesh, cameras: Sequence[Camera], opts: MeshRenderOptions, center: np.ndarray,
               radius: float) -> str:
    import vtk

    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    if mesh.colors is not None:
        h.update(b"colors" + np.ascontiguousarray(mesh.colors, dtype=np.float64).tobytes())
    if opts.smooth_shading and mesh.normals is not None:
        h.update(b"normals" + np.ascontiguousarray(mesh.normals, dtype=np.float64).tobytes())
    for c in cameras:
        h.update(np.asarray([c.width, c.height, c.fx, c.fy, c.cx, c.cy], np.float64).tobytes())
        h.update(np.ascontiguousarray(c.c2w.double().numpy()).tobytes())
    h.update(json.dumps({"v": CACHE_VERSION, "opts": asdict(opts), "center": center.tolist(),
                         "radius": radius, "vtk": vtk.vtkVersion.GetVTKVersion()}, sort_keys=True).encode())
    return h.hexdigest()[:24]


def render_mesh_views(mesh: Mesh, cameras: Sequence[Camera], opts: MeshRenderOptions | None = None, *,
                      name: str = "mesh", source: str = "", bound_margin: float = BOUND_MARGIN, cache: bool = False,
                      cache_dir: str | os.PathLike | None = None, field_prefix: str = "dataset"
                      ) -> MultiViewDataset:
    """Render ``mesh`` (world coordinates = its own) from ``cameras`` with VTK and return the views:
    images (N, H, W, 3) float32 in [0, 1] composited on ``opts.background``, soft coverage masks
    (N, H, W) in [0, 1], names ``view_000 …``, the bounding sphere centred on the mesh's bounding
    box with radius ``bound_margin`` × half its diagonal, ``source`` ``mesh:<source>`` and no
    ``gt_sdf``. All cameras must share one size, have a centred principal point and square pixels
    (:class:`ConfigError` naming ``<field_prefix>.camera…`` otherwise). With ``cache`` the arrays
    are read from / written to ``cache_dir`` (see the module docstring)."""
    opts = opts or MeshRenderOptions()
    if not cameras:
        raise ConfigError(f"{field_prefix}.camera.n_views", "no cameras to render")
    sizes = {(c.width, c.height) for c in cameras}
    if len(sizes) != 1:
        raise ConfigError(f"{field_prefix}.camera", f"all views must share one image size, got {sorted(sizes)}")
    for i, c in enumerate(cameras):
        _check_camera(c, i, f"{field_prefix}.camera")
    if mesh.n_faces == 0:
        raise ConfigError(f"{field_prefix}.path", "the mesh has no triangles")
    center, half = bounding_sphere(mesh)
    if not half > 0:
        raise ConfigError(f"{field_prefix}.path", "the mesh has an empty bounding box")
    imgs = masks = None
    path = None
    if cache:
        key = _cache_key(mesh, cameras, opts, center, half)
        safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name) or "mesh"
        path = Path(cache_dir if cache_dir is not None else DEFAULT_CACHE_DIR).expanduser() / \
            f"mesh_views-{safe}-{key}.npz"
        try:
            with np.load(path, allow_pickle=False) as z:
                imgs, masks = z["rgb"], z["mask"]
            if imgs.shape[0] != len(cameras) or masks.shape != imgs.shape[:3]:
                imgs = masks = None
        except Exception:  # missing, truncated or foreign: render again
            imgs = masks = None
    if imgs is None:
        imgs, masks = _render_arrays(mesh, cameras, opts, center, half)
        if path is not None:
            try:
                with atomic_file(path) as f:
                    np.savez(f, rgb=imgs, mask=masks)
            except OSError:
                pass  # the cache is only an optimisation; a read-only location must not break loading
    return MultiViewDataset(
        name=name, images=torch.from_numpy(np.ascontiguousarray(imgs)), cameras=list(cameras),
        names=[f"view_{i:03d}" for i in range(len(cameras))],
        bound_center=torch.as_tensor(center, dtype=torch.float64),
        bound_radius=half * float(bound_margin), masks=torch.from_numpy(np.ascontiguousarray(masks)),
        background=tuple(opts.background), source=f"mesh:{source}" if source else "mesh")


# -- from config ----------------------------------------------------------------------------------

@dataclass
class MeshViews:
    """What :func:`mesh_views_from_config` returns: the rendered views, the mesh they show (the
    ground truth) and its source (``procedural:<name>`` or the resolved file path), and the seconds
    :func:`render_mesh_views` took (rendering, or reading the cache on a hit)."""

    dataset: MultiViewDataset
    mesh: Mesh
    source: str
    seconds: float = field(default=0.0)


def mesh_views_from_config(cfg: Any) -> MeshViews:
    """Render the views a ``dataset`` config of ``kind: mesh_views`` describes (a dict, DictConfig
    or :class:`~sdfrecon.data.settings.MeshViewsSettings`, which lists the keys and their defaults:
    those of ``conf/dataset/mesh_views.yaml``). Errors name the field."""
    from sdfrecon.data.procedural import load_mesh_source, source_name

    s = as_settings(MeshViewsSettings, cfg)
    mesh, src = load_mesh_source(s.path, "dataset.path")  # type: ignore[arg-type]
    opts = s.render_options()
    center, half = bounding_sphere(mesh)
    cams = mesh_view_cameras(s.camera, center, half, opts.up)
    t0 = time.perf_counter()
    ds = render_mesh_views(mesh, cams, opts, name=s.name or source_name(s.path), source=src,  # type: ignore[arg-type]
                           bound_margin=s.bound_margin, cache=s.cache, cache_dir=s.cache_dir)
    return MeshViews(ds, mesh, src, time.perf_counter() - t0)
