"""The SDF network a ``model.sdf`` config names, for any task.

``name``: ``grid`` (:class:`~sdfrecon.models.grid_sdf.GridSDF`, dense multi-resolution grids),
``hashgrid`` (:class:`~sdfrecon.models.hash_grid_sdf.HashGridSDF`), anything else the MLP
(:class:`~sdfrecon.models.sdf_net.SDFNet`: ``assignment``, ``geometric``). Every one maps
normalised points (N, 3) in [-1, 1]³ to signed distances (N,) and, with ``n_features``, a feature
vector per point (``forward_with_features``), and has ``sdf_and_gradient``.
"""
from __future__ import annotations

from typing import Any

from torch import nn

from sdfrecon.models.settings import GridSdfSettings, HashGridSdfSettings, sdf_settings



def sdf_from_config(cfg: Any, n_features: int = 0) -> nn.Module:
    """Build the SDF network of a ``model.sdf`` node (a dict, DictConfig or settings object:
    :func:`~sdfrecon.models.settings.sdf_settings`) with a feature head of ``n_features``."""
    settings = sdf_settings(cfg)
    if isinstance(settings, GridSdfSettings):
        from sdfrecon.models.grid_sdf import GridSDF

        return GridSDF.from_config(settings, n_features=n_features)
    if isinstance(settings, HashGridSdfSettings):
        from sdfrecon.models.hash_grid_sdf import HashGridSDF

        return HashGridSDF.from_config(settings, n_features=n_features)
    from sdfrecon.models.sdf_net import SDFNet

    return SDFNet.from_config(settings, n_features=n_features)


def param_groups(model: nn.Module, lr: float, grid_lr_factor: float = 1.0) -> list[dict[str, Any]]:
    """Optimiser parameter groups of a module holding an SDF net: its feature grids (if any, found
    by ``grid_parameters``) at ``lr·grid_lr_factor``, everything else at ``lr``."""
    grids = [p for m in model.modules() if hasattr(m, "grid_parameters") for p in m.grid_parameters()]
    ids = {id(p) for p in grids}
    groups = [{"params": [p for p in model.parameters() if id(p) not in ids], "lr": lr}]
    if grids:
        groups.append({"params": grids, "lr": lr * float(grid_lr_factor)})
    return groups


def set_step(model: nn.Module, step: int) -> None:
    """Tell coarse-to-fine parts of ``model`` (``set_step``) the training step they are at."""
    for m in model.modules():
        if hasattr(m, "set_step"):
            m.set_step(step)
