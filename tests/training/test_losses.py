"""Loss terms (sdfrecon/training/losses.py): central differences and the curvature term on analytic SDFs."""
from __future__ import annotations

import pytest
import torch

from sdfrecon.training.losses import (behind_plate_loss, curvature_loss, eikonal_loss, finite_differences, free_space_loss,
                                      normal_loss)


def sphere(r: float):
    return lambda x: x.norm(dim=-1) - r


def test_central_differences_match_the_exact_gradient_and_laplacian_of_a_sphere():
    torch.manual_seed(0)
    x = torch.randn(500, 3)
    x = x / x.norm(dim=-1, keepdim=True) * torch.empty(500, 1).uniform_(0.3, 0.9)
    g, lap = finite_differences(sphere(0.5), x, 1e-2, laplacian=True)
    exact = x / x.norm(dim=-1, keepdim=True)
    assert (g - exact).abs().max() < 1e-3
    # Δ|x| = 2/|x| (twice the mean curvature 1/r of the sphere through x)
    assert torch.allclose(lap, 2.0 / x.norm(dim=-1), rtol=2e-2)
    assert eikonal_loss(g) < 1e-5


def test_a_plane_has_no_curvature_and_without_the_laplacian_none_is_computed():
    calls = []

    def plane(x):
        calls.append(x.shape[0])
        return x[:, 2] - 0.1

    x = torch.rand(64, 3) * 2 - 1
    g, lap = finite_differences(plane, x, 0.05, laplacian=True)
    assert torch.allclose(g, torch.tensor([0.0, 0.0, 1.0]).expand(64, 3), atol=1e-5)
    assert curvature_loss(lap) < 1e-3
    g2, none = finite_differences(plane, x, 0.05)
    assert none is None and calls == [7 * 64, 6 * 64]  # one batched call: 6 offsets (+ the centre)


def test_the_differences_carry_gradients_to_the_parameters():
    r = torch.tensor(0.5, requires_grad=True)
    scale = torch.tensor(2.0, requires_grad=True)  # a field with |∇f| = 2: the eikonal term pulls it to 1
    x = torch.rand(32, 3) + 0.5
    g, lap = finite_differences(lambda p: scale * (p.norm(dim=-1) - r), x, 1e-2, laplacian=True)
    (eikonal_loss(g) + curvature_loss(lap)).backward()
    assert scale.grad is not None and scale.grad > 0
    assert r.grad is not None and torch.isfinite(r.grad)


@pytest.mark.parametrize("h", [1e-3, 1.0 / 63.5, 0.1])
def test_the_step_sets_the_scale_of_the_difference(h):
    x = torch.tensor([[0.7, 0.0, 0.0]])
    g, _ = finite_differences(sphere(0.5), x, h)
    assert torch.allclose(g, torch.tensor([[1.0, 0.0, 0.0]]), atol=1e-4)


def test_free_space_is_zero_for_the_true_sdf_and_penalises_surface_far_from_the_data():
    """Data: points on the plane z = 0 (spacing 0.05). The true SDF (z) satisfies the bound at
    every sample; a spurious sheet at z = 0.5, far from every point, is charged ~(δ − margin)."""
    g = torch.linspace(-1, 1, 41)
    data = torch.stack(torch.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    data = torch.cat([data, torch.zeros(len(data), 1)], 1)
    x = torch.rand(500, 3) * 2 - 1
    x[:, :2] *= 0.9  # inside the data's extent: the nearest point lies below
    delta = torch.cdist(x, data).min(1).values
    margin = 2 * 0.05
    assert float(free_space_loss(x[:, 2], delta, margin)) == 0.0
    sheet = torch.cat([x[:, :2], torch.full((500, 1), 0.5)], 1)
    d_sheet = torch.cdist(sheet, data).min(1).values
    loss = free_space_loss(torch.zeros(500), d_sheet, margin)  # f = 0 on the sheet: surface there
    assert abs(float(loss) - float((d_sheet - margin).mean())) < 1e-6 and float(loss) > 0.35


def test_free_space_cap_bounds_what_it_asks_and_outside_only_leaves_the_rest_free():
    """A segment that passes 0.1 from a surface the data missed, 0.6 from the nearest point: the
    uncapped bound asks f ≥ 0.6 − margin there, which the true SDF (0.1) fails; capped at 0.05 it
    asks only f ≥ 0.05, which the true SDF meets. outside_only: samples not known outside cost
    nothing, while the known-outside ones keep the signed bound, averaged over all samples."""
    delta, margin = torch.full((4,), 0.6), 0.1
    true_f = torch.full((4,), 0.1)
    assert float(free_space_loss(true_f, delta, margin)) == pytest.approx(0.4)
    assert float(free_space_loss(true_f, delta, margin, cap=0.05)) == 0.0
    assert float(free_space_loss(torch.zeros(4), delta, margin, cap=0.05)) == pytest.approx(0.05)
    # one cap per sample (a scan's open shadow capped, elsewhere inf): the capped half asks 0.05
    per = torch.tensor([0.05, 0.05, float("inf"), float("inf")])
    assert float(free_space_loss(torch.zeros(4), delta, margin, cap=per)) == pytest.approx((0.05 * 2 + 0.5 * 2) / 4)
    outside = torch.tensor([True, True, False, False])
    d = torch.tensor([-0.2, 0.0, -0.2, 0.0])
    full = free_space_loss(d, delta, margin, outside)      # signed on the first two, |f| on the rest
    assert float(full) == pytest.approx((0.7 + 0.5 + 0.3 + 0.5) / 4)
    only = free_space_loss(d, delta, margin, outside, outside_only=True)
    assert float(only) == pytest.approx((0.7 + 0.5) / 4)
    assert float(free_space_loss(d, delta, margin, None, outside_only=True)) == float(free_space_loss(d, delta, margin))


def test_normal_loss_oriented_and_up_to_sign():
    grad = torch.tensor([[0.0, 0.0, 2.0], [0.0, 0.0, -1.0]])
    n = torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    assert float(normal_loss(grad, n)) == pytest.approx(1.0)  # (0 + 2) / 2
    assert float(normal_loss(grad, n, oriented=False)) == pytest.approx(0.0)


def test_normal_loss_weights_leave_out_the_points_they_zero():
    grad = torch.tensor([[0.0, 0.0, 2.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    n = torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    w = torch.tensor([1.0, 0.0, 1.0])
    assert float(normal_loss(grad, n, weight=w)) == pytest.approx(0.5)   # (0 + 1) / 2: the flipped one left out
    assert float(normal_loss(grad, n, weight=torch.zeros(3))) == 0.0       # no trusted normal: no term


def test_behind_plate_loss_is_zero_for_the_plates_sdf_and_positive_for_a_slab():
    """A plate z in [0, 0.04] seen from above: its SDF rises past the underside and costs nothing;
    a slab twice as thick is inside where the term asks for outside."""
    top = torch.tensor([[0.0, 0.0, 0.04], [0.1, 0.0, 0.04]])
    normals = torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    h = torch.full((2,), 0.04)

    def plate(x, lo=0.0):
        return torch.maximum(x[:, 2] - 0.04, lo - x[:, 2])

    torch.manual_seed(0)
    assert float(behind_plate_loss(plate, top, normals, h, reach=0.01, n=256)) == 0.0
    slab = float(behind_plate_loss(lambda x: plate(x, lo=-0.04), top, normals, h, reach=0.01, n=256))
    assert slab > 0.005
