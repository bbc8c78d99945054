"""Scenes (sdfrecon/scenes/scene.py): CSG operations, colours and ids, the culling grid, normals.

The culling grid is an optimisation that must not change results: the distances and nearest ids
it gives are checked against evaluating every primitive at every point.
"""
from __future__ import annotations

import math

import pytest
import torch

from sdfrecon.config.errors import ConfigError
from sdfrecon.scenes.build import build_scene
from sdfrecon.scenes.scene import Node, Scene, enclosing_sphere

RED, GREEN, BLUE = [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]


def _two_spheres(op: str, **extra) -> Scene:
    """Sphere A (origin, r 1, red) and sphere B ((1, 0, 0), r 1, green) under one CSG node."""
    node = {"op": op, "children": [{"type": "sphere", "radius": 1.0, "color": RED},
                                   {"type": "sphere", "center": [1, 0, 0], "radius": 1.0,
                                    "color": GREEN}], **extra}
    return build_scene({"objects": [node]})


PTS = torch.tensor([[-2.0, 0.0, 0.0],    # dA = 1,    dB = 2
                    [0.5, 0.0, 0.0],     # dA = −0.5, dB = −0.5
                    [2.5, 0.0, 0.0],     # dA = 1.5,  dB = 0.5
                    [-0.5, 0.0, 0.0]])   # dA = −0.5, dB = 0.5


@pytest.mark.parametrize("op,want,ids", [
    ("union", [1.0, -0.5, 0.5, -0.5], [0, None, 1, 0]),
    ("intersection", [2.0, -0.5, 1.5, 0.5], [1, None, 0, 1]),
    ("difference", [1.0, 0.5, 1.5, -0.5], [0, 1, 0, 0]),   # A minus B = max(dA, −dB)
])
def test_csg_values_and_ids(op, want, ids):
    """Union = min, intersection = max, difference = max(a, −b); the id is the deciding child."""
    scene = _two_spheres(op)
    d, i = scene.query(PTS, cull=False)
    assert torch.allclose(d, torch.tensor(want), atol=1e-6)
    for got, exp in zip(i.tolist(), ids):
        if exp is not None:  # ties (equal distances) may go either way
            assert got == exp


def test_smooth_union_blends_within_k_and_is_exact_outside():
    """smooth_union equals min where the children differ by ≥ k, and min − k/4 where they tie."""
    k = 0.5
    scene = _two_spheres("smooth_union", k=k)
    tie = torch.tensor([[0.5, 2.0, 0.0], [0.5, 0.0, 3.0]])
    d_a = (tie - torch.tensor([0.0, 0.0, 0.0])).norm(dim=-1) - 1
    assert torch.allclose(scene.sdf(tie, cull=False), d_a - k / 4, atol=1e-6)
    far = torch.tensor([[-2.0, 0.0, 0.0], [3.5, 0.0, 0.0]])  # |dA − dB| = 1 ≥ k
    assert torch.allclose(scene.sdf(far, cull=False), torch.tensor([1.0, 1.5]), atol=1e-6)
    # the blend never exceeds the plain union and is at most k/4 below it
    pts = torch.randn(2000, 3) * 1.5
    smooth = scene.sdf(pts, cull=False)
    hard = _two_spheres("union").sdf(pts, cull=False)
    assert torch.all(smooth <= hard + 1e-6) and torch.all(smooth >= hard - k / 4 - 1e-6)


def test_nested_nodes_and_bounds():
    """A difference of a union: values compose, and the bound is that of the minuend."""
    cfg = {"objects": [{"op": "difference", "children": [
        {"op": "union", "children": [{"type": "sphere", "radius": 1.0},
                                     {"type": "sphere", "center": [2, 0, 0], "radius": 1.0}]},
        {"type": "sphere", "center": [1, 0, 0], "radius": 0.5}]}]}
    scene = build_scene(cfg)
    d = scene.sdf(torch.tensor([[1.0, 0.0, 0.0], [-0.5, 0.0, 0.0], [3.5, 0.0, 0.0]]), cull=False)
    assert torch.allclose(d, torch.tensor([0.5, -0.5, 0.5]), atol=1e-6)
    assert torch.allclose(scene.bound_center, torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64))
    assert scene.bound_radius == pytest.approx(2.0)


def test_node_validation():
    """Unknown op, a difference of three, and an empty node are refused."""
    s = build_scene({"objects": [{"type": "sphere", "radius": 1.0}]}).primitives[0]
    with pytest.raises(ConfigError):
        Node("xor", [s, s])
    with pytest.raises(ConfigError, match="exactly two"):
        Node("difference", [s, s, s])
    with pytest.raises(ConfigError):
        Node("union", [])


