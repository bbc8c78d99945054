"""NeRF-synthetic (Blender) scenes: the reader (:func:`load_nerf_synthetic`, with its cache of decoded
views) and the writer (:func:`write_nerf_synthetic`), both of a
:class:`~sdfrecon.data.multiview.MultiViewDataset`.

NeRF-synthetic layout (``root/transforms_{split}.json``)::

    {"camera_angle_x": <horizontal FOV, radians>,
     "frames": [{"file_path": "./train/r_0", "transform_matrix": [[4×4 Blender c2w]]}, ...]}

``file_path`` is relative to ``root`` (a leading ``./`` is fine) and usually has no extension
(``.png`` is tried first). Images are RGBA; alpha is composited onto ``background`` at full
resolution, then the image is area-resampled (PIL ``BOX``: every output pixel is the mean of the
input pixels it covers, so no ringing and values stay in [0, 1]) to ``size × size``.

Splits. Training on ``split="train"``, the evaluation views are chosen by ``eval_split``: with
``"auto"`` (the default) the frames of ``transforms_test.json`` when the scene has one (as every
official NeRF-synthetic scene), appended after the train frames under the names ``test_<frame>``
and listed in :attr:`~sdfrecon.data.multiview.MultiViewDataset.holdout`; ``"test"`` / ``"val"``
require that file; without a split file (the shared lego has only training views) or with
``"holdout"``, frames ``0, k, 2k, …`` of train (``k = holdout_every``, 10) are held out instead.
:func:`~sdfrecon.data.view_selection.select_views` takes ``holdout`` as the evaluation views, so
they are never trained on. ``split="val"`` or
``"test"`` loads that split alone (or, without its file, exactly the held-out train frames).

Cache. Decoding and resizing 100 PNGs of 800² takes seconds; the resized arrays are cached as
``.npz`` in ``cache_dir`` (default ``~/.cache/sdfrecon/multiview``) under a key of the transforms
file's absolute path and modification time, the frame list, the size and the background, so a
second load reads one file. Writes are atomic (temporary file, then rename); an unreadable cache
entry is rebuilt.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch
from PIL import Image

from sdfrecon.config.errors import ConfigError
from sdfrecon.data.image_cache import CACHE_VERSION, DEFAULT_CACHE_DIR, _read_cache, _write_cache
from sdfrecon.data.layout_checks import _read_json, as_rgb, dataset_root
from sdfrecon.data.multiview import MultiViewDataset
from sdfrecon.geometry.camera import Camera

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PNG_IEND_TAIL = b"IEND\xaeB`\x82"  # the IEND chunk's type and CRC
SPLITS = ("train", "val", "test")


def _frame_image(root: Path, frame: Any, where: str) -> Path:
    if not isinstance(frame, dict) or not isinstance(frame.get("file_path"), str) or not frame["file_path"]:
        raise ConfigError(f"{where}.file_path", "missing (expected a path relative to the dataset root)")
    rel = frame["file_path"]
    for cand in (root / (rel + ".png"), root / rel):
        if cand.is_file():
            return cand
    raise ConfigError(f"{where}.file_path", f"image not found: {root / rel}[.png]")


def _frame_matrix(frame: dict, where: str) -> np.ndarray:
    if "transform_matrix" not in frame:
        raise ConfigError(f"{where}.transform_matrix", "missing")
    try:
        m = np.asarray(frame["transform_matrix"], dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{where}.transform_matrix", f"not a numeric 4×4 matrix ({e})") from e
    if m.shape != (4, 4):
        raise ConfigError(f"{where}.transform_matrix", f"expected 4×4, got shape {m.shape}")
    if not np.isfinite(m).all():
        raise ConfigError(f"{where}.transform_matrix", "contains NaN or Inf")
    return m


def _load_image(path: Path, bg: tuple[float, float, float], size: int | None, where: str,
                expect: tuple[int, int] | None) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    """Return (rgb (S, S, 3), alpha (S, S), original (W, H)) of one RGBA image, composited, resized."""
    try:
        with open(path, "rb") as f:  # a PNG ends with its 12-byte IEND chunk; PIL forgives its loss
            head = f.read(8)
            f.seek(max(0, os.fstat(f.fileno()).st_size - 8))
            if head == PNG_SIGNATURE and f.read(8) != PNG_IEND_TAIL:
                raise ConfigError(f"{where}.file_path", f"{path}: truncated PNG (it does not end with "
                                  "an IEND chunk)")
        with Image.open(path) as im:  # verify: chunk CRCs up to IEND, so a cut file is caught
            im.verify()               # even where the pixels it still holds would decode
        with Image.open(path) as im:
            im.load()
            wh = im.size
            if expect is not None and wh != expect:
                raise ConfigError(f"{where}.file_path", f"{path}: image is {wh[0]}×{wh[1]} but the "
                                  f"first frame's is {expect[0]}×{expect[1]}; all views must share one size")
            rgba = np.asarray(im.convert("RGBA"), dtype=np.float32) / 255.0
    except ConfigError:
        raise
    except Exception as e:  # PIL raises several types for corrupt files
        raise ConfigError(f"{where}.file_path", f"{path}: cannot read image ({type(e).__name__}: {e})") from e
    a = rgba[..., 3]
    rgb = rgba[..., :3] * a[..., None] + np.asarray(bg, np.float32) * (1.0 - a[..., None])
    chans = [rgb[..., 0], rgb[..., 1], rgb[..., 2], a]
    if size is not None and (size, size) != wh:
        chans = [np.asarray(Image.fromarray(np.ascontiguousarray(c, dtype=np.float32))
                            .resize((size, size), Image.Resampling.BOX)) for c in chans]
    out = np.clip(np.stack(chans, -1), 0.0, 1.0).astype(np.float32)
    return out[..., :3], out[..., 3], wh


def _cache_key(transforms: Path, frames: list[str], size: int | None, bg: tuple[float, ...]) -> str:
    blob = json.dumps({"v": CACHE_VERSION, "path": str(transforms.resolve()),
                       "mtime_ns": transforms.stat().st_mtime_ns, "frames": frames, "size": size,
                       "background": list(bg)}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:24]


def _resize_camera(cam: Camera, size: int | None) -> Camera:
    if size is None:
        return cam
    sx, sy = size / cam.width, size / cam.height
    return Camera(size, size, cam.fx * sx, cam.fy * sy, cam.cx * sx, cam.cy * sy, cam.c2w, cam.distortion)


EVAL_SPLITS = ("auto", "test", "val", "holdout")


def _read_split(root: Path, transforms: Path, split: str, pick: Callable[[int], list[int]], size: int | None,
                bg: tuple[float, float, float], cache_dir: str | os.PathLike | None, cache: bool,
                expect: tuple[int, int] | None = None
                ) -> tuple[np.ndarray, np.ndarray, list[Camera], list[str], tuple[int, int]]:
    """Read the frames ``pick(n_frames)`` of one transforms file: (rgb (N, S, S, 3), alpha (N, S, S),
    cameras, names, original (W, H)); ``expect`` is the (W, H) every image must have."""
    meta = _read_json(transforms)
    angle = meta.get("camera_angle_x")
    if isinstance(angle, bool) or not isinstance(angle, (int, float)) or not 0 < angle < math.pi:
        raise ConfigError(f"{transforms}: camera_angle_x",
                          "missing" if angle is None else f"expected a field of view in (0, π) radians, got {angle!r}")
    frames = meta.get("frames")
    if not isinstance(frames, list) or not frames:
        raise ConfigError(f"{transforms}: frames", "no frames" if isinstance(frames, list) or frames is None
                          else f"expected a list, got {type(frames).__name__}")
    chosen = pick(len(frames))
    where = [f"{transforms}: frames[{i}]" for i in chosen]
    paths = [_frame_image(root, frames[i], w) for i, w in zip(chosen, where)]
    mats = [_frame_matrix(frames[i], w) for i, w in zip(chosen, where)]

    key = _cache_key(transforms, [str(p) for p in paths], size, bg)
    cache_path = Path(cache_dir if cache_dir is not None else DEFAULT_CACHE_DIR).expanduser() / \
        f"{root.name}-{split}-{key}.npz"
    cached = _read_cache(cache_path, len(paths)) if cache else None
    if cached is not None and (expect is None or cached[2] == expect):
        rgb, alpha, wh = cached
    else:
        rgbs, alphas, wh = [], [], expect
        for p, w in zip(paths, where):
            c, a, wh_i = _load_image(p, bg, size, w, wh)
            wh = wh or wh_i
            rgbs.append(c)
            alphas.append(a)
        rgb, alpha = np.stack(rgbs), np.stack(alphas)
        if cache:
            _write_cache(cache_path, rgb, alpha, wh)
    w0, h0 = wh
    cams = []
    for m, w in zip(mats, where):
        try:
            cams.append(_resize_camera(Camera.from_blender(m, w0, h0, float(angle)), size))
        except ConfigError as e:
            raise ConfigError(f"{w}.transform_matrix", str(e)) from e
    names = [Path(frames[i]["file_path"]).name for i in chosen]
    return rgb, alpha, cams, names, wh


def load_nerf_synthetic(root: str | os.PathLike, split: str = "train", size: int | None = 128,
                        background: Sequence[float] = (1.0, 1.0, 1.0),
                        cache_dir: str | os.PathLike | None = None, cache: bool = True,
                        bound_center: Sequence[float] = (0.0, 0.0, 0.0), bound_radius: float = 1.5,
                        holdout_every: int = 10, eval_split: str = "auto") -> MultiViewDataset:
    """Load a NeRF-synthetic split as a :class:`MultiViewDataset` of ``size × size`` views (``None``:
    the original size) with alpha composited onto ``background``; see the module docstring for
    the layout, the fallback split and the cache. The bounding sphere defaults to radius 1.5 at the
    origin (the Blender scenes fit in [−1.5, 1.5]³).

    With ``split="train"`` the evaluation views come from ``eval_split``: ``"auto"`` (the default)
    appends the frames of ``transforms_test.json`` when it exists (named ``test_<frame>``) and
    lists them in ``holdout``, otherwise holds out every ``holdout_every``-th train frame;
    ``"test"`` or ``"val"`` require that split's file; ``"holdout"`` always holds out train frames.
    Raises :class:`ConfigError` naming the file and field of any bad input."""
    root_p, bg = dataset_root(root), as_rgb(background)
    transforms = root_p / f"transforms_{split}.json"
    fallback = False
    if not transforms.is_file():
        train = root_p / "transforms_train.json"
        if split == "train" or not train.is_file():
            raise ConfigError("dataset.root", f"{transforms}: not found"
                              + ("" if split == "train" else " (and no transforms_train.json to split)"))
        transforms, fallback = train, True
    # the split evaluated on, when training on train: a split file, or frames held out of train
    eval_file: Path | None = None
    if split == "train" and eval_split != "holdout":
        name = "test" if eval_split == "auto" else eval_split
        cand = root_p / f"transforms_{name}.json"
        if cand.is_file():
            eval_file = cand
        elif eval_split != "auto":
            raise ConfigError("dataset.eval_split", f"{cand}: not found (eval_split=auto or holdout evaluates "
                              f"on every {holdout_every}th train frame instead)")
    held_of = (lambda n: [i for i in range(n) if i % holdout_every == 0])
    rgb, alpha, cams, names, wh = _read_split(
        root_p, transforms, split, held_of if fallback else (lambda n: list(range(n))), size, bg, cache_dir, cache)
    holdout: list[int] = []
    source = str(transforms)
    if eval_file is not None:
        ename = eval_file.stem.split("_", 1)[1]
        e_rgb, e_alpha, e_cams, e_names, _ = _read_split(
            root_p, eval_file, ename, lambda n: list(range(n)), size, bg, cache_dir, cache,
            expect=wh if size is None else None)  # resized views share a size whatever their originals
        holdout = list(range(len(names), len(names) + len(e_names)))
        rgb, alpha = np.concatenate([rgb, e_rgb]), np.concatenate([alpha, e_alpha])
        cams, names = cams + e_cams, names + [f"{ename}_{n}" for n in e_names]
        source = f"{transforms} + {eval_file.name}"
    elif split == "train":
        holdout = held_of(len(names))
    return MultiViewDataset(
        name=root_p.name, images=torch.from_numpy(rgb), cameras=cams, names=names,
        bound_center=torch.as_tensor(list(bound_center), dtype=torch.float64),
        bound_radius=float(bound_radius), masks=torch.from_numpy(alpha), background=bg,
        holdout=holdout, source=source)


def write_nerf_synthetic(root: str | os.PathLike, ds: MultiViewDataset, test: Sequence[int] = ()) -> Path:
    """Write ``ds`` as a NeRF-synthetic (Blender) scene, the inverse of :func:`load_nerf_synthetic`:
    ``transforms_train.json`` with every view not in ``test`` and ``transforms_test.json`` with
    those in ``test`` (when any), RGBA PNGs (straight colour, alpha the coverage mask or opaque)
    under ``train/`` and ``test/``, Blender camera-to-world matrices. The views must share one
    horizontal field of view with square pixels and a centred principal point (the layout has
    no other intrinsics); the poses are written in ``ds``'s frame as they are."""
    root = Path(root)
    c0 = ds.cameras[0]
    for i, c in enumerate(ds.cameras):
        if (abs(c.fx - c.fy) > 1e-6 * c.fx or abs(c.cx - c.width / 2) > 1e-6 or abs(c.cy - c.height / 2) > 1e-6
                or abs(c.camera_angle_x - c0.camera_angle_x) > 1e-9 or (c.width, c.height) != (c0.width, c0.height)):
            raise ValueError(f"view {i}: the Blender layout needs one field of view, square pixels and a centred "
                             "principal point for every view")
    rgb = ds.straight_images().numpy()
    alpha = np.ones(rgb.shape[:3], np.float32) if ds.masks is None else ds.masks.numpy()
    held = {int(i) for i in test}
    for split, idx in (("train", [i for i in range(len(ds)) if i not in held]), ("test", sorted(held))):
        if not idx:
            continue
        (root / split).mkdir(parents=True, exist_ok=True)
        frames = []
        for k, i in enumerate(idx):
            px = np.dstack([rgb[i], alpha[i]])
            Image.fromarray((px * 255.0 + 0.5).clip(0, 255).astype(np.uint8), "RGBA").save(root / split / f"r_{k}.png")
            frames.append({"file_path": f"./{split}/r_{k}", "transform_matrix": ds.cameras[i].blender_matrix().tolist()})
        (root / f"transforms_{split}.json").write_text(json.dumps(
            {"camera_angle_x": c0.camera_angle_x, "frames": frames}, indent=1))
    return root
