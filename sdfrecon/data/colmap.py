"""COLMAP sparse reconstructions (``dataset=colmap``): ``root/sparse/0/{cameras,images,points3D}``
as ``.txt`` or ``.bin`` and the images under ``root/images/``.

A reader of COLMAP's documented formats (https://colmap.github.io/format.html) — pycolmap's
wheels carry a whole reconstruction library for what is three small tables here:

* cameras: ``CAMERA_ID MODEL WIDTH HEIGHT PARAMS…``; models SIMPLE_PINHOLE (f, cx, cy), PINHOLE
  (fx, fy, cx, cy), SIMPLE_RADIAL (f, cx, cy, k), RADIAL (f, cx, cy, k1, k2) and OPENCV (fx, fy,
  cx, cy, k1, k2, p1, p2); the distortion goes into the rays (:class:`~sdfrecon.geometry.camera.Camera`).
  COLMAP puts the first pixel's centre at (0.5, 0.5), as this project does.
* images: ``IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME`` then a line of 2-D points; the pose is
  world-to-camera (``x_cam = R(q)·x + t``, OpenCV axes).
* points3D: ``POINT3D_ID X Y Z R G B ERROR TRACK…``: the scene's bounds (robust to stray points,
  :mod:`sdfrecon.data.scene_bounds`), or the cameras when there are none.

Training happens in the frame where the scene's bounding sphere is the unit sphere (COLMAP's
arbitrary scale removed, :func:`~sdfrecon.data.scene_bounds.normalize_cameras`); the mesh is
written back in COLMAP's world (``world_from_scene``). Masks: ``masks/<image name>`` (or with ``.png``
appended) where ``masks_dir`` is set; images are resized to ``size`` pixels wide. Evaluation views:
every ``holdout_every``-th image in name order.
"""
from __future__ import annotations

import os
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO, Sequence

import numpy as np
import torch

from sdfrecon.config.errors import ConfigError
from sdfrecon.data.colmap_models import MODELS, N_PARAMS, SUPPORTED
from sdfrecon.data.kinds import as_settings
from sdfrecon.data.multiview import MultiViewDataset
from sdfrecon.data.settings import ColmapSettings
from sdfrecon.geometry.camera import Camera



@dataclass
class ColmapCamera:
    """One camera of ``cameras.*``: model name, size in pixels and its parameters."""

    id: int
    model: str
    width: int
    height: int
    params: np.ndarray

    def intrinsics(self, where: str) -> tuple[float, float, float, float, tuple[float, float, float, float] | None]:
        """(fx, fy, cx, cy, distortion (k1, k2, p1, p2) or None)."""
        p = [float(v) for v in self.params]
        if self.model not in SUPPORTED:
            raise ConfigError(where, f"camera {self.id}: model {self.model} is not supported; expected one of {SUPPORTED}")
        if len(p) != N_PARAMS[self.model] or not np.isfinite(p).all():
            raise ConfigError(where, f"camera {self.id}: {self.model} takes {N_PARAMS[self.model]} finite "
                              f"parameters, got {p}")
        if self.model == "SIMPLE_PINHOLE":
            return p[0], p[0], p[1], p[2], None
        if self.model == "PINHOLE":
            return p[0], p[1], p[2], p[3], None
        if self.model == "SIMPLE_RADIAL":
            return p[0], p[0], p[1], p[2], (p[3], 0.0, 0.0, 0.0)
        if self.model == "RADIAL":
            return p[0], p[0], p[1], p[2], (p[3], p[4], 0.0, 0.0)
        return p[0], p[1], p[2], p[3], (p[4], p[5], p[6], p[7])


