"""A neural surface field for volume rendering: SDF network + colour network + density.

:class:`SurfaceField` owns the three modules and the map between world coordinates (the rays',
the cameras') and the networks' normalised box::

    x_net = (x_world − center) / scale        d_world = scale · d_net

with ``center``/``scale`` the scene's bounding sphere, so the sphere is the unit ball of the
network's [-1, 1]³ and the eikonal constraint ‖∇d‖ = 1 holds in both frames. Its ``sdf`` and
``color`` methods are the callables ``sdfrecon.render.volume_renderer.render_rays`` takes.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any, Sequence

import torch
from torch import Tensor, nn

from sdfrecon.models.color_net import ColorNet

if TYPE_CHECKING:
    import numpy as np

    from sdfrecon.geometry.mesh import Mesh


class SurfaceField(nn.Module):
    """``sdf(x_world) -> (d_world (M,), features (M, F))``; ``color(x_world, normals, dirs,
    features) -> rgb (M, 3)``; ``density(d_world) -> σ``."""

    def __init__(self, sdf: nn.Module, color: ColorNet, density: nn.Module,
                 center: Sequence[float] | Tensor = (0.0, 0.0, 0.0), scale: float = 1.0,
                 background: nn.Module | None = None):
        super().__init__()
        self.sdf_net = sdf
        self.color_net = color
        self.density = density
        # what rays see beyond the bounding sphere, learned from their direction (None: the
        # dataset's constant background; see sdfrecon.models.background)
        self.background_net = background
        self.register_buffer("center", torch.as_tensor(center, dtype=torch.float32).reshape(3).clone())
        self.scale = float(scale)

    @classmethod
    def from_config(cls, model_cfg: Any, center: Sequence[float] | Tensor, scale: float,
                    has_masks: bool = True, background_color: Any = (1.0, 1.0, 1.0)) -> "SurfaceField":
        """Build from a ``model`` mapping with ``sdf``, ``color`` and ``density`` blocks; the SDF
        net gets a feature head of ``model.color.n_features`` outputs. ``model.background``
        (optional) chooses the background: a learned directional one starts at
        ``background_color``; ``auto`` learns one when the dataset ``has_masks`` not."""
        from sdfrecon.config.errors import ConfigError
        from sdfrecon.models.background import DirectionalBackground
        from sdfrecon.models.density import density_from_config
        from sdfrecon.models.sdf import sdf_from_config
        from sdfrecon.models.settings import BackgroundSettings, ColorSettings

        for k in ("sdf", "color", "density"):
            if model_cfg.get(k) is None:
                raise ConfigError(f"model.{k}", "missing (choose one, e.g. model/sdf=geometric)")
        color = ColorSettings.from_config(model_cfg["color"])
        n_feat = color.n_features  # the SDF grows a feature head that wide
        density = density_from_config(model_cfg["density"])
        sdf = sdf_from_config(model_cfg["sdf"], n_features=n_feat)
        background = BackgroundSettings.from_config(model_cfg.get("background"))
        bg = DirectionalBackground.from_config(background, background_color) \
            if background.kind_for(has_masks) == "directional" else None
        return cls(sdf, ColorNet.from_config(color), density, center, scale, bg)

    def to_net(self, x: Tensor) -> Tensor:
        """World → network coordinates."""
        return (x - self.center.to(x)) / self.scale

    def sdf(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Return (signed distances (M,) in world units, SDF features (M, F)) at world points (M, 3)."""
        d, feat = self.sdf_net.forward_with_features(self.to_net(x))
        return d * self.scale, feat

    def sdf_only(self, x: Tensor) -> Tensor:
        """Return signed distances (M,) in world units at world points (M, 3)."""
        return self.sdf(x)[0]

    def color(self, x: Tensor, normals: Tensor | None, dirs: Tensor, features: Tensor | None) -> Tensor:
        """Return RGB (M, 3) in (0, 1) at world points; normals and directions are world unit
        vectors (a uniform scale leaves them unchanged in the network's frame)."""
        return self.color_net(self.to_net(x), normals, dirs, features)

    def param_groups(self, lr: float, grid_lr_factor: float = 1.0) -> list[dict[str, Any]]:
        """Optimiser parameter groups: feature grids (if the SDF has any) at ``lr·grid_lr_factor``,
        everything else at ``lr``."""
        from sdfrecon.models.sdf import param_groups

        return param_groups(self, lr, grid_lr_factor)

    @property
    def needs_normals(self) -> bool:
        """Whether the colour network takes the SDF's normal (then rendering needs the spatial
        gradient of every sample, a double backward when training)."""
        return bool(self.color_net.use_normals)


@torch.no_grad()
def vertex_colors(field: SurfaceField, mesh: "Mesh", device: torch.device, chunk: int = 65536) -> "np.ndarray":
    """Return 8-bit RGB (V, 3) for the vertices of ``mesh`` (world coordinates) from ``field``'s
    colour network, seen along the outward vertex normal from outside (view direction −n).

    The field is evaluated ``chunk`` vertices at a time in eval mode and put back in train mode
    after. Where the colour network takes the SDF's normal, it gets the SDF's spatial gradient at
    the vertex (normalised), as in rendering."""
    import numpy as np

    if chunk < 1:
        raise ValueError(f"chunk must be positive, got {chunk}")
    normals = mesh.vertex_normals()
    out = np.zeros((mesh.n_vertices, 3), dtype=np.uint8)
    was_training = field.training
    field.eval()
    try:
        for i in range(0, mesh.n_vertices, chunk):
            x = torch.as_tensor(mesh.vertices[i:i + chunk], dtype=torch.float32, device=device)
            n = torch.as_tensor(normals[i:i + chunk], dtype=torch.float32, device=device)
            _, features = field.sdf(x)
            sdf_normals = None
            if field.needs_normals:
                _, g = field.sdf_net.sdf_and_gradient(field.to_net(x), create_graph=False)
                sdf_normals = g / g.norm(dim=-1, keepdim=True).clamp_min(1e-8)
            features = features if features is not None and features.shape[-1] else None
            rgb = field.color(x, sdf_normals, -n, features)
            out[i:i + chunk] = np.rint(rgb.clamp(0, 1).cpu().numpy() * 255.0).astype(np.uint8)
    finally:
        field.train(was_training)
    return out
