"""Chunked volume renderer (sdfrecon/render/volume_renderer.py) on an analytic sphere."""
from __future__ import annotations

import pytest
import torch

from sdfrecon.config.errors import ConfigError
from sdfrecon.data.synthetic import render_synthetic_views
from sdfrecon.geometry.camera import Camera
from sdfrecon.geometry.poses import look_at
from sdfrecon.models.color_net import ColorNet
from sdfrecon.models.density import VolSDFDensity
from sdfrecon.models.sdf_net import SDFNet
from sdfrecon.render.settings import Rays, VolumeSettings
from sdfrecon.render.surface import SurfaceRenderOptions, render_surface
from sdfrecon.render.volume import ray_sphere_near_far
from sdfrecon.render.volume_renderer import render_rays

RADIUS = 0.5
BETA = 0.005
RED = torch.tensor([0.9, 0.1, 0.1])
# no jitter and no skip but the colour net's: the exact renderer these tests compare against
PLAIN = VolumeSettings().replace(n_coarse=64, n_fine=64, chunk=4096, perturb=False, conservative=False,
                                 skip_opacity=0.0, stop_transmittance=0.0)


def sphere_sdf(p: torch.Tensor) -> torch.Tensor:
    return p.norm(dim=-1) - RADIUS


def red(points, normals, view_dirs, features):
    return RED.to(points).expand(points.shape[0], 3)


@pytest.fixture(scope="module")
def sphere_view():
    """Rays of a 24×24 camera 2.5 from a sphere of radius 0.5, its exact hits, and a render."""
    cam = Camera.from_fov(24, 24, 40.0, look_at((0.0, 0.0, 2.5), (0.0, 0.0, 0.0), "y"))
    o, d = cam.rays()
    near, far, _ = ray_sphere_near_far(o, d, (0.0, 0.0, 0.0), 1.0)
    b = (o * d).sum(-1)
    closest = (o - b[:, None] * d).norm(dim=-1)  # distance of each ray's line from the centre
    t_hit = -b - torch.sqrt((RADIUS ** 2 - closest ** 2).clamp_min(0))
    density = VolSDFDensity(beta=BETA, learn_beta=False)
    with torch.no_grad():
        out = render_rays(sphere_sdf, red, density, Rays(o, d, near, far), PLAIN.replace(chunk=256),
                          background=(1.0, 1.0, 1.0))
    return dict(o=o, d=d, near=near, far=far, closest=closest, t_hit=t_hit, out=out, density=density,
                rays=Rays(o, d, near, far))


def test_sphere_silhouette_depth_and_normals(sphere_view):
    """Opacity ≈ 1 inside the silhouette and ≈ 0 outside; depth within a few β of the exact
    intersection; normals ≈ the sphere's outward normal there; colours red on white."""
    v, out = sphere_view, sphere_view["out"]
    inside, outside = v["closest"] < 0.8 * RADIUS, v["closest"] > 1.2 * RADIUS
    assert inside.sum() > 30 and outside.sum() > 100
    assert (out.opacity[inside] > 0.999).all()
    assert (out.opacity[outside] < 1e-3).all()
    err = (out.depth[inside] - v["t_hit"][inside]).abs()
    assert err.max() < BETA, float(err.max())  # measured: ≈ 0.35 β
    hit = v["o"][inside] + v["t_hit"][inside, None] * v["d"][inside]
    cos = (out.normal[inside] * hit / RADIUS).sum(-1)
    assert cos.min() > 0.99
    assert torch.allclose(out.rgb[inside], RED.expand(int(inside.sum()), 3), atol=1e-3)
    assert torch.allclose(out.rgb[outside], torch.ones(int(outside.sum()), 3), atol=1e-3)
    assert out.rgb.shape == (576, 3) and out.depth.shape == out.opacity.shape == (576,)
    assert out.t.shape == out.weights.shape == out.grad_norm.shape == (576, 128)
    assert torch.allclose(out.grad_norm, torch.ones_like(out.grad_norm), atol=1e-5)  # an exact SDF
    for x in (out.rgb, out.depth, out.normal, out.opacity, out.weights):
        assert torch.isfinite(x).all()


