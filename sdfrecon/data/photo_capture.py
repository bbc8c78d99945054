"""A hand-held photo capture made by code, for tests and benchmarks of ``dataset=photos``: a textured
object standing on a textured ground, rendered by VTK from cameras a person would hold, written as
plain JPEGs with **no poses** (the true cameras go to a separate ``truth.json`` for scoring).

The scene. The object (default: the cow of ``../shared/data/cow.obj``, y-up) carries an image
texture from scikit-image's bundled images (``astronaut`` by default) through the mesh's own UVs;
it stands on a square of ground ``ground_size`` × the object's footprint, textured with the bundled
``gravel`` image tinted brown. Both are one mesh with a two-part texture atlas, rendered unlit
(:func:`~sdfrecon.data.mesh_views.render_textured_views`: the texel is the radiance) on a dark
grey sky.

The cameras (OpenCV convention, world = the mesh's): around the object at azimuths spread over 360°
with jitter, elevations drawn in ``elevation_deg``, distances in ``distance`` × the object's
bounding radius, aimed at the object's centre plus a jitter, rolled by up to ``roll_deg`` about the
optical axis; a vertical field of view ``fov_deg``, square pixels, the principal point centred. Each
photo's exposure is scaled by exp(N(0, ``exposure_sigma``)). Everything is seeded.

Layout written under ``out``::

    out/photos/IMG_0001.jpg …     the photos (what a user has)
    out/photos/masks/IMG_0001.png the object's coverage (only with ``masks=True``; white = object)
    out/truth.json                the true cameras, the object's mesh and its bounds (scoring only)

The folder is built in a temporary sibling and renamed into place, so a crash leaves no half capture.
"""
from __future__ import annotations

import json
import math
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from sdfrecon.geometry.camera import Camera
from sdfrecon.geometry.poses import look_at

COW = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "cow.obj"


@dataclass
class PhotoCapture:
    """What :func:`make_photo_capture` wrote: the photo folder, the true cameras (in the mesh's
    world, one per photo in name order), the photos' names, the object's mesh file and its up axis."""

    root: Path
    photos: Path
    cameras: list[Camera]
    names: list[str]
    mesh_path: Path
    up: tuple[float, float, float]

    @classmethod
    def load(cls, root: str | Path) -> "PhotoCapture":
        """Read ``root/truth.json`` back (raises FileNotFoundError / KeyError on a folder that is not a capture)."""
        root = Path(root)
        t = json.loads((root / "truth.json").read_text())
        cams = [Camera(c["width"], c["height"], c["fx"], c["fy"], c["cx"], c["cy"], torch.tensor(c["c2w"]))
                for c in t["cameras"]]
        return cls(root, root / "photos", cams, [c["name"] for c in t["cameras"]], Path(t["mesh"]),
                   tuple(t["up"]))


def _texture(name: str, size: int, tint: Sequence[float] | None = None) -> np.ndarray:
    """A bundled scikit-image picture as (size, size, 3) uint8 (grey ones ``tint``-ed)."""
    from PIL import Image
    from skimage import data

    a = np.asarray(getattr(data, name)())
    if a.ndim == 2:
        t = np.asarray(tint if tint is not None else (1.0, 1.0, 1.0), np.float32)
        a = np.clip(a[..., None].astype(np.float32) * t, 0, 255).astype(np.uint8)
    return np.asarray(Image.fromarray(a[..., :3]).resize((size, size), Image.BICUBIC))


