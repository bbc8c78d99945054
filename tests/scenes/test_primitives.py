"""SDF primitive kernels (sdfrecon/scenes/primitives.py): closed-form values, 1-Lipschitz, gradients.

The sphere tracer and the culling grid both rely on every kernel being an exact Euclidean SDF:
values match hand computations, |f(p) − f(q)| ≤ |p − q|, and |∇f| = 1 off the medial axes.
"""
from __future__ import annotations

import math

import pytest
import torch

from sdfrecon.scenes import primitives as P
from sdfrecon.scenes.build import build_scene

F64 = torch.float64
EYE = torch.eye(3, dtype=F64)
ORIGIN = torch.zeros(3, dtype=F64)


def t(*xs):
    return torch.tensor(xs, dtype=F64)


def _eval(kind, params, points):
    return P.PRIMITIVE_TYPES[kind].kernel(torch.as_tensor(points, dtype=F64), params)


# -- closed-form values ------------------------------------------------------------------------
def test_sphere_values():
    """Sphere at (1, 2, 3), radius 0.5: distance = |p − c| − r, negative inside."""
    params, bc, br = P.make_sphere(t(1.0, 2.0, 3.0), 0.5)
    d = _eval("sphere", params, [[1, 2, 5], [1, 2, 3], [1.5, 2, 3], [0, 2, 3]])
    assert torch.allclose(d, t(1.5, -0.5, 0.0, 0.5), atol=1e-9)
    assert br == 0.5 and torch.equal(bc, t(1.0, 2.0, 3.0))


def test_box_values():
    """Axis-aligned box with half extents (1, 2, 3): face, edge, corner and interior distances."""
    params, _, br = P.make_box(ORIGIN, EYE, t(1.0, 2.0, 3.0))
    pts = [[2, 0, 0], [2, 3, 0], [2, 3, 4], [0, 0, 0], [0.5, 1.9, 0], [-1, 0, 0]]
    want = t(1.0, math.sqrt(2), math.sqrt(3), -1.0, -0.1, 0.0)
    assert torch.allclose(_eval("box", params, pts), want, atol=1e-9)
    assert br == pytest.approx(math.sqrt(14))


def test_rotated_box_values():
    """A box turned 90° about z swaps its x and y extents."""
    rot = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], dtype=F64)
    params, _, _ = P.make_box(t(1.0, 0.0, 0.0), rot, t(1.0, 2.0, 3.0))
    d = _eval("box", params, [[4, 0, 0], [1, 2, 0]])
    assert torch.allclose(d, t(1.0, 1.0), atol=1e-9)


def test_torus_values():
    """Torus R = 1, r = 0.25 in the xy-plane: centre, tube centre, outside, above the tube, axis."""
    params, _, br = P.make_torus(ORIGIN, EYE, 1.0, 0.25)
    pts = [[0, 0, 0], [1, 0, 0], [2, 0, 0], [1, 0, 1], [0, 0, 1], [0, -1.25, 0], [0.6, 0.8, 0.25]]
    want = t(0.75, -0.25, 0.75, 0.75, math.sqrt(2) - 0.25, 0.0, 0.0)
    assert torch.allclose(_eval("torus", params, pts), want, atol=1e-9)
    assert br == 1.25


def test_link_values():
    """Chain link (half_length 0.3, R 0.3, r 0.08): the straight parts run along local y."""
    params, _, br = P.make_link(ORIGIN, EYE, 0.3, 0.3, 0.08)
    pts = [[0, 0, 0], [0.3, 0.2, 0], [0.3, -0.3, 0], [0, 0.6, 0], [0, 1.0, 0], [0.5, 0, 0],
           [0.3, 0.1, 0.5]]
    want = t(0.22, -0.08, -0.08, -0.08, 0.32, 0.12, 0.42)
    assert torch.allclose(_eval("link", params, pts), want, atol=1e-9)
    assert br == pytest.approx(0.68)


def test_capsule_values():
    """Capsule a = 0, b = (0, 0, 1), radius 0.2: side, both caps and the axis."""
    params, bc, br = P.make_capsule(ORIGIN, t(0.0, 0.0, 1.0), 0.2)
    d = _eval("capsule", params, [[1, 0, 0.5], [0, 0, 2], [0, 0, -1], [0, 0, 0.5], [0.6, 0.8, 0.3]])
    assert torch.allclose(d, t(0.8, 0.8, 0.8, -0.2, 0.8), atol=1e-9)
    assert torch.allclose(bc, t(0.0, 0.0, 0.5)) and br == pytest.approx(0.7)


def test_plane_values():
    """Plane with normal (0, 0, 2) (normalised) and offset 0.5: signed height above z = 0.5."""
    params, bc, br = P.make_plane(t(0.0, 0.0, 2.0), 0.5)
    assert torch.allclose(params, t(0.0, 0.0, 1.0, 0.5))
    d = _eval("plane", params, [[0, 0, 2], [5, -3, 0.5], [1, 1, -1]])
    assert torch.allclose(d, t(1.5, 0.0, -1.5))
    assert bc is None and br == math.inf
    assert not P.Primitive("plane", params, bound_center=bc, bound_radius=br).bounded


def test_kernels_broadcast_over_batches():
    """(N, 1, 3) points × (1, M, P) params → (N, M) distances, equal to one-by-one evaluation."""
    params = torch.stack([P.make_sphere(t(float(i), 0.0, 0.0), 0.1 * (i + 1))[0] for i in range(4)])
    pts = torch.randn(10, 3, dtype=F64)
    batched = P.sdf_sphere(pts[:, None, :], params[None])
    assert batched.shape == (10, 4)
    for j in range(4):
        assert torch.allclose(batched[:, j], P.sdf_sphere(pts, params[j]))