@dataclass
class ColmapImage:
    """One registered image of ``images.*``: world-to-camera rotation (quaternion w, x, y, z)
    and translation, its camera and file name."""

    id: int
    qvec: np.ndarray
    tvec: np.ndarray
    camera_id: int
    name: str

    def c2w(self, where: str) -> np.ndarray:
        """The OpenCV camera-to-world pose (4×4)."""
        q = np.asarray(self.qvec, np.float64)
        n = float(np.linalg.norm(q))
        if not np.isfinite(q).all() or not np.isfinite(self.tvec).all() or n < 1e-8:
            raise ConfigError(where, f"image {self.id} ({self.name}): pose has NaN/Inf or a zero quaternion")
        w, x, y, z = q / n
        r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                      [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                      [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
        m = np.eye(4)
        m[:3, :3] = r.T
        m[:3, 3] = -r.T @ np.asarray(self.tvec, np.float64)
        return m


# -- text ---------------------------------------------------------------------------------------

def _lines(path: Path) -> list[tuple[int, str]]:
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(str(path), f"cannot read ({e})") from e
    return [(i + 1, ln) for i, ln in enumerate(text.splitlines())]


def read_cameras_text(path: Path) -> dict[int, ColmapCamera]:
    cams = {}
    for no, ln in _lines(path):
        if not ln.strip() or ln.lstrip().startswith("#"):
            continue
        f = ln.split()
        try:
            cid, model, w, h = int(f[0]), f[1], int(f[2]), int(f[3])
            params = np.array([float(v) for v in f[4:]])
        except (IndexError, ValueError) as e:
            raise ConfigError(f"{path}: line {no}", f"expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS…, got {ln!r}") from e
        cams[cid] = ColmapCamera(cid, model, w, h, params)
    return cams


def read_images_text(path: Path) -> dict[int, ColmapImage]:
    images = {}
    rows = [(no, ln) for no, ln in _lines(path) if not ln.lstrip().startswith("#")]
    k = 0
    while k < len(rows):
        no, ln = rows[k]
        if not ln.strip():
            k += 1
            continue
        f = ln.split(maxsplit=9)
        try:
            iid = int(f[0])
            q = np.array([float(v) for v in f[1:5]])
            t = np.array([float(v) for v in f[5:8]])
            cid, name = int(f[8]), f[9].strip()
        except (IndexError, ValueError) as e:
            raise ConfigError(f"{path}: line {no}", "expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME, "
                              f"got {ln!r}") from e
        images[iid] = ColmapImage(iid, q, t, cid, name)
        k += 2  # the next line holds the image's 2-D points (possibly empty)
    return images


def read_points_text(path: Path) -> np.ndarray:
    pts = []
    for no, ln in _lines(path):
        if not ln.strip() or ln.lstrip().startswith("#"):
            continue
        f = ln.split()
        try:
            pts.append([float(f[1]), float(f[2]), float(f[3])])
        except (IndexError, ValueError) as e:
            raise ConfigError(f"{path}: line {no}", f"expected POINT3D_ID X Y Z R G B ERROR TRACK…, got {ln!r}") from e
    return np.asarray(pts, np.float64).reshape(-1, 3)


# -- binary -------------------------------------------------------------------------------------

def _read(f: BinaryIO, fmt: str, path: Path) -> tuple:
    size = struct.calcsize("<" + fmt)
    b = f.read(size)
    if len(b) != size:
        raise ConfigError(str(path), "truncated (the file ends inside a record)")
    return struct.unpack("<" + fmt, b)


def _count(f: BinaryIO, path: Path, unit: int) -> int:
    (n,) = _read(f, "Q", path)
    left = os.fstat(f.fileno()).st_size - f.tell()
    if n * unit > left:
        raise ConfigError(str(path), f"says it holds {n} records but has room for fewer ({left} bytes)")
    return int(n)


def read_cameras_binary(path: Path) -> dict[int, ColmapCamera]:
    cams = {}
    with open(path, "rb") as f:
        for _ in range(_count(f, path, 24)):
            cid, mid, w, h = _read(f, "iiQQ", path)
            if mid not in MODELS:
                raise ConfigError(str(path), f"camera {cid}: unknown model id {mid}")
            name, n = MODELS[mid]
            cams[cid] = ColmapCamera(cid, name, int(w), int(h), np.array(_read(f, "d" * n, path)))
    return cams


def read_images_binary(path: Path) -> dict[int, ColmapImage]:
    images = {}
    with open(path, "rb") as f:
        for _ in range(_count(f, path, 64)):
            iid, qw, qx, qy, qz, tx, ty, tz, cid = _read(f, "idddddddi", path)
            name = b""
            while True:
                c = f.read(1)
                if not c:
                    raise ConfigError(str(path), f"image {iid}: truncated name")
                if c == b"\0":
                    break
                name += c
            (n2d,) = _read(f, "Q", path)
            f.seek(24 * n2d, os.SEEK_CUR)  # x, y (double) and point3D_id (int64) per 2-D point
            images[iid] = ColmapImage(iid, np.array([qw, qx, qy, qz]), np.array([tx, ty, tz]), cid,
                                      name.decode("utf-8", "replace"))
    return images


def read_points_binary(path: Path) -> np.ndarray:
    pts = []
    with open(path, "rb") as f:
        for _ in range(_count(f, path, 43)):
            _, x, y, z, _, _, _, _, n = _read(f, "QdddBBBdQ", path)
            f.seek(8 * n, os.SEEK_CUR)  # the track: image_id, point2D_idx (int32 each)
            pts.append((x, y, z))
    return np.asarray(pts, np.float64).reshape(-1, 3)


def read_model(sparse: Path) -> tuple[dict[int, ColmapCamera], dict[int, ColmapImage], np.ndarray | None, str]:
    """(cameras, images, points (N, 3) or None, "txt"|"bin") of a sparse model directory; the
    binary files win when both exist (COLMAP writes binary by default)."""
    for ext, readers in (("bin", (read_cameras_binary, read_images_binary, read_points_binary)),
                         ("txt", (read_cameras_text, read_images_text, read_points_text))):
        cp, ip, pp = (sparse / f"{n}.{ext}" for n in ("cameras", "images", "points3D"))
        if cp.is_file() and ip.is_file():
            pts = readers[2](pp) if pp.is_file() else None
            return readers[0](cp), readers[1](ip), pts, ext
    raise ConfigError("dataset.sparse_dir", f"{sparse}: no cameras.bin/images.bin or cameras.txt/images.txt")


def write_model_text(sparse: Path, cams: Sequence[Camera], names: Sequence[str],
                     points: np.ndarray | None = None, model: str = "OPENCV") -> None:
    """Write ``cams`` (one COLMAP camera each) as a text model: the inverse of :func:`read_model`
    (for tests and exports). ``model`` is OPENCV, PINHOLE or SIMPLE_PINHOLE (fx = fy)."""
    sparse.mkdir(parents=True, exist_ok=True)
    c_lines, i_lines = ["# Camera list"], ["# Image list"]
    for i, (c, name) in enumerate(zip(cams, names), start=1):
        d = c.distortion or (0.0, 0.0, 0.0, 0.0)
        params = {"OPENCV": (c.fx, c.fy, c.cx, c.cy, *d), "PINHOLE": (c.fx, c.fy, c.cx, c.cy),
                  "SIMPLE_PINHOLE": (c.fx, c.cx, c.cy)}[model]
        c_lines.append(f"{i} {model} {c.width} {c.height} " + " ".join(repr(float(v)) for v in params))
        w2c = np.linalg.inv(c.c2w.numpy())
        q = _quaternion(w2c[:3, :3])
        i_lines.append(f"{i} " + " ".join(repr(float(v)) for v in (*q, *w2c[:3, 3])) + f" {i} {name}")
        i_lines.append("")
    (sparse / "cameras.txt").write_text("\n".join(c_lines) + "\n")
    (sparse / "images.txt").write_text("\n".join(i_lines) + "\n")
    if points is not None:
        (sparse / "points3D.txt").write_text("".join(
            f"{k + 1} {float(p[0])!r} {float(p[1])!r} {float(p[2])!r} 128 128 128 0.5\n"
            for k, p in enumerate(np.asarray(points, float))))


def write_model_binary(sparse: Path, cams: Sequence[Camera], names: Sequence[str],
                       points: np.ndarray | None = None) -> None:
    """As :func:`write_model_text`, in COLMAP's binary format (OPENCV cameras)."""
    sparse.mkdir(parents=True, exist_ok=True)
    with open(sparse / "cameras.bin", "wb") as f:
        f.write(struct.pack("<Q", len(cams)))
        for i, c in enumerate(cams, start=1):
            f.write(struct.pack("<iiQQ", i, 4, c.width, c.height))
            f.write(struct.pack("<8d", c.fx, c.fy, c.cx, c.cy, *(c.distortion or (0.0,) * 4)))
    with open(sparse / "images.bin", "wb") as f:
        f.write(struct.pack("<Q", len(cams)))
        for i, (c, name) in enumerate(zip(cams, names), start=1):
            w2c = np.linalg.inv(c.c2w.numpy())
            f.write(struct.pack("<i7di", i, *_quaternion(w2c[:3, :3]), *w2c[:3, 3], i))
            f.write(name.encode() + b"\0")
            f.write(struct.pack("<Q", 1) + struct.pack("<ddq", 1.0, 2.0, -1))  # one unmatched 2-D point
    if points is not None:
        with open(sparse / "points3D.bin", "wb") as f:
            f.write(struct.pack("<Q", len(points)))
            for k, p in enumerate(np.asarray(points, float)):
                f.write(struct.pack("<QdddBBBdQ", k + 1, *p, 128, 128, 128, 0.5, 1) + struct.pack("<ii", 1, 0))


def write_colmap(root: str | os.PathLike, ds: MultiViewDataset, world_from_scene: np.ndarray,
                 points: np.ndarray | None = None, fmt: str = "bin") -> Path:
    """Write ``ds`` (views in the scene's frame) as a COLMAP capture in the world that the
    similarity ``world_from_scene`` (4×4) maps the scene into: ``images/img_NNN.png`` (RGBA when
    ``ds`` has masks: straight colour, alpha the coverage, which the loader composites; else
    RGB) and a sparse model in ``sparse/0`` (``fmt``: ``bin`` or ``txt``, OPENCV cameras, the
    views' distortion) with ``points`` (N, 3, in the scene's frame) as its points3D. The inverse
    of :func:`load_colmap`, for round trips and benchmarks."""
    from PIL import Image

    root = Path(root)
    t = np.asarray(world_from_scene, np.float64)
    cams = ds.transformed(t).cameras
    names = [f"img_{i:03d}.png" for i in range(len(ds))]
    (root / "images").mkdir(parents=True, exist_ok=True)
    rgb = ds.straight_images().numpy()
    for i, n in enumerate(names):
        px = rgb[i] if ds.masks is None else np.dstack([rgb[i], ds.masks[i].numpy()])
        Image.fromarray((px * 255.0 + 0.5).clip(0, 255).astype(np.uint8), "RGB" if ds.masks is None else "RGBA"
                        ).save(root / "images" / n)
    pts = None if points is None else np.asarray(points, np.float64).reshape(-1, 3) @ t[:3, :3].T + t[:3, 3]
    if fmt not in ("bin", "txt"):
        raise ValueError(f"fmt: expected 'bin' or 'txt', got {fmt!r}")
    (write_model_binary if fmt == "bin" else write_model_text)(root / "sparse" / "0", cams, names, pts)
    return root


def _quaternion(r: np.ndarray) -> np.ndarray:
    """(w, x, y, z) of a rotation matrix (Shepperd's method, w ≥ 0)."""
    m = np.asarray(r, np.float64)
    tr = np.trace(m)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        q = [0.0] * 4
        q[0] = (m[k, j] - m[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (m[j, i] + m[i, j]) / s
        q[1 + k] = (m[k, i] + m[i, k]) / s
    q = np.asarray(q)
    return q if q[0] >= 0 else -q


# -- dataset ------------------------------------------------------------------------------------

def load_colmap(root: str | os.PathLike, size: int | None = 128, background: Sequence[float] = (1.0, 1.0, 1.0),
                sparse_dir: str = "sparse/0", images_dir: str = "images", masks_dir: str | None = None,
                bound_center: Sequence[float] | None = None, bound_radius: float | None = None,
                camera_ratio: float = 2.5, holdout_every: int = 8,
                cache_dir: str | os.PathLike | None = None, cache: bool = True) -> MultiViewDataset:
    """Load a COLMAP reconstruction (see the module docstring) as a :class:`MultiViewDataset` in
    the frame of its unit bounding sphere (``world_from_scene`` back to COLMAP's world), images in
    name order. Errors name the file and field."""
    from sdfrecon.data.capture import cached_views, composite, read_image, read_mask
    from sdfrecon.data.layout_checks import dataset_root, as_rgb
    from sdfrecon.data.scene_bounds import normalize_cameras, resolve_bounds

    root_p, bg = dataset_root(root), as_rgb(background)
    sparse = root_p / sparse_dir
    if not sparse.is_dir() and sparse_dir == "sparse/0" and (root_p / "sparse").is_dir():
        sparse = root_p / "sparse"  # a single model written straight into sparse/
    cams, images, points, ext = read_model(sparse)
    if not images:
        raise ConfigError(str(sparse / f"images.{ext}"), "no registered images")
    order = sorted(images.values(), key=lambda im: im.name)
    where_c, where_i = str(sparse / f"cameras.{ext}"), str(sparse / f"images.{ext}")
    paths, masks, poses, intr = [], [], [], []
    for im in order:
        if im.camera_id not in cams:
            raise ConfigError(where_i, f"image {im.id} ({im.name}) uses camera {im.camera_id}, which "
                              f"{where_c} does not define")
        p = root_p / images_dir / im.name
        if not p.is_file():
            raise ConfigError("dataset.images_dir", f"image not found: {p} (image {im.id} of {where_i})")
        paths.append(p)
        if masks_dir:
            cands = [root_p / masks_dir / im.name, root_p / masks_dir / (im.name + ".png"),
                     (root_p / masks_dir / im.name).with_suffix(".png")]
            mp = next((c for c in cands if c.is_file()), None)
            if mp is None:
                raise ConfigError("dataset.masks_dir", f"no mask for {im.name} in {root_p / masks_dir}")
            masks.append(mp)
        poses.append(im.c2w(where_i))
        cam = cams[im.camera_id]
        intr.append((cam, cam.intrinsics(where_c)))
    sizes = {(c.width, c.height) for c, _ in intr}
    if len(sizes) != 1:
        raise ConfigError(where_c, f"the images' cameras must share one size, got {sorted(sizes)}")

    want = next(iter(sizes))

    def build() -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
        rgbs, alphas = [], []
        for i, p in enumerate(paths):
            c, a, _ = read_image(p, size, f"dataset.images_dir: {order[i].name}", expect=want)
            if masks:
                a = read_mask(masks[i], c.shape[:2], f"dataset.masks_dir: {masks[i].name}")
            rgbs.append(composite(c, a, bg))
            alphas.append(np.full(c.shape[:2], np.nan, np.float32) if a is None else a.astype(np.float32))
        return np.stack(rgbs), np.stack(alphas), want

    rgb, alpha, wh = cached_views(f"colmap-{root_p.name}", {
        "sparse": str(sparse.resolve()), "mtime_ns": (sparse / f"images.{ext}").stat().st_mtime_ns,
        "images": [str(p) for p in paths], "masks": [str(p) for p in masks], "size": size,
        "background": list(bg)}, len(paths), build, cache, cache_dir)
    known = ~np.isnan(alpha).any(axis=(1, 2))  # masks, or every image's alpha channel
    if known.any() and not known.all():
        raise ConfigError("dataset.images_dir", f"{int((~known).sum())} of {len(known)} images have no alpha "
                          "channel; give every image one, or none (or use masks_dir)")
    h, w = rgb.shape[1:3]
    sx, sy = w / wh[0], h / wh[1]
    cameras = [Camera(w, h, fx * sx, fy * sy, cx * sx, cy * sy, torch.from_numpy(c2w), dist)
               for (_, (fx, fy, cx, cy, dist)), c2w in zip(intr, poses)]
    centre, radius, how = resolve_bounds(bound_center, bound_radius, points, np.stack(poses), camera_ratio,
                                         f"{sparse}: scene bounds")
    cameras, back = normalize_cameras(cameras, centre, radius)
    return MultiViewDataset(
        name=root_p.name, images=torch.from_numpy(rgb), cameras=cameras, names=[Path(p).stem for p in paths],
        bound_center=torch.zeros(3, dtype=torch.float64), bound_radius=1.0,
        masks=torch.from_numpy(alpha) if known.all() else None, background=bg,
        holdout=list(range(0, len(paths), holdout_every)), source=f"{sparse} ({ext}; bounds from {how})",
        world_from_scene=back)


def colmap_from_config(cfg: Any) -> MultiViewDataset:
    """:func:`load_colmap` with the fields of a ``dataset=colmap`` config (a dict, DictConfig or
    :class:`~sdfrecon.data.settings.ColmapSettings`)."""
    s = as_settings(ColmapSettings, cfg)
    return load_colmap(s.root, s.size, s.background, s.sparse_dir, s.images_dir, s.masks_dir,  # type: ignore[arg-type]
                       s.bound_center, s.bound_radius, s.camera_ratio, s.holdout_every, s.cache_dir, s.cache)
