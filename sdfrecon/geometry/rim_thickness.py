"""How thick a plate seen from one side is, read off its rim.

A scan from above sees a wing's top face and nothing of its underside, so its faces say nothing of
its thickness, and the free-space terms leave the underside anywhere in the band the carving cannot
resolve (a slab, README: *What the sensors could not see*). The rim says it: low sensors see the
plate's edge face, a strip as wide as the plate is thick (91–94% of the dev plates' rims lie within
2 spacings of a point, against 4–11% of their undersides).

At a point i whose normal n_i is trusted (planar, turned toward its sensor), the points within
``radius`` whose normals cross n_i (|n_i·n_j| < 0.5: an edge face, not the seen face curving away)
and that lie more than 3 noise below i's plane are the edge face under i's rim: their depths
(p_i − p_j)·n_i run from 0 to the thickness h at a plate's rim. At a solid's edge the side runs on:
the rim is *open* when the depths reach most of the radius, or when a ball 2.5 times as large finds
points farther below, under the rim. Every trusted point then takes the estimate of the nearest rim
point with a like normal (cos > 0.95) within ``spread``; an open rim gives none (inf). The fit's
term past the thickness is :func:`sdfrecon.training.losses.behind_plate_loss`.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def rim_thickness(points: np.ndarray, normals: np.ndarray, trusted: np.ndarray, noise: float, spacing: float,
                  radius: float = 10.0, spread: float = 20.0, min_points: int = 4) -> np.ndarray:
    """(N,) float: the thickness behind each point along −normal, read off the nearest closed rim
    (the units of ``points``; inf where none: no rim near, an open one, or an untrusted normal).

    ``points`` (N, 3) and unit ``normals`` (N, 3) turned toward the sensors; ``trusted`` (N,) bool;
    ``noise``: the points' noise along the ray and ``spacing`` their median spacing (the units of
    ``points``, > 0); ``radius`` and ``spread``: in spacings, the ball that finds a rim's edge face
    and how far a rim's estimate reaches along a face; ``min_points``: the fewest edge-face points
    that make a rim."""
    p = np.asarray(points, np.float64)
    n = np.asarray(normals, np.float64)
    ok = np.asarray(trusted, bool)
    est = np.full(len(p), np.inf)
    if len(p) == 0 or not ok.any():
        return est
    tree = cKDTree(p)
    rho, floor = radius * spacing, 3.0 * noise
    idx = np.flatnonzero(ok)
    rim_h, rim_open, rim_i = [], [], []
    for i, js in zip(idx, tree.query_ball_point(p[idx], rho)):
        js = np.asarray(js)
        depth = (p[i] - p[js]) @ n[i]
        edge = depth[(depth > floor) & (np.abs(n[js] @ n[i]) < 0.5)]
        if len(edge) < min_points:
            continue
        h = float(np.percentile(edge, 95))
        is_open = h > 0.7 * rho
        if not is_open:
            # the side of a solid runs on below the rim; a plate's edge face ends at its underside
            ks = np.asarray(tree.query_ball_point(p[i], 2.5 * rho))
            rel = p[i] - p[ks]
            d2 = rel @ n[i]
            lateral = np.linalg.norm(rel - d2[:, None] * n[i], axis=1)
            is_open = int(((d2 > h + floor + spacing) & (lateral < rho)).sum()) >= 3
        rim_i.append(i)
        rim_h.append(h)
        rim_open.append(is_open)
    if not rim_i:
        return est
    rim_i, rim_h, rim_open = np.asarray(rim_i), np.asarray(rim_h), np.asarray(rim_open)
    dist, near = cKDTree(p[rim_i]).query(p[idx], k=min(8, len(rim_i)), distance_upper_bound=spread * spacing)
    dist, near = dist.reshape(len(idx), -1), near.reshape(len(idx), -1)
    for a, ds, ks in zip(idx, dist, near):
        for d, k in zip(ds, ks):
            if not np.isfinite(d):
                break
            if n[rim_i[k]] @ n[a] > 0.95:  # the same face: the nearest rim of a like normal decides
                est[a] = np.inf if rim_open[k] else rim_h[k]
                break
    return est

