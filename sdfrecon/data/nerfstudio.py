"""nerfstudio captures (``dataset=nerfstudio``): ``root/transforms.json`` as ``ns-process-data``
writes it.

Fields (top level, or per frame where a frame overrides them)::

    camera_model   PINHOLE | SIMPLE_PINHOLE | OPENCV (k1, k2, p1, p2; k3 = k4 = 0)
    fl_x, fl_y     focal lengths in pixels (SIMPLE_PINHOLE: fl_x for both)
    cx, cy         principal point in pixels (nerfstudio's rays, as this project's, go through pixel
                   centres at +0.5, so these are used as they are)
    w, h           image size in pixels
    frames         [{file_path, transform_matrix (4×4 camera-to-world, OpenGL axes: −z forward,
                   +y up), mask_path (optional)}]
    applied_transform  3×4 (optional): the transform ns-process-data applied to the capture's
                   world (e.g. COLMAP's) to give these poses; meshes are written back in that world
    ply_file_path  (optional) sparse points in the poses' world, for the scene's bounds

Images are resized to ``size`` pixels wide (aspect kept); an RGBA image's alpha or the frame's
mask (grey, white = object) gives the coverage mask and composites the image onto ``background``.
Distortion is not resampled away: the rays go through the OpenCV model
(:class:`~sdfrecon.geometry.camera.Camera`'s ``distortion``). The bounding sphere comes from the sparse
points or the cameras (:mod:`sdfrecon.data.scene_bounds`) unless ``bound_center``/``bound_radius``
are given, in the poses' world; training happens in the frame where it is the unit sphere. Evaluation views: every ``holdout_every``-th frame unless
``eval_views`` says otherwise.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
from PIL import Image

from sdfrecon.config.errors import ConfigError
from sdfrecon.data.kinds import as_settings
from sdfrecon.data.layout_checks import _read_json
from sdfrecon.data.multiview import MultiViewDataset
from sdfrecon.data.settings import NerfstudioSettings
from sdfrecon.geometry.camera import Camera, blender_to_opencv
from sdfrecon.geometry.mesh import similarity_scale

CAMERA_MODELS = ("PINHOLE", "SIMPLE_PINHOLE", "OPENCV")
INTRINSICS = ("fl_x", "fl_y", "cx", "cy", "w", "h", "k1", "k2", "k3", "k4", "p1", "p2", "camera_model")


def _num(v: Any, where: str, positive: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or (positive and v <= 0):
        raise ConfigError(where, f"expected a {'positive ' if positive else ''}finite number, got {v!r}")
    return float(v)


def _intrinsics(meta: dict, frame: dict, where: str) -> tuple[int, int, float, float, float, float, tuple | None]:
    """(w, h, fx, fy, cx, cy, distortion) of a frame: its own fields over the file's."""
    f = {k: frame[k] if k in frame else meta.get(k) for k in INTRINSICS}
    model = f["camera_model"] or "PINHOLE"
    if model not in CAMERA_MODELS:
        raise ConfigError(f"{where}.camera_model", f"{model!r} is not supported; expected one of {CAMERA_MODELS}")
    for k in ("fl_x", "cx", "cy", "w", "h") + (("fl_y",) if model != "SIMPLE_PINHOLE" else ()):
        if f[k] is None:
            raise ConfigError(f"{where}.{k}", "missing (neither in the frame nor at the top level)")
    w, h = _num(f["w"], f"{where}.w", True), _num(f["h"], f"{where}.h", True)
    if w != int(w) or h != int(h):
        raise ConfigError(f"{where}.w/h", f"expected whole pixels, got {w}×{h}")
    fx = _num(f["fl_x"], f"{where}.fl_x", True)
    fy = fx if model == "SIMPLE_PINHOLE" else _num(f["fl_y"], f"{where}.fl_y", True)
    cx, cy = _num(f["cx"], f"{where}.cx"), _num(f["cy"], f"{where}.cy")
    dist = None
    if model == "OPENCV":
        dist = tuple(_num(f[k] or 0.0, f"{where}.{k}") for k in ("k1", "k2", "p1", "p2"))
        for k in ("k3", "k4"):
            if f[k]:
                raise ConfigError(f"{where}.{k}", f"is {f[k]}; only k1, k2, p1, p2 of the OPENCV model are supported")
    return int(w), int(h), fx, fy, cx, cy, dist


def _matrix(v: Any, shape: tuple[int, int], where: str) -> np.ndarray:
    try:
        m = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ConfigError(where, f"not a numeric matrix ({e})") from e
    if m.shape == (3, 4) and shape == (4, 4):
        m = np.vstack([m, [0.0, 0.0, 0.0, 1.0]])
    if m.shape != shape:
        raise ConfigError(where, f"expected {shape[0]}×{shape[1]}, got shape {m.shape}")
    if not np.isfinite(m).all():
        raise ConfigError(where, "contains NaN or Inf")
    return m


