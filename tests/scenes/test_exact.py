"""Exact ray intersections (sdfrecon/scenes/exact.py): the ground truth of the sphere-tracer tests.

Closed-form and hand-computed cases, plus a brute-force check: march each ray in tiny steps and
find the first sign change of the float64 SDF.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from sdfrecon.scenes import primitives as P
from sdfrecon.scenes.build import build_scene, rotation_matrix
from sdfrecon.scenes.exact import exact_first_hit, primitive_hit, ray_sphere, ray_torus

EYE = np.eye(3)
ZERO = np.zeros(3)


def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _brute_first_hit(sdf, origins, dirs, t_max=8.0, step=1e-3):
    """First t where sdf(o + t·d) changes sign (bisection-refined); inf where it never does."""
    ts = np.arange(0.0, t_max, step)
    pts = origins[:, None, :] + ts[None, :, None] * dirs[:, None, :]
    sign = np.sign(sdf(pts.reshape(-1, 3)).reshape(len(origins), len(ts)))
    change = sign[:, 1:] != sign[:, :1]
    out = np.full(len(origins), np.inf)
    rows = np.nonzero(change.any(1))[0]
    j = np.argmax(change[rows], axis=1)
    lo, hi, s0 = ts[j], ts[j + 1], sign[rows, 0]
    o, d = origins[rows], dirs[rows]
    for _ in range(45):
        mid = 0.5 * (lo + hi)
        same = np.sign(sdf(o + mid[:, None] * d)) == s0
        lo, hi = np.where(same, mid, lo), np.where(same, hi, mid)
    out[rows] = 0.5 * (lo + hi)
    return out


def _kernel(kind, params):
    p = torch.as_tensor(params, dtype=torch.float64)
    return lambda x: P.PRIMITIVE_TYPES[kind].kernel(torch.as_tensor(x), p).numpy()


# -- spheres ------------------------------------------------------------------------------------
def test_ray_sphere_closed_form_cases():
    """Hit from outside, start inside (exit distance), tangent, miss, sphere behind."""
    o = np.array([[-3.0, 0, 0], [0.2, 0, 0], [-3.0, 1.0, 0], [-3.0, 1.5, 0], [3.0, 0, 0]])
    d = np.array([[1.0, 0, 0]] * 5)
    t = ray_sphere(o, d, ZERO, 1.0)
    assert t[0] == pytest.approx(2.0)
    assert t[1] == pytest.approx(0.8)
    assert t[2] == pytest.approx(3.0)
    assert np.isinf(t[3]) and np.isinf(t[4])


def test_ray_sphere_matches_brute_force():
    """Random rays toward an off-centre sphere: exact t equals the first sign change."""
    rng = np.random.default_rng(0)
    c, r = np.array([0.3, -0.2, 0.1]), 0.8
    o = rng.normal(size=(300, 3)) * 0.5 + np.array([3.0, 0.0, 0.0])
    dirs = _unit(c + rng.normal(size=(300, 3)) * 0.6 - o)
    exact = ray_sphere(o, dirs, c, r)
    brute = _brute_first_hit(_kernel("sphere", list(c) + [r]), o, dirs)
    assert np.isfinite(exact).sum() > 50 and np.isinf(exact).sum() > 10
    assert np.array_equal(np.isfinite(exact), np.isfinite(brute))
    hit = np.isfinite(exact)
    assert np.abs(exact[hit] - brute[hit]).max() < 1e-9


# -- tori ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("origin,direction,want", [
    ((3.0, 0.0, 0.0), (-1.0, 0.0, 0.0), 1.75),              # outer equator
    ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), 0.75),               # from the centre: inner equator
    ((0.0, 0.0, 3.0), (0.0, 0.0, -1.0), math.inf),          # down the axis, through the hole
    ((1.0, 0.0, 3.0), (0.0, 0.0, -1.0), 2.75),              # onto the top of the tube
    ((1.0, -3.0, 0.0), (0.0, 1.0, 0.0), 2.25),              # a chord: sqrt(1 + y²) = 1.25
    ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0), 0.25),               # inside the tube: exit distance
    ((3.0, 0.0, 0.26), (-1.0, 0.0, 0.0), math.inf),         # just above the tube: miss
    ((3.0, 0.0, 0.24), (-1.0, 0.0, 0.0), 2.0 - math.sqrt(0.25 ** 2 - 0.24 ** 2)),  # just below
    ((-3.0, 0.0, 0.0), (-1.0, 0.0, 0.0), math.inf),         # pointing away
    ((3.0, 3.0, 3.0), tuple(_unit((-1.0, -1.0, -1.0))), math.inf),  # diagonal through the hole
])
def test_ray_torus_known_answers(origin, direction, want):
    """Axis-aligned rays against the torus R = 1, r = 0.25 with hand-computed distances."""
    t = ray_torus(np.array([origin]), np.array([direction]), ZERO, EYE, 1.0, 0.25)[0]
    if math.isinf(want):
        assert np.isinf(t)
    else:
        assert t == pytest.approx(want, abs=1e-9)


def test_ray_torus_rotated_and_translated():
    """A torus turned into the xz-plane and moved: the known answers move with it."""
    rot = rotation_matrix([90, 0, 0]).numpy()
    c = np.array([0.5, -1.0, 2.0])
    o = np.array([[0.5, 2.0, 2.0], [3.5, -1.0, 2.0], [0.5, -1.0, 5.0], [0.5 + 1.0, -1.0, 2.0]])
    d = np.array([[0, -1.0, 0], [-1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    t = ray_torus(o, d, c, rot, 1.0, 0.25)
    assert np.isinf(t[0])                      # along the new axis (y): through the hole
    assert t[1] == pytest.approx(1.75, abs=1e-9)
    assert t[2] == pytest.approx(1.75, abs=1e-9)
    assert t[3] == pytest.approx(0.25, abs=1e-9)  # inside the tube, leaving along y


@pytest.mark.parametrize("euler", [(0, 0, 0), (90, 0, 0), (35, -20, 70)])
def test_ray_torus_matches_brute_force(euler):
    """Random rays toward a (rotated) torus: same hits as brute-force marching, same distances."""
    rng = np.random.default_rng(1)
    rot = rotation_matrix(list(euler))
    c = np.array([0.2, 0.1, -0.1])
    params = np.concatenate([c, rot.numpy().reshape(-1), [0.9, 0.3]])
    o = _unit(rng.normal(size=(400, 3))) * 3.5
    dirs = _unit(c + rng.normal(size=(400, 3)) * 0.7 - o)
    exact = ray_torus(o, dirs, c, rot.numpy(), 0.9, 0.3)
    brute = _brute_first_hit(_kernel("torus", params), o, dirs)
    both = np.isfinite(exact) & np.isfinite(brute)
    assert both.sum() > 100 and (np.isinf(exact) & np.isinf(brute)).sum() > 20
    # a grazing hit thinner than the march step may be seen by one side only
    assert (np.isfinite(exact) != np.isfinite(brute)).mean() < 0.01
    assert np.abs(exact[both] - brute[both]).max() < 1e-8


def test_exact_first_hit_over_a_scene():
    """exact_first_hit takes the nearest of several spheres and tori and reports its id."""
    scene = build_scene({"objects": [{"type": "torus", "R": 1.0, "r": 0.25},
                                     {"type": "sphere", "center": [2.0, 0, 0], "radius": 0.5},
                                     {"type": "sphere", "center": [0, 0, 0], "radius": 0.3}]})
    o = np.array([[4.0, 0, 0], [0, 0, 3.0], [0, 4.0, 0], [0, 0, 3.0]])
    d = np.array([[-1.0, 0, 0], [0, 0, -1.0], [0, -1.0, 0], [0, 1.0, 0]])
    t, ids = exact_first_hit(scene, o, d)
    assert t[:3] == pytest.approx([1.5, 2.7, 2.75])
    assert ids.tolist() == [1, 2, 0, -1] and np.isinf(t[3])
    assert primitive_hit(scene, 0, o[:1], d[:1])[0] == pytest.approx(4.0 - 1.25)


def test_exact_first_hit_refuses_other_scenes():
    """Only unions of spheres and tori have exact intersections here."""
    box = build_scene({"objects": [{"type": "box", "half_extents": [1, 1, 1]}]})
    with pytest.raises(ValueError, match="box"):
        exact_first_hit(box, np.zeros((1, 3)), np.array([[1.0, 0, 0]]))
    assert np.isnan(primitive_hit(box, 0, np.zeros((1, 3)), np.array([[1.0, 0, 0]]))).all()
    csg = build_scene({"objects": [{"op": "union", "children": [{"type": "sphere", "radius": 1}]}]})
    with pytest.raises(ValueError, match="CSG"):
        exact_first_hit(csg, np.zeros((1, 3)), np.array([[1.0, 0, 0]]))
