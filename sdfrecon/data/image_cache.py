"""The cache of decoded views: images decoded and resized once, kept as ``.npz`` (``rgb``,
``alpha``, ``orig_wh``) under ``cache_dir`` (default ``~/.cache/sdfrecon/multiview``), written
atomically; an unreadable entry is rebuilt, an unwritable location skipped. The layouts read from
disk (:mod:`sdfrecon.data.nerf_synthetic`, :mod:`sdfrecon.data.capture`) and the mesh renders
(:mod:`sdfrecon.data.mesh_views`) key their entries themselves.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from sdfrecon.records.atomic import atomic_file

CACHE_VERSION = 1
DEFAULT_CACHE_DIR = Path("~/.cache/sdfrecon/multiview")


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
