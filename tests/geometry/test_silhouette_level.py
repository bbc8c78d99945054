"""The silhouette level: the isosurface of a learnt SDF whose silhouettes match the masks."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from sdfrecon.geometry.camera import Camera
from sdfrecon.geometry.meshing import extract_mesh
from sdfrecon.geometry.poses import orbit_poses
from sdfrecon.geometry.silhouette_level import best_threshold, edge_band, ray_min_sdf, silhouette_level
from sdfrecon.models.density import volsdf_density
from sdfrecon.render.volume import ray_sphere_near_far

R = 0.6  # the true sphere's radius


def _cameras(n: int = 8, size: int = 48) -> list[Camera]:
    poses = torch.cat([orbit_poses(n // 2, 2.5, 20.0), orbit_poses(n - n // 2, 2.5, -35.0, start_azimuth_deg=17.0)])
    return [Camera.from_fov(size, size, 40.0, p) for p in poses]


def _hard_masks(cams: list[Camera]) -> torch.Tensor:
    """Point-sampled coverage of the true sphere at each pixel centre (N, H, W)."""
    out = []
    for c in cams:
        o, d = c.rays()
        b = (o * d).sum(-1)
        disc = b * b - ((o * o).sum(-1) - R * R)
        out.append((disc > 0).float().reshape(c.height, c.width))
    return torch.stack(out)


def _near_far(o, d):
    return ray_sphere_near_far(o, d, torch.zeros(3), 1.0)


def _sphere(radius: float):
    return lambda x: x.norm(dim=-1) - radius


def test_ray_min_sdf_is_the_closest_approach():
    o = torch.tensor([[0.0, -3.0, 0.3], [0.0, -3.0, 0.9]])
    d = torch.tensor([[0.0, 1.0, 0.0], [0.0, 1.0, 0.0]])
    near, far, _ = ray_sphere_near_far(o, d, torch.zeros(3), 2.0)
    got = ray_min_sdf(_sphere(R), o, d, near, far)
    assert torch.allclose(got, torch.tensor([0.3 - R, 0.9 - R]), atol=1e-5)


def test_best_threshold_separates_hard_labels_in_the_middle_of_the_gap():
    d = np.array([-0.3, -0.1, -0.02, 0.04, 0.2, 0.5])
    m = np.array([1, 1, 1, 0, 0, 0], dtype=float)
    c, err, err0 = best_threshold(d, m)
    assert c == pytest.approx(0.01) and err == 0.0 and err0 == 0.0
    c, err, err0 = best_threshold(d - 0.1, m)
    assert c == pytest.approx(-0.09) and err == 0.0 and err0 == pytest.approx(1 / 6)


def test_best_threshold_weighs_soft_coverage():
    # a ray half covered costs ½ on either side: the threshold may fall on either side of it
    d = np.array([-0.2, 0.0, 0.2])
    c, err, _ = best_threshold(d, np.array([1.0, 0.5, 0.0]))
    assert -0.2 < c < 0.2 and err == pytest.approx(0.5 / 3)
    c, _, _ = best_threshold(d, np.array([1.0, 0.9, 0.0]))
    assert 0.0 < c < 0.2


def test_edge_band_marks_both_sides_of_an_edge_and_fractional_coverage():
    m = torch.zeros(1, 9, 9)
    m[0, :, :4] = 1.0
    band = edge_band(m, 0)
    assert band[0, :, 3].all() and band[0, :, 4].all() and not band[0, :, 2].any() and not band[0, :, 5].any()
    assert edge_band(m, 1)[0, :, 2].all() and edge_band(m, 1)[0, :, 5].all() and not edge_band(m, 1)[0, :, 6].any()
    aa = torch.zeros(1, 5, 7)
    aa[0, :, :3], aa[0, :, 3] = 1.0, 0.4  # an anti-aliased edge: its fractional pixel is an edge pixel
    assert edge_band(aa, 0)[0, :, 3].all() and not edge_band(aa, 0)[0, :, 0].any()
    faint = torch.zeros(1, 5, 5)
    faint[0, 2, 2] = 0.4  # a step under ½ is no edge (as for the mask term)
    assert not edge_band(faint, 0).any()


def test_the_mask_term_and_the_level_share_one_edge_rule():
    """Issue 35: the band the silhouette level measures is the band the mask term leaves out
    (mask_keep with one pixel more), on hard, anti-aliased and faint masks alike."""
    from sdfrecon.tasks.image_fitter import mask_keep

    g = torch.Generator().manual_seed(0)
    hard = (torch.rand(3, 16, 16, generator=g) > 0.6).float()
    soft = torch.nn.functional.avg_pool2d(hard.unsqueeze(1), 3, 1, 1).squeeze(1)
    for m in (hard, soft, soft * 0.45):
        for b in (0, 1, 2):
            assert torch.equal(edge_band(m, b), mask_keep(m, b + 1) == 0)


@pytest.mark.parametrize("shrink", [0.0, 0.012, 0.03, -0.02])
def test_the_level_undoes_a_shrunken_or_swollen_sdf(shrink):
    cams = _cameras()
    lv = silhouette_level(_sphere(R - shrink), cams, _hard_masks(cams), _near_far, limit=0.1)
    # the masks are point-sampled: the level is known to the gap between neighbouring rays' d_min
    assert lv.level == pytest.approx(shrink, abs=2e-3)
    assert lv.rays > 500 and not lv.clamped
    if shrink:
        # the point of the level: silhouettes that match the masks, and the mesh meshed there lies
        # on the true surface where the zero level's is |shrink| off
        assert lv.error < lv.error_zero, (lv.error, lv.error_zero)
        sdf = _sphere(R - shrink)
        gt = _sphere(R)
        err = {}
        for name, level in (("zero", 0.0), ("silhouette", lv.level)):
            mesh, _ = extract_mesh(sdf, resolution=64, level=level)
            v = torch.as_tensor(mesh.vertices, dtype=torch.float32)
            err[name] = float(gt(v).abs().mean())  # the mesh's mean distance to the true sphere
        assert err["zero"] == pytest.approx(abs(shrink), rel=0.1, abs=2e-3)
        assert err["silhouette"] < 0.25 * err["zero"] + 1e-3, err
    else:
        assert lv.error <= lv.error_zero


def test_a_level_beyond_the_limit_is_refused_and_none_is_measured_without_masks():
    """Silhouettes far from the masks (a collapsed fit) keep the zero level rather than being
    inflated into a different surface."""
    cams = _cameras()
    lv = silhouette_level(_sphere(R - 0.08), cams, _hard_masks(cams), _near_far, limit=0.05)
    assert lv.level == 0.0 and lv.clamped and "beyond" in lv.reason and lv.error == lv.error_zero
    none = silhouette_level(_sphere(R), cams, None, _near_far, limit=0.05)
    assert none.level == 0.0 and none.rays == 0 and "no masks" in none.reason
    empty = silhouette_level(_sphere(R), cams, torch.zeros(len(cams), 48, 48), _near_far, limit=0.05)
    assert empty.level == 0.0 and "no mask edges" in empty.reason


def test_volsdf_silhouettes_lie_outside_the_zero_level_by_the_predicted_offset():
    """The masks VolSDF itself renders of a sphere (opacity ½ contour) put the level near
    β·ln(√(πR/2β)/ln 2) outside its zero level, the offset the module docstring derives."""
    beta = 0.004
    cams = _cameras(6, 64)
    sdf = _sphere(R)
    masks = []
    for c in cams:
        o, d = c.rays()
        near, far, _ = _near_far(o, d)
        t = near[:, None] + (far - near)[:, None] * torch.linspace(0, 1, 4000)[None]
        dist = sdf(o[:, None] + t[..., None] * d[:, None])
        sigma = volsdf_density(dist, 1.0 / beta, beta)
        tau = (sigma[:, :-1] * (t[:, 1:] - t[:, :-1])).sum(1)
        masks.append((1.0 - torch.exp(-tau)).reshape(c.height, c.width))
    lv = silhouette_level(sdf, cams, torch.stack(masks), _near_far, limit=0.1)
    predicted = beta * math.log(math.sqrt(math.pi * R / (2 * beta)) / math.log(2))
    assert lv.level == pytest.approx(predicted, rel=0.15)