def test_param_widths_match_layouts():
    """The packed parameter widths documented in the module."""
    widths = {k: v.width for k, v in P.PRIMITIVE_TYPES.items()}
    assert widths == {"sphere": 4, "box": 15, "torus": 14, "link": 15, "capsule": 7, "plane": 4}
    assert P.make_link(ORIGIN, EYE, 0.3, 0.3, 0.08)[0].numel() == 15


# -- Lipschitz and gradients on built (possibly rotated) primitives ------------------------------
SHAPES = {
    "sphere": {"type": "sphere", "center": [0.2, -0.1, 0.3], "radius": 0.7},
    "box": {"type": "box", "center": [0.1, 0.2, -0.1], "rotation": [20, 35, -50],
            "half_extents": [0.5, 0.3, 0.8]},
    "torus": {"type": "torus", "R": 1.0, "r": 0.25},
    "torus_rotated": {"type": "torus", "center": [0.3, 0.0, -0.2], "rotation": [90, 30, 10],
                      "R": 0.8, "r": 0.2},
    "link": {"type": "link", "center": [0.0, 0.0, 0.45], "rotation": [90, 0, 0],
             "half_length": 0.3, "R": 0.3, "r": 0.08},
    "link_rotated": {"type": "link", "rotation": [15, 60, 120], "half_length": 0.5, "R": 0.4,
                     "r": 0.1},
    "capsule": {"type": "capsule", "a": [-0.5, 0.2, 0.0], "b": [0.4, -0.3, 0.6], "radius": 0.15},
    "plane": {"type": "plane", "normal": [1.0, 2.0, -0.5], "offset": 0.3},
}


def _primitive(name):
    cfg = {"objects": [SHAPES[name]], "bounds": {"radius": 3.0}}
    return build_scene(cfg).primitives[0]


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_one_lipschitz(name):
    """|f(p) − f(q)| ≤ |p − q| on random pairs, both far apart and close together."""
    prim = _primitive(name)
    p = (torch.rand(4000, 3, dtype=F64) * 2 - 1) * 2.5
    q_far = (torch.rand(4000, 3, dtype=F64) * 2 - 1) * 2.5
    q_near = p + torch.randn(4000, 3, dtype=F64) * 0.05
    for q in (q_far, q_near):
        lhs = (prim.sdf(p) - prim.sdf(q)).abs()
        assert torch.all(lhs <= (p - q).norm(dim=-1) + 1e-5), name


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_gradient_has_unit_norm(name):
    """Away from medial axes the gradient of an exact SDF has length 1 (autograd, float64)."""
    prim = _primitive(name)
    p = ((torch.rand(2000, 3, dtype=F64) * 2 - 1) * 2.5).requires_grad_(True)
    (g,) = torch.autograd.grad(prim.sdf(p).sum(), p)
    norm = g.norm(dim=-1)
    assert torch.isfinite(norm).all()
    assert torch.allclose(norm, torch.ones_like(norm), atol=1e-6), float((norm - 1).abs().max())


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_torus_gradient_finite_on_its_axis(dtype):
    """On the torus axis (x = y = 0) every direction toward the ring is nearest: the gradient
    must stay finite (no NaN from sqrt(0)), and the value is exact."""
    params, _, _ = P.make_torus(ORIGIN, EYE, 1.0, 0.25)
    z = torch.linspace(-2, 2, 9, dtype=dtype)
    p = torch.stack([torch.zeros_like(z), torch.zeros_like(z), z], -1).requires_grad_(True)
    d = P.sdf_torus(p, params.to(dtype))
    (g,) = torch.autograd.grad(d.sum(), p)
    assert torch.isfinite(g).all()
    assert torch.allclose(d.detach(), torch.sqrt(1 + z * z) - 0.25, atol=1e-6)
    # by symmetry the gradient on the axis is along z
    assert torch.allclose(g[:, :2], torch.zeros_like(g[:, :2]))


def test_sphere_and_capsule_gradients_finite_at_centre():
    """At a sphere's centre / on a capsule's segment the gradient is finite too."""
    sp, _, _ = P.make_sphere(ORIGIN, 1.0)
    cp, _, _ = P.make_capsule(ORIGIN, t(0.0, 0.0, 1.0), 0.2)
    p = torch.tensor([[0.0, 0.0, 0.0], [0.0, 0.0, 0.5]], dtype=F64, requires_grad=True)
    (g1,) = torch.autograd.grad(P.sdf_sphere(p, sp).sum(), p)
    (g2,) = torch.autograd.grad(P.sdf_capsule(p, cp).sum(), p)
    assert torch.isfinite(g1).all() and torch.isfinite(g2).all()


def test_rotated_torus_from_config_places_the_ring():
    """rotation [90, 0, 0] turns the xy-ring into the xz-plane: (0, 0, ±1) lie inside the tube."""
    prim = build_scene({"objects": [{"type": "torus", "rotation": [90, 0, 0], "R": 1.0,
                                     "r": 0.25}]}).primitives[0]
    d = prim.sdf(torch.tensor([[0, 0, 1.0], [0, 0, -1.0], [1.0, 0, 0], [0, 1.0, 0]], dtype=F64))
    assert torch.allclose(d, t(-0.25, -0.25, -0.25, math.sqrt(2) - 0.25), atol=1e-9)
