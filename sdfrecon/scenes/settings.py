"""Settings of a ``scene`` node (``conf/scene/*.yaml``), one default each, checked on construction.

:class:`SceneSettings` is the whole node: ``name``, ``bounds`` (:class:`BoundsSettings`),
``objects`` (the scene description, expanded by :func:`sdfrecon.scenes.build.build_scene`) and
``view`` (:class:`~sdfrecon.geometry.camera_settings.ViewSettings`, the default views the camera configs
interpolate). The nodes of ``objects`` have their own classes, built one node at a time by the
builder so that an error names its path: :class:`PrimitiveSettings` (``{type: ..., center,
rotation, color, name}`` plus the type's fields), :class:`CsgSettings` (``{op, children, k}``),
:class:`GroupSettings` (``{group, center, rotation}``) and :class:`RingSettings` (the ``ring``
block of ``{ring, item}``). Every class is frozen, refuses unknown keys and raises
:class:`~sdfrecon.config.errors.ConfigError` naming the key by its path (``scene.objects[1].ring.count``,
``scene.bounds.radius``, ``scene.view.fov_deg``). Coordinates are world units; rotations XYZ Euler
angles in degrees (x applied first); colours RGB in [0, 1].
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import InitVar, dataclass, field, fields
from types import MappingProxyType
from typing import Any, ClassVar, TypeVar

from sdfrecon.config.errors import ConfigError, set_frozen
from sdfrecon.config.root import to_plain
from sdfrecon.geometry.camera_settings import ViewSettings
from sdfrecon.scenes.primitives import PRIMITIVE_TYPES
from sdfrecon.scenes.scene import CSG_OPS

#: each primitive type's own fields (all required)
PRIMITIVE_FIELDS: dict[str, frozenset[str]] = {
    "sphere": frozenset({"radius"}),
    "box": frozenset({"half_extents"}),
    "torus": frozenset({"R", "r"}),
    "link": frozenset({"half_length", "R", "r"}),
    "capsule": frozenset({"a", "b", "radius"}),
    "plane": frozenset({"normal", "offset"}),
}
AXES = ("x", "y", "z")

Vec3 = tuple[float, float, float]
N = TypeVar("N")


def vector(value: Any, path: str, n: int = 3) -> tuple[float, ...]:
    """``value`` (a list of ``n`` finite numbers) as a tuple of floats; else a ConfigError naming ``path``."""
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise ConfigError(path, f"expected a list of {n} numbers, got {value!r}")
    try:
        v = tuple(float(x) for x in value)
    except (TypeError, ValueError):
        raise ConfigError(path, f"expected numbers, got {value!r}") from None
    if not all(math.isfinite(x) for x in v):
        raise ConfigError(path, f"must be finite, got {value!r}")
    return v


def number(value: Any, path: str, positive: bool = False, nonneg: bool = False) -> float:
    """``value`` (a finite number, not a bool; > 0 when ``positive``, ≥ 0 when ``nonneg``) as a float."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(path, f"expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError(path, f"must be finite, got {value!r}")
    if positive and not v > 0:
        raise ConfigError(path, f"must be positive, got {value!r}")
    if nonneg and v < 0:
        raise ConfigError(path, f"must not be negative, got {value!r}")
    return v


def _color(value: Any, path: str) -> Vec3:
    c = vector(value, path)
    if not all(0.0 <= x <= 1.0 for x in c):
        raise ConfigError(path, f"RGB components must lie in [0, 1], got {value!r}")
    return c  # type: ignore[return-value]


def _known(cfg: Mapping[str, Any], path: str, keys: set[str] | frozenset[str], what: str) -> None:
    """Refuse keys of node ``cfg`` outside ``keys`` (``what``: the node's kind, for the message)."""
    unknown = set(cfg) - set(keys)
    if unknown:
        raise ConfigError(path, f"unknown field(s) {sorted(unknown)} for {what}; expected {sorted(keys)}")


def _names(cls: type) -> set[str]:
    return {f.name for f in fields(cls)}


class _Node:
    """A settings class read from one node (a plain mapping) at path ``where``: ``from_config``
    refuses keys that are not its fields (``WHAT`` names the node in the message)."""

    WHAT: ClassVar[str]

    @classmethod
    def from_config(cls: type[N], cfg: Any, where: str) -> N:
        if not isinstance(cfg, Mapping):
            raise ConfigError(where, f"expected a mapping with {', '.join(f.name for f in fields(cls))}")
        _known(cfg, where, _names(cls), cls.WHAT)  # type: ignore[attr-defined]
        return cls(**cfg, where=where)  # type: ignore[call-arg]


