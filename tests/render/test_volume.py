"""Volume compositing (sdfrecon/render/volume.py): closed forms, invariants, numerical safety."""
from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from sdfrecon.render.samplers import stratified_samples
from sdfrecon.render.volume import (composite, composite_depth, composite_normals, composite_weights,
                                    ray_sphere_near_far, sample_deltas, terminated)


@pytest.mark.parametrize("sigma", [0.01, 0.5, 3.0, 40.0])
@pytest.mark.parametrize("length", [0.25, 2.0])
@pytest.mark.parametrize("n", [1, 7, 64])
def test_constant_slab_opacity_is_closed_form(sigma, length, n):
    """A ray through a slab of constant density σ and length L: opacity = 1 − exp(−σL) for any
    sample count (the intervals tile the slab), and the weights sum to it."""
    near, far = torch.tensor([1.0]), torch.tensor([1.0 + length])
    t = stratified_samples(near, far, n)
    deltas = sample_deltas(t, near, far)
    assert torch.allclose(deltas.sum(-1), far - near)
    comp = composite_weights(torch.full_like(t, sigma), deltas)
    want = -math.expm1(-sigma * length)
    assert float(comp.opacity) == pytest.approx(want, rel=1e-5)
    assert float(comp.weights.sum()) == pytest.approx(want, rel=1e-4)
    # transmittance at sample i is exp(−σ·(distance from near to the start of its interval))
    starts = torch.cat([near, 0.5 * (t[0, 1:] + t[0, :-1])]) - near
    assert torch.allclose(comp.transmittance[0], torch.exp(-sigma * starts), rtol=1e-4, atol=1e-7)


@pytest.mark.parametrize("sigma,length", [(2.0, 0.5), (10.0, 0.3)])
def test_slab_inside_a_longer_ray_converges(sigma, length):
    """Density σ on [a, a + L] of a ray over [0, 3], zero elsewhere: the opacity converges to
    1 − exp(−σL) as samples get denser (error at most one boundary interval's worth)."""
    a = 1.1
    near, far = torch.zeros(1), torch.full((1,), 3.0)
    want = -math.expm1(-sigma * length)
    errs = []
    for n in (32, 256, 2048):
        t = stratified_samples(near, far, n)
        dens = torch.where((t >= a) & (t <= a + length), sigma, 0.0)
        op = float(composite_weights(dens, sample_deltas(t, near, far)).opacity)
        errs.append(abs(op - want))
        assert abs(op - want) <= sigma * 2 * (3.0 / n) + 1e-6
    assert errs[-1] < 1e-2


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(0.0, 1e6), st.floats(0.0, 10.0)), min_size=1, max_size=40),
       st.booleans())
def test_invariants(samples, infinite_last):
    """Weights in [0, 1] summing to ≤ 1 (= opacity), transmittance in [0, 1] and non-increasing,
    for densities up to 1e6 and intervals up to 10 (the last one possibly infinite)."""
    sigma = torch.tensor([[s for s, _ in samples]], dtype=torch.float32)
    deltas = torch.tensor([[d for _, d in samples]], dtype=torch.float32)
    if infinite_last:
        deltas[0, -1] = math.inf
    comp = composite_weights(sigma, deltas)
    for x in (comp.weights, comp.transmittance, comp.alpha, comp.opacity):
        assert torch.isfinite(x).all()
        assert (x >= 0).all() and (x <= 1).all()
    assert float(comp.weights.sum()) <= 1.0 + 1e-6
    assert float(comp.weights.sum()) == pytest.approx(float(comp.opacity), abs=1e-5)
    tr = comp.transmittance[0]
    assert tr[0] == 1.0 and torch.all(tr[1:] <= tr[:-1])


def test_gradients_are_finite_for_extreme_densities():
    sigma = torch.tensor([[0.0, 1e-8, 1.0, 1e6, 1e8, 0.0]], requires_grad=True)
    deltas = torch.tensor([[0.1, 0.1, 0.1, 0.1, 0.1, math.inf]])
    comp = composite_weights(sigma, deltas)
    loss = comp.weights.sum() + comp.opacity.sum() + composite(comp.weights, torch.rand(1, 6, 3),
                                                               comp.opacity, (1.0, 1.0, 1.0)).sum()
    (g,) = torch.autograd.grad(loss, sigma)
    assert torch.isfinite(g).all()


