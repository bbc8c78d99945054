"""A folder of photos without poses (``dataset=photos``): poses by structure-from-motion
(:mod:`sdfrecon.data.sfm`, cached in ``root/<sfm_dir>``), then the COLMAP loader's path
(:func:`~sdfrecon.data.colmap.load_colmap`): the camera's distortion in the rays, the scene's bounds
from the sparse points (robust to strays; or ``bound_center``/``bound_radius`` in the SfM world),
images resized to ``size``, masks from ``masks_dir`` where given (else the learned background, or
a plain background's masks). Only the photos that registered are views; the mesh is written in
the SfM model's world (COLMAP's, up to the similarity any SfM is free to choose).
"""
from __future__ import annotations

import logging
from typing import Any

from sdfrecon.data.kinds import as_settings
from sdfrecon.data.multiview import MultiViewDataset
from sdfrecon.data.settings import PhotosSettings

log = logging.getLogger(__name__)


def photos_from_config(cfg: Any, progress: bool = True) -> MultiViewDataset:
    """The registered photos of a ``dataset=photos`` config (a dict, DictConfig or
    :class:`~sdfrecon.data.settings.PhotosSettings`) as a :class:`MultiViewDataset` in the frame of
    its unit bounding sphere (``world_from_scene`` back to the SfM world). SfM runs once per folder
    and options (the cache); its errors name ``dataset.root``."""
    from sdfrecon.data.colmap import load_colmap
    from sdfrecon.data.layout_checks import dataset_root
    from sdfrecon.data.sfm import run_sfm

    s = as_settings(PhotosSettings, cfg)
    root = dataset_root(s.root)
    res = run_sfm(root, s.sfm, s.sfm_dir, progress=progress, log=log.info)
    missing = sorted(set(res.photos) - set(res.registered))
    if missing:
        log.warning("%d of %d photos did not register and are left out: %s", len(missing), len(res.photos),
                    ", ".join(missing[:8]) + ("…" if len(missing) > 8 else ""))
    sparse = res.sparse.relative_to(root)
    ds = load_colmap(root, s.size, s.background, str(sparse), ".", s.masks_dir, s.bound_center,  # type: ignore[arg-type]
                     s.bound_radius, s.camera_ratio, s.holdout_every, s.cache_dir, s.cache)
    ds.name = root.name
    how = ds.source.rsplit("bounds from ", 1)[-1].rstrip(")")
    ds.source = (f"{root} (photos; SfM {'cached' if res.cached else 'run'}: {len(res.registered)} of "
                 f"{len(res.photos)} registered; bounds from {how})")
    return ds
