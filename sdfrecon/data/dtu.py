"""DTU scenes in the IDR / NeuS layout (``dataset=dtu``).

Layout (``root/``)::

    image/000000.png …        RGB (or RGBA) views, sorted by name; any one size
    mask/000.png …            optional object masks, one per image in the same order (grey or RGB)
    cameras_sphere.npz        world_mat_i (4×4, rows 0–2 = P_i = K·[R|t], world → pixels) and
                              scale_mat_i (4×4: the unit sphere → the world region of the object)

``P_i · scale_mat_i`` projects *normalised* coordinates (the object inside the unit sphere) to
pixels; it is split into intrinsics K and a rotation by an RQ decomposition of its left 3×3 block
(made positive on K's diagonal, a proper rotation), and the camera centre is its null vector
(``−M⁻¹ p₄``), so the poses are exact whatever the scale of ``scale_mat``. K's skew (zero for
DTU's calibration up to rounding) is dropped, and a camera with a real one refused. NeuS's pixel
convention (the first pixel's centre at 0) is kept by adding 0.5 to the principal point
(:meth:`~sdfrecon.geometry.camera.Camera.rays` puts pixel centres at +0.5).

Training happens in the normalised frame (bounding sphere: the unit sphere); the dataset's
``world_from_scene`` is ``scale_mat_0`` so that meshes are written in the input's world
coordinates (``mesh.ply``) and a ``gt_mesh`` given in world coordinates is scored correctly.

Images are resized to ``size`` pixels wide (the aspect kept; PIL ``BOX``) and, where masks exist
and ``use_masks`` is set, composited onto ``background`` through the mask (the masked-DTU setting
of IDR and NeuS); masks then give the mask loss its coverage. Decoded views are cached as
nerf_synthetic's are.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
from PIL import Image

from sdfrecon.config.errors import ConfigError
from sdfrecon.data.kinds import as_settings
from sdfrecon.data.multiview import MultiViewDataset
from sdfrecon.data.settings import DtuSettings
from sdfrecon.geometry.camera import Camera
from sdfrecon.geometry.mesh import similarity_scale

IMAGE_EXTS = (".png", ".jpg", ".jpeg")


def rq(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """RQ decomposition of a 3×3 matrix: ``m = K @ R`` with K upper triangular with a positive
    diagonal and R orthogonal (``det R = ±1``, the sign of ``det m``)."""
    flip = np.eye(3)[::-1]
    q, r = np.linalg.qr((flip @ m).T)
    k = flip @ r.T @ flip
    rot = flip @ q.T
    d = np.diag(np.sign(np.diag(k)))
    return k @ d, d @ rot


def decompose_projection(p: np.ndarray, where: str) -> tuple[np.ndarray, np.ndarray]:
    """Split a 3×4 projection ``P = λ·K·[R | −R·C]`` into (K (3×3, K[2,2] = 1), camera-to-world
    (4×4, OpenCV axes)). Errors name ``where``."""
    m = p[:, :3]
    if not np.isfinite(p).all() or not np.linalg.cond(m) < 1e12:
        raise ConfigError(where, "the projection's left 3×3 block is singular (not a camera)")
    centre = -np.linalg.solve(m, p[:, 3])  # the null vector: unchanged by P's scale and sign
    k, rot = rq(m)
    if np.linalg.det(rot) < 0:  # P and −P are the same camera: take the proper rotation
        rot, k = -rot, -k
    k = k / k[2, 2]
    if k[0, 0] <= 0 or k[1, 1] <= 0:
        raise ConfigError(where, f"decomposes to non-positive focal lengths ({k[0, 0]:.4g}, {k[1, 1]:.4g})")
    if abs(k[0, 1]) > 1e-3 * k[0, 0]:  # rays are built without skew: refuse rather than bend them
        raise ConfigError(where, f"has a skew of {k[0, 1]:.4g} px (fx {k[0, 0]:.4g}); only cameras without "
                          "skew are supported")
    c2w = np.eye(4)
    c2w[:3, :3] = rot.T
    c2w[:3, 3] = centre
    return k, c2w


def _list_images(d: Path, field: str) -> list[Path]:
    if not d.is_dir():
        raise ConfigError(field, f"{d}: directory not found")
    files = sorted(p for p in d.iterdir() if p.suffix.lower() in IMAGE_EXTS and not p.name.startswith("."))
    if not files:
        raise ConfigError(field, f"{d}: no images ({', '.join(IMAGE_EXTS)})")
    return files


def _matrix(z: Any, key: str, npz: Path) -> np.ndarray:
    if key not in z:
        raise ConfigError(f"{npz}: {key}", "missing")
    try:
        m = np.asarray(z[key], dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{npz}: {key}", f"not numeric ({e})") from e
    if m.shape not in ((4, 4), (3, 4)):
        raise ConfigError(f"{npz}: {key}", f"expected a 4×4 (or 3×4) matrix, got shape {m.shape}")
    if not np.isfinite(m).all():
        raise ConfigError(f"{npz}: {key}", "contains NaN or Inf")
    return m if m.shape == (4, 4) else np.vstack([m, [0.0, 0.0, 0.0, 1.0]])


def load_dtu(root: str | os.PathLike, size: int | None = 200, background: Sequence[float] = (1.0, 1.0, 1.0),
             use_masks: bool = True, cameras_file: str = "cameras_sphere.npz",
             cache_dir: str | os.PathLike | None = None, cache: bool = True,
             bound_radius: float = 1.0) -> MultiViewDataset:
    """Load a DTU scene (IDR/NeuS layout, see the module docstring) as a :class:`MultiViewDataset`
    in the normalised frame, views ``size`` pixels wide (``None``: the original size), with
    ``world_from_scene`` = ``scale_mat_0``. Every bad input raises :class:`ConfigError` naming the
    file and field."""
    from sdfrecon.data.capture import cached_views, composite, read_image, read_mask
    from sdfrecon.data.layout_checks import dataset_root, as_rgb

    root_p, bg = dataset_root(root), as_rgb(background)
    images = _list_images(root_p / "image", "dataset.root")
    mask_dir = root_p / "mask"
    masks = _list_images(mask_dir, "dataset.root") if use_masks and mask_dir.is_dir() else None
    if masks is not None and len(masks) != len(images):
        raise ConfigError(f"{mask_dir}", f"{len(masks)} masks for {len(images)} images; expected one per image")
    npz = root_p / cameras_file
    if not npz.is_file():
        raise ConfigError("dataset.cameras_file", f"{npz}: not found")
    try:
        z = dict(np.load(npz, allow_pickle=False))
    except Exception as e:
        raise ConfigError(str(npz), f"cannot read ({type(e).__name__}: {e})") from e
    n_cams = len([k for k in z if k.startswith("world_mat_") and not k.startswith("world_mat_inv")])
    if n_cams != len(images):
        raise ConfigError(f"{npz}: world_mat_*", f"{n_cams} cameras for {len(images)} images in "
                          f"{root_p / 'image'}; expected one per image (world_mat_0 … world_mat_{len(images) - 1})")
    cams_raw, scale0 = [], None
    for i in range(len(images)):
        world = _matrix(z, f"world_mat_{i}", npz)
        scale = _matrix(z, f"scale_mat_{i}", npz)
        if similarity_scale(scale) is None:
            raise ConfigError(f"{npz}: scale_mat_{i}", "expected a similarity (a scaled rotation and a shift)")
        if scale0 is None:
            scale0 = scale
        k, c2w = decompose_projection((world @ scale)[:3], f"{npz}: world_mat_{i}")
        cams_raw.append((k, c2w))

    def build() -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
        rgbs, alphas, wh = [], [], None
        for i, p in enumerate(images):
            c, a, wh_i = read_image(p, size, f"{root_p / 'image'}[{i}]", wh)
            wh = wh or wh_i
            if masks is not None:
                a = read_mask(masks[i], c.shape[:2], f"{mask_dir}[{i}]")
            rgbs.append(composite(c, a, bg))
            alphas.append(np.ones(c.shape[:2], np.float32) if a is None else a.astype(np.float32))
        return np.stack(rgbs), np.stack(alphas), wh

    rgb, alpha, wh = cached_views(f"dtu-{root_p.name}", {
        "npz": str(npz.resolve()), "mtime_ns": npz.stat().st_mtime_ns, "images": [str(p) for p in images],
        "masks": [str(p) for p in masks or []], "size": size, "background": list(bg)}, len(images), build,
        cache, cache_dir)
    w0, h0 = wh
    h, w = rgb.shape[1:3]
    sx, sy = w / w0, h / h0
    cams = [Camera(w, h, k[0, 0] * sx, k[1, 1] * sy, (k[0, 2] + 0.5) * sx, (k[1, 2] + 0.5) * sy,
                   torch.from_numpy(c2w)) for k, c2w in cams_raw]
    return MultiViewDataset(
        name=root_p.name, images=torch.from_numpy(rgb), cameras=cams, names=[p.stem for p in images],
        bound_center=torch.zeros(3, dtype=torch.float64), bound_radius=float(bound_radius),
        masks=torch.from_numpy(alpha) if masks is not None else None, background=bg,
        source=str(npz), world_from_scene=scale0)


def write_dtu(root: str | os.PathLike, ds: MultiViewDataset, world_from_scene: np.ndarray) -> Path:
    """Write ``ds`` (views in the scene's frame, masks where it has them) in the IDR/NeuS layout
    with the world ``world_from_scene`` (4×4 similarity) maps the scene into: the inverse of
    :func:`load_dtu`, for round-trip tests and for exporting renders of known geometry."""
    root = Path(root)
    (root / "image").mkdir(parents=True, exist_ok=True)
    mats: dict[str, np.ndarray] = {}
    t = np.asarray(world_from_scene, np.float64)
    straight = ds.straight_images()  # the loader composites onto the background again
    for i, cam in enumerate(ds.cameras):
        img = (straight[i].numpy() * 255.0 + 0.5).clip(0, 255).astype(np.uint8)
        Image.fromarray(img, "RGB").save(root / "image" / f"{i:06d}.png")
        if ds.masks is not None:
            (root / "mask").mkdir(exist_ok=True)
            m = (ds.masks[i].numpy() * 255.0 + 0.5).clip(0, 255).astype(np.uint8)
            Image.fromarray(np.repeat(m[..., None], 3, -1), "RGB").save(root / "mask" / f"{i:03d}.png")
        k = np.array([[cam.fx, 0.0, cam.cx - 0.5], [0.0, cam.fy, cam.cy - 0.5], [0.0, 0.0, 1.0]])
        c2w_world = t @ cam.c2w.numpy()  # the camera in the world (its rotation scaled by s)
        s = abs(np.linalg.det(t[:3, :3])) ** (1.0 / 3.0)
        rot = c2w_world[:3, :3] / s
        w2c = np.eye(4)
        w2c[:3, :3] = rot.T
        w2c[:3, 3] = -rot.T @ c2w_world[:3, 3]
        world = np.eye(4)
        world[:3] = k @ w2c[:3]
        mats[f"world_mat_{i}"] = world
        mats[f"scale_mat_{i}"] = t
    np.savez(root / "cameras_sphere.npz", **mats)
    return root


def dtu_from_config(cfg: Any) -> MultiViewDataset:
    """:func:`load_dtu` with the fields of a ``dataset=dtu`` config (a dict, DictConfig or
    :class:`~sdfrecon.data.settings.DtuSettings`)."""
    s = as_settings(DtuSettings, cfg)
    return load_dtu(s.root, s.size, s.background, s.use_masks, s.cameras_file, s.cache_dir, s.cache,  # type: ignore[arg-type]
                    s.bound_radius)


__all__ = ["decompose_projection", "dtu_from_config", "load_dtu", "rq", "write_dtu"]
