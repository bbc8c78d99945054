"""What a scan's sensors could not see: the voxels behind the seen surface that no ray passed.

Occupancy carving (:mod:`sdfrecon.geometry.carving`) floods the free space from the box's
boundary. A scan taken from one side has a gap as wide as its unseen side (a cow seen from above
has no points under its belly), and the flood runs through it into the solid: the interior is
labelled outside, and the signed free-space term hollows the object out from below.

A sensor tells more than its points. Seen from its origin o, each direction either returns a
point at depth d (the space beyond d along it is hidden from o) or returns nothing (the whole ray
is free: the background). :func:`hidden_voxels` builds each sensor's depth image from its own
points, in an azimuthal equidistant projection about the sensor's mean view direction (valid for
any field of view short of a full sphere), with pixels of ``pixel_spacings`` point spacings at
the median depth; small holes (sparse points) are closed, and a pixel's depth is the least over
its 3 × 3 neighbourhood, so a silhouette errs toward hiding. A voxel is **hidden** where some
sensor sees it more than ``margin`` behind that depth (in its shadow) and no sensor sees it more
than ``margin`` in front of it (on a ray that went on to a point). A pixel without a return says
nothing: sensors lose grazing returns (a seat seen edge-on gives none), so "no return" is not
"free". The flood does not enter hidden voxels: a solid's interior stays enclosed, while the
space under a belly that a low sensor looks through to the far legs is still reached.

Not every hidden voxel is inside: the shadow under a plate seen from above is hidden too, and walled
off it settles as a slab under the plate. :func:`enclosure` counts, for each voxel, the share of its
26 rays (one per neighbour direction) that meet the data through hidden voxels only: a solid seen
from above encloses its unseen inside from above and around (about 2/3 of the rays or more), a
plate its shadow from above alone (9 of 26). The carving walls only the voxels enclosed enough
(:func:`sdfrecon.geometry.carving.scan_carving`, ``hidden_enclosed``), and optionally only those
met both ways along a few lines (:func:`opposite_pairs`, ``hidden_pairs``): a solid's seen sides
face each other across its inside, while under a sloping plate the ray down the slope meets the
plate and the ray up the slope runs out of its shadow.

This needs the sensors as a few discrete origins (a tripod scanner's stations, a depth camera's
poses, :mod:`sdfrecon.data.scan_capture`'s cameras). A scan whose points each have their own
origin (a moving sensor) gets ``None``: no image can be built from one point per origin.
"""
from __future__ import annotations

import numpy as np
from scipy import ndimage

#: most distinct origins treated as sensors (more: a moving sensor, no depth images)
MAX_SENSORS = 64
#: largest depth image per sensor (pixels); the pixel grows past it
MAX_PIXELS = 1 << 22


def voxel_centres(resolution: int) -> np.ndarray:
    """The centres (R³, 3) of a ``resolution``³ grid over [-1, 1]³ (network units), in the
    (i, j, k) order of ``np.meshgrid(..., indexing="ij")``."""
    c = (np.arange(resolution) + 0.5) * (2.0 / resolution) - 1.0
    return np.stack(np.meshgrid(c, c, c, indexing="ij"), -1).reshape(-1, 3)


