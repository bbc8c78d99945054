"""What the loaders of captured scenes (DTU, nerfstudio, COLMAP) share beside
:func:`sdfrecon.data.layout_checks.check_common`: images and masks read and resized to a width with
the aspect kept, and the cache of the decoded views (:mod:`sdfrecon.data.image_cache`, as
nerf_synthetic's: ``.npz`` under ``cache_dir``, keyed by what was read)."""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
from PIL import Image

from sdfrecon.config.errors import ConfigError
from sdfrecon.data.image_cache import DEFAULT_CACHE_DIR, _read_cache, _write_cache

CACHE_VERSION = 1


def _resize(arr: np.ndarray, size: int | None) -> np.ndarray:
    """(H, W, C) float32 → ``size`` pixels wide, the aspect kept (PIL ``BOX``: area averaging).
    Never enlarged: an image no wider than ``size`` is kept as it is (upsampling adds rays, not
    information)."""
    h0, w0 = arr.shape[:2]
    if size is None or size >= w0:
        return arr
    h = max(1, round(h0 * size / w0))
    return np.stack([np.asarray(Image.fromarray(np.ascontiguousarray(arr[..., c])).resize(
        (size, h), Image.Resampling.BOX)) for c in range(arr.shape[-1])], -1)


def read_image(path: Path, size: int | None, where: str, expect: tuple[int, int] | None = None
               ) -> tuple[np.ndarray, np.ndarray | None, tuple[int, int]]:
    """(rgb (h, w, 3), alpha (h, w) or None when the file has none, original (W, H)) in [0, 1],
    resized to ``size`` wide; ``expect`` is the (W, H) the file must have."""
    try:
        with Image.open(path) as im:
            im.load()
            wh = im.size
            if expect is not None and wh != expect:
                raise ConfigError(where, f"{path}: image is {wh[0]}×{wh[1]} but {expect[0]}×{expect[1]} "
                                  "was expected; all views must share one size")
            has_alpha = im.mode in ("RGBA", "LA") or "transparency" in im.info
            arr = np.asarray(im.convert("RGBA" if has_alpha else "RGB"), dtype=np.float32) / 255.0
    except ConfigError:
        raise
    except Exception as e:  # PIL raises several types for corrupt files
        raise ConfigError(where, f"{path}: cannot read image ({type(e).__name__}: {e})") from e
    arr = np.clip(_resize(arr, size), 0.0, 1.0)
    return arr[..., :3], (arr[..., 3] if has_alpha else None), wh


def read_mask(path: Path, shape: tuple[int, int], where: str) -> np.ndarray:
    """A coverage mask (grey or RGB, white = object) as (h, w) in [0, 1], area-resized to ``shape``."""
    try:
        with Image.open(path) as im:
            m = np.asarray(im.convert("L"), dtype=np.float32) / 255.0
    except Exception as e:
        raise ConfigError(where, f"{path}: cannot read mask ({type(e).__name__}: {e})") from e
    if m.shape != shape:
        m = np.asarray(Image.fromarray(m).resize((shape[1], shape[0]), Image.Resampling.BOX))
    return np.clip(m, 0.0, 1.0)


def cached_views(prefix: str, key: dict[str, Any], n: int, build: Callable[[], tuple[np.ndarray, np.ndarray, Any]],
                 cache: bool, cache_dir: str | os.PathLike | None) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    """(rgb (N, h, w, 3), alpha (N, h, w), original (W, H)) from the cache entry of ``key`` (a
    JSON-able description of what is read: files, their modification times, size, background)
    when it holds ``n`` views, else from ``build()`` (then cached, atomically)."""
    blob = json.dumps({"v": CACHE_VERSION, **key}, sort_keys=True, default=str)
    path = Path(cache_dir if cache_dir is not None else DEFAULT_CACHE_DIR).expanduser() / \
        f"{prefix}-{hashlib.sha256(blob.encode()).hexdigest()[:24]}.npz"
    got = _read_cache(path, n) if cache else None
    if got is not None:
        return got
    rgb, alpha, wh = build()
    if cache:
        _write_cache(path, rgb, alpha, wh)
    return rgb, alpha, tuple(wh)  # type: ignore[return-value]


def composite(rgb: np.ndarray, alpha: np.ndarray | None, bg: Sequence[float]) -> np.ndarray:
    """``rgb·α + bg·(1 − α)`` (the image as is without a coverage)."""
    if alpha is None:
        return rgb.astype(np.float32)
    return (rgb * alpha[..., None] + np.asarray(bg, np.float32) * (1.0 - alpha[..., None])).astype(np.float32)
