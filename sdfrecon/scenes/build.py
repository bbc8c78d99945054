"""Build a :class:`~sdfrecon.scenes.scene.Scene` from its configuration, validating every field.

A scene config has ``name``, optional ``bounds`` (``center``, ``radius``) and ``objects``: a list
of nodes, each one of

* a primitive: ``{type: sphere|box|torus|capsule|link|plane, ...}`` with its own fields
  (``radius``; ``half_extents``; ``R``, ``r``; ``a``, ``b``, ``radius``; ``half_length``, ``R``,
  ``r``; ``normal``, ``offset``), an optional ``center``, ``rotation`` (XYZ Euler angles in
  degrees, applied x first) and ``color`` (RGB in [0, 1]);
* a CSG node: ``{op: union|intersection|difference|smooth_union, children: [...], k: 0.1}``;
* a group: ``{group: [...], center, rotation}`` — its children moved together, no CSG;
* a ring: ``{ring: {count, radius, axis, phase_deg, hue_step}, item: {...}}`` — ``count`` copies of
  ``item`` spaced around ``axis``, each turned to face outwards; copy i's colours are shifted in
  hue by ``i·hue_step``.

Errors name the field by its path, e.g. ``scene.objects[1].ring.count``.
"""
from __future__ import annotations

import colorsys
import math
from typing import Any, Mapping, Sequence

import torch
from torch import Tensor

from sdfrecon.config import to_plain
from sdfrecon.errors import ConfigError
from sdfrecon.scenes import primitives as P
from sdfrecon.scenes.scene import CSG_OPS, Item, Node, Scene

_FIELDS = {
    "sphere": {"radius"},
    "box": {"half_extents"},
    "torus": {"R", "r"},
    "link": {"half_length", "R", "r"},
    "capsule": {"a", "b", "radius"},
    "plane": {"normal", "offset"},
}
_COMMON = {"type", "center", "rotation", "color", "name"}
_AXIS = {"x": 0, "y": 1, "z": 2}


def rotation_matrix(euler_deg: Sequence[float]) -> Tensor:
    """Return the 3×3 rotation (float64) of XYZ Euler angles in degrees: ``Rz @ Ry @ Rx``."""
    rx, ry, rz = (math.radians(float(a)) for a in euler_deg)
    cx, sx, cy, sy, cz, sz = math.cos(rx), math.sin(rx), math.cos(ry), math.sin(ry), math.cos(rz), math.sin(rz)
    mx = torch.tensor([[1, 0, 0], [0, cx, -sx], [0, sx, cx]], dtype=torch.float64)
    my = torch.tensor([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]], dtype=torch.float64)
    mz = torch.tensor([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]], dtype=torch.float64)
    return mz @ my @ mx


def axis_rotation(axis: int, angle: float) -> Tensor:
    """Return the 3×3 rotation (float64) by ``angle`` radians about coordinate axis 0, 1 or 2."""
    euler = [0.0, 0.0, 0.0]
    euler[axis] = math.degrees(angle)
    return rotation_matrix(euler)


def _vec(value: Any, path: str, n: int = 3) -> Tensor:
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise ConfigError(path, f"expected a list of {n} numbers, got {value!r}")
    try:
        v = torch.tensor([float(x) for x in value], dtype=torch.float64)
    except (TypeError, ValueError):
        raise ConfigError(path, f"expected numbers, got {value!r}") from None
    if not torch.isfinite(v).all():
        raise ConfigError(path, f"must be finite, got {value!r}")
    return v


def _num(value: Any, path: str, positive: bool = False, nonneg: bool = False) -> float:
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


def _color(value: Any, path: str) -> tuple[float, float, float]:
    c = _vec(value, path)
    if (c < 0).any() or (c > 1).any():
        raise ConfigError(path, f"RGB components must lie in [0, 1], got {value!r}")
    return tuple(float(x) for x in c)  # type: ignore[return-value]


def _shift_hue(rgb: tuple[float, float, float], shift: float) -> tuple[float, float, float]:
    h, s, v = colorsys.rgb_to_hsv(*rgb)
    return colorsys.hsv_to_rgb((h + shift) % 1.0, s, v)


