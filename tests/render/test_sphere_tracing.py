"""The sphere tracer (sdfrecon/render/sphere_tracing.py) against exact intersections.

Core requirements: on the torus and on a few spheres, sphere-traced masks and depths match the
exact (quartic / closed-form) first intersections; the accelerated path (culling grid +
compaction) gives the brute-force answer on the 158-primitive scene; the tracer never steps past
a surface; eps / max_iters behave as documented and bad values are config errors.
"""
from __future__ import annotations

import numpy as np
import pytest
import torch

from sdfrecon.config.errors import ConfigError
from sdfrecon.geometry.camera import Camera, ray_sphere_interval
from sdfrecon.geometry.poses import look_at
from sdfrecon.render.sphere_tracing import sphere_trace
from sdfrecon.render.surface import SurfaceRenderOptions, trace_camera
from sdfrecon.scenes.build import build_scene
from sdfrecon.scenes.exact import exact_first_hit, ray_sphere, ray_torus

SPHERES = {"objects": [
    {"type": "sphere", "center": [0.0, 0.0, 0.0], "radius": 0.6},
    {"type": "sphere", "center": [0.9, 0.3, 0.2], "radius": 0.35},
    {"type": "sphere", "center": [-0.7, -0.6, 0.1], "radius": 0.3},
    {"type": "sphere", "center": [0.1, 0.8, -0.5], "radius": 0.25},
]}


def _trace(scene, cam, **opts):
    """Trace a camera through a scene; return (result, origins, directions) as tensors."""
    res, d = trace_camera(scene, cam, SurfaceRenderOptions(color=False, **opts))
    o, _ = cam.rays(device=scene.device)
    return res, o, d


def _exact(scene, cam):
    """Exact first-hit distances (float64 NumPy) of the camera's rays."""
    o, d = cam.rays(dtype=torch.float64)
    return exact_first_hit(scene, o.numpy(), d.numpy())[0]


def _views(orbit_cameras, radius, fov=60.0):
    """Two orbit views and one steep view from above (64×64), so the torus hole is seen too."""
    cams = orbit_cameras(2, radius, size=64, fov=fov, elevation=30.0, start_azimuth=10.0)
    top = Camera.from_fov(64, 64, fov, look_at((0.4, -0.3, radius), (0.0, 0.0, 0.0), "y"))
    return cams + [top]


def _closest_pass(scene, o, d, t_stop, n=8000):
    """The smallest |SDF| along each ray from where it enters the scene's bounds up to ``t_stop``
    (dense samples; inf if that stretch is empty). Small for a ray that passes close by a
    surface, where sphere tracing slows to a crawl, without (yet) hitting it."""
    near, far, _ = ray_sphere_interval(o, d, scene.bound_center.float(), scene.bound_radius)
    stop = torch.minimum(far, torch.as_tensor(t_stop, dtype=far.dtype))
    s = torch.linspace(0.0, 1.0, n)
    out = [scene.sdf(oi + (a + (b - a) * s)[:, None] * di, cull=False).abs().min() if b > a
           else torch.tensor(float("inf")) for oi, di, a, b in zip(o, d, near, stop)]
    return torch.stack(out) if out else torch.zeros(0)


def _grazing(scene, o, d, exact):
    """Whether each ray is grazing: it meets its surface at a glancing angle (|cos| < 0.2), or
    passes within 1e-3 of some surface before its exact hit (anywhere, for a miss)."""
    hit = np.isfinite(exact)
    stop = np.where(hit, exact - 1e-2, np.inf).astype(np.float32)
    close = _closest_pass(scene, o, d, stop) < 1e-3
    t = torch.from_numpy(np.where(hit, exact, 0.0)).float()
    cos = (scene.normals(o + t[:, None] * d) * d).sum(-1).abs()
    return close | (torch.from_numpy(hit) & (cos < 0.2))


def _check_against_exact(scene, cam, mean_tol=1e-4, max_tol=1e-3):
    """Masks agree on ≥ 99.5 % of pixels and disagreements are grazing rays (sphere tracing may
    run out of iterations creeping past a silhouette); depth errors on common hits are small."""
    res, o, d = _trace(scene, cam)
    exact = _exact(scene, cam)
    exact_hit = np.isfinite(exact)
    mask = res.hit.numpy()
    assert exact_hit.mean() > 0.05, "the view should see the object"
    assert (mask == exact_hit).mean() >= 0.995
    bad = np.nonzero(mask != exact_hit)[0]
    if bad.size:
        assert bool(_grazing(scene, o[bad], d[bad], exact[bad]).all())
    both = mask & exact_hit
    err = np.abs(res.depth.double().numpy()[both] - exact[both])
    assert err.mean() <= mean_tol
    assert err.max() <= max_tol