def test_colours_follow_primitive_ids():
    """query() ids index scene.colors: each primitive's colour is seen next to it."""
    scene = build_scene({"objects": [
        {"type": "sphere", "center": [-2, 0, 0], "radius": 0.5, "color": RED},
        {"type": "box", "center": [0, 0, 0], "half_extents": [0.4, 0.4, 0.4], "color": GREEN},
        {"type": "torus", "center": [2, 0, 0], "R": 0.5, "r": 0.1, "color": BLUE}]})
    pts = torch.tensor([[-2.0, 0.0, 0.6], [0.0, 0.0, 0.5], [2.5, 0.0, 0.0]])
    for cull in (False, True):
        _, ids = scene.query(pts, cull=cull)
        assert ids.tolist() == [0, 1, 2]
        assert torch.equal(scene.colors[ids], torch.tensor([RED, GREEN, BLUE]))
    assert scene.type_of == ["sphere", "box", "torus"]


def test_ids_follow_item_order_depth_first():
    """Global ids number the primitives in item order, a node's children depth first; the ids
    returned for points inside a node's child and a top-level primitive match that numbering."""
    scene = build_scene({"objects": [
        {"op": "union", "children": [{"type": "sphere", "center": [5, 0, 0], "radius": 0.5},
                                     {"type": "capsule", "a": [5, 3, 0], "b": [5, 4, 0],
                                      "radius": 0.2}]},
        {"type": "box", "half_extents": [0.5, 0.5, 0.5]}]})
    assert scene.type_of == ["sphere", "capsule", "box"]
    pts = torch.tensor([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0], [5.0, 3.5, 0.0]])
    for cull in (False, True):
        _, ids = scene.query(pts, cull=cull)
        assert ids.tolist() == [2, 0, 1]


def test_complex_scene_counts(complex_scene):
    """conf/scene/complex.yaml holds 12 tori, 144 spheres and 2 links: 158 primitives."""
    assert complex_scene.counts() == {"torus": 12, "sphere": 144, "link": 2}
    assert len(complex_scene) == 158


def _random_points(scene: Scene, n: int, spread: float = 1.15) -> torch.Tensor:
    """Uniform points in a cube a little larger than the scene's bounding cube."""
    c = scene.bound_center.float()
    return c + (torch.rand(n, 3) * 2 - 1) * scene.bound_radius * spread


def _assert_culling_exact(scene: Scene, pts: torch.Tensor) -> None:
    d_all, i_all = scene.query(pts, cull=False)
    d_cull, i_cull = scene.query(pts, cull=True)
    assert scene.grid is not None
    assert float((d_all - d_cull).abs().max()) <= 1e-6
    assert torch.equal(i_all, i_cull)


def test_culling_matches_brute_force_on_complex_scene(complex_scene):
    """50k random points (some outside the grid): identical distances and ids with culling."""
    pts = _random_points(complex_scene, 50_000)
    _assert_culling_exact(complex_scene, pts)
    # the grid really culls: far fewer candidates per cell than primitives
    assert complex_scene.grid.mean_candidates < len(complex_scene) / 4


def test_culling_near_surfaces_of_complex_scene(complex_scene):
    """Points close to the surfaces (where the sphere tracer spends its time) agree too."""
    pts = _random_points(complex_scene, 20_000, spread=1.0)
    d, _ = complex_scene.query(pts, cull=False)
    near = pts[d.abs() < 0.1]
    assert len(near) > 100
    _assert_culling_exact(complex_scene, near)


def csg_plane_scene() -> Scene:
    """A scene with a CSG node (sphere minus box), a smooth union, spheres and a ground plane."""
    return build_scene({"bounds": {"center": [0.0, 0.0, 0.0], "radius": 2.5}, "objects": [
        {"type": "plane", "normal": [0, 0, 1], "offset": -1.0},
        {"op": "difference", "children": [{"type": "sphere", "radius": 0.8},
                                          {"type": "box", "center": [0.5, 0, 0],
                                           "half_extents": [0.4, 0.4, 0.4]}]},
        {"op": "smooth_union", "k": 0.2, "children": [
            {"type": "sphere", "center": [1.5, 1.0, 0.0], "radius": 0.3},
            {"type": "capsule", "a": [1.5, 1.0, 0.0], "b": [1.5, -1.0, 0.5], "radius": 0.1}]},
        {"ring": {"count": 6, "radius": 1.6, "axis": "z"},
         "item": {"type": "sphere", "radius": 0.15, "center": [0, 0, 0.8]}}]})


def test_culling_matches_brute_force_with_csg_and_plane():
    """Culling with nodes and an unbounded plane (explicit bounds) gives the same answers."""
    scene = csg_plane_scene()
    assert scene.counts() == {"plane": 1, "sphere": 8, "box": 1, "capsule": 1}
    _assert_culling_exact(scene, _random_points(scene, 50_000))


