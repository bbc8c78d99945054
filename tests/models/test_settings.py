"""The networks' settings (sdfrecon/models/settings.py): one default per key, shared by the
constructors, and errors that name the key of the node a value came from."""
from __future__ import annotations

import dataclasses
import inspect

import pytest

from sdfrecon.config.errors import ConfigError
from sdfrecon.models.background import DirectionalBackground, background_kind
from sdfrecon.models.color_net import ColorNet
from sdfrecon.models.density import NeuSDensity, NeuSNaiveDensity, VolSDFDensity, density_from_config
from sdfrecon.models.grid_sdf import GridSDF
from sdfrecon.models.hash_grid_sdf import HashGridSDF
from sdfrecon.models.sdf import sdf_from_config
from sdfrecon.models.sdf_net import SDFNet
from sdfrecon.models.settings import (BackgroundSettings, ColorSettings, GridSdfSettings, HashGridSdfSettings,
                                      MlpSdfSettings, NeuSNaiveSettings, NeuSSettings, VolSDFSettings,
                                      density_settings, sdf_settings)

PAIRS = [(SDFNet, MlpSdfSettings), (GridSDF, GridSdfSettings), (HashGridSDF, HashGridSdfSettings),
         (ColorNet, ColorSettings), (VolSDFDensity, VolSDFSettings), (NeuSDensity, NeuSSettings),
         (NeuSNaiveDensity, NeuSNaiveSettings), (DirectionalBackground, BackgroundSettings)]


@pytest.mark.parametrize("module,settings", PAIRS, ids=[m.__name__ for m, _ in PAIRS])
def test_a_constructors_defaults_are_its_settings_defaults(module: type, settings: type) -> None:
    defaults = {f.name: f.default for f in dataclasses.fields(settings)}
    params = inspect.signature(module.__init__).parameters
    shared = [n for n in params if n in defaults]
    assert len(shared) >= 2
    for name in shared:
        if module is GridSDF and name == "level_steps":
            assert params[name].default is None  # None: every level from step 0 (documented)
            continue
        assert params[name].default == defaults[name], name


@pytest.mark.parametrize("build,key", [
    (lambda: ColorNet(n_frequencies=-1), "model.color.n_frequencies"),
    (lambda: ColorNet(use_view_dirs=True, view_frequencies=-2), "model.color.view_frequencies"),
    (lambda: SDFNet(n_frequencies=-1), "model.sdf.n_frequencies"),
    (lambda: DirectionalBackground(n_frequencies=-1), "model.background.n_frequencies"),
    (lambda: ColorNet.from_config({"hidden": 0}), "model.color.hidden"),
    (lambda: sdf_from_config({"name": "grid", "channels": 0}), "model.sdf.channels"),
    (lambda: sdf_from_config({"name": "hashgrid", "max_resolution": 8}), "model.sdf.max_resolution"),
    (lambda: sdf_from_config({"name": "geometric", "skips": [9]}), "model.sdf.skips"),
    (lambda: sdf_from_config({"name": "grid", "lr_factor": 0}), "model.sdf.lr_factor"),
    (lambda: density_from_config({"name": "volsdf", "beta": 0.0}), "model.density.beta"),
    (lambda: density_from_config({"name": "neus", "max_slope": -1}), "model.density.max_slope"),
    (lambda: background_kind({"kind": "sky"}, True), "model.background.kind"),
])
def test_an_error_names_the_key_the_value_came_from(build, key: str) -> None:
    with pytest.raises(ConfigError) as exc:
        build()
    assert exc.value.field == key


def test_a_family_picks_its_class_by_name() -> None:
    assert isinstance(sdf_settings({"name": "grid"}), GridSdfSettings)
    assert isinstance(sdf_settings({"name": "hashgrid"}), HashGridSdfSettings)
    assert isinstance(sdf_settings({"name": "geometric", "activation": "softplus"}), MlpSdfSettings)
    assert isinstance(density_settings({}), VolSDFSettings)  # a density node without a name is VolSDF's
    assert isinstance(density_settings({"name": "neus"}), NeuSSettings)
    assert sdf_settings({"name": "assignment"}).lr_factor == 1.0  # no grids
    assert sdf_settings({"name": "grid", "lr_factor": 4.0}).lr_factor == 4.0
    with pytest.raises(ConfigError, match="model.sdf"):
        sdf_settings({"name": "grid", "n_frequencies": 6})  # an MLP key on a grid
    with pytest.raises(ConfigError, match="model.density.name"):
        density_settings({"name": "plenoxel"})


def test_settings_objects_build_the_same_networks_as_dicts() -> None:
    import torch

    torch.manual_seed(0)
    a = sdf_from_config({"name": "grid", "resolutions": [8, 16], "level_steps": [0, 0]}, n_features=3)
    torch.manual_seed(0)
    b = sdf_from_config(GridSdfSettings(resolutions=(8, 16), level_steps=(0, 0)), n_features=3)
    assert all(torch.equal(p, q) for p, q in zip(a.state_dict().values(), b.state_dict().values()))
    assert ColorNet.from_config(ColorSettings(n_features=2)).n_features == 2