@pytest.mark.parametrize("which", ["torus", "spheres"])
def test_masks_and_depths_match_exact_intersections(which, torus_scene, orbit_cameras):
    """≥ 99.5 % of pixels agree on hit/miss (disagreements only on grazing rays); on common hits
    the mean depth error is ≤ 1e-4 and the largest is small (64×64, three views)."""
    scene = torus_scene if which == "torus" else build_scene(SPHERES)
    for cam in _views(orbit_cameras, 3.0):
        _check_against_exact(scene, cam)


def test_many_primitives_match_exact_intersections(scene_yaml, orbit_cameras):
    """The complex scene without its two links (12 tori + 144 spheres, traced with the culling
    grid) against exact intersections, 64×64 from two views."""
    cfg = scene_yaml("complex")
    cfg["objects"] = [o for o in cfg["objects"] if o.get("type") != "link"]
    scene = build_scene(cfg)
    assert scene.counts() == {"torus": 12, "sphere": 144}
    for cam in orbit_cameras(2, 7.0, size=64, fov=50.0, elevation=25.0, start_azimuth=7.0):
        _check_against_exact(scene, cam)


def test_never_steps_past_the_surface(torus_scene, orbit_cameras):
    """Each step is at most the distance to the nearest surface: every hit lies at or before the
    exact first intersection (float32 slack 1e-4), whatever eps and max_iters."""
    for cam in _views(orbit_cameras, 3.0):
        exact = _exact(torus_scene, cam)
        for eps, iters in [(1e-5, 128), (1e-3, 16), (1e-2, 8)]:
            res, _, _ = _trace(torus_scene, cam, eps=eps, max_iters=iters)
            hit = res.hit.numpy()
            assert hit.any()
            if eps <= 1e-5:  # a loose eps also accepts rays that pass within eps of the surface
                assert np.all(np.isfinite(exact[hit]))
            assert np.all(res.depth.double().numpy()[hit] <= exact[hit] + 1e-4)


def test_missing_rays_are_not_hits(torus_scene):
    """Rays that point away from the scene, or pass beside it, miss: hit False, depth = far."""
    o = torch.tensor([[3.0, 0.0, 0.0], [3.0, 0.0, 0.0], [0.0, 0.0, 3.0], [3.0, 0.0, 1.0]])
    d = torch.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])
    near, far, inside = ray_sphere_interval(o, d, torus_scene.bound_center.float(),
                                            torus_scene.bound_radius)
    res = sphere_trace(torus_scene.sdf, o, d, near, far, active=inside)
    assert res.hit.tolist() == [False, False, False, False]
    assert torch.equal(res.depth, far)
    assert res.iterations[:2].tolist() == [0, 0]  # never entered the bounds: never evaluated
    assert res.hit_rate == 0.0


def test_grazing_ray_just_outside_the_torus_misses(torus_scene):
    """A ray 1e-3 outside the tube's outer equator marches past it and leaves the bounds; one
    1e-3 inside hits at the exact distance."""
    o = torch.tensor([[1.25 + 1e-3, -3.0, 0.0], [1.25 - 1e-3, -3.0, 0.0]])
    d = torch.tensor([[0.0, 1.0, 0.0], [0.0, 1.0, 0.0]])
    near, far, inside = ray_sphere_interval(o, d, torus_scene.bound_center.float(),
                                            torus_scene.bound_radius)
    res = sphere_trace(torus_scene.sdf, o, d, near, far, eps=1e-5, max_iters=5000, active=inside)
    assert res.hit.tolist() == [False, True]
    assert int(res.iterations[0]) < 5000, "the miss must come from leaving the bounds"
    exact = ray_torus(o.double().numpy(), d.double().numpy(), np.zeros(3), np.eye(3), 1.0, 0.25)
    assert np.isinf(exact[0])
    assert float(res.depth[1]) == pytest.approx(exact[1], abs=1e-4)


