"""Writing pictures: PNG images and GIF animations, atomically (temp file, then rename)."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

import numpy as np
from PIL import Image

from sdfrecon.records.atomic import atomic_file


def to_uint8(image) -> np.ndarray:
    """Return an (H, W, C) or (H, W) uint8 array from floats in [0, 1] (tensor or array)."""
    a = image.detach().cpu().numpy() if hasattr(image, "detach") else np.asarray(image)
    if a.dtype == np.uint8:
        return a
    a = np.nan_to_num(a.astype(np.float32), nan=0.0)
    return (np.clip(a, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def colorize(values, mask=None, vmin: float | None = None, vmax: float | None = None) -> np.ndarray:
    """Map a scalar image (H, W) to grey levels in [0, 1] (H, W, 3): near is bright, background 0."""
    v = values.detach().cpu().numpy() if hasattr(values, "detach") else np.asarray(values, dtype=np.float32)
    m = np.ones_like(v, dtype=bool) if mask is None else (mask.cpu().numpy() if hasattr(mask, "cpu") else mask)
    if not m.any():
        return np.zeros(v.shape + (3,), np.float32)
    lo = float(v[m].min()) if vmin is None else vmin
    hi = float(v[m].max()) if vmax is None else vmax
    g = 1.0 - (v - lo) / max(hi - lo, 1e-12)
    g = np.where(m, 0.15 + 0.85 * np.clip(g, 0, 1), 0.0)
    return np.repeat(g[..., None], 3, axis=-1).astype(np.float32)


def save_png(path: str | os.PathLike, image) -> Path:
    """Write an image (H, W[, C], floats in [0, 1] or uint8) as PNG; return the path."""
    img = Image.fromarray(to_uint8(image))
    with atomic_file(path) as f:
        img.save(f, format="PNG")
    return Path(path)


def save_gif(path: str | os.PathLike, frames: Sequence, fps: float = 12.0) -> Path:
    """Write frames (each H×W×3) as a looping GIF at ``fps`` frames per second; return the path."""
    if not frames:
        raise ValueError(f"{path}: no frames to write")
    imgs = [Image.fromarray(to_uint8(f)).convert("P", palette=Image.Palette.ADAPTIVE, colors=255)
            for f in frames]
    duration = max(int(round(1000.0 / fps)), 20)
    with atomic_file(path) as f:
        imgs[0].save(f, format="GIF", save_all=True, append_images=imgs[1:], duration=duration,
                     loop=0, disposal=2)
    return Path(path)


def save_mp4(path: str | os.PathLike, frames: Sequence, fps: float = 12.0) -> Path:
    """Write frames (each H×W×3; sizes may differ) as an H.264 MP4 (yuv420p, which players and
    browsers take) at ``fps`` frames per second with the ffmpeg that imageio-ffmpeg bundles; return
    the path. Each frame is padded with black, centred, to the largest frame's size rounded up to
    even (yuv420p's chroma is subsampled 2×2). Written beside ``path`` and moved into place."""
    import imageio_ffmpeg

    if not frames:
        raise ValueError(f"{path}: no frames to write")
    imgs = [to_uint8(f) for f in frames]
    h = max(i.shape[0] for i in imgs) + 1 & ~1
    w = max(i.shape[1] for i in imgs) + 1 & ~1
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")  # ffmpeg picks the format by suffix
    writer = None
    try:
        writer = imageio_ffmpeg.write_frames(str(tmp), (w, h), fps=float(fps), codec="libx264", quality=8,
                                             macro_block_size=2, ffmpeg_log_level="error")
        writer.send(None)  # start ffmpeg
        for img in imgs:
            canvas = np.zeros((h, w, 3), dtype=np.uint8)
            y, x = (h - img.shape[0]) // 2, (w - img.shape[1]) // 2
            canvas[y:y + img.shape[0], x:x + img.shape[1]] = img[..., :3]
            writer.send(np.ascontiguousarray(canvas))
        writer.close()
        writer = None
        os.replace(tmp, path)
    finally:
        if writer is not None:
            writer.close()  # stops ffmpeg
        tmp.unlink(missing_ok=True)
    return path


def _pyvista():
    """Import pyvista for off-screen rendering (EGL when there is no X display)."""
    if not os.environ.get("DISPLAY"):
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    import pyvista as pv

    pv.OFF_SCREEN = True
    return pv


def turntable_frames(mesh=None, points: np.ndarray | None = None, n_frames: int = 24, size: int = 256,
                     up: Sequence[float] = (0.0, 0.0, 1.0), color: str = "#d9a066",
                     elevation_deg: float = 20.0) -> list[np.ndarray]:
    """Render a mesh (:class:`sdfrecon.geometry.mesh.Mesh`) and/or a point cloud (N, 3) headless with
    pyvista from ``n_frames`` azimuths around ``up``; return RGB uint8 frames (size×size×3)."""
    pv = _pyvista()
    up_v = np.asarray(up, dtype=np.float64)
    up_v /= np.linalg.norm(up_v)
    geoms = []
    if mesh is not None:
        geoms.append(mesh.vertices)
    if points is not None:
        geoms.append(np.asarray(points))
    allp = np.vstack(geoms)
    center = (allp.min(0) + allp.max(0)) / 2
    radius = float(np.linalg.norm(allp.max(0) - allp.min(0))) * 1.9  # fits a 30° view
    helper = np.array([1.0, 0.0, 0.0]) if abs(up_v[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    a = helper - helper.dot(up_v) * up_v
    a /= np.linalg.norm(a)
    b = np.cross(up_v, a)
    pl = pv.Plotter(off_screen=True, window_size=(size, size))
    pl.set_background("white")
    if mesh is not None:
        pl.add_mesh(mesh.to_pyvista(), color=color, smooth_shading=mesh.normals is not None)
    if points is not None:
        pl.add_points(np.asarray(points, dtype=np.float32), color="#3d6fb6", point_size=3.0,
                      render_points_as_spheres=False)
    frames = []
    el = np.radians(elevation_deg)
    try:
        for i in range(int(n_frames)):
            az = 2 * np.pi * i / int(n_frames)
            eye = center + radius * (np.cos(el) * (np.cos(az) * a + np.sin(az) * b) + np.sin(el) * up_v)
            pl.camera_position = [tuple(eye), tuple(center), tuple(up_v)]
            pl.render()  # screenshot() alone reuses the last rendered frame
            frames.append(np.asarray(pl.screenshot(return_img=True))[..., :3].copy())
    finally:
        pl.close()
    return frames
