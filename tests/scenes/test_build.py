"""Scene building and validation (sdfrecon/scenes/build.py).

Bad input must fail with a ConfigError whose ``field`` is the dotted path of the offending value
(e.g. ``scene.objects[0].r``), so a user can find it in the YAML.
"""
from __future__ import annotations

import math

import pytest
import torch

from sdfrecon.config.errors import ConfigError
from sdfrecon.scenes.build import build_scene, rotation_matrix

TORUS = {"type": "torus", "R": 1.0, "r": 0.25}


def _error(cfg) -> ConfigError:
    with pytest.raises(ConfigError) as exc:
        build_scene(cfg)
    return exc.value


@pytest.mark.parametrize("cfg,field,text", [
    ({"objects": [{"type": "blob", "radius": 1.0}]}, "scene.objects[0].type", "unknown primitive type 'blob'"),
    ({"objects": [{"type": "torus", "R": 1.0, "r": -0.25}]}, "scene.objects[0].r", "must be positive"),
    ({"objects": [TORUS, {"type": "sphere", "radius": -1}]}, "scene.objects[1].radius", "must be positive"),
    ({"objects": [{"type": "sphere", "radius": float("nan")}]}, "scene.objects[0].radius", "finite"),
    ({"objects": [{"type": "sphere", "radius": "big"}]}, "scene.objects[0].radius", "expected a number"),
    ({"objects": [{"type": "sphere", "radius": True}]}, "scene.objects[0].radius", "expected a number"),
    ({"objects": [{"type": "torus", "R": 1.0}]}, "scene.objects[0]", "needs field(s) ['r']"),
    ({"objects": [{"type": "sphere", "radius": 1.0, "raduis": 2.0}]}, "scene.objects[0]", "unknown field(s) ['raduis']"),
    ({"objects": []}, "scene.objects", "empty"),
    ({}, "scene.objects", "empty"),
    ({"objects": {"type": "sphere"}}, "scene.objects", "expected a list"),
    ({"objects": [{"ring": {"count": 0, "radius": 1.0}, "item": TORUS}]}, "scene.objects[0].ring.count", "positive integer"),
    ({"objects": [{"ring": {"count": 2.5, "radius": 1.0}, "item": TORUS}]}, "scene.objects[0].ring.count", "positive integer"),
    ({"objects": [{"ring": {"count": 3, "radius": 1.0, "axis": "w"}, "item": TORUS}]}, "scene.objects[0].ring.axis", "expected x, y or z"),
    ({"objects": [{"ring": {"count": 3, "radius": 1.0}}]}, "scene.objects[0].item", "needs an item"),
    ({"objects": [{"op": "difference", "children": [TORUS, TORUS, TORUS]}]}, "scene.objects[0].children", "exactly two"),
    ({"objects": [{"op": "xor", "children": [TORUS, TORUS]}]}, "scene.objects[0].op", "unknown operation"),
    ({"objects": [{"op": "union", "children": []}]}, "scene.objects[0].children", "non-empty"),
    ({"objects": [{"op": "smooth_union", "children": [TORUS, TORUS]}]}, "scene.objects[0].k", "positive blend"),
    ({"objects": [{"type": "plane", "normal": [0, 0, 1], "offset": 0.0}]}, "scene.bounds", "unbounded"),
    ({"objects": [{"type": "plane", "normal": [0, 0, 0], "offset": 0.0}], "bounds": {"radius": 1}}, "scene.objects[0].normal", "non-zero"),
    ({"objects": [TORUS], "bounds": {"radius": -2.0}}, "scene.bounds.radius", "must be positive"),
    ({"objects": [{"type": "box", "half_extents": [1, 0, 1]}]}, "scene.objects[0].half_extents", "positive"),
    ({"objects": [{"type": "box", "half_extents": [1, 1]}]}, "scene.objects[0].half_extents", "list of 3"),
    ({"objects": [dict(TORUS, center=[0, "a", 0])]}, "scene.objects[0].center", "expected numbers"),
    ({"objects": [dict(TORUS, color=[1.5, 0, 0])]}, "scene.objects[0].color", "[0, 1]"),
    ({"objects": [{"op": "union", "children": [TORUS, {"type": "sphere", "radius": 0}]}]}, "scene.objects[0].children[1].radius", "must be positive"),
    ({"objects": [{"group": [TORUS, {"type": "link", "R": 1, "r": 0.1, "half_length": -1}]}]}, "scene.objects[0].group[1].half_length", "must not be negative"),
    ({"objects": [{"ring": {"count": 2, "radius": 1.0}, "item": {"type": "capsule", "a": [0, 0, 0], "b": [0, 0, 1], "radius": -1}}]}, "scene.objects[0].item.radius", "must be positive"),
    ({"objects": [{"size": 3}]}, "scene.objects[0]", "expected one of the keys"),
    ({"objects": ["sphere"]}, "scene.objects[0]", "expected a mapping"),
    ("torus", "scene", "expected a mapping"),
])
def test_errors_name_the_field(cfg, field, text):
    """Each kind of bad input fails with the field's path in ConfigError.field and the message."""
    err = _error(cfg)
    assert err.field == field
    assert str(err).startswith(f"{field}: ")
    assert text in str(err)


