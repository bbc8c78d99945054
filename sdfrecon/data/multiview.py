"""Multi-view image datasets: :class:`MultiViewDataset` holds N views as float32 images (N, H, W, 3)
in [0, 1], one :class:`~sdfrecon.geometry.camera.Camera` per view (OpenCV convention, intrinsics
for the stored size) and a bounding sphere of the scene, and turns views into rays in world
coordinates.

Every layout builds one: NeRF-synthetic (Blender) scenes (:mod:`sdfrecon.data.nerf_synthetic`),
renders of analytic scenes (:mod:`sdfrecon.data.synthetic`) and of triangle meshes, by VTK
(:mod:`sdfrecon.data.mesh_views`, ``kind: mesh_views``), and the captures (DTU, nerfstudio,
COLMAP). Which views train and which evaluate: :mod:`sdfrecon.data.view_selection`; a dataset
node → its split views: :mod:`sdfrecon.data.split`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np
import torch
from torch import Tensor

from sdfrecon.config.errors import ConfigError
from sdfrecon.data.scene_bounds import check_center, check_radius
from sdfrecon.geometry.camera import Camera


@dataclass
class MultiViewDataset:
    """N posed views. ``images`` (N, H, W, 3) float32 in [0, 1] (alpha already composited onto
    ``background``), ``masks`` (N, H, W) float32 coverage in [0, 1] where known, ``cameras`` (OpenCV
    c2w, intrinsics in pixels of the stored H×W), ``names`` per view, the scene's bounding sphere
    (``bound_center`` (3,) float64, ``bound_radius``, world units), ``holdout`` (view indices kept
    for evaluation, see :mod:`sdfrecon.data.nerf_synthetic`) and ``gt_sdf`` (exact signed distances of world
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
        c = torch.as_tensor(self.bound_center, dtype=torch.float64).reshape(-1)
        self.bound_center = torch.tensor(check_center(c.tolist(), nullable=False), dtype=torch.float64)
        self.bound_radius = check_radius(self.bound_radius, nullable=False)  # (a loader's computed bound too)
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
        from sdfrecon.geometry.mesh import similarity_scale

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