def test_negative_density_counts_as_empty():
    comp = composite_weights(torch.tensor([[-5.0, 2.0]]), torch.tensor([[1.0, 1.0]]))
    assert float(comp.weights[0, 0]) == 0.0
    assert float(comp.opacity) == pytest.approx(1 - math.exp(-2.0), rel=1e-6)


def test_colour_composite_with_background():
    """Empty rays show the background; an opaque first sample shows its own colour; a
    half-transparent one mixes its colour with the background."""
    colours = torch.tensor([[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]]).expand(3, 2, 3)
    sigma = torch.tensor([[0.0, 0.0], [1e4, 0.0], [math.log(2.0), 0.0]])
    comp = composite_weights(sigma, torch.ones(3, 2))
    rgb = composite(comp.weights, colours, comp.opacity, (0.0, 0.0, 1.0))
    assert torch.allclose(rgb[0], torch.tensor([0.0, 0.0, 1.0]))
    assert torch.allclose(rgb[1], torch.tensor([1.0, 0.0, 0.0]))
    assert torch.allclose(rgb[2], torch.tensor([0.5, 0.0, 0.5]), atol=1e-6)
    # per-ray backgrounds, and no background (black)
    per_ray = composite(comp.weights, colours, comp.opacity, torch.eye(3))
    assert torch.allclose(per_ray[0], torch.tensor([1.0, 0.0, 0.0]))
    assert torch.allclose(composite(comp.weights, colours)[0], torch.zeros(3))


def test_depth_and_normals():
    t = torch.tensor([[1.0, 2.0, 3.0], [1.0, 2.0, 3.0], [1.0, 2.0, 3.0]])
    sigma = torch.tensor([[0.0, 1e4, 0.0], [0.0, 0.0, 0.0], [0.0, math.log(2.0), 0.0]])
    comp = composite_weights(sigma, torch.ones(3, 3))
    depth = composite_depth(comp.weights, t, comp.opacity)
    assert depth[0] == pytest.approx(2.0) and depth[1] == 0.0 and depth[2] == pytest.approx(2.0)
    raw = composite_depth(comp.weights, t, normalize=False)
    assert raw[2] == pytest.approx(1.0)  # half the weight at t = 2
    n = torch.tensor([0.0, 0.0, 2.0]).expand(3, 3, 3)
    normals = composite_normals(comp.weights, n)
    assert torch.allclose(normals[0], torch.tensor([0.0, 0.0, 1.0]))
    assert torch.equal(normals[1], torch.zeros(3))


def test_early_termination_mask():
    comp = composite_weights(torch.full((1, 10), 5.0), torch.ones(1, 10))
    mask = terminated(comp.transmittance, 1e-4)
    # T_i = exp(−5i): below 1e-4 from i = 2 on (exp(−10) ≈ 4.5e-5)
    assert mask.tolist() == [[False, False] + [True] * 8]
    assert (comp.weights[mask] < 1e-4).all()


def test_ray_sphere_near_far():
    o = torch.tensor([[0.0, 0.0, -3.0], [0.0, 2.0, -3.0], [0.0, 0.0, 0.0], [0.0, 0.0, 3.0]])
    d = torch.tensor([[0.0, 0.0, 1.0]] * 4)
    near, far, hit = ray_sphere_near_far(o, d, (0.0, 0.0, 0.0), 1.0)
    assert hit.tolist() == [True, False, True, False]
    assert near[0] == pytest.approx(2.0) and far[0] == pytest.approx(4.0)
    assert near[2] == 0.0 and far[2] == pytest.approx(1.0)  # starting inside
    assert near[1] == far[1] and near[3] == far[3]  # misses: empty intervals
    # an empty interval composites to the background, whatever the density
    t = stratified_samples(near, far, 8)
    comp = composite_weights(torch.full_like(t, 1e3), sample_deltas(t, near, far))
    assert comp.opacity[1] == 0.0 and comp.opacity[3] == 0.0 and comp.opacity[0] == 1.0
    near2, _, _ = ray_sphere_near_far(o, d, (0.0, 0.0, 0.0), 1.0, min_near=0.5)
    assert near2[2] == pytest.approx(0.5)