def test_omegaconf_input_is_accepted(scene_yaml):
    """build_scene takes OmegaConf nodes as well as plain dicts (the CLI passes DictConfig)."""
    from omegaconf import OmegaConf

    plain = build_scene(scene_yaml("complex"))
    omega = build_scene(OmegaConf.create(scene_yaml("complex")))
    assert len(plain) == len(omega) == 158
    for a, b in zip(plain.primitives, omega.primitives):
        assert a.type == b.type and torch.equal(a.params, b.params) and a.color == b.color


def test_torus_yaml_builds_the_reference_torus(scene_yaml):
    """conf/scene/torus.yaml: one torus R = 1, r = 0.25 at the origin, bounds radius 1.25."""
    scene = build_scene(scene_yaml("torus"))
    assert scene.name == "torus" and scene.counts() == {"torus": 1}
    p = scene.primitives[0].params
    assert torch.allclose(p[12:], torch.tensor([1.0, 0.25], dtype=torch.float64))
    assert scene.bound_radius == pytest.approx(1.25)
    assert scene.primitives[0].color == pytest.approx((0.85, 0.45, 0.2))


def test_explicit_bounds_are_used():
    """scene.bounds overrides the computed bounding sphere; a radius alone centres it at 0."""
    scene = build_scene({"objects": [TORUS], "bounds": {"center": [1, 2, 3], "radius": 4.0}})
    assert scene.bound_radius == 4.0
    assert torch.equal(scene.bound_center, torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64))
    scene = build_scene({"objects": [TORUS], "bounds": {"radius": 2.0}})
    assert torch.equal(scene.bound_center, torch.zeros(3, dtype=torch.float64))


def test_rotation_matrix_is_rz_ry_rx():
    """XYZ Euler angles in degrees, x applied first: Rz @ Ry @ Rx, a proper rotation."""
    r = rotation_matrix([90, 0, 0])
    assert torch.allclose(r @ torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64),
                          torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64), atol=1e-12)
    r = rotation_matrix([90, 0, 90])  # x first: y → z, then z about z stays z; x → y
    assert torch.allclose(r @ torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64),
                          torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64), atol=1e-12)
    r = rotation_matrix([10, 20, 30])
    assert torch.allclose(r.T @ r, torch.eye(3, dtype=torch.float64), atol=1e-12)
    assert float(torch.det(r)) == pytest.approx(1.0)


def test_ring_places_copies_around_the_axis_and_shifts_hue():
    """A ring of 4 spheres of radius 2 about z: copies at (±2, 0), (0, ±2); hues advance."""
    scene = build_scene({"objects": [{"ring": {"count": 4, "radius": 2.0, "axis": "z",
                                               "hue_step": 0.25},
                                      "item": {"type": "sphere", "radius": 0.1,
                                               "color": [1.0, 0.0, 0.0]}}]})
    centres = torch.stack([p.params[:3] for p in scene.primitives])
    want = torch.tensor([[2, 0, 0], [0, 2, 0], [-2, 0, 0], [0, -2, 0]], dtype=torch.float64)
    assert torch.allclose(centres, want, atol=1e-12)
    colours = [tuple(round(c, 6) for c in p.color) for p in scene.primitives]
    assert colours[0] == (1.0, 0.0, 0.0)
    assert len(set(colours)) == 4  # four different hues


