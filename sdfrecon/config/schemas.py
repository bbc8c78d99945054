"""Structured-config schemas of every config group, registered in Hydra's ConfigStore and used as
the base of the YAML files (``defaults: [base_<name>, _self_]``), so that composing a config checks
the type of every value and refuses unknown keys, naming the key, before anything runs.

The schemas are not written by hand: each is derived from the settings class that reads its node
(:func:`schema_of`), so a key's default and type live in one place, the settings class, whose
``__post_init__`` checks ranges when the library reads the node. Type mapping (OmegaConf 2.3):
``int``/``float``/``str``/``bool`` as they are (OmegaConf's boolean node would read ``yes`` or ``3``
as true: :func:`sdfrecon.config.root.check_flag_overrides` refuses them on the command line, once), ``X | None`` → ``Optional[X]``, unions of primitives
as unions, tuples and lists of one primitive → ``List[...]``, a nested settings class (not a family
of kinds) → its schema; anything else (a polymorphic node such as ``dataset.eval_views`` or a
camera whose keys depend on its ``kind``) → ``Any``, left to the settings class.

:func:`register` stores them (idempotently); the CLI, the benchmarks and the tests call it before
composing (:func:`register_resolvers` does, with the configs' resolvers).
"""
from __future__ import annotations

import copy
import dataclasses
import sys
import types
import typing
from functools import cache
from typing import Any, List, Optional, Union

from omegaconf import MISSING

PRIMITIVES = (int, float, bool, str)


def _resolve(cls: type, annotation: Any) -> Any:
    """A field's annotation as a type (string annotations evaluated in the class's module); Any
    when it cannot be evaluated."""
    if not isinstance(annotation, str):
        return annotation
    namespace = dict(vars(sys.modules[cls.__module__]))
    namespace.update({c.__name__: c for c in cls.__mro__})
    try:
        return eval(annotation, namespace)  # noqa: S307 - the project's own annotations
    except Exception:
        return Any


def _is_family(cls: type) -> bool:
    """A settings class with subclasses (the keys depend on a ``kind``): no fixed schema."""
    return bool(cls.__subclasses__())


def omegaconf_type(tp: Any) -> Any:
    """The OmegaConf field type for a settings field of type ``tp`` (see the module docstring)."""
    if tp in PRIMITIVES or tp is Any:
        return tp
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (Union, types.UnionType):
        inner = [a for a in args if a is not type(None)]
        optional = len(inner) < len(args)
        if len(inner) == 1:
            one = omegaconf_type(inner[0])
        elif all(a in PRIMITIVES for a in inner):
            one = Union[tuple(inner)]
        else:
            return Any
        return Optional[one] if optional and one is not Any else one
    if origin in (tuple, list):
        elems = {a for a in args if a is not Ellipsis}
        return List[elems.pop()] if len(elems) == 1 and next(iter(elems)) in PRIMITIVES else List[Any]
    if dataclasses.is_dataclass(tp) and not _is_family(tp):
        return schema_of(tp)
    return Any


def _plain(value: Any) -> Any:
    """A default as OmegaConf takes it: tuples as lists, settings objects as their schemas'
    values, mappings as dicts."""
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, typing.Mapping):
        return {k: _plain(v) for k, v in value.items()}
    return value


def schema_fields(cls: type, prefix: str = "", exclude: tuple[str, ...] = ()) -> list[tuple[str, Any, Any]]:
    """The schema fields of settings dataclass ``cls``: ``(prefix + name, type, dataclasses.field)``
    for each field not in ``exclude``, with ``cls``'s default (MISSING where it has none)."""
    out = []
    for f in dataclasses.fields(cls):
        if f.name in exclude:
            continue
        tp = omegaconf_type(_resolve(cls, f.type))
        if f.default is not dataclasses.MISSING:
            default = _plain(f.default)
        elif f.default_factory is not dataclasses.MISSING:
            default = _plain(f.default_factory())
        else:
            default = MISSING
        if isinstance(tp, type) and dataclasses.is_dataclass(tp):
            spec = dataclasses.field(default_factory=tp)
            tp = Optional[tp]  # null: the settings class decides (off, computed, …)
        elif isinstance(default, (list, dict)):
            spec = dataclasses.field(default_factory=lambda d=default: copy.deepcopy(d))
        else:
            spec = dataclasses.field(default=default)
        out.append((prefix + f.name, tp, spec))
    return out


def make_schema(name: str, fields: list[tuple[str, Any, Any]]) -> type:
    """A plain dataclass named ``name`` with ``fields`` (``(name, type, dataclasses.field)``)."""
    schema = dataclasses.make_dataclass(name, fields)
    schema.__module__ = __name__
    return schema


@cache
def schema_of(cls: type, exclude: tuple[str, ...] = (), extra: tuple[tuple[str, Any, Any], ...] = ()) -> type:
    """The schema of settings class ``cls``: its fields (less ``exclude``) and ``extra`` ones
    (``(name, type, default)``: keys the node holds that the class does not read itself)."""
    fields = schema_fields(cls, exclude=exclude) + [(n, t, dataclasses.field(default=d)) for n, t, d in extra]
    return make_schema(f"{cls.__name__}Schema", fields)