@dataclass(frozen=True)
class PrimitiveSettings:
    """A primitive node: ``type`` (one of :data:`PRIMITIVE_FIELDS`), its ``center`` and
    ``rotation`` in the parent's frame, ``color``, an optional ``name`` and ``params``, the type's
    own fields, checked: ``radius``, ``R``, ``r`` > 0; ``half_length`` ≥ 0; ``half_extents`` three
    positive half-sizes; ``a``, ``b`` (capsule ends, in the primitive's frame) points; ``normal``
    a non-zero vector and ``offset`` a number (the plane ``normal·p = offset`` in its frame)."""

    type: str
    center: Vec3 = (0.0, 0.0, 0.0)
    rotation: Vec3 = (0.0, 0.0, 0.0)
    color: Vec3 = (0.8, 0.8, 0.8)
    name: str = ""
    params: Mapping[str, Any] = field(default_factory=dict)
    where: InitVar[str] = "scene.objects[0]"

    def __post_init__(self, where: str) -> None:
        if not isinstance(self.type, str) or self.type not in PRIMITIVE_TYPES:  # (a list is not hashable)
            raise ConfigError(f"{where}.type", f"unknown primitive type {self.type!r}; expected one of "
                              f"{sorted(PRIMITIVE_TYPES)}")
        set_frozen(self, "center", vector(self.center, f"{where}.center"))
        set_frozen(self, "rotation", vector(self.rotation, f"{where}.rotation"))
        set_frozen(self, "color", _color(self.color, f"{where}.color"))
        set_frozen(self, "name", str(self.name))
        p, out = self.params, {}
        if self.type in ("sphere", "capsule"):
            if self.type == "capsule":
                out["a"], out["b"] = vector(p["a"], f"{where}.a"), vector(p["b"], f"{where}.b")
            out["radius"] = number(p["radius"], f"{where}.radius", positive=True)
        elif self.type == "box":
            out["half_extents"] = vector(p["half_extents"], f"{where}.half_extents")
            if not all(h > 0 for h in out["half_extents"]):
                raise ConfigError(f"{where}.half_extents", f"must be positive, got {p['half_extents']!r}")
        elif self.type in ("torus", "link"):
            if self.type == "link":
                out["half_length"] = number(p["half_length"], f"{where}.half_length", nonneg=True)
            out["R"] = number(p["R"], f"{where}.R", positive=True)
            out["r"] = number(p["r"], f"{where}.r", positive=True)
        else:  # plane
            out["normal"] = vector(p["normal"], f"{where}.normal")
            if not any(out["normal"]):
                raise ConfigError(f"{where}.normal", "must be a non-zero vector")
            out["offset"] = number(p["offset"], f"{where}.offset")
        set_frozen(self, "params", MappingProxyType(out))

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any], where: str) -> "PrimitiveSettings":
        """Build from a primitive node (a plain mapping with ``type``); unknown and missing fields
        of its type are refused, naming the node."""
        kind = cfg["type"]
        if not isinstance(kind, str) or kind not in PRIMITIVE_FIELDS:
            return cls(type=kind, where=where)  # refused, naming the type
        own = PRIMITIVE_FIELDS[kind]
        common = _names(cls) - {"params"}
        _known(cfg, where, own | common, f"a {kind}")
        missing = own - set(cfg)
        if missing:
            raise ConfigError(where, f"a {kind} needs field(s) {sorted(missing)}")
        return cls(**{k: cfg[k] for k in cfg if k in common},
                   params={k: cfg[k] for k in own}, where=where)


@dataclass(frozen=True)
class CsgSettings(_Node):
    """A CSG node: ``op`` (union, intersection, difference, smooth_union) of ``children`` (a
    non-empty list of nodes), ``k`` the blend radius of smooth_union (world units, > 0 there)."""

    op: str
    children: tuple[Any, ...] = ()
    k: float = 0.0
    where: InitVar[str] = "scene.objects[0]"
    WHAT: ClassVar[str] = "an op node"

    def __post_init__(self, where: str) -> None:
        if not isinstance(self.op, str) or self.op not in CSG_OPS:
            raise ConfigError(f"{where}.op", f"unknown operation {self.op!r}; expected one of {CSG_OPS}")
        if not isinstance(self.children, (list, tuple)) or not self.children:
            raise ConfigError(f"{where}.children", f"{self.op} needs a non-empty list of children")
        set_frozen(self, "children", tuple(self.children))
        set_frozen(self, "k", number(self.k, f"{where}.k", nonneg=True))
        if self.op == "smooth_union" and self.k <= 0:
            raise ConfigError(f"{where}.k", "smooth_union needs a positive blend radius k")