def test_ring_item_faces_outwards():
    """A ring of upright tori (as in complex.yaml): each torus axis points away from the centre."""
    scene = build_scene({"objects": [{"ring": {"count": 6, "radius": 2.0, "axis": "z"},
                                      "item": {"type": "torus", "rotation": [0, 90, 0],
                                               "R": 0.3, "r": 0.05}}]})
    for p in scene.primitives:
        centre, rot = p.params[:3], p.params[3:12].reshape(3, 3)
        axis_world = rot @ torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
        radial = centre / centre.norm()
        assert abs(float(axis_world @ radial)) == pytest.approx(1.0, abs=1e-9)
        assert float(centre.norm()) == pytest.approx(2.0)


def test_group_moves_children_together():
    """A group's centre and rotation apply to all its children."""
    scene = build_scene({"objects": [{"group": [{"type": "sphere", "center": [1, 0, 0], "radius": 0.1},
                                                {"type": "sphere", "center": [0, 1, 0], "radius": 0.1}],
                                      "center": [0, 0, 5], "rotation": [0, 0, 90]}]})
    centres = torch.stack([p.params[:3] for p in scene.primitives])
    want = torch.tensor([[0, 1, 5], [-1, 0, 5]], dtype=torch.float64)
    assert torch.allclose(centres, want, atol=1e-12)


def test_complex_yaml_structure(scene_yaml):
    """complex.yaml: the links interlock at the centre and the 12 tori sit at radius 2.2."""
    scene = build_scene(scene_yaml("complex"))
    tori = [p for p in scene.primitives if p.type == "torus"]
    radii = torch.stack([p.params[:2] for p in tori]).norm(dim=-1)
    assert torch.allclose(radii, torch.full((12,), 2.2, dtype=torch.float64), atol=1e-9)
    spheres = [p for p in scene.primitives if p.type == "sphere"]
    assert all(float(p.params[3]) == pytest.approx(0.06) for p in spheres)
    assert math.isfinite(scene.bound_radius) and scene.bound_radius < 3.0


# Every primitive accepts the common fields `center` and `rotation` (module docstring of build.py:
# "an optional center, rotation ... and color"). A primitive with its own center/rotation should
# therefore equal the same primitive inside a group carrying that center/rotation.
_POSED = {
    "sphere": {"type": "sphere", "radius": 0.5},
    "box": {"type": "box", "half_extents": [0.1, 0.2, 0.3]},
    "torus": {"type": "torus", "R": 1.0, "r": 0.25},
    "link": {"type": "link", "half_length": 0.3, "R": 0.3, "r": 0.08},
    "capsule": {"type": "capsule", "a": [0, 0, 0], "b": [0, 0, 1], "radius": 0.1},
    "plane": {"type": "plane", "normal": [0, 0, 1], "offset": 0.0},
}


@pytest.mark.parametrize("prim", list(_POSED.values()), ids=list(_POSED))
def test_primitive_center_and_rotation_are_applied(prim):
    """{type: X, center: c, rotation: e} ≡ {group: [{type: X}], center: c, rotation: e}."""
    pose = {"center": [1.0, 2.0, 3.0], "rotation": [30.0, 40.0, 50.0]}
    own = build_scene({"objects": [dict(prim, **pose)], "bounds": {"radius": 10.0}})
    grouped = build_scene({"objects": [dict(group=[prim], **pose)], "bounds": {"radius": 10.0}})
    pts = torch.randn(500, 3) * 2 + torch.tensor([1.0, 2.0, 3.0])
    assert torch.allclose(own.sdf(pts, cull=False), grouped.sdf(pts, cull=False), atol=1e-5)