class _Xf:
    """A rigid transform (rotation R, translation t) plus a hue shift, applied to nodes."""

    def __init__(self, rot: Tensor | None = None, t: Tensor | None = None, hue: float = 0.0):
        self.rot = rot if rot is not None else torch.eye(3, dtype=torch.float64)
        self.t = t if t is not None else torch.zeros(3, dtype=torch.float64)
        self.hue = hue

    def then_local(self, rot: Tensor, t: Tensor, hue: float = 0.0) -> "_Xf":
        """Compose: the result maps local → (this frame) → world."""
        return _Xf(self.rot @ rot, self.rot @ t + self.t, self.hue + hue)


def _primitive(cfg: Mapping[str, Any], path: str, xf: _Xf) -> P.Primitive:
    kind = cfg.get("type")
    if not isinstance(kind, str) or kind not in P.PRIMITIVE_TYPES:  # (a list is not hashable)
        raise ConfigError(f"{path}.type", f"unknown primitive type {kind!r}; expected one of "
                          f"{sorted(P.PRIMITIVE_TYPES)}")
    required = _FIELDS[kind]
    unknown = set(cfg) - required - _COMMON
    if unknown:
        raise ConfigError(f"{path}", f"unknown field(s) {sorted(unknown)} for a {kind}; "
                          f"expected {sorted(required | _COMMON)}")
    missing = required - set(cfg)
    if missing:
        raise ConfigError(f"{path}", f"a {kind} needs field(s) {sorted(missing)}")
    center = _vec(cfg.get("center", [0, 0, 0]), f"{path}.center")
    rot_local = rotation_matrix(_vec(cfg.get("rotation", [0, 0, 0]), f"{path}.rotation").tolist())
    rot = xf.rot @ rot_local
    c = xf.rot @ center + xf.t
    color = _shift_hue(_color(cfg.get("color", [0.8, 0.8, 0.8]), f"{path}.color"), xf.hue)
    if kind == "sphere":
        params, bc, br = P.make_sphere(c, _num(cfg["radius"], f"{path}.radius", positive=True))
    elif kind == "box":
        half = _vec(cfg["half_extents"], f"{path}.half_extents")
        if (half <= 0).any():
            raise ConfigError(f"{path}.half_extents", f"must be positive, got {cfg['half_extents']!r}")
        params, bc, br = P.make_box(c, rot, half)
    elif kind == "torus":
        major = _num(cfg["R"], f"{path}.R", positive=True)
        minor = _num(cfg["r"], f"{path}.r", positive=True)
        params, bc, br = P.make_torus(c, rot, major, minor)
    elif kind == "link":
        hl = _num(cfg["half_length"], f"{path}.half_length", nonneg=True)
        major = _num(cfg["R"], f"{path}.R", positive=True)
        minor = _num(cfg["r"], f"{path}.r", positive=True)
        params, bc, br = P.make_link(c, rot, hl, major, minor)
    elif kind == "capsule":
        # the endpoints are in the primitive's frame (its center and rotation), then the parent's
        a = rot @ _vec(cfg["a"], f"{path}.a") + c
        b = rot @ _vec(cfg["b"], f"{path}.b") + c
        params, bc, br = P.make_capsule(a, b, _num(cfg["radius"], f"{path}.radius", positive=True))
    else:  # plane
        n = _vec(cfg["normal"], f"{path}.normal")
        if n.norm() == 0:
            raise ConfigError(f"{path}.normal", "must be a non-zero vector")
        # normal·p = offset in the primitive's frame; p_local = R^T (p − c) gives the world plane
        n_world = rot @ (n / n.norm())
        offset = _num(cfg["offset"], f"{path}.offset") + float(n_world @ c)
        params, bc, br = P.make_plane(n_world, offset)
    return P.Primitive(kind, params, color, str(cfg.get("name", "")), bc, br)