def test_colour_network_runs_only_where_weights_matter(sphere_view):
    v = sphere_view
    seen = []

    def counting(points, normals, view_dirs, features):
        seen.append(points.shape[0])
        return red(points, normals, view_dirs, features)

    with torch.no_grad():
        out = render_rays(sphere_sdf, counting, v["density"], v["rays"],
                          PLAIN.replace(n_coarse=32, n_fine=32, chunk=100000))
    total = v["o"].shape[0] * 64
    assert sum(seen) == out.color_evals
    assert 0 < out.color_evals < 0.2 * total  # (≈ 11%) most samples are empty space or occluded
    # the skipped samples do not change the picture
    with torch.no_grad():
        full = render_rays(sphere_sdf, red, v["density"], v["rays"],
                           PLAIN.replace(n_coarse=32, n_fine=32, weight_threshold=0.0))
    assert torch.allclose(out.rgb, full.rgb, atol=64 * 1e-4)


def test_chunking_does_not_change_the_result(sphere_view):
    v = sphere_view
    sel = slice(250, 330)
    args = (sphere_sdf, red, v["density"], v["rays"][sel])
    with torch.no_grad():
        a = render_rays(*args, PLAIN.replace(n_coarse=16, n_fine=16, chunk=7))
        b = render_rays(*args, PLAIN.replace(n_coarse=16, n_fine=16, chunk=10000))
    for name in ("rgb", "depth", "normal", "opacity", "t", "weights"):
        assert torch.allclose(getattr(a, name), getattr(b, name), atol=1e-6), name
    assert a.color_evals == b.color_evals


def test_training_gradients_are_finite_and_reach_every_parameter():
    """A neural SDF + colour net + learnable β: one MSE step has finite gradients everywhere,
    including the normals' (double backward) path into the SDF; perturbed sampling is seeded."""
    torch.manual_seed(0)
    sdf = SDFNet(n_frequencies=2, hidden=16, n_layers=2, activation="softplus", init="geometric",
                 init_radius=0.5, n_features=4)
    col = ColorNet(n_frequencies=2, hidden=16, n_layers=2, n_features=4, use_normals=True,
                   use_view_dirs=True, view_frequencies=2)
    dens = VolSDFDensity(beta=0.05)
    o = torch.tensor([[0.0, 0.0, 2.0]]).expand(12, 3)
    d = torch.nn.functional.normalize(torch.cat([torch.randn(12, 2) * 0.2, -torch.ones(12, 1)], 1), dim=-1)
    near, far, _ = ray_sphere_near_far(o, d, (0.0, 0.0, 0.0), 1.0)
    outs = []
    for _ in range(2):
        out = render_rays(sdf.forward_with_features, col, dens, Rays(o, d, near, far),
                          PLAIN.replace(n_coarse=16, n_fine=16, chunk=5, perturb=True, weight_threshold=0.0),
                          generator=torch.Generator().manual_seed(1))
        outs.append(out)
    assert torch.equal(outs[0].t, outs[1].t)
    out = outs[0]
    loss = ((out.rgb - 0.5) ** 2).mean() + ((out.grad_norm - 1) ** 2).mean() + out.depth.mean()
    loss.backward()
    for m in (sdf, col, dens):
        for name, p in m.named_parameters():
            assert p.grad is not None and torch.isfinite(p.grad).all(), name
    assert dens.raw_beta.grad.abs() > 0


def test_bad_arguments():
    o, d = torch.zeros(2, 3), torch.tensor([[0.0, 0.0, 1.0]] * 2)
    near, far = torch.zeros(2), torch.ones(2)
    dens = VolSDFDensity(beta=0.1)
    with pytest.raises(ConfigError, match="renderer.chunk"):
        PLAIN.replace(chunk=0)
    with pytest.raises(ConfigError, match="renderer.weight_threshold"):
        PLAIN.replace(weight_threshold=1.5)
    with pytest.raises(ValueError, match="background colours"):
        render_rays(sphere_sdf, red, dens, Rays(o, d, near, far), PLAIN, background=torch.ones(3, 3))
    with pytest.raises(ValueError, match="near"):
        Rays(o, d, near[:1], far)
    with pytest.raises(TypeError, match="VolumeSettings"):
        render_rays(sphere_sdf, red, dens, Rays(o, d, near, far), {"n_coarse": 8})