def test_ray_starting_inside_returns_the_exit_distance():
    """From inside a shape the step |d| marches forward to where the ray leaves it."""
    gen = torch.Generator().manual_seed(3)
    d = torch.nn.functional.normalize(torch.randn(64, 3, generator=gen, dtype=torch.float64), dim=-1)
    o = torch.tensor([0.3, 0.2, -0.1], dtype=torch.float64).expand_as(d).contiguous()
    unit_sphere = lambda p: p.norm(dim=-1) - 1.0  # noqa: E731
    res = sphere_trace(unit_sphere, o, d, torch.zeros(64, dtype=torch.float64),
                       torch.full((64,), 5.0, dtype=torch.float64), eps=1e-7, max_iters=256)
    exact = ray_sphere(o.numpy(), d.numpy(), np.zeros(3), 1.0)
    assert res.hit.all()
    assert np.abs(res.depth.numpy() - exact).max() < 1e-6
    assert np.all(res.depth.numpy() <= exact + 1e-9)  # approached from inside, never passed


def test_hits_converge_to_within_eps(torus_scene, orbit_cameras):
    """On every hit the final |SDF| is below eps; TraceResult.points are o + depth·d."""
    cam = orbit_cameras(1, 3.0, size=48)[0]
    for eps in (1e-5, 1e-3):
        res, o, d = _trace(torus_scene, cam, eps=eps)
        assert res.hit.any()
        assert torch.all(res.distance[res.hit].abs() < eps)
        assert torch.allclose(res.points, o + res.depth[:, None] * d)
        assert torch.all(torus_scene.sdf(res.points[res.hit]).abs() < eps * 1.01 + 1e-6)


def test_larger_eps_needs_fewer_iterations(torus_scene, orbit_cameras):
    """The marching sequence does not depend on eps, so a looser eps stops each ray no later."""
    cam = orbit_cameras(1, 3.0, size=48)[0]
    tight, _, _ = _trace(torus_scene, cam, eps=1e-6)
    loose, _, _ = _trace(torus_scene, cam, eps=1e-2)
    assert torch.all(loose.iterations <= tight.iterations)
    assert int(loose.iterations.sum()) < int(tight.iterations.sum())
    assert torch.all(loose.hit >= tight.hit)  # everything hit tightly is hit loosely


def test_max_iters_one_hits_only_where_the_first_step_converges():
    """With one iteration, a ray is a hit iff the SDF at its start point is already below eps."""
    sdf = lambda p: p.norm(dim=-1) - 1.0  # noqa: E731
    y = torch.linspace(-0.9, 0.9, 10)
    o = torch.stack([torch.full_like(y, -3.0), y, torch.zeros_like(y)], -1)
    d = torch.tensor([[1.0, 0.0, 0.0]]).expand_as(o).contiguous()
    surface_t = torch.from_numpy(ray_sphere(o.double().numpy(), d.double().numpy(),
                                            np.zeros(3), 1.0)).float()
    on_surface = torch.arange(10) % 2 == 0
    near = torch.where(on_surface, surface_t, torch.zeros(10))
    res = sphere_trace(sdf, o, d, near, torch.full((10,), 6.0), eps=1e-5, max_iters=1)
    assert torch.equal(res.hit, sdf(o + near[:, None] * d).abs() < 1e-5)
    assert torch.equal(res.hit, on_surface)
    assert torch.all(res.iterations == 1)
    two = sphere_trace(sdf, o, d, near, torch.full((10,), 6.0), eps=1e-5, max_iters=2)
    assert torch.all(two.hit >= res.hit)


def test_max_iters_one_on_a_camera_hits_nothing(torus_scene, orbit_cameras):
    """Rays start on the bounding sphere, not on the torus: one step converges nowhere."""
    res, o, d = _trace(torus_scene, orbit_cameras(1, 3.0, size=32)[0], max_iters=1)
    assert int(res.iterations.max()) == 1 and not res.hit.any()