def sensors_of(origins: np.ndarray, decimals: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """The distinct sensor positions (S, 3) among per-point ``origins`` (N, 3) and each point's
    sensor index (N,)."""
    uniq, inv = np.unique(np.round(np.asarray(origins, np.float64), decimals), axis=0, return_inverse=True)
    return uniq, inv.reshape(-1)


def _frame(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing ``axis`` (3,) to an orthonormal frame."""
    a = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(axis, a)
    u /= np.linalg.norm(u)
    return u, np.cross(axis, u)


def _project(rel: np.ndarray, axis: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Azimuthal equidistant coordinates (M, 2), radians, of directions ``rel`` (M, 3) about ``axis``."""
    dist = np.maximum(np.linalg.norm(rel, axis=1), 1e-12)
    theta = np.arccos(np.clip(rel @ axis / dist, -1.0, 1.0))
    phi = np.arctan2(rel @ v, rel @ u)
    return np.stack([theta * np.cos(phi), theta * np.sin(phi)], 1)


def hidden_voxels(points: np.ndarray, origins: np.ndarray, resolution: int, spacing: float, margin: float,
                  pixel_spacings: float = 2.0, unknown_pixels: int = 4,
                  centres: np.ndarray | None = None) -> np.ndarray | None:
    """(R, R, R) bool: the voxels of a ``resolution``³ grid over [-1, 1]³ in some sensor's shadow
    and on no sensor's seen ray (see the module's docstring), or None where the origins are not a few
    sensors (more than :data:`MAX_SENSORS` distinct ones).

    ``points`` (N, 3) and ``origins`` (N, 3): network units, each point's sensor position;
    ``spacing``: the points' spacing (network units, > 0) that sizes the pixels; ``margin``: how
    far behind a pixel's depth a voxel centre must lie to be hidden (network units: half a voxel's
    diagonal and the noise, so a voxel the surface passes through is not hidden); ``pixel_spacings``:
    the pixel's width in point spacings at the median depth; ``unknown_pixels``: how far (pixels)
    from a return a pixel without one says nothing (0: every such pixel is background);
    ``centres``: the voxel centres, if already at hand (:func:`voxel_centres`)."""
    r = int(resolution)
    pts = np.asarray(points, np.float64)
    sensors, which = sensors_of(origins)
    if len(sensors) > MAX_SENSORS:
        return None
    x = voxel_centres(r) if centres is None else centres
    shadowed = np.zeros(len(x), dtype=bool)
    seen = np.zeros(len(x), dtype=bool)
    for s, o in enumerate(sensors):
        rel = pts[which == s] - o
        if len(rel) < 16:
            continue  # too few returns for an image: this sensor labels nothing
        dist = np.linalg.norm(rel, axis=1)
        axis = (rel / dist[:, None]).mean(0)
        if np.linalg.norm(axis) < 1e-6:
            continue  # returns all around the sensor, no mean direction: labels nothing
        axis /= np.linalg.norm(axis)
        u, v = _frame(axis)
        q = _project(rel, axis, u, v)
        pix = pixel_spacings * spacing / float(np.median(dist))
        lo = q.min(0) - 2 * pix
        size = np.ceil((q.max(0) + 2 * pix - lo) / pix).astype(np.int64)
        if size.prod() > MAX_PIXELS:
            grow = float(np.sqrt(size.prod() / MAX_PIXELS))
            pix *= grow
            size = np.ceil((q.max(0) + 2 * pix - lo) / pix).astype(np.int64)
        ij = np.floor((q - lo) / pix).astype(np.int64)
        depth = np.full(tuple(size), np.inf)
        np.minimum.at(depth, (ij[:, 0], ij[:, 1]), dist)
        hit = np.isfinite(depth)
        hit = ndimage.binary_closing(hit, structure=np.ones((3, 3), bool), border_value=0) | hit
        # no return near a return is unknown (a grazing loss, a silhouette's edge); farther, background
        unknown = ndimage.binary_dilation(hit, structure=np.ones((3, 3), bool), iterations=unknown_pixels) & ~hit \
            if unknown_pixels > 0 else np.zeros_like(hit)  # (scipy dilates to a fixed point at 0 iterations)
        near = ndimage.minimum_filter(depth, size=3, mode="constant", cval=np.inf)
        # the voxels this sensor's image frames (a full turn away is behind it)
        xr = x - o
        qx = _project(xr, axis, u, v)
        cij = np.floor((qx - lo) / pix).astype(np.int64)
        on = ((cij >= 0) & (cij < size)).all(1) & (np.linalg.norm(qx, axis=1) < 0.95 * np.pi)
        idx = np.flatnonzero(on)
        ci, cj = cij[idx, 0], cij[idx, 1]
        seen[idx[~hit[ci, cj] & ~unknown[ci, cj]]] = True         # the ray saw the background
        idx = idx[hit[ci, cj]]
        d = np.linalg.norm(xr[idx], axis=1)
        dn = near[cij[idx, 0], cij[idx, 1]]
        shadowed[idx[d > dn + margin]] = True
        seen[idx[d < dn - margin]] = True                           # the ray went on to a point
    return (shadowed & ~seen).reshape(r, r, r)


#: the 26 directions of a voxel's neighbourhood, the rays :func:`enclosure` casts
DIRECTIONS = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1) if (i, j, k) != (0, 0, 0)])