def _scene(mesh_path: Path, up: np.ndarray, ground_size: float, texture: str, ground_texture: str
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """(vertices, faces, uv, atlas, object vertices, object face count): the object with its UVs
    into the atlas' left half and the ground square, under the object's lowest point along ``up``,
    into its right half."""
    import trimesh

    m = trimesh.load(mesh_path, process=False, force="mesh")
    uv = getattr(m.visual, "uv", None)
    v = np.asarray(m.vertices, np.float64)
    f = np.asarray(m.faces, np.int64)
    if uv is None or len(uv) != len(v):  # no UVs: a spherical projection about the centre
        d = v - v.mean(0)
        d /= np.linalg.norm(d, axis=1, keepdims=True) + 1e-12
        uv = np.stack([0.5 + np.arctan2(d[:, 0], d[:, 2]) / (2 * np.pi), 0.5 + np.arcsin(d[:, 1]) / np.pi], 1)
    uv = np.asarray(uv, np.float64) % 1.0
    # a frame (a, b) of the ground plane, perpendicular to up
    a = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(up, a)
    h = v @ up
    lo = float(h.min())
    foot = v - np.outer(h, up)
    c = foot.mean(0)
    half = ground_size * float(np.abs((foot - c) @ np.stack([a, b], 1)).max())
    corners = np.array([c + s * half * a + t * half * b + lo * up for s, t in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
    gv = corners - 1e-3 * half * up  # a hair below the feet: no z-fighting where they touch
    gf = np.array([[0, 1, 2], [0, 2, 3]]) + len(v)
    guv = np.array([[0.5, 0.0], [1.0, 0.0], [1.0, 1.0], [0.5, 1.0]])
    size = 1024
    atlas = np.concatenate([_texture(texture, size), _texture(ground_texture, size, (1.0, 0.82, 0.62))], axis=1)
    verts = np.concatenate([v, gv])
    faces = np.concatenate([f, gf])
    uvs = np.concatenate([np.stack([uv[:, 0] * 0.5, uv[:, 1]], 1), guv])
    return verts, faces, uvs, atlas, v, len(f)


def handheld_cameras(n_views: int, center: np.ndarray, radius: float, up: np.ndarray, width: int, height: int,
                     fov_deg: float, elevation_deg: tuple[float, float], distance: tuple[float, float],
                     roll_deg: float, rng: np.random.Generator) -> list[Camera]:
    """``n_views`` cameras a person would hold around an object (centre, bounding radius): see the
    module docstring. OpenCV poses in the object's world."""
    a = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(up, a)
    fy = 0.5 * height / math.tan(math.radians(fov_deg) / 2)
    cams = []
    for i in range(n_views):
        az = 2 * math.pi * (i + rng.uniform(-0.35, 0.35)) / n_views
        el = math.radians(rng.uniform(*elevation_deg))
        dist = radius * rng.uniform(*distance)
        eye = center + dist * (math.cos(el) * (math.cos(az) * a + math.sin(az) * b) + math.sin(el) * up)
        target = center + rng.normal(0.0, 0.08 * radius, 3)
        c2w = look_at(eye, target, up=tuple(float(x) for x in up))
        roll = math.radians(rng.uniform(-roll_deg, roll_deg))
        rz = torch.tensor([[math.cos(roll), -math.sin(roll), 0.0], [math.sin(roll), math.cos(roll), 0.0],
                           [0.0, 0.0, 1.0]], dtype=torch.float64)
        c2w[:3, :3] = c2w[:3, :3] @ rz
        cams.append(Camera(width, height, fy, fy, width / 2, height / 2, c2w))
    return cams


def make_photo_capture(out: str | Path, mesh_path: str | Path = COW, up: Sequence[float] = (0.0, 1.0, 0.0),
                       n_views: int = 60, width: int = 800, height: int = 600, fov_deg: float = 45.0,
                       elevation_deg: tuple[float, float] = (12.0, 45.0), distance: tuple[float, float] = (2.2, 3.2),
                       roll_deg: float = 8.0, exposure_sigma: float = 0.08, ground_size: float = 1.6,
                       texture: str = "astronaut", ground_texture: str = "gravel", masks: bool = False,
                       jpeg_quality: int = 92, supersample: int = 2, seed: int = 0) -> PhotoCapture:
    """Render the capture of the module docstring into ``out`` (replaced if it exists) and return it."""
    from PIL import Image

    from sdfrecon.data.mesh_views import render_textured_views

    out, mesh_path = Path(out), Path(mesh_path)
    upv = np.asarray(up, np.float64)
    upv /= np.linalg.norm(upv)
    verts, faces, uvs, atlas, obj_v, n_obj = _scene(mesh_path, upv, ground_size, texture, ground_texture)
    lo, hi = obj_v.min(0), obj_v.max(0)
    center, radius = (lo + hi) / 2, float(np.linalg.norm(hi - lo) / 2)
    rng = np.random.default_rng(seed)
    cams = handheld_cameras(n_views, center, radius, upv, width, height, fov_deg, elevation_deg, distance,
                            roll_deg, rng)
    rgb, _ = render_textured_views(verts, faces, uvs, atlas, cams, background=(0.25, 0.27, 0.3),
                                   supersample=supersample)
    cover = None
    if masks:  # the object alone: its coverage is the mask
        _, cover = render_textured_views(obj_v, faces[:n_obj], uvs[:len(obj_v)], atlas, cams,
                                         supersample=supersample)
    gain = np.exp(rng.normal(0.0, exposure_sigma, n_views))
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        photos = tmp / "photos"
        photos.mkdir()
        if masks:
            (photos / "masks").mkdir()
        names = [f"IMG_{i + 1:04d}.jpg" for i in range(n_views)]
        for i, n in enumerate(names):
            px = np.clip(rgb[i] * gain[i], 0, 1)
            Image.fromarray((px * 255 + 0.5).astype(np.uint8)).save(photos / n, quality=jpeg_quality)
            if cover is not None:
                Image.fromarray((cover[i] * 255 + 0.5).astype(np.uint8)).save(photos / "masks" / (Path(n).stem + ".png"))
        truth = {"mesh": str(mesh_path.resolve()), "up": upv.tolist(), "object_center": center.tolist(),
                 "object_radius": radius, "seed": seed, "exposure_gain": gain.tolist(),
                 "cameras": [{"name": n, "width": c.width, "height": c.height, "fx": c.fx, "fy": c.fy, "cx": c.cx,
                              "cy": c.cy, "c2w": c.c2w.tolist()} for n, c in zip(names, cams)]}
        (tmp / "truth.json").write_text(json.dumps(truth, indent=1))
        if out.exists():
            shutil.rmtree(out)
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return PhotoCapture(out, out / "photos", cams, names, mesh_path.resolve(), tuple(upv.tolist()))
