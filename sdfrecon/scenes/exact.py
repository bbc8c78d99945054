"""Exact ray intersections in float64 (NumPy), the ground truth for the sphere tracer.

Spheres in closed form; tori by solving their quartic (roots as eigenvalues of the companion
matrix, batched, then polished by Newton steps). Rays are unit-direction, in world coordinates;
every function returns the distance t ≥ 0 to the first intersection along each ray, ``inf`` for
rays that miss.
"""
from __future__ import annotations

import numpy as np

from sdfrecon.scenes.scene import Scene


def ray_sphere(origins: np.ndarray, dirs: np.ndarray, center: np.ndarray, radius: float) -> np.ndarray:
    """Return the first intersection distance (N,) of rays (N×3, unit) with a sphere; inf if none.
    A ray starting inside returns the exit distance."""
    oc = origins - center
    b = np.einsum("ij,ij->i", oc, dirs)
    c = np.einsum("ij,ij->i", oc, oc) - radius * radius
    disc = b * b - c
    sq = np.sqrt(np.maximum(disc, 0.0))
    t0, t1 = -b - sq, -b + sq
    t = np.where(t0 >= 0, t0, t1)
    return np.where((disc >= 0) & (t >= 0), t, np.inf)


def _quartic_coeffs(o: np.ndarray, d: np.ndarray, major: float, minor: float) -> np.ndarray:
    """Coefficients (N, 5), highest power first, of (|p|² + R² − r²)² − 4R²(x² + y²) along p = o + t·d."""
    s = np.einsum("ij,ij->i", o, o)
    od = np.einsum("ij,ij->i", o, d)
    k = s + major * major - minor * minor
    dxy = d[:, 0] ** 2 + d[:, 1] ** 2
    oxy_dxy = o[:, 0] * d[:, 0] + o[:, 1] * d[:, 1]
    oxy = o[:, 0] ** 2 + o[:, 1] ** 2
    r2 = 4.0 * major * major
    return np.stack([np.ones_like(s), 4.0 * od, 4.0 * od * od + 2.0 * k - r2 * dxy,
                     4.0 * k * od - 2.0 * r2 * oxy_dxy, k * k - r2 * oxy], axis=-1)


def ray_torus(origins: np.ndarray, dirs: np.ndarray, center: np.ndarray, rot: np.ndarray,
              major: float, minor: float) -> np.ndarray:
    """Return the first intersection distance (N,) of rays with a torus (ring in its local
    xy-plane; ``rot`` local → world, 3×3); inf if none."""
    o = (origins - center) @ rot  # world → local: R^T (p − c), as row vectors
    d = dirs @ rot
    out = np.full(len(o), np.inf)
    # bounding-sphere test first: most rays of a scene miss a given torus
    oc_b = np.einsum("ij,ij->i", o, d)
    cand = (oc_b * oc_b - (np.einsum("ij,ij->i", o, o) - (major + minor) ** 2)) >= 0
    idx = np.nonzero(cand)[0]
    if idx.size == 0:
        return out
    coeffs = _quartic_coeffs(o[idx], d[idx], major, minor)
    comp = np.zeros((idx.size, 4, 4))
    comp[:, 0, :] = -coeffs[:, 1:]
    comp[:, 1, 0] = comp[:, 2, 1] = comp[:, 3, 2] = 1.0
    roots = np.linalg.eigvals(comp)
    real = roots.real.copy()
    ok = np.abs(roots.imag) <= 1e-4 * (1.0 + np.abs(real))
    # polish every candidate root with Newton steps on the quartic
    for _ in range(4):
        p = np.zeros_like(real)
        dp = np.zeros_like(real)
        for j in range(5):
            dp = dp * real + p
            p = p * real + coeffs[:, j:j + 1]
        step = np.where(np.abs(dp) > 1e-300, p / np.where(dp == 0, 1.0, dp), 0.0)
        real = np.where(ok, real - np.clip(step, -1e-3, 1e-3), real)
    # keep roots that really lie on the surface (rejects spurious near-real pairs of a miss)
    pts = o[idx, None, :] + real[..., None] * d[idx, None, :]
    ring = np.sqrt(pts[..., 0] ** 2 + pts[..., 1] ** 2) - major
    on = np.abs(np.sqrt(ring ** 2 + pts[..., 2] ** 2) - minor) < 1e-6
    ok &= on & (real >= 0)
    t = np.where(ok, real, np.inf).min(axis=1)
    out[idx] = t
    return out


def primitive_hit(scene: Scene, prim: int, origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """Return the exact first-hit distance (N,) of rays with primitive ``prim`` of ``scene``
    (spheres and tori only; NaN for other types, which have no closed form here)."""
    p = scene.primitives[prim]
    v = p.params.double().numpy()
    if p.type == "sphere":
        return ray_sphere(origins, dirs, v[0:3], float(v[3]))
    if p.type == "torus":
        return ray_torus(origins, dirs, v[0:3], v[3:12].reshape(3, 3), float(v[12]), float(v[13]))
    return np.full(len(origins), np.nan)


def exact_first_hit(scene: Scene, origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return (t, primitive id) of the first exact hit of each ray over all spheres and tori of a
    scene that holds only those (a union); t is inf and id −1 for misses."""
    bad = sorted({p.type for p in scene.primitives} - {"sphere", "torus"})
    if bad or scene.nodes:
        raise ValueError(f"exact intersections need a union of spheres and tori; scene has {bad or 'CSG nodes'}")
    best = np.full(len(origins), np.inf)
    best_id = np.full(len(origins), -1)
    for i in range(len(scene.primitives)):
        t = primitive_hit(scene, i, origins, dirs)
        take = t < best
        best[take], best_id[take] = t[take], i
    return best, best_id
