"""Property tests (hypothesis) of the sphere tracer (sdfrecon/render/sphere_tracing.py) on random
scenes of 1–4 spheres (radii 0.01–1), against ray–sphere intersections solved in float64 in this file.

Rays start outside every sphere (on a sphere of radius 6 around the scene) and are traced as
``trace_camera`` does: over the scene's bounding-sphere interval, culling grid optional. Checked,
for any eps ∈ [1e-5, 1e-2], max_iters and compaction: a hit never lies beyond the exact first
intersection (float32 slack 1e-4), every reported hit point is within eps (+ slack) of a surface
(so rays that miss everything are hits only if they graze a sphere within eps), misses report
``far``, all values are finite; and clear (non-grazing) hits are found to within eps/cos.
"""
from __future__ import annotations

import numpy as np
import torch
from hypothesis import example, given
from hypothesis import strategies as st

from sdfrecon.geometry.camera import ray_sphere_interval
from sdfrecon.render.sphere_tracing import sphere_trace
from sdfrecon.scenes.build import build_scene
from sdfrecon.scenes.scene import Scene

SLACK = 1e-4  # float32 error of a depth (|t| ≤ 12) and of the scene's SDF, with margin
ORIGIN_RADIUS = 6.0  # ray origins lie on this sphere; every scene sphere is inside radius 3.7

Spheres = list[tuple[tuple[float, float, float], float]]

_unit = st.tuples(*[st.floats(-1.0, 1.0)] * 3).filter(lambda v: sum(x * x for x in v) > 1e-2)
SPHERES = st.lists(st.tuples(st.tuples(*[st.floats(-1.5, 1.5)] * 3), st.floats(0.01, 1.0)),
                   min_size=1, max_size=4)
# a ray: origin direction, and either a random direction or a target point it is aimed at
RAY = st.tuples(_unit, st.one_of(st.tuples(st.just("dir"), _unit),
                                 st.tuples(st.just("aim"), st.tuples(*[st.floats(-1.5, 1.5)] * 3))))
RAYS = st.lists(RAY, min_size=1, max_size=12)


def _rays(rays: list) -> tuple[torch.Tensor, torch.Tensor]:
    """Float32 origins (N, 3) on the origin sphere and unit directions (N, 3)."""
    o, d = [], []
    for start, (kind, v) in rays:
        oi = ORIGIN_RADIUS * torch.nn.functional.normalize(torch.tensor(start), dim=0)
        di = torch.tensor(v) - oi if kind == "aim" else torch.tensor(v)
        o.append(oi)
        d.append(torch.nn.functional.normalize(di, dim=0))
    return torch.stack(o).float(), torch.stack(d).float()


def _scene(spheres: Spheres) -> Scene:
    return build_scene({"objects": [{"type": "sphere", "center": list(c), "radius": r} for c, r in spheres]})


def exact_first_hit(spheres: Spheres, o: np.ndarray, d: np.ndarray) -> np.ndarray:
    """First intersection t (N,) of rays o + t·d (float64, d not assumed unit) with the union
    of spheres whose surface the ray starts outside of; inf where it misses them all."""
    best = np.full(o.shape[0], np.inf)
    a = np.einsum("ij,ij->i", d, d)
    for c, r in spheres:
        oc = o - np.asarray(c)
        b = np.einsum("ij,ij->i", oc, d)
        cc = np.einsum("ij,ij->i", oc, oc) - r * r
        assert (cc > 0).all(), "ray origins must lie outside every sphere"
        disc = b * b - a * cc
        t0 = (-b - np.sqrt(np.maximum(disc, 0.0))) / a  # the entry (both roots ≥ 0 or both < 0)
        best = np.where((disc >= 0) & (t0 >= 0), np.minimum(best, t0), best)
    return best