def test_agrees_with_the_sphere_tracer_on_the_torus(torus_scene):
    """Volume rendering the torus's exact SDF with a small β gives the sphere tracer's silhouette
    (away from its one-pixel boundary) and its depths, seen through a dataset's rays."""
    cam = Camera.from_fov(32, 32, 60.0, look_at((3.0, 0.0, 1.5), (0.0, 0.0, 0.0), "z"))
    ds = render_synthetic_views(torus_scene, [cam])
    o, d, _ = ds.rays(0)
    near, far, _ = ray_sphere_near_far(o, d, ds.bound_center, ds.bound_radius)
    with torch.no_grad():
        out = render_rays(torus_scene.sdf, red, VolSDFDensity(beta=0.005, learn_beta=False),
                          Rays(o, d, near, far), PLAIN)
    mask = ds.masks[0].reshape(-1) > 0.5
    # pixels whose 3×3 neighbourhood is all hit or all missed: the silhouette's interior/exterior
    m = ds.masks[0][None, None]
    pool = torch.nn.functional.max_pool2d
    solid = (-pool(-m, 3, 1, 1)).reshape(-1) > 0.5
    empty = pool(m, 3, 1, 1).reshape(-1) < 0.5
    assert solid.sum() > 50 and empty.sum() > 200
    assert (out.opacity[solid] > 0.99).all() and (out.opacity[empty] < 0.01).all()
    trace = render_surface(torus_scene, cam, SurfaceRenderOptions(color=False)).depth.reshape(-1)
    assert ((out.depth - trace).abs()[solid & mask] < 0.02).all()


def test_skipping_empty_rays_and_occluded_samples_keeps_the_picture(sphere_view):
    """skip_opacity leaves empty rays to the background and stop_transmittance ends rays behind
    the surface: far fewer SDF evaluations, the same picture (to the thresholds)."""
    v = sphere_view
    args = (sphere_sdf, red, v["density"], v["rays"])
    skips = PLAIN.replace(n_coarse=32, n_fine=32, skip_opacity=1e-3, stop_transmittance=1e-3)
    with torch.no_grad():
        full = render_rays(*args, PLAIN.replace(n_coarse=32, n_fine=32))
        fast = render_rays(*args, skips)
        plain = render_rays(*args, skips.replace(normals=False))
    assert full.sdf_evals == v["o"].shape[0] * 64
    assert fast.sdf_evals < 0.35 * full.sdf_evals, (fast.sdf_evals, full.sdf_evals)
    assert (fast.rgb - full.rgb).abs().max() < 3e-3
    assert (fast.opacity - full.opacity).abs().max() < 3e-3
    hit = full.opacity > 0.99
    assert (fast.depth[hit] - full.depth[hit]).abs().max() < 1e-3
    # without normals: the same colours and depths, zero normals and gradient norms
    assert torch.allclose(plain.rgb, fast.rgb, atol=1e-6) and torch.allclose(plain.depth, fast.depth, atol=1e-6)
    assert plain.normal.abs().max() == 0 and plain.grad_norm.abs().max() == 0


def test_training_render_returns_its_sdf_points_for_regularisers():
    sdf = SDFNet(n_frequencies=0, hidden=16, n_layers=2, activation="softplus", init="geometric", init_radius=0.5)
    dens = VolSDFDensity(beta=0.05)
    o = torch.tensor([[0.0, 0.0, 2.0]]).expand(8, 3)
    d = torch.nn.functional.normalize(torch.cat([torch.randn(8, 2) * 0.1, -torch.ones(8, 1)], 1), dim=-1)
    near, far, _ = ray_sphere_near_far(o, d, (0.0, 0.0, 0.0), 1.0)
    out = render_rays(sdf, red, dens, Rays(o, d, near, far),
                      PLAIN.replace(n_coarse=8, n_fine=8, normals=False, stop_transmittance=1e-3))
    assert out.points is not None and out.points.shape == (out.sdf_evals, 3)
    assert (out.points.norm(dim=-1) <= 1.0 + 1e-5).all()  # inside the bounding sphere
    with torch.no_grad():
        ev = render_rays(sdf, red, dens, Rays(o, d, near, far), PLAIN.replace(n_coarse=8, n_fine=8, normals=False))
    assert ev.points is None  # evaluation keeps nothing


def test_bad_skip_thresholds():
    with pytest.raises(ConfigError, match="renderer.skip_opacity"):
        PLAIN.replace(skip_opacity=1.0)
    with pytest.raises(ConfigError, match="renderer.stop_transmittance"):
        PLAIN.replace(stop_transmittance=-0.1)
    with pytest.raises(ConfigError, match="renderer.n_coarse"):
        PLAIN.replace(n_coarse=0)


