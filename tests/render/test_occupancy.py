"""Occupancy grid (sdfrecon/render/occupancy.py): which cells it keeps, and that rendering through
it changes no pixel beyond its stated bound while evaluating far fewer SDF samples."""
from __future__ import annotations

import math

import pytest
import torch

from sdfrecon.evaluation.metrics import psnr
from sdfrecon.geometry.camera import Camera
from sdfrecon.geometry.poses import look_at
from sdfrecon.models.density import NeuSDensity, NeuSNaiveDensity, VolSDFDensity
from sdfrecon.render.occupancy import OccupancyGrid, density_band
from sdfrecon.render.settings import Rays, VolumeSettings
from sdfrecon.render.volume import ray_sphere_near_far
from sdfrecon.render.volume_renderer import render_rays

RADIUS = 0.5


def sphere_sdf(p: torch.Tensor) -> torch.Tensor:
    return p.norm(dim=-1) - RADIUS


def test_keeps_the_surface_band_and_the_inside_and_drops_empty_space():
    g = OccupancyGrid((0.0, 0.0, 0.0), 1.0, resolution=32, lipschitz=1.0, dilate=0)
    assert g.fraction() == 1.0  # everything until the first update
    band = 0.05
    frac = g.update(sphere_sdf, band)
    limit = g.cell * math.sqrt(3) / 2 + band
    c = g.cell_centers()
    kept = g.occupied.reshape(-1)
    assert torch.equal(kept, sphere_sdf(c) <= limit)
    assert 0.05 < frac < 0.15  # ≈ the volume of a sphere of radius 0.5 + limit in the cube of side 2
    # any point within `band` of the surface lies in a kept cell, any point 2 cells beyond is dropped
    dirs = torch.nn.functional.normalize(torch.randn(2000, 3), dim=-1)
    assert g.query(dirs * (RADIUS + band * torch.rand(2000, 1))).all()
    assert g.query(dirs * RADIUS * torch.rand(2000, 1)).all()  # inside
    assert not g.query(dirs * (RADIUS + limit + 2 * g.cell)).any()
    assert not g.query(torch.tensor([[1.5, 0.0, 0.0], [0.0, -2.0, 0.0]])).any()  # outside the cube


def test_dilation_grows_and_nan_keeps():
    g = OccupancyGrid((0.0, 0.0, 0.0), 1.0, resolution=16, lipschitz=1.0, dilate=0)
    f0 = g.update(sphere_sdf, 0.0)
    g1 = OccupancyGrid((0.0, 0.0, 0.0), 1.0, resolution=16, lipschitz=1.0, dilate=1)
    assert g1.update(sphere_sdf, 0.0) > f0
    g2 = OccupancyGrid((0.0, 0.0, 0.0), 1.0, resolution=16, dilate=0)
    assert g2.update(lambda p: torch.full((p.shape[0],), float("nan")), 0.0) == 1.0


def test_band_follows_the_density():
    assert density_band(VolSDFDensity(beta=0.02, learn_beta=False), 10.0) == pytest.approx(0.2)
    assert density_band(NeuSNaiveDensity(s=50.0, learn_s=False), 10.0) == pytest.approx(0.2, rel=1e-5)
    assert density_band(NeuSDensity(s=100.0, learn_s=False), 5.0) == pytest.approx(0.05, rel=1e-5)


@pytest.mark.parametrize("kw,field", [({"resolution": 2}, "resolution"), ({"lipschitz": 0.5}, "lipschitz"),
                                      ({"dilate": -1}, "dilate")])
def test_bad_options(kw, field):
    """The grid names its argument; renderer.occupancy.* is OccupancySettings' to check."""
    with pytest.raises(ValueError, match=f"{field} must"):
        OccupancyGrid((0.0, 0.0, 0.0), 1.0, **kw)


def shaded(points, normals, view_dirs, features):
    """A colour that varies over the surface, so a wrongly skipped sample would show."""
    return 0.5 + 0.5 * torch.sin(4 * points)


@pytest.mark.parametrize("density", [VolSDFDensity(beta=0.02, learn_beta=False),
                                     NeuSDensity(s=200.0, learn_s=False)], ids=["volsdf", "neus"])
