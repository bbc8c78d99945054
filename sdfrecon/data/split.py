"""A dataset config → its views split for training: :func:`load_multiview` reads any layout the
project knows (``dataset.kind``: ``nerf_synthetic``, ``synthetic``, ``mesh_views``, ``dtu``,
``nerfstudio``, ``colmap``, ``photos``) and returns a :class:`ViewSplit` (training and evaluation views, and
the ground-truth surface where there is one).

The dispatcher sits above the layouts: each layout's reader (``sdfrecon/data/<layout>.py``)
builds a :class:`~sdfrecon.data.multiview.MultiViewDataset`, and only this module imports them,
so the data modules import one way (layouts → multiview, split → layouts). The node is read once
into its kind's settings (:mod:`sdfrecon.data.settings`, below the layouts: the one place of its
defaults and checks), which the readers take in place of a config node.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from sdfrecon.config.errors import ConfigError
from sdfrecon.data.environment import ENVIRONMENTS, with_environment
from sdfrecon.data.kinds import as_settings
from sdfrecon.data.multiview import MultiViewDataset
from sdfrecon.data.nerf_synthetic import load_nerf_synthetic
from sdfrecon.data.plain_background import PlainBackground, with_plain_background
from sdfrecon.data.points_settings import ScenePointsSettings
from sdfrecon.data.settings import (DtuSettings, MeshViewsSettings, MultiViewSettings, NerfstudioSettings,
                                    NerfSyntheticSettings, PhotosSettings, SyntheticSettings)
from sdfrecon.data.synthetic import render_synthetic_views
from sdfrecon.data.view_selection import select_views
from sdfrecon.geometry.mesh import Mesh


@dataclass
class ViewSplit:
    """A dataset with its views split for training: ``train`` and ``eval`` hold the chosen views
    (as :meth:`MultiViewDataset.subset`), ``train_idx``/``eval_idx`` their indices in ``full``
    and ``gt_points`` ground-truth surface points (K, 3, world) where the dataset has an exact
    surface (synthetic scenes, rendered meshes, or any dataset given ``gt_mesh``), for Chamfer and
    F-score; ``gt_mesh`` the ground-truth mesh (world coordinates) where there is one, for exact
    point-to-mesh accuracy, and ``gt_mesh_source`` where it came from."""

    full: MultiViewDataset
    train: MultiViewDataset
    eval: MultiViewDataset
    train_idx: list[int]
    eval_idx: list[int]
    gt_points: np.ndarray | None = None
    gt_normals: np.ndarray | None = None
    gt_mesh: Mesh | None = None
    gt_mesh_source: str | None = None
    plain_background: PlainBackground | None = None

    def describe(self) -> dict[str, Any]:
        """JSON-friendly summary of the split (for ``run.json``)."""
        return {"dataset": self.full.name, "source": self.full.source, "n_total": len(self.full),
                "n_train": len(self.train_idx), "n_eval": len(self.eval_idx),
                "train_views": self.train_idx, "eval_views": self.eval_idx,
                "train_names": self.train.names, "eval_names": self.eval.names,
                "size": [self.full.height, self.full.width],
                "bound_center": self.full.bound_center.tolist(), "bound_radius": self.full.bound_radius,
                "background": list(self.full.background), "has_geometry": self.gt_points is not None,
                "gt_mesh": self.gt_mesh_source, "has_masks": self.full.masks is not None,
                **({} if self.plain_background is None else {"plain_background": self.plain_background.as_record()})}


def load_multiview(cfg: Any, scene_cfg: Any = None, seed: int = 0, progress: bool = True) -> ViewSplit:
    """Load the multi-view dataset of a ``dataset`` config (a dict, DictConfig or
    :class:`~sdfrecon.data.settings.MultiViewSettings`; ``kind: nerf_synthetic``, ``synthetic``,
    ``mesh_views``, ``dtu``, ``nerfstudio``, ``colmap`` or ``photos``) and split its views (``n_views``,
    ``eval_views``: a count, a list of indices, or ``holdout`` for the dataset's own held-out
    frames). ``scene_cfg`` is the scene a ``synthetic`` dataset renders. A ``mesh_views``
    dataset's mesh is its ground truth; any dataset may name one as ``gt_mesh`` (a mesh file or
    ``procedural:<name>``, in the input's world coordinates, mapped into the views' frame where
    the loader normalised it), which then replaces it: ``n_gt_points`` area-weighted samples of
    it, with their face normals (seeded by ``seed``), become ``gt_points``/``gt_normals``.
    ``progress``: bars on long loading (a ``photos`` folder's structure-from-motion). Errors name
    the field."""
    s = as_settings(MultiViewSettings, cfg)
    gt_points = gt_normals = None
    gt_mesh: Mesh | None = None
    gt_src: str | None = None
    if isinstance(s, NerfSyntheticSettings):
        ds = load_nerf_synthetic(s.root, s.split, s.size, s.background, s.cache_dir, s.cache,  # type: ignore[arg-type]
                                 s.bound_center, s.bound_radius, s.holdout_every, s.eval_split)
        if not s.use_masks:
            ds.masks = None
    elif isinstance(s, SyntheticSettings):
        from sdfrecon.data.points import load_point_cloud
        from sdfrecon.geometry.camera_settings import cameras_from_config
        from sdfrecon.render.surface import SurfaceRenderOptions
        from sdfrecon.scenes.build import build_scene

        if scene_cfg is None:
            raise ConfigError("scene", "dataset kind 'synthetic' renders a scene; none is configured")
        scene = build_scene(scene_cfg)
        try:  # (the settings named their keys already; the poses' own errors say camera.…)
            cams = cameras_from_config(s.camera)
        except ConfigError as e:
            raise ConfigError(f"dataset.{e.field}", str(e)[len(e.field) + 2:]) from e
        opts = SurfaceRenderOptions(light_dir=s.light_dir, ambient=s.ambient, background=s.background)
        ds = render_synthetic_views(scene, cams, opts, name=s.name or scene.name, bound_margin=s.bound_margin,
                                    supersample=s.supersample)
        if s.environment is not None:
            ds = with_environment(ds, ENVIRONMENTS[s.environment])
        if not s.use_masks:
            ds.masks = None
        pc = load_point_cloud(ScenePointsSettings(name=ds.name, n_points=s.n_gt_points, n_held_out=1),
                              scene_cfg, seed=seed)
        gt_points, gt_normals = pc.points, pc.normals
    elif isinstance(s, MeshViewsSettings):
        from sdfrecon.data.mesh_views import mesh_views_from_config

        mv = mesh_views_from_config(s)
        ds, gt_mesh, gt_src = mv.dataset, mv.mesh, mv.source
    elif isinstance(s, DtuSettings):
        from sdfrecon.data.dtu import dtu_from_config

        ds = dtu_from_config(s)
    elif isinstance(s, NerfstudioSettings):
        from sdfrecon.data.nerfstudio import nerfstudio_from_config

        ds = nerfstudio_from_config(s)
    elif isinstance(s, PhotosSettings):
        from sdfrecon.data.photos import photos_from_config

        ds = photos_from_config(s, progress=progress)
    else:
        from sdfrecon.data.colmap import colmap_from_config

        ds = colmap_from_config(s)
    ds, plain = with_plain_background(ds, s.plain_background)  # before the bound: its masks give the hull
    if s.gt_mesh is not None:
        from sdfrecon.data.procedural import load_mesh_source

        gt_mesh, gt_src = load_mesh_source(s.gt_mesh, "dataset.gt_mesh")
        if ds.world_from_scene is not None:  # given in the input's world: into the frame of the views
            gt_mesh = gt_mesh.similarity(np.linalg.inv(ds.world_from_scene))
    if gt_mesh is not None:
        try:
            gt_points, gt_normals = gt_mesh.sample(s.n_gt_points, np.random.default_rng(seed))
        except ValueError as e:
            raise ConfigError("dataset.gt_mesh" if s.gt_mesh is not None else "dataset.path",
                              f"{gt_src}: {e}") from e
    train_idx, eval_idx = select_views(len(ds), s.n_views, s.eval_views_for(ds.holdout, ds.source), s.view_seed)
    if not eval_idx:
        raise ConfigError("dataset.eval_views", "no evaluation views: PSNR/SSIM need at least one")
    if getattr(s, "bound", None) == "views":
        ds = _bound_from_training_views(ds, train_idx, s.bound_margin)  # type: ignore[attr-defined]
    return ViewSplit(ds, ds.subset(train_idx), ds.subset(eval_idx), train_idx, eval_idx,
                     gt_points, gt_normals, gt_mesh, gt_src, plain)


def _bound_from_training_views(ds: MultiViewDataset, train_idx: list[int], margin: float) -> MultiViewDataset:
    """``ds`` with the bounding sphere a capture would have: from the training views' cameras and
    masks (:func:`~sdfrecon.data.visual_hull.bound_from_views`), not from the scene or mesh the
    views were rendered from, which enters scoring only (``dataset.bound: views``)."""
    from sdfrecon.data.visual_hull import bound_from_views

    masks = None if ds.masks is None else ds.masks[train_idx]
    c, r, _ = bound_from_views([ds.cameras[i] for i in train_idx], masks, margin)
    ds.bound_center = torch.as_tensor(c, dtype=torch.float64)
    ds.bound_radius = float(r)
    return ds