@pytest.mark.parametrize("value", [0, -3, 2.5, True])
def test_bad_max_iters_is_refused(value):
    """max_iters must be a positive integer: the function names its argument (the config key,
    renderer.max_iters, is its settings class's to name)."""
    o, d = torch.zeros(1, 3), torch.tensor([[1.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="max_iters must be a positive integer") as exc:
        sphere_trace(lambda p: p.norm(dim=-1) - 1, o, d, torch.zeros(1), torch.ones(1),
                     max_iters=value)
    assert not isinstance(exc.value, ConfigError)


@pytest.mark.parametrize("value", [0.0, -1e-5, float("nan")])
def test_bad_eps_is_refused(value):
    """eps must be positive (the function names its argument)."""
    o, d = torch.zeros(1, 3), torch.tensor([[1.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="eps must be positive"):
        sphere_trace(lambda p: p.norm(dim=-1) - 1, o, d, torch.zeros(1), torch.ones(1), eps=value)


def test_inactive_and_empty_intervals_are_misses():
    """Rays masked out by `active`, or with near > far, are misses that cost no evaluation."""
    sdf = lambda p: p.norm(dim=-1) - 1.0  # noqa: E731
    o = torch.tensor([[-3.0, 0.0, 0.0]] * 3)
    d = torch.tensor([[1.0, 0.0, 0.0]] * 3)
    near, far = torch.tensor([0.0, 0.0, 5.0]), torch.tensor([6.0, 6.0, 4.0])
    for compact in (True, False):
        res = sphere_trace(sdf, o, d, near, far, active=torch.tensor([True, False, True]),
                           compact=compact)
        assert res.hit.tolist() == [True, False, False]
        assert res.iterations[1:].tolist() == [0, 0]
        assert float(res.depth[0]) == pytest.approx(2.0, abs=1e-5)


@pytest.mark.parametrize("which", ["torus", "complex"])
def test_compaction_does_not_change_results(which, torus_scene, complex_scene, orbit_cameras):
    """compact=True (only live rays evaluated) equals compact=False: masks, depth, iterations."""
    scene = torus_scene if which == "torus" else complex_scene
    radius, fov = (3.0, 60.0) if which == "torus" else (7.0, 50.0)
    cam = orbit_cameras(1, radius, size=48, fov=fov, start_azimuth=20.0)[0]
    a, _, _ = _trace(scene, cam, compaction=True)
    b, _, _ = _trace(scene, cam, compaction=False)
    assert a.hit.any()
    assert torch.equal(a.hit, b.hit)
    assert float((a.depth - b.depth).abs().max()) <= 1e-6
    assert torch.equal(a.iterations, b.iterations)


def test_accelerated_equals_brute_force_on_complex_scene(complex_scene, orbit_cameras):
    """Culling + compaction vs no culling, no compaction on the 158-primitive scene, 64×64 from
    2 views: identical masks and depth within 1e-5 where both hit."""
    for cam in orbit_cameras(2, 7.0, size=64, fov=50.0, elevation=25.0, start_azimuth=15.0):
        fast, _, _ = _trace(complex_scene, cam, culling=True, compaction=True)
        slow, _, _ = _trace(complex_scene, cam, culling=False, compaction=False)
        assert complex_scene.grid is not None
        assert fast.hit.float().mean() > 0.02
        assert torch.equal(fast.hit, slow.hit)
        both = fast.hit & slow.hit
        assert float((fast.depth[both] - slow.depth[both]).abs().max()) <= 1e-5


def test_complex_scene_never_steps_past_its_spheres_and_tori(complex_scene, orbit_cameras):
    """Where the exact nearest sphere/torus is closer than the traced hit, the tracer must not
    have passed it: hits lie at or before the first sphere/torus intersection (links excluded)."""
    from sdfrecon.scenes.exact import primitive_hit

    cam = orbit_cameras(1, 7.0, size=48, fov=50.0, elevation=25.0)[0]
    res, o, d = _trace(complex_scene, cam)
    od, dd = cam.rays(dtype=torch.float64)
    first = np.full(len(od), np.inf)
    for i, p in enumerate(complex_scene.primitives):
        if p.type in ("sphere", "torus"):
            first = np.minimum(first, primitive_hit(complex_scene, i, od.numpy(), dd.numpy()))
    hit = res.hit.numpy()
    assert hit.any()
    assert np.all(res.depth.double().numpy()[hit] <= first[hit] + 1e-4)


@pytest.mark.parametrize("compact", [True, False])
def test_no_rays(compact):
    """Tracing zero rays returns empty results (and a hit rate of 0)."""
    z3, z = torch.zeros(0, 3), torch.zeros(0)
    res = sphere_trace(lambda p: p.norm(dim=-1) - 1, z3, z3, z, z, compact=compact)
    assert res.depth.shape == res.hit.shape == (0,) and res.points.shape == (0, 3)
    assert res.hit_rate == 0.0