def exact_first_crossing(spheres: Spheres, o: np.ndarray, d: np.ndarray) -> np.ndarray:
    """First t ≥ 0 (N,) where the ray o + t·d (float64) meets the boundary of the union of
    spheres, from any origin (inside a sphere too): the first sphere entry or exit that is not
    strictly inside another sphere; inf where there is none."""
    a = np.einsum("ij,ij->i", d, d)
    cands = []
    for c, r in spheres:
        oc = o - np.asarray(c)
        b = np.einsum("ij,ij->i", oc, d)
        disc = b * b - a * (np.einsum("ij,ij->i", oc, oc) - r * r)
        sq = np.sqrt(np.maximum(disc, 0.0))
        for t in ((-b - sq) / a, (-b + sq) / a):
            cands.append(np.where((disc >= 0) & (t >= 0), t, np.inf))
    cand = np.sort(np.stack(cands, 1), axis=1)  # (N, 2·spheres)
    best = np.full(o.shape[0], np.inf)
    for k in range(cand.shape[1] - 1, -1, -1):  # last to first, so the first boundary one wins
        t = cand[:, k]
        p = o + np.where(np.isfinite(t), t, 0.0)[:, None] * d
        on_boundary = np.isfinite(t) & (exact_sdf(spheres, p) >= -1e-9)
        best = np.where(on_boundary, t, best)
    return best


def exact_sdf(spheres: Spheres, p: np.ndarray) -> np.ndarray:
    """Signed distance (N,) of the union of spheres at points p (N, 3), float64."""
    return np.min([np.linalg.norm(p - np.asarray(c), axis=-1) - r for c, r in spheres], axis=0)


def closest_pass(spheres: Spheres, o: np.ndarray, d: np.ndarray, lo: np.ndarray,
                 hi: np.ndarray) -> np.ndarray:
    """The smallest union SDF (N,) along the segments o + t·d, t ∈ [lo, hi] (inf if empty)."""
    out = np.full(o.shape[0], np.inf)
    a = np.einsum("ij,ij->i", d, d)
    for c, r in spheres:
        t = np.clip(np.einsum("ij,ij->i", np.asarray(c) - o, d) / a, lo, hi)
        dist = np.linalg.norm(o + t[:, None] * d - np.asarray(c), axis=-1) - r
        out = np.where(hi >= lo, np.minimum(out, dist), out)
    return out


def _trace(scene: Scene, o: torch.Tensor, d: torch.Tensor, eps: float, max_iters: int,
           compact: bool, cull: bool):
    """Trace as ``trace_camera`` does; return (result, near, far, active)."""
    near, far, active = ray_sphere_interval(o, d, scene.bound_center.float(), scene.bound_radius)
    if cull:
        scene.build_grid(8)
    res = sphere_trace(lambda p: scene.sdf(p, cull=cull), o, d, near, far, eps=eps,
                       max_iters=max_iters, compact=compact, active=active)
    return res, near, far, active


@given(SPHERES, RAYS, st.sampled_from([1e-5, 1e-4, 1e-3, 1e-2]), st.sampled_from([4, 16, 64, 128]),
       st.booleans(), st.booleans())
def test_never_steps_past_a_surface(spheres: Spheres, rays: list, eps: float, max_iters: int,
                                    compact: bool, cull: bool) -> None:
    """Hits lie at or before the exact first intersection (+1e-4) and within eps (+1e-4) of a
    surface; misses report depth = far; depths, points and traced distances are finite."""
    scene = _scene(spheres)
    o, d = _rays(rays)
    res, near, far, active = _trace(scene, o, d, eps, max_iters, compact, cull)
    o64, d64 = o.double().numpy(), d.double().numpy()
    exact = exact_first_hit(spheres, o64, d64)
    hit = res.hit.numpy()
    depth = res.depth.double().numpy()
    assert np.isfinite(depth).all() and torch.isfinite(res.points).all()
    assert torch.isfinite(res.distance[active]).all()
    assert (res.iterations <= max_iters).all()
    assert not hit[~active.numpy()].any()
    assert (depth[hit] <= exact[hit] + SLACK).all()
    assert (depth[hit] >= near.double().numpy()[hit]).all()
    on_surface = np.abs(exact_sdf(spheres, o64[hit] + depth[hit, None] * d64[hit]))
    assert (on_surface <= eps + SLACK).all()
    assert (res.distance[res.hit].abs() < eps).all()
    assert torch.equal(res.depth[~res.hit], far[~res.hit])


