"""Build a :class:`~sdfrecon.scenes.scene.Scene` from its configuration, validating every field.

A scene config has ``name``, optional ``bounds`` (``center``, ``radius``), ``view`` (the default
views the camera configs interpolate) and ``objects``: a list of nodes, each one of

* a primitive: ``{type: sphere|box|torus|capsule|link|plane, ...}`` with its own fields
  (``radius``; ``half_extents``; ``R``, ``r``; ``a``, ``b``, ``radius``; ``half_length``, ``R``,
  ``r``; ``normal``, ``offset``), an optional ``center``, ``rotation`` (XYZ Euler angles in
  degrees, applied x first) and ``color`` (RGB in [0, 1]);
* a CSG node: ``{op: union|intersection|difference|smooth_union, children: [...], k: 0.1}``;
* a group: ``{group: [...], center, rotation}`` — its children moved together, no CSG;
* a ring: ``{ring: {count, radius, axis, phase_deg, hue_step}, item: {...}}`` — ``count`` copies of
  ``item`` spaced around ``axis``, each turned to face outwards; copy i's colours are shifted in
  hue by ``i·hue_step``.

Each node is read into its settings class (:mod:`sdfrecon.scenes.settings`, which holds the
defaults and the checks of every field) as it is expanded, so errors name the field by its path,
e.g. ``scene.objects[1].ring.count``; unknown fields are refused.
"""
from __future__ import annotations

import colorsys
import math
from typing import Any, Mapping, Sequence

import torch
from torch import Tensor

from sdfrecon.config.errors import ConfigError
from sdfrecon.scenes import primitives as P
from sdfrecon.scenes.scene import Item, Node, Scene
from sdfrecon.scenes.settings import AXES, CsgSettings, GroupSettings, PrimitiveSettings, RingSettings, SceneSettings

_AXIS = {a: i for i, a in enumerate(AXES)}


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


def _f64(v: Sequence[float]) -> Tensor:
    return torch.tensor(v, dtype=torch.float64)


def _primitive(cfg: Mapping[str, Any], path: str, xf: _Xf) -> P.Primitive:
    s = PrimitiveSettings.from_config(cfg, path)
    kind, p = s.type, s.params
    rot = xf.rot @ rotation_matrix(s.rotation)
    c = xf.rot @ _f64(s.center) + xf.t
    color = _shift_hue(s.color, xf.hue)
    if kind == "sphere":
        params, bc, br = P.make_sphere(c, p["radius"])
    elif kind == "box":
        params, bc, br = P.make_box(c, rot, _f64(p["half_extents"]))
    elif kind == "torus":
        params, bc, br = P.make_torus(c, rot, p["R"], p["r"])
    elif kind == "link":
        params, bc, br = P.make_link(c, rot, p["half_length"], p["R"], p["r"])
    elif kind == "capsule":
        # the endpoints are in the primitive's frame (its center and rotation), then the parent's
        params, bc, br = P.make_capsule(rot @ _f64(p["a"]) + c, rot @ _f64(p["b"]) + c, p["radius"])
    else:  # plane
        n = _f64(p["normal"])
        # normal·p = offset in the primitive's frame; p_local = R^T (p − c) gives the world plane
        n_world = rot @ (n / n.norm())
        params, bc, br = P.make_plane(n_world, p["offset"] + float(n_world @ c))
    return P.Primitive(kind, params, color, s.name, bc, br)


def _nodes(cfg: Any, path: str, xf: _Xf) -> list[Item]:
    """Expand one config node into scene items (a group or ring gives several)."""
    if not isinstance(cfg, Mapping):
        raise ConfigError(path, f"expected a mapping (primitive, op, group or ring), got {cfg!r}")
    if "type" in cfg:
        return [_primitive(cfg, path, xf)]
    if "op" in cfg:
        csg = CsgSettings.from_config(cfg, path)
        children: list[Item] = []
        for i, c in enumerate(csg.children):
            children.extend(_nodes(c, f"{path}.children[{i}]", xf))
        if csg.op == "difference" and len(children) != 2:
            raise ConfigError(f"{path}.children", "difference takes exactly two children (a minus b)")
        return [Node(csg.op, children, csg.k)]
    if "group" in cfg:
        g = GroupSettings.from_config(cfg, path)
        sub = xf.then_local(rotation_matrix(g.rotation), _f64(g.center))
        out: list[Item] = []
        for i, c in enumerate(g.group):
            out.extend(_nodes(c, f"{path}.group[{i}]", sub))
        return out
    if "ring" in cfg:
        unknown = set(cfg) - {"ring", "item"}
        if unknown:
            raise ConfigError(path, f"unknown field(s) {sorted(unknown)} for a ring node; expected ['item', 'ring']")
        ring = RingSettings.from_config(cfg["ring"], f"{path}.ring")
        axis = _AXIS[ring.axis]
        radial = torch.zeros(3, dtype=torch.float64)
        radial[(axis + 1) % 3] = ring.radius  # x-ring spreads in y, y-ring in z, z-ring in x
        phase = math.radians(ring.phase_deg)
        if "item" not in cfg:
            raise ConfigError(f"{path}.item", "a ring needs an item to repeat")
        out = []
        for i in range(ring.count):  # type: ignore[arg-type]
            rot = axis_rotation(axis, phase + 2.0 * math.pi * i / ring.count)  # type: ignore[operator]
            out.extend(_nodes(cfg["item"], f"{path}.item", xf.then_local(rot, rot @ radial, i * ring.hue_step)))
        return out
    raise ConfigError(path, f"expected one of the keys type, op, group or ring; got {sorted(cfg)}")


def build_scene(cfg: Any, device: torch.device | str = "cpu", path: str = "scene") -> Scene:
    """Return the scene described by ``cfg`` (a mapping, an OmegaConf node or
    :class:`~sdfrecon.scenes.settings.SceneSettings`) on ``device``; errors name the key by its
    path under ``path``."""
    s = cfg if isinstance(cfg, SceneSettings) else SceneSettings.from_config(cfg, path)
    items: list[Item] = []
    for i, node in enumerate(s.objects):
        items.extend(_nodes(node, f"{path}.objects[{i}]", _Xf()))
    if not items:
        raise ConfigError(f"{path}.objects", "the scene is empty: its nodes expand to no primitive")
    bc = None if s.bounds.center is None else _f64(s.bounds.center)
    if s.bounds.radius is not None and bc is None:
        bc = torch.zeros(3, dtype=torch.float64)
    return Scene(items, name=s.name, bound_center=bc, bound_radius=s.bounds.radius, device=device)