def _sparse_points(root: Path, meta: dict, where: str) -> np.ndarray | None:
    rel = meta.get("ply_file_path")
    if not rel:
        return None
    path = root / str(rel)
    try:
        import pyvista as pv

        return np.asarray(pv.read(str(path)).points, dtype=np.float64)
    except Exception as e:
        raise ConfigError(f"{where}: ply_file_path", f"{path}: cannot read sparse points ({e})") from e


def load_nerfstudio(root: str | os.PathLike, size: int | None = 128, background: Sequence[float] = (1.0, 1.0, 1.0),
                    bound_center: Sequence[float] | None = None, bound_radius: float | None = None,
                    camera_ratio: float = 2.5, holdout_every: int = 8, transforms: str = "transforms.json",
                    cache_dir: str | os.PathLike | None = None, cache: bool = True) -> MultiViewDataset:
    """Load a nerfstudio capture (see the module docstring) as a :class:`MultiViewDataset` in the
    frame where the scene's bounding sphere is the unit sphere, with ``world_from_scene`` back to
    the capture's world (that normalisation and ``applied_transform`` undone) and ``holdout``
    every ``holdout_every``-th frame. Errors name the file and field."""
    from sdfrecon.data.capture import cached_views, composite, read_image, read_mask
    from sdfrecon.data.layout_checks import dataset_root, as_rgb
    from sdfrecon.data.scene_bounds import normalize_cameras, resolve_bounds

    root_p, bg = dataset_root(root), as_rgb(background)
    tf = root_p / transforms
    if not tf.is_file():
        raise ConfigError("dataset.root", f"{tf}: not found")
    meta = _read_json(tf)
    frames = meta.get("frames")
    if not isinstance(frames, list) or not frames:
        raise ConfigError(f"{tf}: frames", "no frames" if isinstance(frames, list) or frames is None
                          else f"expected a list, got {type(frames).__name__}")
    intr, c2ws, paths, masks = [], [], [], []
    for i, fr in enumerate(frames):
        where = f"{tf}: frames[{i}]"
        if not isinstance(fr, dict):
            raise ConfigError(where, f"expected an object, got {type(fr).__name__}")
        intr.append(_intrinsics(meta, fr, where))
        if "transform_matrix" not in fr:
            raise ConfigError(f"{where}.transform_matrix", "missing")
        c2ws.append(blender_to_opencv(torch.from_numpy(_matrix(fr["transform_matrix"], (4, 4),
                                                               f"{where}.transform_matrix"))).numpy())
        fp = fr.get("file_path")
        if not isinstance(fp, str) or not fp:
            raise ConfigError(f"{where}.file_path", "missing (expected a path relative to the capture)")
        if not (root_p / fp).is_file():
            raise ConfigError(f"{where}.file_path", f"image not found: {root_p / fp}")
        paths.append(root_p / fp)
        mp = fr.get("mask_path")
        if mp is not None and not (isinstance(mp, str) and (root_p / mp).is_file()):
            raise ConfigError(f"{where}.mask_path", f"mask not found: {root_p / str(mp)}")
        masks.append(root_p / mp if mp else None)
    sizes = {(w, h) for w, h, *_ in intr}
    if len(sizes) != 1:
        raise ConfigError(f"{tf}: w/h", f"all frames must share one image size, got {sorted(sizes)}")
    t_world = None
    if meta.get("applied_transform") is not None:
        applied = _matrix(meta["applied_transform"], (4, 4), f"{tf}: applied_transform")
        if similarity_scale(applied) is None:
            raise ConfigError(f"{tf}: applied_transform", "expected a similarity (a scaled rotation and a shift)")
        t_world = np.linalg.inv(applied)

    want = next(iter(sizes))

    def build() -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
        rgbs, alphas = [], []
        for i, (p, mp) in enumerate(zip(paths, masks)):
            c, a, _ = read_image(p, size, f"{tf}: frames[{i}].file_path", expect=want)
            if mp is not None:
                a = read_mask(mp, c.shape[:2], f"{tf}: frames[{i}].mask_path")
            rgbs.append(composite(c, a, bg))
            alphas.append(np.full(c.shape[:2], np.nan, np.float32) if a is None else a.astype(np.float32))
        return np.stack(rgbs), np.stack(alphas), want

    rgb, alpha, wh = cached_views(f"ns-{root_p.name}", {
        "tf": str(tf.resolve()), "mtime_ns": tf.stat().st_mtime_ns, "images": [str(p) for p in paths],
        "masks": [str(p) for p in masks], "size": size, "background": list(bg)}, len(paths), build, cache, cache_dir)
    known = ~np.isnan(alpha).any(axis=(1, 2))
    if known.any() and not known.all():
        raise ConfigError(f"{tf}: frames", f"{int((~known).sum())} of {len(known)} frames have no mask or "
                          "alpha; give every frame one, or none")
    h, w = rgb.shape[1:3]
    sx, sy = w / wh[0], h / wh[1]
    cams = [Camera(w, h, fx * sx, fy * sy, cx * sx, cy * sy, torch.from_numpy(c2w), dist)
            for (_, _, fx, fy, cx, cy, dist), c2w in zip(intr, c2ws)]
    centre, radius, how = resolve_bounds(bound_center, bound_radius, _sparse_points(root_p, meta, str(tf)),
                                         np.stack(c2ws), camera_ratio, f"{tf}: scene bounds")
    cams, back = normalize_cameras(cams, centre, radius)
    return MultiViewDataset(
        name=root_p.name, images=torch.from_numpy(rgb), cameras=cams, names=[p.stem for p in paths],
        bound_center=torch.zeros(3, dtype=torch.float64), bound_radius=1.0,
        masks=torch.from_numpy(alpha) if known.all() else None, background=bg,
        holdout=list(range(0, len(paths), holdout_every)), source=f"{tf} (bounds from {how})",
        world_from_scene=back if t_world is None else t_world @ back)