@dataclass(frozen=True)
class GroupSettings(_Node):
    """A group node: the nodes of ``group`` moved together by ``center`` and ``rotation`` (no CSG)."""

    group: tuple[Any, ...] = ()
    center: Vec3 = (0.0, 0.0, 0.0)
    rotation: Vec3 = (0.0, 0.0, 0.0)
    where: InitVar[str] = "scene.objects[0]"
    WHAT: ClassVar[str] = "a group"

    def __post_init__(self, where: str) -> None:
        if not isinstance(self.group, (list, tuple)):
            raise ConfigError(f"{where}.group", "expected a list of nodes")
        set_frozen(self, "group", tuple(self.group))
        set_frozen(self, "rotation", vector(self.rotation, f"{where}.rotation"))
        set_frozen(self, "center", vector(self.center, f"{where}.center"))



@dataclass(frozen=True)
class RingSettings(_Node):
    """The ``ring`` block of a ring node ``{ring: ..., item: ...}``: ``count`` copies of the item
    spaced evenly around coordinate ``axis`` (x, y or z) at ``radius`` (world units), the first at
    ``phase_deg`` (degrees), each turned to face outwards; copy i's colours shift in hue by
    ``i·hue_step`` (a fraction of the colour wheel). ``where`` names the block
    (``scene.objects[2].ring``)."""

    count: int | None = None
    radius: float = 0.0
    axis: str = "z"
    phase_deg: float = 0.0
    hue_step: float = 0.0
    where: InitVar[str] = "scene.objects[0].ring"
    WHAT: ClassVar[str] = "a ring"

    def __post_init__(self, where: str) -> None:
        c = self.count
        if isinstance(c, bool) or not isinstance(c, int) or c < 1:
            raise ConfigError(f"{where}.count", f"must be a positive integer, got {c!r}")
        set_frozen(self, "radius", number(self.radius, f"{where}.radius", nonneg=True))
        if self.axis not in AXES:
            raise ConfigError(f"{where}.axis", f"expected x, y or z, got {self.axis!r}")
        set_frozen(self, "phase_deg", number(self.phase_deg, f"{where}.phase_deg"))
        set_frozen(self, "hue_step", number(self.hue_step, f"{where}.hue_step"))



@dataclass(frozen=True)
class BoundsSettings(_Node):
    """``scene.bounds``: the bounding sphere (``center``, ``radius`` in world units) the renderers
    clip rays to; a field left null is computed from the primitives (a radius alone is centred at
    the origin)."""

    center: Vec3 | None = None
    radius: float | None = None
    where: InitVar[str] = "scene.bounds"
    WHAT: ClassVar[str] = "the bounds"

    def __post_init__(self, where: str) -> None:
        if self.center is not None:
            set_frozen(self, "center", vector(self.center, f"{where}.center"))
        if self.radius is not None:
            set_frozen(self, "radius", number(self.radius, f"{where}.radius", positive=True))

    @classmethod
    def from_config(cls, cfg: Any, where: str = "scene.bounds") -> "BoundsSettings":
        """A null node: both computed."""
        return cls(where=where) if cfg is None else super().from_config(cfg, where)


@dataclass(frozen=True)
class SceneSettings:
    """A ``scene`` node: ``name``, ``bounds``, ``objects`` (a non-empty list of nodes, as the
    module docstring lists) and ``view``. Every scene YAML names itself and lists its objects, so
    there is no default scene: ``name`` falls back to ``scene``; ``bounds`` and ``view`` default
    to ``conf/scene/torus.yaml``'s (computed bounds; the torus's views)."""

    name: str = "scene"
    bounds: BoundsSettings = field(default_factory=BoundsSettings)
    objects: tuple[Any, ...] = ()
    view: ViewSettings = field(default_factory=ViewSettings)
    where: InitVar[str] = "scene"

    def __post_init__(self, where: str) -> None:
        set_frozen(self, "name", str(self.name))
        objs = self.objects
        if objs is None or (isinstance(objs, (list, tuple)) and not objs):
            raise ConfigError(f"{where}.objects", "the scene is empty: list at least one primitive")
        if not isinstance(objs, (list, tuple)):
            raise ConfigError(f"{where}.objects", f"expected a list, got {type(objs).__name__}")
        set_frozen(self, "objects", tuple(objs))
        if not isinstance(self.bounds, BoundsSettings):
            set_frozen(self, "bounds", BoundsSettings.from_config(self.bounds, f"{where}.bounds"))
        if not isinstance(self.view, ViewSettings):
            set_frozen(self, "view", ViewSettings.from_config(self.view, f"{where}.view"))

    @classmethod
    def from_config(cls, cfg: Any, where: str = "scene") -> "SceneSettings":
        """Build from a scene node (a dict or DictConfig); unknown keys are refused."""
        cfg = to_plain(cfg)
        if not isinstance(cfg, Mapping):
            raise ConfigError(where, f"expected a mapping, got {cfg!r}")
        _known(cfg, where, _names(cls), "a scene")
        return cls(**cfg, where=where)
