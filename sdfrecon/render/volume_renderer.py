"""Volume rendering of an SDF field: hierarchical samples, VolSDF-style density, compositing.

``render_rays`` takes the fields as callables (nerfacc style), so the same code renders an
analytic scene, a neural SDF or anything else:

* ``sdf_fn(points (M, 3)) -> distances (M,)`` or ``(distances (M,), features (M, F))``;
* ``color_fn(points (M, 3), normals (M, 3), view_dirs (M, 3), features (M, F) | None) -> rgb (M, 3)``;
* ``density(distances) -> sigma`` (e.g. :class:`sdfrecon.models.density.VolSDFDensity`), or a
  module with ``interval_optical_depth(d, t, deltas) -> tau`` (NeuS, whose opacity belongs to
  intervals between samples, not to points).

Its settings are one :class:`~sdfrecon.render.settings.VolumeSettings` (sampling, compositing,
chunk; defaults those of ``conf/renderer/volume.yaml``) and its rays one
:class:`~sdfrecon.render.settings.Rays`, so a call reads
``render_rays(sdf_fn, color_fn, density, Rays(o, d, near, far), settings)``. All coordinates are
the rays' (world coordinates unless the caller maps them). Rays are processed ``settings.chunk``
at a time, so memory is bounded by ``chunk·(n_coarse + n_fine)`` samples whatever the number of
rays. The colour network only runs on samples whose weight exceeds ``weight_threshold``: the
others contribute less than that to the pixel and get colour 0.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import torch
from torch import Tensor

from sdfrecon.config.errors import ConfigError
from sdfrecon.models.density import EMPTY_DISTANCE
from sdfrecon.render.samplers import importance_samples, merge_samples, stratified_samples
from sdfrecon.render.settings import CompositingSettings, Rays, SamplingSettings, VolumeSettings
from sdfrecon.render.volume import (Compositing, composite, composite_depth, composite_normals,
                                    composite_optical_depths, composite_weights, sample_deltas)

SdfFn = Callable[[Tensor], "Tensor | tuple[Tensor, Tensor]"]
ColorFn = Callable[[Tensor, Tensor, Tensor, "Tensor | None"], Tensor]
DensityFn = Callable[[Tensor], Tensor]
OccupancyFn = Callable[[Tensor], Tensor]  # points (M, 3) -> (M,) bool, e.g. render.occupancy.OccupancyGrid

# EMPTY_DISTANCE: the distance given to samples a pass skips (defined with the densities: far
# outside any surface, σ = 0 for every density, and NeuS's slope estimate ignores such samples)


@dataclass
class VolumeRender:
    """Per-ray results for R rays: ``rgb`` (R, 3) composited over the background, ``depth`` (R,)
    expected distance along the ray given that it stops (world units; 0 where opacity ≈ 0),
    ``normal`` (R, 3) composited unit normal (world; zero where empty), ``opacity`` (R,) in
    [0, 1]; per sample: ``t`` (R, S) distances, ``weights`` (R, S) and ``grad_norm`` (R, S) the
    norm of the SDF gradient (for an eikonal loss; 0 where not evaluated); ``color_evals`` and
    ``sdf_evals`` count the points the colour net and the final SDF pass evaluated; when training
    (gradients enabled), ``points`` (K, 3) are those SDF points (for regularisers) and
    ``sample_index`` their flat indices into (R·S) (single chunk only); ``optical_depth`` (R,)
    is Στ per ray (−log(1 − opacity), exact where the opacity rounds to 1)."""

    rgb: Tensor
    depth: Tensor
    normal: Tensor
    opacity: Tensor
    t: Tensor
    weights: Tensor
    grad_norm: Tensor
    color_evals: int = 0
    sdf_evals: int = 0
    points: Tensor | None = None
    sample_index: Tensor | None = None
    optical_depth: Tensor | None = None


def _split(out: "Tensor | tuple[Tensor, Tensor]") -> tuple[Tensor, Tensor | None]:
    if isinstance(out, tuple):
        return out[0].reshape(-1), out[1]
    return out.reshape(-1), None


def _sdf_with_gradient(sdf_fn: SdfFn, pts: Tensor, create_graph: bool
                       ) -> tuple[Tensor, Tensor | None, Tensor]:
    """Return (distances (M,), features or None, spatial gradients (M, 3)) at points (M, 3)."""
    with torch.enable_grad():
        x = pts.detach().requires_grad_(True)
        d, feat = _split(sdf_fn(x))
        (g,) = torch.autograd.grad(d, x, torch.ones_like(d), create_graph=create_graph)
    if not create_graph:
        d, g = d.detach(), g.detach()
        feat = None if feat is None else feat.detach()
    return d, feat, g


def _composite(density: DensityFn, d: Tensor, t: Tensor, deltas: Tensor) -> Compositing:
    """Composite SDF values ``d`` (R, S) at samples ``t``: through ``density(d)`` (σ per point,
    VolSDF, naive NeuS) or, when the density defines it, ``interval_optical_depth`` (NeuS)."""
    per_interval = getattr(density, "interval_optical_depth", None)
    if per_interval is not None:
        return composite_optical_depths(per_interval(d, t, deltas))
    return composite_weights(density(d), deltas)


def _guards(occupancy: OccupancyFn | None) -> bool:
    """Whether ``occupancy`` lets starved rays through (an OccupancyGrid's ``never_starve``;
    any other callable: yes)."""
    return occupancy is not None and bool(getattr(occupancy, "never_starve", True))


def _stop_distance(t_c: Tensor, comp_c, threshold: float) -> Tensor:
    """Return per ray (R,) the distance after which the coarse pass's transmittance stays below
    ``threshold``: the first coarse sample that the light reaches with T < threshold, pushed one
    coarse bin further (the coarse estimate is only accurate to a bin). +inf where never."""
    below = comp_c.transmittance < threshold
    inf = torch.full_like(t_c, float("inf"))
    first = torch.where(below, t_c, inf).min(dim=-1).values
    bin_w = (t_c[:, -1] - t_c[:, 0]) / max(t_c.shape[1] - 1, 1)
    return first + bin_w


def first_crossing(sdf_fn: SdfFn, o: Tensor, v: Tensor, near: Tensor, far: Tensor, iters: int = 32,
                   lipschitz: float = 1.5, eps: float = 1e-3) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    """Sphere-trace ``sdf_fn`` (no gradients) along rays ``o + t·v`` from ``near``: steps of
    ``d / lipschitz`` (safe for a field whose slope may exceed 1 a little), at most ``iters``.
    Return ``(t (R,), hit (R,) bool, t_min (R,), d_min (R,), slope (R,))``: the distance where
    the SDF first fell below ``eps`` (a ray starting inside has t = near) or ``far`` where no
    crossing was found; the closest approach seen (where the SDF was smallest, and that value: a
    ray that passes within a few β of a surface still gathers density); and the SDF's rate of
    descent along the ray at the last step (≈ |cos| of the incidence; near 0 for grazing rays).
    Only rays still marching are evaluated at each iteration."""
    with torch.no_grad():
        t = near.clone()
        hit = torch.zeros_like(near, dtype=torch.bool)
        t_min, d_min = near.clone(), torch.full_like(near, float("inf"))
        slope = torch.ones_like(near)
        d_prev = torch.full_like(near, float("nan"))
        t_prev = near.clone()
        active = far > near
        for _ in range(int(iters)):
            idx = active.nonzero().squeeze(-1)
            if idx.numel() == 0:
                break
            d, _ = _split(sdf_fn(o[idx] + t[idx, None] * v[idx]))
            d = d.to(t.dtype)
            ds = (d_prev[idx] - d) / (t[idx] - t_prev[idx]).clamp_min(1e-9)
            slope[idx] = torch.where(torch.isfinite(ds), ds.clamp(0.0, 1.0), slope[idx])
            d_prev[idx], t_prev[idx] = d, t[idx]
            closer = d < d_min[idx]
            d_min[idx] = torch.where(closer, d, d_min[idx])
            t_min[idx] = torch.where(closer, t[idx], t_min[idx])
            crossed = d < eps
            hit[idx[crossed]] = True
            t_new = torch.where(crossed, t[idx], t[idx] + d.clamp_min(eps) / lipschitz)
            t[idx] = t_new
            active[idx] = ~crossed & (t_new < far[idx])
        return torch.minimum(t, far), hit, t_min, d_min, slope


def _surface_samples(sdf_fn: SdfFn, rays: Rays, sampling: SamplingSettings,
                     generator: torch.Generator | None) -> tuple[Tensor, Tensor, Tensor]:
    """Surface-guided samples: ``sampling.n_fine`` stratified in ``[t* − width, t* + width]``
    (``width = sampling.surface_width``, world units, resolved: not None) around each ray's
    first crossing ``t*`` (sphere-traced in ``sampling.trace_iters`` steps), plus
    ``sampling.n_coarse`` stratified over the whole ray in front of ``t* + width`` (so a wrong
    early surface still gets gradient and can move); rays without a crossing get all of them
    spread over ``[near, far]``. Returns ``(t (R, S) sorted, missed (R,), end (R,))``: ``missed``
    rays marched to ``far`` without a crossing (a ray that ran out of iterations is not missed:
    its samples are spread), ``end`` the last distance worth evaluating."""
    o, v, near, far = rays.origins, rays.directions, rays.near, rays.far
    width = float(sampling.surface_width)  # type: ignore[arg-type]
    t_hit, hit, t_min, d_min, slope = first_crossing(sdf_fn, o, v, near, far, sampling.trace_iters)
    # a ray passing within `width` of a surface without crossing it centres on its closest approach
    grazing = ~hit & (d_min < width)
    t_hit = torch.where(grazing, t_min, t_hit)
    slope = torch.where(grazing, torch.zeros_like(slope), slope)
    hit = hit | grazing
    missed = ~hit & (t_hit >= far)
    # `width` is a distance from the surface; along a ray that meets it at a shallow angle the
    # same band is longer, width / slope (grazing rays: up to 20 widths)
    w_t = width / slope.clamp_min(0.05)
    lo = torch.where(hit, torch.maximum(t_hit - w_t, near), near)
    end = torch.where(hit, torch.minimum(t_hit + w_t, far), far)
    t_c = stratified_samples(near, end, sampling.n_coarse, sampling.perturb, generator)
    t_f = stratified_samples(lo, end, sampling.n_fine, sampling.perturb, generator) if sampling.n_fine > 0 \
        else t_c[:, :0]
    return merge_samples(t_c, t_f), missed, end


def _render_chunk(sdf_fn: SdfFn, color_fn: ColorFn, density: DensityFn, rays: Rays, settings: VolumeSettings,
                  occupancy: OccupancyFn | None, bg: Tensor, generator: torch.Generator | None) -> VolumeRender:
    """Render one chunk of rays (see :func:`render_rays`; ``settings.sampling.surface_width`` is
    resolved, not None, for the surface sampler; ``bg`` (3,) or (R, 3))."""
    sampling, comp = settings.sampling, settings.compositing
    o, v, near, far, skippable = rays.origins, rays.directions, rays.near, rays.far, rays.skippable
    if sampling.sampler == "surface":  # surface-guided: sphere-trace first, no coarse pass
        t, missed, _ = _surface_samples(sdf_fn, rays, sampling, generator)
        r, s = t.shape
        live = torch.ones(r, s, dtype=torch.bool, device=t.device)
        if comp.skip_opacity > 0:  # no crossing: an empty ray (training: only where the target is empty)
            empty = missed if skippable is None else (missed & skippable)
            live &= ~empty[:, None]
        # a ray that should show a surface but meets none is not left to the grid (see below)
        starved = None if not _guards(occupancy) or skippable is None else (missed & ~skippable)
        return _final_pass(sdf_fn, color_fn, density, rays, t, live, bg, comp, occupancy, starved)
    # coarse pass: stratified samples, distances only, never a graph
    t_c = stratified_samples(near, far, sampling.n_coarse, sampling.perturb, generator)
    with torch.no_grad():
        pts_c = rays.points(t_c).reshape(-1, 3)
        if occupancy is None:
            d_c, _ = _split(sdf_fn(pts_c))
        else:  # the SDF only in occupied cells; elsewhere the density is negligible (empty)
            occ = occupancy(pts_c).nonzero().squeeze(-1)
            d_c = torch.full((pts_c.shape[0],), EMPTY_DISTANCE, dtype=pts_c.dtype, device=pts_c.device)
            if occ.numel():
                d_c[occ] = _split(sdf_fn(pts_c[occ]))[0].to(d_c.dtype)
        deltas_c = sample_deltas(t_c, near, far)
        comp_c = _composite(density, d_c.reshape(t_c.shape), t_c, deltas_c)
        starved = None
        if _guards(occupancy) and skippable is not None:
            # no starving: a training ray whose target shows a surface (not skippable) but whose
            # occupied cells hold almost no opacity -- a thin part carved away, or a field that
            # collapsed -- is evaluated everywhere, so its gradient can grow the surface back.
            # Left to the grid its samples would all be EMPTY_DISTANCE: no density, no gradient,
            # and the scene stays empty for good
            starved = ~skippable & (comp_c.opacity < 0.5)
            if starved.any():
                d_full = d_c.reshape(t_c.shape).clone()
                pts_s = (o[starved, None, :] + t_c[starved][..., None] * v[starved, None, :]).reshape(-1, 3)
                d_full[starved] = _split(sdf_fn(pts_s))[0].to(d_c.dtype).reshape(-1, t_c.shape[1])
                d_c = d_full.reshape(-1)
                comp_c = _composite(density, d_full, t_c, deltas_c)
            else:
                starved = None
        if sampling.conservative:
            # a 1-Lipschitz SDF can dip to d − δ/2 between samples: a thin surface the stratified
            # samples straddle still gets weight (and fine samples), and its ray is not skipped
            d_lo = d_c.reshape(t_c.shape) - 0.5 * deltas_c
            comp_s = _composite(density, d_lo, t_c, deltas_c)
        else:
            comp_s = comp_c
    if sampling.n_fine > 0:
        t_f = importance_samples(t_c, comp_s.weights, near, far, sampling.n_fine, sampling.perturb, generator,
                                 dilate=True)
        t = merge_samples(t_c, t_f)
    else:
        t = t_c
    r, s = t.shape
    # which samples the final pass evaluates: rays the coarse pass found (nearly) empty are left
    # to the background, and samples the light cannot reach (coarse T < threshold) are skipped
    live = torch.ones(r, s, dtype=torch.bool, device=t.device)
    if comp.skip_opacity > 0:
        empty = comp_s.opacity <= comp.skip_opacity
        if skippable is not None:
            empty &= skippable
        live &= ~empty[:, None]
    if comp.stop_transmittance > 0:
        live &= t <= _stop_distance(t_c, comp_c, comp.stop_transmittance)[:, None]
    return _final_pass(sdf_fn, color_fn, density, rays, t, live, bg, comp, occupancy, starved)


def _final_pass(sdf_fn: SdfFn, color_fn: ColorFn, density: DensityFn, rays: Rays, t: Tensor, live: Tensor,
                bg: Tensor, comp_settings: CompositingSettings, occupancy: OccupancyFn | None,
                starved: Tensor | None = None) -> VolumeRender:
    """Evaluate the ``live`` samples ``t`` (R, S) (with gradients when training), composite them
    (the others are empty space) over ``bg`` (3,) or (R, 3), and run the colour net only where
    the weight exceeds ``comp_settings.weight_threshold``. ``starved`` (R,) bool: rays the
    occupancy grid does not restrict."""
    v, near, far = rays.directions, rays.near, rays.far
    r, s = t.shape
    pts_all = rays.points(t).reshape(-1, 3)
    if occupancy is not None:
        occ = occupancy(pts_all).reshape(r, s)
        if starved is not None:
            occ |= starved[:, None]
        live &= occ
    flat = live.reshape(-1).nonzero().squeeze(-1)
    pts = pts_all[flat]
    training = torch.is_grad_enabled()
    grad_norm = torch.zeros(r * s, dtype=pts_all.dtype, device=pts_all.device)
    normals_s = torch.zeros(r * s, 3, dtype=pts_all.dtype, device=pts_all.device)
    if flat.numel() == 0:
        d_live, feat, n_live = pts.new_zeros(0), None, pts.new_zeros(0, 3)
    elif comp_settings.normals:
        d_live, feat, g = _sdf_with_gradient(sdf_fn, pts, create_graph=training)
        gn = g.norm(dim=-1)
        n_live = g / gn[:, None].clamp_min(1e-8)
        grad_norm = grad_norm.index_put((flat,), gn)
        normals_s = normals_s.index_put((flat,), n_live)
    else:
        d_live, feat = _split(sdf_fn(pts))
        n_live = None
    # skipped samples are empty space (σ = 0): their weight is below the thresholds anyway
    d = torch.full((r * s,), EMPTY_DISTANCE, dtype=pts_all.dtype, device=pts_all.device)
    d = d.index_put((flat,), d_live.to(d.dtype)).reshape(r, s)
    comp = _composite(density, d, t, sample_deltas(t, near, far))
    w = comp.weights
    # colour only where it can matter: weights are known before the colour network runs
    w_live = w.detach().reshape(-1)[flat]
    keep_live = (w_live > comp_settings.weight_threshold).nonzero().squeeze(-1)
    keep = flat[keep_live]
    rgb_s = torch.zeros(r * s, 3, dtype=pts_all.dtype, device=pts_all.device)
    if keep.numel():
        # the view direction of each kept sample is its ray's (flat index // samples per ray)
        c = color_fn(pts[keep_live], None if n_live is None else n_live[keep_live], v[keep // s],
                     None if feat is None else feat[keep_live])
        rgb_s = rgb_s.index_put((keep,), c.to(rgb_s.dtype))
    rgb = composite(w, rgb_s.reshape(r, s, 3), comp.opacity, bg)
    depth = composite_depth(w, t, comp.opacity)
    normal = composite_normals(w, normals_s.reshape(r, s, 3))
    return VolumeRender(rgb, depth, normal, comp.opacity, t, w, grad_norm.reshape(r, s),
                        int(keep.numel()), int(flat.numel()), pts if training else None,
                        flat if training else None, comp.optical_depth)


def render_rays(sdf_fn: SdfFn, color_fn: ColorFn, density: DensityFn, rays: Rays,
                settings: VolumeSettings = VolumeSettings(), occupancy: OccupancyFn | None = None,
                background: Sequence[float] | Tensor = (1.0, 1.0, 1.0),
                generator: torch.Generator | None = None) -> VolumeRender:
    """Volume-render ``rays`` (:class:`~sdfrecon.render.settings.Rays`: ``origins + t·directions``,
    (R, 3) with unit directions, over ``[near, far]`` (R,) world units) with ``settings``
    (:class:`~sdfrecon.render.settings.VolumeSettings`; its defaults are the app's,
    ``conf/renderer/volume.yaml``); see :class:`VolumeRender` for the outputs. ``background``
    (3,) or (R, 3) (one colour per ray, e.g. a learned environment): what a ray sees past ``far``,
    RGB in [0, 1]. ``generator`` seeds the jitter of ``settings.sampling.perturb`` (None: torch's
    global generator).

    Under ``torch.no_grad()`` nothing keeps a graph (evaluation); with gradients enabled the
    outputs are differentiable in the fields' parameters, normals included (double backward).
    The coarse pass only places samples and never keeps a graph.

    Work skipped (each exact up to its threshold, see
    :class:`~sdfrecon.render.settings.CompositingSettings`): ``normals=False`` evaluates the SDF
    without its spatial gradient (``normal`` and ``grad_norm`` are then zero; a colour net that
    wants normals must not be used); ``skip_opacity > 0`` leaves rays whose coarse opacity is at
    most that to the background (their error is at most ``skip_opacity``; with ``rays.skippable``
    only the rays marked, e.g. training rays whose target is the background: a ray that should
    show a surface must keep its gradient even where the field is still empty);
    ``stop_transmittance > 0`` ends each ray one coarse bin after its coarse transmittance falls
    below that value. ``sampling.conservative`` places fine samples (and decides skipping) by the
    densities of the lowest distance a 1-Lipschitz SDF can reach between coarse samples, so
    surfaces thinner than the coarse spacing are not missed. ``occupancy`` (points → bool, e.g. an
    :class:`~sdfrecon.render.occupancy.OccupancyGrid`) evaluates the SDF only at samples in
    occupied space, coarse and fine; the others are empty (their density is below the grid's
    band), and a ray that crosses no occupied cell costs only its lookups.

    ``sampling.sampler="surface"`` replaces the coarse pass by sphere tracing (``trace_iters``
    steps, no gradients): ``n_fine`` samples within ``surface_width`` of each ray's first crossing
    and ``n_coarse`` spread in front of it (so a wrong early surface can still move); rays without
    a crossing are empty (with ``skip_opacity > 0``; ``stop_transmittance`` and ``conservative``
    belong to the coarse pass and do not apply). ``surface_width`` None: 6 widths of the density
    (6β or 6/s; at least 1% of the longest ray of this call), where all but e^(−6) of a surface's
    weight lies.
    """
    if not isinstance(settings, VolumeSettings):
        raise TypeError(f"render_rays: settings must be a VolumeSettings, got {type(settings).__name__}")
    o = rays.origins
    bg = torch.as_tensor(background, dtype=o.dtype, device=o.device)
    sampling = settings.sampling
    if sampling.sampler == "surface" and sampling.surface_width is None:
        from sdfrecon.render.occupancy import density_band

        try:
            band = density_band(density, 6.0)
        except ConfigError:
            band = 0.0
        span = float((rays.far - rays.near).max()) if rays.far.numel() else 0.0
        width = max(band, 0.01 * span)
        if not width > 0:
            raise ConfigError("renderer.surface_width", f"must be positive (or null), got {width!r}")
        settings = settings.replace(surface_width=width)  # one width for every chunk
    per_ray = bg.ndim == 2  # (R, 3): one background colour per ray (a learned environment)
    if per_ray and bg.shape[0] != len(rays):
        raise ValueError(f"render_rays: {bg.shape[0]} background colours for {len(rays)} rays")
    chunk = settings.chunk
    parts = [_render_chunk(sdf_fn, color_fn, density, rays[i:i + chunk], settings, occupancy,
                           bg[i:i + chunk] if per_ray else bg, generator)
             for i in range(0, len(rays), chunk)]
    if not parts:
        raise ValueError("render_rays: no rays given")
    if len(parts) == 1:
        return parts[0]
    cat = lambda name: torch.cat([getattr(p, name) for p in parts])  # noqa: E731
    pts = None if parts[0].points is None else torch.cat([p.points for p in parts])
    return VolumeRender(cat("rgb"), cat("depth"), cat("normal"), cat("opacity"), cat("t"),
                        cat("weights"), cat("grad_norm"), sum(p.color_evals for p in parts),
                        sum(p.sdf_evals for p in parts), pts, None, cat("optical_depth"))