def renderer_volume_schema() -> type:
    """``conf/renderer/volume.yaml``: the flat keys :class:`~sdfrecon.render.settings.RendererSettings`
    reads (sampling, compositing, ``chunk``, the ``eval_*`` keys) and its two sub-nodes (null: off)."""
    from sdfrecon.render.settings import (CoarsePhaseSettings, CompositingSettings, EvaluationSettings,
                                          OccupancySettings, SamplingSettings)

    from sdfrecon.render.settings import VolumeSettings

    fields = [("name", str, dataclasses.field(default="volume")),
              ("chunk", int, dataclasses.field(default=VolumeSettings.chunk))]
    fields += schema_fields(SamplingSettings) + schema_fields(CompositingSettings, exclude=("normals",))
    fields += schema_fields(EvaluationSettings, prefix="eval_")
    for key, cls in (("occupancy", OccupancySettings), ("coarse_phase", CoarsePhaseSettings)):
        fields.append((key, Optional[schema_of(cls)], dataclasses.field(default_factory=schema_of(cls))))
    return make_schema("RendererVolumeSchema", fields)


def schemas() -> dict[tuple[str, str], type]:
    """Every schema by ``(group, name)`` (group ``""``: the root config)."""
    from sdfrecon.config.root import RootSettings
    from sdfrecon.data.points_settings import (BunnySettings, MeshPointsSettings, PointFileSettings, ScanSettings,
                                               ScenePointsSettings)
    from sdfrecon.data.settings import (ColmapSettings, DtuSettings, MeshViewsSettings, NerfstudioSettings,
                                        NerfSyntheticSettings, PhotosSettings, SyntheticSettings)
    from sdfrecon.geometry.camera_settings import CAMERA_SETTINGS
    from sdfrecon.models.settings import (ColorSettings, GridSdfSettings, HashGridSdfSettings, MlpSdfSettings,
                                          NeuSNaiveSettings, NeuSSettings, VolSDFSettings)
    from sdfrecon.render.surface import SurfaceRenderOptions
    from sdfrecon.scenes.settings import SceneSettings
    from sdfrecon.tasks.export_settings import ExportTaskSettings
    from sdfrecon.tasks.images_settings import ImageTaskSettings
    from sdfrecon.tasks.points_settings import PointTaskSettings
    from sdfrecon.tasks.render_settings import RenderTaskSettings

    named = (("name", str, MISSING),)
    return {
        ("", "base_config"): schema_of(RootSettings),
        ("task", "base_fit_images"): schema_of(ImageTaskSettings),
        ("task", "base_fit_points"): schema_of(PointTaskSettings),
        ("task", "base_render"): schema_of(RenderTaskSettings),
        ("task", "base_export"): schema_of(ExportTaskSettings),
        ("dataset", "base_synthetic"): schema_of(SyntheticSettings),
        ("dataset", "base_mesh_views"): schema_of(MeshViewsSettings),
        ("dataset", "base_nerf_synthetic"): schema_of(NerfSyntheticSettings),
        ("dataset", "base_dtu"): schema_of(DtuSettings),
        ("dataset", "base_nerfstudio"): schema_of(NerfstudioSettings),
        ("dataset", "base_colmap"): schema_of(ColmapSettings),
        ("dataset", "base_photos"): schema_of(PhotosSettings),
        ("dataset", "base_bunny"): schema_of(BunnySettings),
        ("dataset", "base_points"): schema_of(PointFileSettings),
        ("dataset", "base_mesh"): schema_of(MeshPointsSettings),
        ("dataset", "base_scene"): schema_of(ScenePointsSettings),
        ("dataset", "base_scan"): schema_of(ScanSettings),
        ("model/sdf", "base_mlp"): schema_of(MlpSdfSettings),
        ("model/sdf", "base_grid"): schema_of(GridSdfSettings),
        ("model/sdf", "base_hashgrid"): schema_of(HashGridSdfSettings),
        ("model/color", "base_color"): schema_of(ColorSettings),
        ("model/density", "base_volsdf"): schema_of(VolSDFSettings),
        ("model/density", "base_neus"): schema_of(NeuSSettings),
        ("model/density", "base_neus_naive"): schema_of(NeuSNaiveSettings),
        ("renderer", "base_volume"): renderer_volume_schema(),
        ("renderer", "base_sphere_tracer"): schema_of(SurfaceRenderOptions, extra=named),
        ("scene", "base_scene"): schema_of(SceneSettings),
        ("camera", "base_orbit"): schema_of(CAMERA_SETTINGS["orbit"]),
        ("camera", "base_look_at"): schema_of(CAMERA_SETTINGS["look_at"]),
    }


_REGISTERED = False


def register_resolvers() -> None:
    """Register what composing ``conf/`` needs (the CLI, the benchmarks and the tests call this
    first): the resolver ``${stem:path}`` (:func:`sdfrecon.config.root.stem`: a file name without
    directory and suffix, or a procedural mesh's name) and the schemas (:func:`register`)."""
    from omegaconf import OmegaConf

    from sdfrecon.config.root import stem

    if not OmegaConf.has_resolver("stem"):
        OmegaConf.register_new_resolver("stem", stem)
    register()


def register() -> None:
    """Store every schema in Hydra's ConfigStore (once per process)."""
    global _REGISTERED
    if _REGISTERED:
        return
    from hydra.core.config_store import ConfigStore

    store = ConfigStore.instance()
    for (group, name), node in schemas().items():
        store.store(group=group or None, name=name, node=node, provider="sdfrecon")
    _REGISTERED = True