def test_points_outside_the_grid_are_evaluated_exactly(complex_scene):
    """Points far outside the culling grid fall back to full evaluation."""
    far = torch.tensor([[50.0, 0.0, 0.0], [0.0, -40.0, 3.0], [1e3, 1e3, 1e3]])
    mixed = torch.cat([far, torch.zeros(1, 3)])
    _assert_culling_exact(complex_scene, mixed)
    exact = min(float(p.sdf(far[:1].double())) for p in complex_scene.primitives)
    assert float(complex_scene.sdf(far[:1])) == pytest.approx(exact, abs=1e-4)


def test_query_chunks_give_the_same_answer(complex_scene):
    """Splitting a query into chunks does not change it."""
    pts = _random_points(complex_scene, 3000)
    d1, i1 = complex_scene.query(pts, chunk=65536)
    d2, i2 = complex_scene.query(pts, chunk=257)
    assert torch.equal(d1, d2) and torch.equal(i1, i2)


def test_build_grid_validation_and_resolution():
    """A custom grid resolution is kept; non-positive ones are refused (renderer.cull_grid is
    SurfaceRenderOptions' to check)."""
    scene = csg_plane_scene()
    with pytest.raises(ValueError, match="resolution must be a positive integer"):
        scene.build_grid(0)
    grid = scene.build_grid(8)
    assert grid.resolution == 8 and scene.grid is grid
    _assert_culling_exact(scene, _random_points(scene, 5000))


def test_unbounded_scene_needs_bounds():
    """A plane makes the scene unbounded: without scene.bounds it is refused."""
    with pytest.raises(ConfigError) as exc:
        build_scene({"objects": [{"type": "plane", "normal": [0, 0, 1], "offset": 0.0}]})
    assert exc.value.field == "scene.bounds"


def test_enclosing_sphere_contains_all():
    """The enclosing sphere of spheres contains each of them."""
    bounds = [(torch.tensor([1.0, 0, 0], dtype=torch.float64), 0.5),
              (torch.tensor([-1.0, 2, 0], dtype=torch.float64), 1.0)]
    c, r = enclosing_sphere(bounds)
    for bc, br in bounds:
        assert float((bc - c).norm()) + br <= r + 1e-12
    assert enclosing_sphere([(None, math.inf)]) == (None, math.inf)


@pytest.mark.parametrize("make", ["torus", "complex", "csg_plane"])
def test_normals_autograd_and_central_agree(make, torus_scene, complex_scene):
    """Normals on the surface by autograd and by central differences point the same way."""
    scene = {"torus": torus_scene, "complex": complex_scene, "csg_plane": csg_plane_scene()}[make]
    pts = _random_points(scene, 40_000, spread=1.0)
    d = scene.sdf(pts)
    pts = pts[(d.abs() < 0.02)][:500]
    assert len(pts) > 20
    na = scene.normals(pts, method="autograd")
    nc = scene.normals(pts, method="central", h=1e-3)
    assert torch.allclose(na.norm(dim=-1), torch.ones(len(pts)), atol=1e-5)
    cos = (na * nc).sum(-1)
    # creases where two primitives meet (unions, CSG) have no unique normal: allow a few outliers
    assert float(cos.median()) > 0.9999
    assert float((cos > 0.999).float().mean()) > 0.98


def test_torus_normals_point_outwards(torus_scene):
    """On the torus, the normal is the direction from the tube's centre circle to the point."""
    phi = torch.rand(200) * 2 * math.pi
    theta = torch.rand(200) * 2 * math.pi
    ring = torch.stack([phi.cos(), phi.sin(), torch.zeros(200)], -1)
    n_true = torch.stack([theta.cos() * phi.cos(), theta.cos() * phi.sin(), theta.sin()], -1)
    pts = ring + 0.25 * n_true
    assert torch.allclose(torus_scene.normals(pts), n_true, atol=1e-4)


def test_normals_unknown_method(torus_scene):
    """An unknown normals method is refused (renderer.normals is SurfaceRenderOptions' to check)."""
    with pytest.raises(ValueError, match="unknown normals method 'sobel'"):
        torus_scene.normals(torch.zeros(1, 3), method="sobel")


def test_empty_queries(complex_scene):
    """Zero points give empty distances, ids and normals, with or without culling."""
    for cull in (True, False):
        d, i = complex_scene.query(torch.zeros(0, 3), cull=cull)
        assert d.shape == i.shape == (0,)
    assert complex_scene.normals(torch.zeros(0, 3)).shape == (0, 3)
