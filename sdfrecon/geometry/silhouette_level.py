"""The level of a learnt SDF whose silhouettes match the training masks: where to mesh it.

A volume-rendered SDF need not put its rendered silhouette at its zero level. Along a ray that
passes δ outside a surface of curvature radius ρ, VolSDF's density (``α·Ψβ(−d)``, α = 1/β) gathers
an optical depth of about ``e^(−δ/β)·√(πρ/2β)``, which is ln 2 (opacity ½) at
``δ ≈ β·ln(√(πρ/2β)/ln 2)``, 2–3 β for the cow of bench-geometry. Images of a uniformly coloured
object fix its shape through their silhouettes, so the fit pulls the zero level inward by as much:
the cow's mesh at 600 s lay on average 0.46% of the diagonal inside the true surface, against a
mean absolute distance of 0.47%. Marching cubes at the zero level then meshes a shrunken surface.

:func:`silhouette_level` measures the offset against the data instead of predicting it. For
rays through the pixels near each training mask's edge (the ``band_px``-pixel band around it),
``d_min``, the least SDF value along the ray, says at which levels the ray hits: the isosurface
``f = c`` meets the ray exactly when ``d_min < c``. The level is the ``c`` whose hits best agree
with the masks' coverage (:func:`best_threshold`): one scalar fitted to the training masks, no
ground truth. It holds for any density (NeuS, whose grazing opacity is ½ at the zero level, gets
about 0) and for hard masks too: a pixel-centre ray is labelled by whether it truly hits, so the
threshold falls where the true surface lies in the learnt SDF's own values.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import torch
from torch import Tensor

from sdfrecon.geometry.mask_edges import near_mask_edge

#: rays of the edge band used at most (seeded choice): enough for a 1-D threshold to ±1e-4
MAX_RAYS = 24000
#: samples along each ray: a coarse pass over the ray's span in the bounding sphere, then a fine
#: pass over the two coarse steps around the coarse minimum
COARSE_SAMPLES = 128
FINE_SAMPLES = 33


@dataclass(frozen=True)
class SilhouetteLevel:
    """The result of :func:`silhouette_level`: ``level`` (world units; 0 when not measured),
    ``rays`` used, the fraction of their coverage the level gets wrong (``error``) and the zero
    level's (``error_zero``), whether the best level lay beyond the ``limit`` (``clamped``: then
    the zero level is used), the ``seconds`` it took and,
    when not measured, why."""

    level: float
    rays: int = 0
    error: float | None = None
    error_zero: float | None = None
    clamped: bool = False
    reason: str = ""
    seconds: float = 0.0

    def as_record(self) -> dict[str, object]:
        """The keys a run's geometry records (``mesh_level`` and the silhouette agreement)."""
        out: dict[str, object] = {"mesh_level": self.level, "mesh_level_rays": self.rays,
                                  "mesh_level_seconds": self.seconds}
        if self.error is not None:
            out.update(silhouette_error=self.error, silhouette_error_zero=self.error_zero)
        if self.clamped:
            out["mesh_level_clamped"] = True
        if self.reason:
            out["mesh_level_reason"] = self.reason
        return out


def edge_band(masks: Tensor, band_px: int) -> Tensor:
    """The edge pixels and those within ``band_px`` more: (N, H, W) bool for coverage ``masks``
    (N, H, W) in [0, 1]. The edge pixels are those next to a coverage step of at least ½ (both
    sides of a hard edge, an anti-aliased edge's fractional pixels): the rule the mask term
    leaves out, :func:`~sdfrecon.geometry.mask_edges.near_mask_edge` within ``band_px + 1``."""
    return near_mask_edge(masks, band_px + 1)


@torch.no_grad()
def ray_min_sdf(sdf: Callable[[Tensor], Tensor], origins: Tensor, directions: Tensor, near: Tensor, far: Tensor,
                chunk: int = 2048) -> Tensor:
    """The least value (R,) of ``sdf`` along each ray ``o + t·d``, t ∈ [near, far] (world units;
    rays (R, 3), unit directions; near, far (R,)). A coarse pass of :data:`COARSE_SAMPLES` even
    samples finds the minimum's neighbourhood, and :data:`FINE_SAMPLES` over the two steps around
    it place it to 1/16 of a coarse step (the error of the minimum then goes as the square of that)."""
    out = torch.empty(len(origins), dtype=torch.float32, device=origins.device)
    u = torch.linspace(0.0, 1.0, COARSE_SAMPLES, device=origins.device)
    v = torch.linspace(-1.0, 1.0, FINE_SAMPLES, device=origins.device)
    for s in range(0, len(origins), chunk):
        o, d = origins[s:s + chunk], directions[s:s + chunk]
        n, f = near[s:s + chunk], far[s:s + chunk]
        span = (f - n).clamp_min(0.0)
        t = n[:, None] + span[:, None] * u[None]                                   # (r, C)
        vals = sdf((o[:, None] + t[..., None] * d[:, None]).reshape(-1, 3)).reshape(t.shape)
        k = vals.argmin(1)
        step = span / (COARSE_SAMPLES - 1)
        tc = torch.gather(t, 1, k[:, None]) + step[:, None] * v[None]             # (r, K)
        tc = torch.minimum(torch.maximum(tc, n[:, None]), f[:, None])
        fine = sdf((o[:, None] + tc[..., None] * d[:, None]).reshape(-1, 3)).reshape(tc.shape)
        out[s:s + chunk] = torch.minimum(vals.min(1).values, fine.min(1).values).float()
    return out


