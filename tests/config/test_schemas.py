"""The config schemas (sdfrecon/config/schemas.py): every option of every group extends one, composing
checks types and refuses unknown keys with the key's name, and the YAML of each settings class's
own option restates that class's defaults (one default per setting)."""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import pytest
import yaml
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from sdfrecon.__main__ import describe_config_error
from sdfrecon.config.docs import GROUPS, options
from sdfrecon.config.root import RootSettings
from sdfrecon.config.schemas import register_resolvers
from sdfrecon.config.schemas import omegaconf_type, schema_of, schemas
from sdfrecon.models.settings import (BackgroundSettings, ColorSettings, GridSdfSettings, HashGridSdfSettings,
                                      MlpSdfSettings, NeuSNaiveSettings, NeuSSettings, VolSDFSettings)
from sdfrecon.render.surface import SurfaceRenderOptions
from sdfrecon.tasks.render_settings import RenderTaskSettings

CONF_DIR = Path(__file__).resolve().parents[2] / "conf"
register_resolvers()


def _defaults(path: Path) -> list[Any]:
    return (yaml.safe_load(path.read_text()) or {}).get("defaults", [])


def _extends_schema(group: str, name: str, seen: tuple[str, ...] = ()) -> bool:
    """Whether conf/<group>/<name>.yaml lists a stored schema, or another option of its group
    that does, in its defaults list."""
    stored = {n for (g, n) in schemas() if g == group}
    for entry in _defaults(CONF_DIR / group / f"{name}.yaml"):
        if not isinstance(entry, str):
            continue
        base = entry.split("@")[0]
        if base in stored:
            return True
        if (CONF_DIR / group / f"{base}.yaml").is_file() and base not in seen:
            return _extends_schema(group, base, (*seen, name))
    return False


@pytest.mark.parametrize("group,name", [(g, n) for g in GROUPS for n in options(g)])
def test_every_option_of_every_group_extends_a_schema(group: str, name: str) -> None:
    assert _extends_schema(group, name), f"conf/{group}/{name}.yaml lists no base_* schema in its defaults"


def test_the_root_config_extends_the_root_schema() -> None:
    assert _defaults(CONF_DIR / "config.yaml")[0] == "base_config"


def _compose(*overrides: str):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides))


@pytest.mark.parametrize("overrides,key", [
    (["task=fit_images", "task.train.steps=abc"], "task.train.steps"),
    (["task=fit_images", "task.train.steps=2.5"], "task.train.steps"),
    (["task=fit_images", "model.sdf.hidden=1.5"], "model.sdf.hidden"),
    (["task=fit_images", "renderer.n_coarse=many"], "renderer.n_coarse"),
    (["task=fit_images", "renderer.occupancy.resolution=fine"], "renderer.occupancy.resolution"),
    (["task=fit_images", "model/density=neus", "model.density.s=sharp"], "model.density.s"),
    (["task=fit_points", "task.train.lr=fast"], "task.train.lr"),
    (["task=fit_images", "dataset=lego", "dataset.size=big"], "dataset.size"),
    (["renderer.max_iters=lots"], "renderer.max_iters"),
    (["seed=abc"], "seed"),
    (["min_free_mb=plenty"], "min_free_mb"),
])
def test_a_value_of_the_wrong_type_fails_at_composition_naming_its_key(overrides: list[str], key: str) -> None:
    with pytest.raises(Exception) as exc:
        _compose(*overrides)
    line = describe_config_error(exc.value)
    assert line.startswith(f"{key}: "), line
    assert "\n" not in line


@pytest.mark.parametrize("overrides,key", [
    (["task=fit_images", "task.train.stepz=3"], "task.train.stepz"),
    (["task=fit_images", "renderer.occupancy.resolutionn=3"], "renderer.occupancy.resolutionn"),
    (["task=fit_images", "model.color.hiden=3"], "model.color.hiden"),
    (["task=fit_points", "dataset.pth=x.npz"], "dataset.pth"),
])
def test_an_unknown_key_fails_at_composition_naming_it(overrides: list[str], key: str) -> None:
    with pytest.raises(Exception) as exc:
        _compose(*overrides)
    assert describe_config_error(exc.value).startswith(f"{key}: ")


def test_composed_values_take_the_schema_types() -> None:
    cfg = _compose("task=fit_images", "task.train.lr=1", "renderer.skip_opacity=0")
    assert cfg.task.train.lr == 1.0 and isinstance(cfg.task.train.lr, float)
    assert isinstance(cfg.renderer.skip_opacity, float)
    assert _compose("task=fit_images", "dataset=mesh_views", "dataset.camera.n_views=12").dataset.camera.n_views == 12


#: each settings class and the option whose YAML is that class's defaults (other options are
#: presets that change some of them: model/sdf=geometric, model/color=fast)
OWN_OPTIONS = [
    ("model/sdf/assignment.yaml", None, MlpSdfSettings),
    ("model/sdf/grid.yaml", None, GridSdfSettings),
    ("model/sdf/hashgrid.yaml", None, HashGridSdfSettings),
    ("model/color/assignment.yaml", None, ColorSettings),
    ("model/density/volsdf.yaml", None, VolSDFSettings),
    ("model/density/neus.yaml", None, NeuSSettings),
    ("model/density/neus_naive.yaml", None, NeuSNaiveSettings),
    ("renderer/sphere_tracer.yaml", None, SurfaceRenderOptions),
    ("task/render.yaml", None, RenderTaskSettings),
    ("task/fit_images.yaml", "model.background", BackgroundSettings),
    ("config.yaml", None, RootSettings),
]


def _plain(v: Any) -> Any:
    return [_plain(x) for x in v] if isinstance(v, (list, tuple)) else v


@pytest.mark.parametrize("rel,node,cls", OWN_OPTIONS, ids=[r for r, _, _ in OWN_OPTIONS])
def test_an_options_yaml_restates_its_settings_class_defaults(rel: str, node: str | None, cls: type) -> None:
    body = yaml.safe_load((CONF_DIR / rel).read_text())
    body.pop("defaults", None)
    if node:
        body = OmegaConf.select(OmegaConf.create(body), node)
        body = OmegaConf.to_container(body)
    defaults = {f.name: f.default for f in dataclasses.fields(cls) if f.default is not dataclasses.MISSING}
    checked = 0
    for key, value in body.items():
        if isinstance(value, str) and "${" in value or key not in defaults:
            continue
        assert _plain(value) == _plain(defaults[key]), f"{rel}: {key}: YAML {value!r}, {cls.__name__} {defaults[key]!r}"
        checked += 1
    assert checked >= min(3, len(defaults))


@pytest.mark.parametrize("tp,expected", [
    (int, int), (bool, bool), (bool | None, "Optional[bool]"), (float | None, "Optional[float]"), (int | str, "Union[int, str]"),
    (tuple[float, float, float], "List[float]"), (tuple[int, ...] | None, "Optional[List[int]]"),
    (int | str | tuple[int, ...], Any), (dict, Any),
])
def test_field_types_map_to_what_omegaconf_checks(tp: Any, expected: Any) -> None:
    got = omegaconf_type(tp)
    assert got == expected if not isinstance(expected, str) else str(got).replace("typing.", "") == expected


def test_a_schema_is_its_settings_class_with_its_defaults() -> None:
    schema = OmegaConf.structured(schema_of(GridSdfSettings))
    assert schema.resolutions == [32, 64, 128] and schema.level_steps == [0, 0, 400]
    assert schema.lr_factor == GridSdfSettings.lr_factor
    assert set(schema.keys()) == {f.name for f in dataclasses.fields(GridSdfSettings)}