def test_rendering_through_the_grid_changes_no_pixel_and_saves_evaluations(density):
    cam = Camera.from_fov(32, 32, 40.0, look_at((0.0, 0.3, 2.5), (0.0, 0.0, 0.0), "y"))
    o, d = cam.rays()
    near, far, _ = ray_sphere_near_far(o, d, (0.0, 0.0, 0.0), 1.0)
    grid = OccupancyGrid((0.0, 0.0, 0.0), 1.0, resolution=48)
    grid.update(sphere_sdf, density_band(density, 10.0))
    s = VolumeSettings().replace(n_coarse=64, n_fine=32, chunk=4096, perturb=False, conservative=False,
                                 normals=False, skip_opacity=0.0, stop_transmittance=1e-3)
    with torch.no_grad():
        full = render_rays(sphere_sdf, shaded, density, Rays(o, d, near, far), s)
        fast = render_rays(sphere_sdf, shaded, density, Rays(o, d, near, far), s, occupancy=grid)
    assert (fast.rgb - full.rgb).abs().max() < 2e-3
    assert (fast.opacity - full.opacity).abs().max() < 2e-3
    assert psnr(fast.rgb, full.rgb) > 50.0
    assert fast.sdf_evals < 0.6 * full.sdf_evals  # measured ≈ 0.3-0.4: most of the ray is empty


def test_a_starved_ray_keeps_its_gradient_unless_the_guard_is_off():
    """The field shrank to a small sphere and the grid kept only its cells; training rays whose
    target shows a surface where the field has none (here: rays passing 0.5 or more from it) must
    still be evaluated (never_starve), or their opacity has no gradient and the missing part can
    never grow back."""
    cam = Camera.from_fov(16, 16, 60.0, look_at((0.0, 0.0, 2.5), (0.0, 0.0, 0.0), "y"))
    o, d = cam.rays()
    b = (o * d).sum(-1)
    off = (o - b[:, None] * d).norm(dim=-1) > 0.5  # far from the kept cells
    o, d = o[off], d[off]
    near, far, _ = ray_sphere_near_far(o, d, (0.0, 0.0, 0.0), 1.0)
    density = VolSDFDensity(beta=0.02, learn_beta=False)
    grads = {}
    for guard in (True, False):
        grid = OccupancyGrid((0.0, 0.0, 0.0), 1.0, resolution=32, dilate=0, never_starve=guard)
        grid.update(lambda p: p.norm(dim=-1) - 0.05, density_band(density, 10.0))
        r = torch.tensor(0.05, requires_grad=True)
        s = VolumeSettings().replace(n_coarse=32, n_fine=8, chunk=4096, perturb=False, conservative=False,
                                     normals=False, skip_opacity=1e-3, stop_transmittance=0.0)
        out = render_rays(lambda p: p.norm(dim=-1) - r, shaded, density,
                          Rays(o, d, near, far, skippable=torch.zeros(o.shape[0], dtype=torch.bool)), s,
                          occupancy=grid)
        # every ray "should hit": the mask term's miss part, −log(opacity)
        loss = (-torch.log(out.opacity + 1e-4)).mean()
        grads[guard] = torch.autograd.grad(loss, r, allow_unused=True)[0] if loss.requires_grad else None
    assert off.sum() > 50
    assert grads[True] is not None and grads[True] < 0  # a larger sphere would cover them: grow it
    assert grads[False] is None or grads[False] == 0  # left to the grid: no gradient at all


def test_the_grid_owns_its_update_schedule_and_keeps_it_in_its_state():
    """``update_every_n_steps`` rebuilds at the first call, then every ``update_every`` steps (or
    when forced), and the step of the last rebuild travels with the state (an exact resume)."""
    calls = []

    def sdf(x):
        calls.append(len(x))
        return x.norm(dim=-1) - 0.5

    g = OccupancyGrid((0.0, 0.0, 0.0), 1.0, resolution=8, update_every=4)
    done = [g.update_every_n_steps(step, sdf, band=0.05) for step in range(10)]
    assert done == [True, False, False, False, True, False, False, False, True, False] and g.last_step == 8
    assert g.update_every_n_steps(9, sdf, 0.05, force=True) and g.updates == 4
    h = OccupancyGrid((0.0, 0.0, 0.0), 1.0, resolution=8, update_every=4)
    h.load_state_dict(g.state_dict())
    assert h.last_step == 9 and not h.update_every_n_steps(12, sdf, 0.05) and h.update_every_n_steps(13, sdf, 0.05)
    with pytest.raises(ValueError, match="update_every must"):
        OccupancyGrid((0.0, 0.0, 0.0), 1.0, update_every=0)