def best_threshold(d_min: np.ndarray, coverage: np.ndarray) -> tuple[float, float, float]:
    """The threshold c minimising the coverage predicted wrong by "the ray hits when d_min < c":
    Σ_{d_min > c} m + Σ_{d_min < c} (1 − m) over rays with least SDF ``d_min`` (R,) and coverage
    ``m`` (R,) in [0, 1]. Returns (c, its error, the error of c = 0), errors as fractions of R.
    Among equally good thresholds, c is the middle of the best run of gaps (a tie between hard
    labels leaves the whole gap between a miss and a hit, whose middle is the unbiased guess)."""
    order = np.argsort(d_min, kind="stable")
    d, m = d_min[order].astype(np.float64), coverage[order].astype(np.float64)
    n = len(d)
    # cost of a threshold just below sorted ray i (rays < i hit, rays ≥ i miss), i = 0..n
    hit_cost = np.concatenate([[0.0], np.cumsum(1.0 - m)])
    miss_cost = np.concatenate([np.cumsum(m[::-1])[::-1], [0.0]])
    cost = hit_cost + miss_cost
    best = np.flatnonzero(cost <= cost.min() + 1e-9)
    i = int(best[len(best) // 2])
    lo = d[i - 1] if i > 0 else d[0] - 1e-3
    hi = d[i] if i < n else d[-1] + 1e-3
    c = 0.5 * (lo + hi)
    i0 = int(np.searchsorted(d, 0.0, side="left"))
    return float(c), float(cost[i] / n), float(cost[i0] / n)


def silhouette_level(sdf: Callable[[Tensor], Tensor], cameras: Sequence, masks: Tensor | None,
                     near_far: Callable[[Tensor, Tensor], tuple[Tensor, Tensor, Tensor]], limit: float,
                     device: torch.device | str = "cpu", band_px: int = 2, max_rays: int = MAX_RAYS,
                     seed: int = 0) -> SilhouetteLevel:
    """The level (world units) at which ``sdf``'s silhouettes match the coverage ``masks``
    (N, H, W) of the training views ``cameras`` (N, with ``rays()`` as :class:`sdfrecon.geometry.camera.Camera`);
    beyond ±``limit`` the zero level, flagged ``clamped`` (silhouettes that far from the masks
    belong to a collapsed or unfinished fit, which an offset would only disguise). ``near_far(origins, directions)`` gives each ray's span in the scene's
    bounding sphere (and whether it meets it). Level 0 with a ``reason`` when there are no masks or
    no edge pixels."""
    if masks is None:
        return SilhouetteLevel(0.0, reason="no masks: the zero level")
    t0 = time.perf_counter()
    band = edge_band(masks, band_px)
    origins, dirs, cov = [], [], []
    for i, cam in enumerate(cameras):
        sel = band[i].reshape(-1).nonzero().squeeze(1)
        if not len(sel):
            continue
        o, d = cam.rays(device=device)
        origins.append(o[sel.to(o.device)])
        dirs.append(d[sel.to(d.device)])
        cov.append(masks[i].reshape(-1)[sel].float())
    if not origins:
        return SilhouetteLevel(0.0, reason="no mask edges in the training views: the zero level")
    o, d, m = torch.cat(origins), torch.cat(dirs), torch.cat(cov).cpu().numpy()
    if len(o) > max_rays:
        pick = np.sort(np.random.default_rng(seed).choice(len(o), max_rays, replace=False))
        o, d, m = o[pick], d[pick], m[pick]
    near, far, hit = near_far(o, d)
    keep = hit.cpu().numpy().astype(bool)
    if not keep.any():
        return SilhouetteLevel(0.0, reason="no edge ray meets the bounding sphere: the zero level")
    dm = ray_min_sdf(sdf, o[keep], d[keep], near[keep], far[keep]).cpu().numpy()
    c, err, err0 = best_threshold(dm, m[keep])
    if abs(c) > limit:
        # no small offset makes these silhouettes the masks' (a collapsed or unfinished fit): an
        # offset that large would be a different surface, not a correction of this one
        return SilhouetteLevel(0.0, int(keep.sum()), err0, err0, True, f"the silhouettes' level {c:.4g} lies beyond "
                               f"±{limit:.4g}: the zero level", time.perf_counter() - t0)
    return SilhouetteLevel(float(c), int(keep.sum()), err, err0, seconds=time.perf_counter() - t0)