def test_conservative_sampling_finds_a_sheet_thinner_than_the_coarse_spacing():
    """A slab 0.04 thick between coarse samples 0.25 apart: plain coarse weights miss it (the ray
    is skipped as empty), the Lipschitz bound d − δ/2 does not, and the fine samples find it."""
    half = 0.02

    def slab(p):
        return p[..., 2].abs() - half  # the plane z = 0, thickened to ±0.02

    o = torch.tensor([[0.0, 0.0, 1.0]])
    d = torch.tensor([[0.0, 0.0, -1.0]])
    near, far = torch.tensor([0.0]), torch.tensor([2.0])  # coarse midpoints at z = ±0.125, ±0.375…
    dens = VolSDFDensity(beta=0.002, learn_beta=False)
    with torch.no_grad():
        s = PLAIN.replace(n_coarse=8, n_fine=32, skip_opacity=1e-3)
        plain = render_rays(slab, red, dens, Rays(o, d, near, far), s)
        safe = render_rays(slab, red, dens, Rays(o, d, near, far), s.replace(conservative=True))
    assert plain.opacity.item() < 1e-3  # missed
    assert safe.opacity.item() > 0.99  # found: α = 1/β = 500 over 0.04
    assert torch.allclose(safe.rgb, RED[None], atol=1e-2)


def test_skippable_limits_skipping_to_marked_rays(sphere_view):
    """Rays that must show a surface (not skippable) keep their fine pass even when empty."""
    v = sphere_view
    n = v["o"].shape[0]
    s = PLAIN.replace(n_coarse=16, n_fine=16, skip_opacity=1e-3)
    none = Rays(v["o"], v["d"], v["near"], v["far"], skippable=torch.zeros(n, dtype=torch.bool))
    with torch.no_grad():
        skip_all = render_rays(sphere_sdf, red, v["density"], v["rays"], s)
        skip_none = render_rays(sphere_sdf, red, v["density"], none, s)
    assert skip_none.sdf_evals == n * 32 > skip_all.sdf_evals
    assert (skip_none.rgb - skip_all.rgb).abs().max() < 2e-3
    assert torch.isfinite(skip_all.optical_depth).all() and skip_all.optical_depth.shape == (n,)
    inside = v["closest"] < 0.8 * RADIUS
    assert (skip_all.optical_depth[inside] > 7).all()  # −log(1 − 0.999)


def test_optical_depth_keeps_a_gradient_where_opacity_saturates():
    """Inside a thick solid 1 − opacity underflows and its gradient vanishes; Στ's does not (why
    task=fit_images' mask term is a cross-entropy in optical depth)."""
    r = torch.tensor(0.6, requires_grad=True)
    o, d = torch.tensor([[0.0, 0.0, 2.0]]), torch.tensor([[0.0, 0.0, -1.0]])
    near, far, _ = ray_sphere_near_far(o, d, (0.0, 0.0, 0.0), 1.0)
    out = render_rays(lambda p: p.norm(dim=-1) - r, red, VolSDFDensity(beta=0.01, learn_beta=False),
                      Rays(o, d, near, far), PLAIN.replace(n_coarse=32, n_fine=32, normals=False))
    (g_op,) = torch.autograd.grad(out.opacity.sum(), r, retain_graph=True)
    (g_tau,) = torch.autograd.grad(out.optical_depth.sum(), r)
    assert abs(float(g_op)) < 1e-6 and float(g_tau) > 10.0


def test_first_crossing_stops_at_the_surface_and_reports_misses(sphere_view):
    from sdfrecon.render.volume_renderer import first_crossing

    v = sphere_view
    t, hit, t_min, d_min, _ = first_crossing(sphere_sdf, v["o"], v["d"], v["near"], v["far"], iters=64, lipschitz=1.0)
    inside, outside = v["closest"] < 0.95 * RADIUS, v["closest"] > 1.05 * RADIUS
    assert hit[inside].all() and not hit[outside].any()
    assert (t[inside] - v["t_hit"][inside]).abs().max() < 5e-3  # within eps/cos of the exact hit
    assert (t[inside] <= v["t_hit"][inside] + 1e-4).all()  # never past it
    assert torch.allclose(t[outside], v["far"][outside])
    assert (d_min[outside] >= v["closest"][outside] - RADIUS - 1e-5).all()  # the closest approach seen


def test_surface_guided_sampler_matches_hierarchical_with_fewer_samples(sphere_view):
    v = sphere_view
    with torch.no_grad():
        out = render_rays(sphere_sdf, red, v["density"], v["rays"],
                          PLAIN.replace(n_coarse=8, n_fine=24, chunk=256, sampler="surface", skip_opacity=1e-3))
    ref = v["out"]  # hierarchical, 64 + 64 samples
    assert (out.rgb - ref.rgb).abs().max() < 0.02
    inside = v["closest"] < 0.9 * RADIUS
    assert (out.depth[inside] - ref.depth[inside]).abs().max() < BETA
    assert out.sdf_evals < 0.25 * ref.sdf_evals
    with pytest.raises(ConfigError, match="renderer.sampler"):
        PLAIN.replace(sampler="magic")