def write_nerfstudio(root: str | os.PathLike, ds: MultiViewDataset, applied_transform: np.ndarray | None = None,
                     camera_model: str = "OPENCV", masks_as: str = "mask", points: np.ndarray | None = None) -> Path:
    """Write ``ds`` as a nerfstudio capture (the inverse of :func:`load_nerfstudio`): its poses
    in OpenGL axes, global intrinsics, per-frame masks (``masks_as="mask"``) or RGBA images
    (``"alpha"``). ``applied_transform`` (4×4 similarity) is recorded as the transform that took
    the capture's world to ``ds``'s frame (so that world is ``applied⁻¹ · frame``), as
    ns-process-data records the one it applied to COLMAP's world. ``points`` (N, 3), in the poses'
    frame, are written as ``sparse_pc.ply`` and named by ``ply_file_path`` (the sparse points
    ns-process-data exports, which bound the scene)."""
    from sdfrecon.geometry.camera import opencv_to_blender

    root = Path(root)
    (root / "images").mkdir(parents=True, exist_ok=True)
    c0 = ds.cameras[0]
    meta: dict[str, Any] = {"camera_model": camera_model, "fl_x": c0.fx, "fl_y": c0.fy, "cx": c0.cx, "cy": c0.cy,
                            "w": c0.width, "h": c0.height, "frames": []}
    if c0.distortion is not None:
        meta.update(zip(("k1", "k2", "p1", "p2"), c0.distortion))
    if applied_transform is not None:
        meta["applied_transform"] = np.asarray(applied_transform, np.float64)[:3].tolist()
    straight = ds.straight_images()  # the loader composites onto the background again
    for i, cam in enumerate(ds.cameras):
        img = (straight[i].numpy() * 255.0 + 0.5).clip(0, 255).astype(np.uint8)
        name = f"images/frame_{i:05d}.png"
        frame: dict[str, Any] = {"file_path": name}
        if ds.masks is not None and masks_as == "alpha":
            m = (ds.masks[i].numpy() * 255.0 + 0.5).clip(0, 255).astype(np.uint8)
            Image.fromarray(np.dstack([img, m]), "RGBA").save(root / name)
        else:
            Image.fromarray(img, "RGB").save(root / name)
            if ds.masks is not None:
                (root / "masks").mkdir(exist_ok=True)
                m = (ds.masks[i].numpy() * 255.0 + 0.5).clip(0, 255).astype(np.uint8)
                Image.fromarray(m, "L").save(root / f"masks/mask_{i:05d}.png")
                frame["mask_path"] = f"masks/mask_{i:05d}.png"
        frame["transform_matrix"] = opencv_to_blender(cam.c2w).tolist()
        meta["frames"].append(frame)
    if points is not None:
        pts = np.asarray(points, np.float64).reshape(-1, 3)
        (root / "sparse_pc.ply").write_text(
            f"ply\nformat ascii 1.0\nelement vertex {len(pts)}\nproperty float x\nproperty float y\n"
            "property float z\nend_header\n" + "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in pts.tolist()))
        meta["ply_file_path"] = "sparse_pc.ply"
    (root / "transforms.json").write_text(json.dumps(meta, indent=1))
    return root


def nerfstudio_from_config(cfg: Any) -> MultiViewDataset:
    """:func:`load_nerfstudio` with the fields of a ``dataset=nerfstudio`` config (a dict,
    DictConfig or :class:`~sdfrecon.data.settings.NerfstudioSettings`)."""
    s = as_settings(NerfstudioSettings, cfg)
    return load_nerfstudio(s.root, s.size, s.background, s.bound_center, s.bound_radius,  # type: ignore[arg-type]
                           s.camera_ratio, s.holdout_every, s.transforms, s.cache_dir, s.cache)