@given(SPHERES, RAYS, st.sampled_from([1e-5, 1e-4, 1e-3]), st.booleans())
# regression: a small sphere (its own bounding sphere) hit head-on from 6 away; `near` used to
# round 1.4e-5 inside it (cancellation in ray_sphere_interval) and the tracer marched through
@example([((0.0, 0.0, 0.0), 0.05)], [((0.0, 0.0, -1.0), ("dir", (0.0, 0.0, 1.0)))], 1e-5, True)
def test_clear_hits_are_found(spheres: Spheres, rays: list, eps: float, compact: bool) -> None:
    """A ray meeting a sphere at incidence |cos| ≥ 0.5 and passing no surface closer than 1e-2
    before it is a hit (128 iterations), at depth within eps/|cos| + 1e-4 of the exact one; a
    ray passing every sphere farther than eps + 1e-4 is a miss."""
    scene = _scene(spheres)
    o, d = _rays(rays)
    res, near, far, _ = _trace(scene, o, d, eps, 128, compact, False)
    o64, d64 = o.double().numpy(), d.double().numpy()
    exact = exact_first_hit(spheres, o64, d64)
    hit = res.hit.numpy()
    depth = res.depth.double().numpy()
    finite = np.isfinite(exact)
    t_hit = np.where(finite, exact, 0.0)
    p = o64 + t_hit[:, None] * d64
    # the hit sphere's outward normal at p: the nearest sphere there
    normals = np.stack([p - np.asarray(c) for c, _ in spheres], 1)
    nearest = np.argmin([np.abs(np.linalg.norm(p - np.asarray(c), axis=-1) - r) for c, r in spheres], axis=0)
    n = normals[np.arange(len(p)), nearest]
    cos = np.abs(np.einsum("ij,ij->i", n, d64)) / np.maximum(np.linalg.norm(n, axis=-1), 1e-12)
    far64 = far.double().numpy()
    before = closest_pass(spheres, o64, d64, near.double().numpy(), np.where(finite, exact - 0.05, far64))
    clear = finite & (cos >= 0.5) & (before >= 1e-2)
    assert hit[clear].all()
    assert (np.abs(depth[clear] - exact[clear]) <= eps / cos[clear] + SLACK).all()
    whole = closest_pass(spheres, o64, d64, near.double().numpy(), far64)
    assert not hit[~finite & (whole > eps + SLACK)].any()


@given(SPHERES, st.lists(st.tuples(st.tuples(*[st.floats(-3.0, 3.0)] * 3), _unit), min_size=1, max_size=12),
       st.sampled_from([1e-5, 1e-4, 1e-3]), st.booleans())
def test_never_steps_past_the_union_boundary_from_any_origin(
        spheres: Spheres, rays: list, eps: float, compact: bool) -> None:
    """Rays from anywhere, inside spheres too (the tracer then marches forwards by |d|): a hit
    lies at or before the first crossing of the union's boundary (+1e-4) and within eps (+1e-4)
    of it (min of the spheres' SDFs is a lower bound of the distance to the union's boundary
    inside it as well, so no step jumps over the boundary)."""
    scene = _scene(spheres)
    o = torch.tensor([p for p, _ in rays], dtype=torch.float32)
    d = torch.nn.functional.normalize(torch.tensor([v for _, v in rays], dtype=torch.float32), dim=-1)
    res, _, far, active = _trace(scene, o, d, eps, 128, compact, False)
    o64, d64 = o.double().numpy(), d.double().numpy()
    first = exact_first_crossing(spheres, o64, d64)
    hit = res.hit.numpy()
    depth = res.depth.double().numpy()
    assert np.isfinite(depth).all() and torch.isfinite(res.distance[active]).all()
    assert (depth[hit] <= first[hit] + SLACK).all()
    assert (np.abs(exact_sdf(spheres, o64[hit] + depth[hit, None] * d64[hit])) <= eps + SLACK).all()
    assert torch.equal(res.depth[~res.hit], far[~res.hit])
