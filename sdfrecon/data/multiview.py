"""Multi-view image datasets: NeRF-synthetic (Blender) scenes and renders of analytic scenes
(and of triangle meshes, by VTK: :mod:`sdfrecon.data.mesh_views`, ``kind: mesh_views``).

:class:`MultiViewDataset` holds N views as float32 images (N, H, W, 3) in [0, 1], one
:class:`~sdfrecon.cameras.Camera` per view (OpenCV convention, intrinsics for the stored size) and
a bounding sphere of the scene, and turns views into rays in world coordinates.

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
and listed in :attr:`MultiViewDataset.holdout`; ``"test"`` / ``"val"`` require that file;
without a split file (the shared lego has only training views) or with ``"holdout"``, frames
``0, k, 2k, …`` of train (``k = holdout_every``, 10) are held out instead. :func:`select_views`
takes ``holdout`` as the evaluation views, so they are never trained on. ``split="val"`` or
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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch
from PIL import Image
from torch import Tensor

from sdfrecon.cameras import Camera
from sdfrecon.errors import ConfigError
from sdfrecon.runs import atomic_file

CACHE_VERSION = 1
DEFAULT_CACHE_DIR = Path("~/.cache/sdfrecon/multiview")
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PNG_IEND_TAIL = b"IEND\xaeB`\x82"  # the IEND chunk's type and CRC
SPLITS = ("train", "val", "test")


@dataclass
class MultiViewDataset:
    """N posed views. ``images`` (N, H, W, 3) float32 in [0, 1] (alpha already composited onto
    ``background``), ``masks`` (N, H, W) float32 coverage in [0, 1] where known, ``cameras`` (OpenCV
    c2w, intrinsics in pixels of the stored H×W), ``names`` per view, the scene's bounding sphere
    (``bound_center`` (3,) float64, ``bound_radius``, world units), ``holdout`` (view indices kept
    for evaluation, see the module docstring) and ``gt_sdf`` (exact signed distances of world
    points, for synthetic scenes)."""

    name: str
    images: Tensor
    cameras: list[Camera]
    names: list[str]
    bound_center: Tensor = field(default_factory=lambda: torch.zeros(3, dtype=torch.float64))
    bound_radius: float = 1.5
    masks: Tensor | None = None
    background: tuple[float, float, float] = (1.0, 1.0, 1.0)
    holdout: list[int] = field(default_factory=list)
    gt_sdf: Callable[[Any], Any] | None = field(default=None, repr=False)
    source: str = ""
    world_from_scene: np.ndarray | None = None

    # ``world_from_scene``: where a loader normalised the input (DTU's scale_mat, a COLMAP
    # scene's bounds), the 4×4 similarity from the frame the views live in to the input's world;
    # meshes are written through it so that they compare with the user's own ground truth

    def __post_init__(self) -> None:
        if self.images.ndim != 4 or self.images.shape[-1] != 3:
            raise ValueError(f"images must be (N, H, W, 3), got {tuple(self.images.shape)}")
        if not (len(self.cameras) == len(self.names) == self.images.shape[0]):
            raise ValueError(f"{self.images.shape[0]} images, {len(self.cameras)} cameras, {len(self.names)} names")
        c = torch.as_tensor(self.bound_center, dtype=torch.float64)
        if c.numel() != 3 or not torch.isfinite(c).all():
            raise ConfigError("dataset.bound_center", f"expected three finite numbers, got {c.tolist()}")
        self.bound_center = c.reshape(3)
        if not (self.bound_radius > 0 and math.isfinite(self.bound_radius)):
            raise ConfigError("dataset.bound_radius", f"must be positive and finite, got {self.bound_radius}")
        if self.world_from_scene is not None:
            t = np.asarray(self.world_from_scene, dtype=np.float64)
            if t.shape != (4, 4) or not np.isfinite(t).all():
                raise ValueError(f"world_from_scene must be a finite 4×4 matrix, got shape {t.shape}")
            self.world_from_scene = t

    def __len__(self) -> int:
        return int(self.images.shape[0])

    @property
    def height(self) -> int:
        """Image height in pixels."""
        return int(self.images.shape[1])

    @property
    def width(self) -> int:
        """Image width in pixels."""
        return int(self.images.shape[2])

    def rays(self, i: int, device: torch.device | str = "cpu") -> tuple[Tensor, Tensor, Tensor]:
        """Return ``(origins, directions, rgb)`` of every pixel of view ``i``, each (H·W, 3)
        float32 on ``device``: world-coordinate origins and unit directions, row-major over pixels
        (index v·W + u, as :meth:`Camera.rays`), and the pixel colours."""
        o, d = self.cameras[i].rays(device=device)
        return o, d, self.images[i].reshape(-1, 3).to(device)

    def rays_of(self, indices: Sequence[int] | None = None, device: torch.device | str = "cpu"
                ) -> tuple[Tensor, Tensor, Tensor]:
        """Return the rays of several views (all when ``indices`` is None), concatenated view after
        view: ``(origins, directions, rgb)``, each (len(indices)·H·W, 3), as :meth:`rays`."""
        idx = range(len(self)) if indices is None else indices
        parts = [self.rays(int(i), device) for i in idx]
        if not parts:
            raise ConfigError("dataset.views", "no views selected")
        return tuple(torch.cat([p[k] for p in parts]) for k in range(3))  # type: ignore[return-value]

    def near_far(self, origins: Tensor, directions: Tensor, min_near: float = 0.0
                 ) -> tuple[Tensor, Tensor, Tensor]:
        """Return ``(near, far, hit)`` (R,) of world-coordinate rays (R, 3) against the scene's
        bounding sphere (``sdfrecon.render.volume.ray_sphere_near_far``: misses get near = far)."""
        from sdfrecon.render.volume import ray_sphere_near_far

        return ray_sphere_near_far(origins, directions, self.bound_center, self.bound_radius, min_near)

    def transformed(self, matrix: np.ndarray) -> "MultiViewDataset":
        """Return the views in the frame a 4×4 similarity ``matrix`` (``[[s·R, t], [0, 1]]``) maps
        this one into: camera poses ``matrix · c2w`` with the rotation's scale taken out (the
        intrinsics are unchanged), the bounding sphere moved and scaled with them, and
        ``world_from_scene`` composed so it still leads to the same input world."""
        from sdfrecon.mesh import similarity_scale

        m = np.asarray(matrix, dtype=np.float64)
        s = similarity_scale(m)
        if s is None:
            raise ValueError("expected a 4×4 similarity (a scaled rotation and a shift)")
        cams = []
        for c in self.cameras:
            pose = m @ c.c2w.numpy()
            pose[:3, :3] /= s
            cams.append(Camera(c.width, c.height, c.fx, c.fy, c.cx, c.cy, torch.from_numpy(pose), c.distortion))
        center = m[:3, :3] @ self.bound_center.numpy() + m[:3, 3]
        world = None if self.world_from_scene is None else self.world_from_scene @ np.linalg.inv(m)
        return MultiViewDataset(self.name, self.images, cams, list(self.names), torch.from_numpy(center),
                                self.bound_radius * s, self.masks, self.background, list(self.holdout), None,
                                self.source, world)

    def straight_images(self) -> Tensor:
        """The views' own colours before compositing (N, H, W, 3) float32 in [0, 1]: where a pixel
        has coverage ``a > 0``, ``(rgb − (1 − a)·background) / a``; elsewhere (and without masks)
        the image as stored. What a writer stores beside the mask or as an RGBA image's colour, so
        that a loader compositing onto the background gets back these images exactly."""
        if self.masks is None:
            return self.images
        a = self.masks[..., None]
        bg = torch.tensor(self.background, dtype=self.images.dtype)
        straight = (self.images - (1.0 - a) * bg) / a.clamp_min(1e-6)
        return torch.where(a > 0, straight.clamp(0.0, 1.0), self.images)

    def subset(self, indices: Sequence[int]) -> "MultiViewDataset":
        """Return the views ``indices`` as a new dataset (``holdout`` re-indexed to it)."""
        idx = [int(i) for i in indices]
        pos = {j: k for k, j in enumerate(idx)}
        return MultiViewDataset(
            self.name, self.images[idx], [self.cameras[i] for i in idx], [self.names[i] for i in idx],
            self.bound_center, self.bound_radius, None if self.masks is None else self.masks[idx],
            self.background, [pos[j] for j in self.holdout if j in pos], self.gt_sdf, self.source,
            self.world_from_scene)


# -- view selection -----------------------------------------------------------------------------

def _evenly_spaced(items: Sequence[int], k: int, offset: int = 0) -> list[int]:
    """Return ``k`` of ``items`` at evenly spaced positions (``offset`` < len/k shifts them)."""
    n = len(items)
    return [items[offset + (i * n) // k] for i in range(k)]


def select_views(n_total: int, n_views: int | str = "all", eval_views: int | Sequence[int] = 10,
                 seed: int = 0, field_prefix: str = "dataset") -> tuple[list[int], list[int]]:
    """Split view indices ``0 … n_total−1`` into ``(train, eval)`` lists, both sorted and disjoint.

    ``eval_views`` is a list of indices, or a count of views spread evenly over all of them; they
    are fixed by the dataset alone, so runs with different ``n_views`` evaluate on the same views
    and never train on them. ``n_views`` is ``"all"`` (every other view) or a count chosen evenly
    spaced among the rest; ``seed`` shifts that even spacing deterministically (seed 0 starts at the
    first remaining view).
    """
    f_n, f_e = f"{field_prefix}.n_views", f"{field_prefix}.eval_views"
    if isinstance(n_total, bool) or not isinstance(n_total, int) or n_total < 1:
        raise ConfigError(field_prefix, f"the dataset has no views (n_total={n_total!r})")
    if isinstance(eval_views, bool):
        raise ConfigError(f_e, f"expected a count or a list of view indices, got {eval_views!r}")
    if isinstance(eval_views, int):
        if not 0 <= eval_views < n_total:
            raise ConfigError(f_e, f"must be a count in [0, {n_total - 1}] (at least one view must "
                              f"remain for training), got {eval_views}")
        ev = _evenly_spaced(list(range(n_total)), eval_views) if eval_views else []
    else:
        try:
            ev = [int(i) for i in eval_views]
            ok = all(not isinstance(i, bool) and int(i) == i for i in eval_views)
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise ConfigError(f_e, f"expected a count or a list of view indices, got {eval_views!r}")
        bad = [i for i in ev if not 0 <= i < n_total]
        if bad:
            raise ConfigError(f_e, f"view indices {bad} out of range 0..{n_total - 1}")
        if len(set(ev)) != len(ev):
            raise ConfigError(f_e, f"duplicate view indices in {ev}")
        if len(ev) >= n_total:
            raise ConfigError(f_e, "every view is an evaluation view; none is left for training")
    ev_set = set(ev)
    rest = [i for i in range(n_total) if i not in ev_set]
    if isinstance(n_views, str):
        if n_views != "all":
            raise ConfigError(f_n, f"expected a positive integer or 'all', got {n_views!r}")
        return rest, sorted(ev)
    if isinstance(n_views, bool) or not isinstance(n_views, (int, np.integer)):
        raise ConfigError(f_n, f"expected a positive integer or 'all', got {n_views!r}")
    k = int(n_views)
    if k < 1:
        raise ConfigError(f_n, f"must be at least 1, got {k}")
    if k > len(rest):
        raise ConfigError(f_n, f"asks for {k} training views but only {len(rest)} remain "
                          f"({n_total} views, {len(ev)} for evaluation)")
    offset = int(seed) % max(len(rest) // k, 1)
    return _evenly_spaced(rest, k, offset), sorted(ev)


# -- NeRF-synthetic loading ---------------------------------------------------------------------

def _background(background: Any, where: str = "dataset.background") -> tuple[float, float, float]:
    """``background`` (or another colour, named ``where`` in errors) as an RGB triple in [0, 1]."""
    try:
        bg = tuple(float(c) for c in background)
        ok = len(bg) == 3 and all(0.0 <= c <= 1.0 for c in bg)
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ConfigError(where, f"expected an RGB triple in [0, 1], got {background!r}")
    return bg  # type: ignore[return-value]


def _read_json(path: Path) -> dict:
    try:
        with open(path, encoding="utf-8") as f:
            meta = json.load(f)
    except json.JSONDecodeError as e:
        raise ConfigError(str(path), f"not valid JSON ({e})") from e
    except OSError as e:
        raise ConfigError(str(path), f"cannot read ({e})") from e
    if not isinstance(meta, dict):
        raise ConfigError(str(path), f"expected a JSON object, got {type(meta).__name__}")
    return meta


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


def _read_cache(path: Path, n: int) -> tuple[np.ndarray, np.ndarray, tuple[int, int]] | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            rgb, alpha, wh = z["rgb"], z["alpha"], tuple(int(v) for v in z["orig_wh"])
    except Exception:  # missing, truncated or foreign: rebuild
        return None
    if rgb.shape[0] != n or alpha.shape != rgb.shape[:3]:
        return None
    return rgb, alpha, wh  # type: ignore[return-value]


def _write_cache(path: Path, rgb: np.ndarray, alpha: np.ndarray, wh: tuple[int, int]) -> None:
    try:
        with atomic_file(path) as f:
            np.savez(f, rgb=rgb, alpha=alpha, orig_wh=np.asarray(wh, np.int64))
    except OSError:
        pass  # the cache is only an optimisation; a read-only location must not break loading


def _resize_camera(cam: Camera, size: int | None) -> Camera:
    if size is None:
        return cam
    sx, sy = size / cam.width, size / cam.height
    return Camera(size, size, cam.fx * sx, cam.fy * sy, cam.cx * sx, cam.cy * sy, cam.c2w, cam.distortion)


def check_size(size: Any) -> int | None:
    """``size`` (the width views are resized to, pixels) if it is a positive int or None."""
    if size is not None and (isinstance(size, bool) or not isinstance(size, int) or size < 1):
        raise ConfigError("dataset.size", f"must be a positive integer (or null), got {size!r}")
    return size


def check_holdout_every(holdout_every: Any) -> int:
    """``holdout_every`` (every k-th frame held out) if it is an int ≥ 2."""
    if isinstance(holdout_every, bool) or not isinstance(holdout_every, int) or holdout_every < 2:
        raise ConfigError("dataset.holdout_every", f"must be an integer ≥ 2, got {holdout_every!r}")
    return holdout_every


def check_common(root: str | os.PathLike, size: Any, background: Sequence[float],
                 holdout_every: Any = 8) -> tuple[Path, tuple[float, float, float]]:
    """Validate ``size`` (positive int or None), ``holdout_every`` (int ≥ 2) and ``background``
    and resolve ``root`` to an existing directory; return (root, background)."""
    from sdfrecon.config import resolve_path

    check_size(size)
    check_holdout_every(holdout_every)
    bg = _background(background)
    root_p = resolve_path(root)
    if not root_p.is_dir():
        raise ConfigError("dataset.root", f"{root_p}: directory not found")
    return root_p, bg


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
    if split not in SPLITS:
        raise ConfigError("dataset.split", f"expected one of {SPLITS}, got {split!r}")
    if eval_split not in EVAL_SPLITS:
        raise ConfigError("dataset.eval_split", f"expected one of {EVAL_SPLITS}, got {eval_split!r}")
    root_p, bg = check_common(root, size, background, holdout_every)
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


# -- renders of analytic scenes -----------------------------------------------------------------

def render_synthetic_views(scene: Any, cameras: Sequence[Camera], opts: Any = None, name: str | None = None,
                           bound_margin: float = 1.1, supersample: int = 1) -> MultiViewDataset:
    """Render ``scene`` (a :class:`~sdfrecon.scenes.scene.Scene`) from ``cameras`` with the sphere
    tracer (``sdfrecon.render.surface.render_surface``) and return the views as a
    :class:`MultiViewDataset`: Lambert-shaded primitive colours on a white background under a fixed
    light (so the radiance does not depend on the view), masks from the hits, the scene's bounding
    sphere widened by ``bound_margin``, and ``gt_sdf`` the scene's exact SDF (world points (K, 3),
    numpy in → numpy float64 out, tensor in → tensor out). ``opts`` (``SurfaceRenderOptions``)
    overrides the shading. ``supersample`` k > 1 traces k×k rays a pixel (the camera at k× the
    size) and box-averages colour and hits: anti-aliased edges and soft coverage masks, as a
    camera integrates a pixel (one ray a pixel gives stair-stepped silhouettes that no smooth
    field reproduces, which then dominate a fit's PSNR)."""
    from sdfrecon.render.surface import SurfaceRenderOptions, render_surface

    if not cameras:
        raise ConfigError("camera.n_views", "no cameras to render")
    sizes = {(c.width, c.height) for c in cameras}
    if len(sizes) != 1:
        raise ConfigError("camera", f"all views must share one image size, got {sorted(sizes)}")
    if opts is None:
        opts = SurfaceRenderOptions(light_dir=(0.4, 0.3, 1.0), ambient=0.3)
    k = int(supersample)
    if isinstance(supersample, bool) or k != supersample or k < 1:
        raise ConfigError("dataset.supersample", f"must be an integer ≥ 1, got {supersample!r}")
    rgbs, masks = [], []
    for cam in cameras:  # (k = 1: the camera itself, and the pooling keeps every value)
        big = Camera(cam.width * k, cam.height * k, cam.fx * k, cam.fy * k, cam.cx * k, cam.cy * k, cam.c2w,
                     cam.distortion)
        out = render_surface(scene, big, opts)
        pooled = torch.nn.functional.avg_pool2d(
            torch.cat([out.rgb.float(), out.mask.float()[..., None]], -1).permute(2, 0, 1)[None], k)[0]
        rgbs.append(pooled[:3].permute(1, 2, 0))
        masks.append(pooled[3])

    def gt_sdf(x: Any) -> Any:
        if isinstance(x, Tensor):
            return scene.sdf(x.to(scene.device, torch.float32)).to(x.device)
        return scene.sdf(torch.as_tensor(np.asarray(x), dtype=torch.float32)).double().cpu().numpy()

    return MultiViewDataset(
        name=name or scene.name, images=torch.stack(rgbs).float(), cameras=list(cameras),
        names=[f"view_{i:03d}" for i in range(len(cameras))], bound_center=scene.bound_center,
        bound_radius=float(scene.bound_radius) * float(bound_margin), masks=torch.stack(masks),
        background=tuple(opts.background), gt_sdf=gt_sdf, source=f"scene:{scene.name}")


def sky(d: Tensor) -> Tensor:
    """A textured environment at infinity: smooth colour bands of the unit direction ``d`` (…, 3)
    → RGB (…, 3) in [0.15, 0.85], the same from every camera position (multi-view consistent)."""
    x, y, z = d.unbind(-1)
    return 0.5 + 0.35 * torch.stack([torch.sin(3.0 * x + 1.0) * torch.cos(2.0 * y),
                                     torch.sin(4.0 * y + 2.0 * z),
                                     torch.cos(5.0 * z - x)], -1)


ENVIRONMENTS: dict[str, Callable[[Tensor], Tensor]] = {"sky": sky}


def with_environment(ds: MultiViewDataset, env: Callable[[Tensor], Tensor]) -> MultiViewDataset:
    """``ds`` with its background replaced by ``env`` of each pixel's ray direction, blended
    through the coverage masks (which ``ds`` must have)."""
    if ds.masks is None:
        raise ConfigError("dataset.environment", "needs the views' coverage masks to composite behind the object")
    imgs = []
    for i, cam in enumerate(ds.cameras):
        _, d = cam.rays(dtype=torch.float64)
        bg = env(d).float().reshape(cam.height, cam.width, 3)
        m = ds.masks[i][..., None]
        bgc = torch.as_tensor(ds.background, dtype=torch.float32)
        fg = ds.images[i] - (1 - m) * bgc  # the object's share of each pixel
        imgs.append((fg + (1 - m) * bg).clamp(0, 1))
    out = ds.subset(range(len(ds)))
    out.images = torch.stack(imgs)
    return out