def _nodes(cfg: Any, path: str, xf: _Xf) -> list[Item]:
    """Expand one config node into scene items (a group or ring gives several)."""
    if not isinstance(cfg, Mapping):
        raise ConfigError(path, f"expected a mapping (primitive, op, group or ring), got {cfg!r}")
    if "type" in cfg:
        return [_primitive(cfg, path, xf)]
    if "op" in cfg:
        op = cfg["op"]
        if not isinstance(op, str) or op not in CSG_OPS:
            raise ConfigError(f"{path}.op", f"unknown operation {op!r}; expected one of {CSG_OPS}")
        kids = cfg.get("children")
        if not isinstance(kids, list) or not kids:
            raise ConfigError(f"{path}.children", f"{op} needs a non-empty list of children")
        children: list[Item] = []
        for i, c in enumerate(kids):
            children.extend(_nodes(c, f"{path}.children[{i}]", xf))
        if op == "difference" and len(children) != 2:
            raise ConfigError(f"{path}.children", "difference takes exactly two children (a minus b)")
        k = _num(cfg.get("k", 0.0), f"{path}.k", nonneg=True)
        if op == "smooth_union" and k <= 0:
            raise ConfigError(f"{path}.k", "smooth_union needs a positive blend radius k")
        return [Node(op, children, k)]
    if "group" in cfg:
        kids = cfg["group"]
        if not isinstance(kids, list):
            raise ConfigError(f"{path}.group", "expected a list of nodes")
        sub = xf.then_local(rotation_matrix(_vec(cfg.get("rotation", [0, 0, 0]), f"{path}.rotation").tolist()),
                            _vec(cfg.get("center", [0, 0, 0]), f"{path}.center"))
        out: list[Item] = []
        for i, c in enumerate(kids):
            out.extend(_nodes(c, f"{path}.group[{i}]", sub))
        return out
    if "ring" in cfg:
        ring = cfg["ring"]
        if not isinstance(ring, Mapping):
            raise ConfigError(f"{path}.ring", "expected a mapping with count, radius, axis")
        count = ring.get("count")
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            raise ConfigError(f"{path}.ring.count", f"must be a positive integer, got {count!r}")
        radius = _num(ring.get("radius", 0.0), f"{path}.ring.radius", nonneg=True)
        axis_name = ring.get("axis", "z")
        if axis_name not in _AXIS:
            raise ConfigError(f"{path}.ring.axis", f"expected x, y or z, got {axis_name!r}")
        axis = _AXIS[axis_name]
        radial = torch.zeros(3, dtype=torch.float64)
        radial[(axis + 1) % 3] = radius  # x-ring spreads in y, y-ring in z, z-ring in x
        phase = math.radians(_num(ring.get("phase_deg", 0.0), f"{path}.ring.phase_deg"))
        hue_step = _num(ring.get("hue_step", 0.0), f"{path}.ring.hue_step")
        if "item" not in cfg:
            raise ConfigError(f"{path}.item", "a ring needs an item to repeat")
        out = []
        for i in range(count):
            rot = axis_rotation(axis, phase + 2.0 * math.pi * i / count)
            out.extend(_nodes(cfg["item"], f"{path}.item", xf.then_local(rot, rot @ radial, i * hue_step)))
        return out
    raise ConfigError(path, f"expected one of the keys type, op, group or ring; got {sorted(cfg)}")


def build_scene(cfg: Any, device: torch.device | str = "cpu", path: str = "scene") -> Scene:
    """Return the scene described by ``cfg`` (a mapping or OmegaConf node) on ``device``."""
    cfg = to_plain(cfg)
    if not isinstance(cfg, Mapping):
        raise ConfigError(path, f"expected a mapping, got {cfg!r}")
    objects = cfg.get("objects")
    if objects is None or (isinstance(objects, list) and not objects):
        raise ConfigError(f"{path}.objects", "the scene is empty: list at least one primitive")
    if not isinstance(objects, list):
        raise ConfigError(f"{path}.objects", f"expected a list, got {type(objects).__name__}")
    items: list[Item] = []
    for i, node in enumerate(objects):
        items.extend(_nodes(node, f"{path}.objects[{i}]", _Xf()))
    if not items:
        raise ConfigError(f"{path}.objects", "the scene is empty: its nodes expand to no primitive")
    bounds = cfg.get("bounds") or {}
    if not isinstance(bounds, Mapping):
        raise ConfigError(f"{path}.bounds", "expected a mapping with center and radius")
    bc = _vec(bounds["center"], f"{path}.bounds.center") if bounds.get("center") is not None else None
    br = _num(bounds["radius"], f"{path}.bounds.radius", positive=True) if bounds.get("radius") is not None else None
    if br is not None and bc is None:
        bc = torch.zeros(3, dtype=torch.float64)
    return Scene(items, name=str(cfg.get("name", "scene")), bound_center=bc, bound_radius=br, device=device)