def ray_hits(surface: np.ndarray, transparent: np.ndarray) -> np.ndarray:
    """(26, R, R, R) bool: for each of :data:`DIRECTIONS` and each voxel, whether the ray it casts
    that way (in voxel steps) meets a ``surface`` voxel having crossed only ``transparent`` ones (a
    ray that leaves the box, or enters a voxel neither, is open). ``surface``, ``transparent``:
    (R, R, R) bool, e.g. the voxels near the data and the voxels no sensor saw."""
    if surface.shape != transparent.shape or surface.ndim != 3:
        raise ValueError(f"surface {surface.shape} and transparent {transparent.shape}: want the same (R, R, R)")
    out = np.zeros((len(DIRECTIONS),) + surface.shape, bool)
    for n, d in enumerate(DIRECTIONS):
        a = int(np.flatnonzero(d)[0])                 # sweep along the first axis the ray moves on
        s = np.moveaxis(surface, a, 0)
        t = np.moveaxis(transparent, a, 0)
        step = int(d[a])
        rest = [int(c) for i, c in enumerate(d) if i != a]
        hit = np.moveaxis(out[n], a, 0)               # a view: filled in place
        order = range(s.shape[0] - 2, -1, -1) if step > 0 else range(1, s.shape[0])
        for i in order:                               # hit[i] from the slice the ray steps into
            nxt = s[i + step] | (t[i + step] & hit[i + step])
            hit[i] = _shift2(nxt, rest[0], rest[1])
    return out


def enclosure(surface: np.ndarray, transparent: np.ndarray) -> np.ndarray:
    """(R, R, R) float in [0, 1]: for each voxel, the share of the 26 rays it casts that meet the
    ``surface`` through ``transparent`` voxels (:func:`ray_hits`).

    A solid seen from above encloses its interior from above and around (~2/3 of the rays), while
    the space under a plate seen from above is enclosed from above alone (~1/3): the share tells
    the unseen inside of a solid from the unseen shadow of a sheet."""
    return ray_hits(surface, transparent).mean(0, dtype=np.float32)


def opposite_pairs(hits: np.ndarray) -> np.ndarray:
    """(R, R, R) int in 0..13: of the 13 lines through each voxel (a direction and its opposite),
    how many meet the surface both ways (``hits``: :func:`ray_hits`). A solid's unseen inside is
    met both ways across (its seen sides face each other); the wedge under a sloping plate or
    beside a body is met one way only, the other ray running out of the shadow."""
    n = len(DIRECTIONS)
    # DIRECTIONS is antisymmetric: entry n − 1 − i is −(entry i)
    return (hits[: n // 2] & hits[::-1][: n // 2]).sum(0)


def _shift2(m: np.ndarray, dj: int, dk: int) -> np.ndarray:
    """out[j, k] = m[j + dj, k + dk] (False beyond the edge), for dj, dk in {-1, 0, 1}."""
    out = np.zeros_like(m)
    J, K = m.shape
    out[max(0, -dj):J - max(0, dj), max(0, -dk):K - max(0, dk)] = m[max(0, dj):J - max(0, -dj), max(0, dk):K - max(0, -dk)]
    return out
