"""The bounding sphere of a captured scene whose loader gives none (nerfstudio, COLMAP): from sparse
points when there are some, otherwise from the cameras.

Points: the sphere around the middle of the 2nd–98th percentile box of the points (taken along their
principal axes, so the same whatever the world's rotation) that holds 98% of them, widened by
``margin`` — a few stray points (sky, a far wall) do not inflate it. Cameras: the
point nearest every optical axis in the least-squares sense (an object-centric capture looks at
its object), and a radius of the median camera distance over ``camera_ratio`` (the NeRF-synthetic
cameras stand 2.7 radii from their scenes' centres, DTU's about 3). Either can be overridden by
``dataset.bound_center`` / ``dataset.bound_radius``.

:func:`normalize_cameras` then moves the cameras into the frame where that sphere is the unit
sphere — training's hyperparameters (β, sample spacing, grid sizes) are tuned for scenes of about
that size, whatever the units of the capture — and returns the similarity back to the capture's
world, so meshes are written there.
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from sdfrecon.config.errors import ConfigError


def _geometric_median(pts: np.ndarray, iters: int = 64) -> np.ndarray:
    """The point of least summed distance to ``pts`` (N, 3) by Weiszfeld's iteration from the mean:
    robust to strays, and unlike a per-axis median it moves with the points under rotations."""
    m = pts.mean(0)
    for _ in range(iters):
        w = 1.0 / np.maximum(np.linalg.norm(pts - m, axis=1), 1e-12)
        m_new = (pts * w[:, None]).sum(0) / w.sum()
        if np.linalg.norm(m_new - m) < 1e-12 * (1.0 + np.linalg.norm(m)):
            return m_new
        m = m_new
    return m


def bounds_from_points(points: np.ndarray, margin: float = 1.1, keep: float = 0.98) -> tuple[np.ndarray, float]:
    """(centre (3,), radius) of the sphere holding ``keep`` of ``points`` (N, 3), times ``margin``;
    equivariant under rotations and translations of the points (the box is along their principal axes)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(1)]
    if len(pts) < 8:
        raise ValueError(f"too few finite points ({len(pts)}) to bound the scene")
    # the box is taken along the points' principal axes (of those nearest their median: strays do
    # not tilt them), so the sphere does not depend on how the capture's world is rotated: a
    # structure-from-motion world's axes are arbitrary, and a box along them about a tilted table
    # centred the sphere near the table (bench-photos)
    med = _geometric_median(pts)
    near = pts[np.linalg.norm(pts - med, axis=1) <= np.quantile(np.linalg.norm(pts - med, axis=1), keep)]
    _, _, axes = np.linalg.svd(near - near.mean(0), full_matrices=False)
    q = (pts - med) @ axes.T
    lo, hi = np.percentile(q, [100 * (1 - keep) / 2, 100 * (1 + keep) / 2], axis=0)
    centre = med + (0.5 * (lo + hi)) @ axes
    radius = float(np.quantile(np.linalg.norm(pts - centre, axis=1), keep)) * margin
    return centre, radius


def bounds_from_cameras(c2w: Sequence[np.ndarray] | np.ndarray, camera_ratio: float = 2.5
                        ) -> tuple[np.ndarray, float]:
    """(centre, radius) from OpenCV camera-to-world poses (N, 4, 4): the least-squares point
    nearest every optical axis (+z of each camera) and the median camera distance over
    ``camera_ratio``. Raises ValueError when the axes are (nearly) parallel."""
    m = np.asarray(c2w, dtype=np.float64).reshape(-1, 4, 4)
    o, d = m[:, :3, 3], m[:, :3, 2]
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    proj = np.eye(3)[None] - d[:, :, None] * d[:, None, :]  # onto the plane normal to each axis
    a, b = proj.sum(0), np.einsum("nij,nj->i", proj, o)
    if len(m) < 2 or np.linalg.cond(a) > 1e8:
        raise ValueError("the cameras' optical axes are (nearly) parallel: no point they look at")
    centre = np.linalg.solve(a, b)
    radius = float(np.median(np.linalg.norm(o - centre, axis=1))) / camera_ratio
    return centre, radius


def check_center(center: Any, nullable: bool = True) -> tuple[float, float, float]:
    """``center`` (``dataset.bound_center``, world units) as three finite floats."""
    try:
        c = tuple(float(v) for v in center)
        ok = len(c) == 3 and all(np.isfinite(c)) and not isinstance(center, str)
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ConfigError("dataset.bound_center", f"expected three finite numbers{' (or null: auto)' if nullable else ''}, "
                          f"got {center!r}")
    return c  # type: ignore[return-value]


#: how much a rendered dataset widens its bounding sphere (the sphere about the masks' hull, the
#: cameras' or the truth's extent): ``dataset.bound_margin``'s default for every kind that has one
BOUND_MARGIN = 1.15


def check_margin(margin: Any) -> float:
    """``margin`` (``dataset.bound_margin``: the factor a bounding sphere is widened by) as a
    finite float ≥ 1 (below 1 the sphere would cut into what it bounds)."""
    if isinstance(margin, bool) or not isinstance(margin, (int, float)) or not 1.0 <= float(margin) < float("inf"):
        raise ConfigError("dataset.bound_margin", f"must be a number ≥ 1, got {margin!r}")
    return float(margin)


def check_radius(radius: Any, nullable: bool = True) -> float:
    """``radius`` (``dataset.bound_radius``, world units) as a positive finite float."""
    if isinstance(radius, bool) or not isinstance(radius, (int, float)) or not 0 < float(radius) < float("inf"):
        raise ConfigError("dataset.bound_radius", f"must be positive and finite{' (or null: auto)' if nullable else ''}, "
                          f"got {radius!r}")
    return float(radius)


def resolve_bounds(center: Sequence[float] | None, radius: float | None, points: np.ndarray | None,
                   c2w: np.ndarray, camera_ratio: float, where: str) -> tuple[np.ndarray, float, str]:
    """The configured bounds where given, else from ``points``, else from the cameras; returns
    (centre, radius, how) with ``how`` one of ``config``, ``points``, ``cameras``. Errors name
    ``dataset.bound_center`` / ``dataset.bound_radius`` or ``where``."""
    how = []
    c = None if center is None else np.asarray(check_center(center), dtype=np.float64)
    r = None if radius is None else check_radius(radius)
    if c is None or r is None:
        try:
            if points is not None and len(points) >= 8:
                ac, ar = bounds_from_points(points)
                how.append("points")
            else:
                ac, ar = bounds_from_cameras(c2w, camera_ratio)
                how.append("cameras")
        except ValueError as e:
            raise ConfigError(where, f"{e}; give dataset.bound_center and dataset.bound_radius") from e
        c = ac if c is None else c
        r = ar if r is None else r
    return c, r, how[0] if how else "config"


def normalize_cameras(cameras: Sequence[Any], centre: np.ndarray, radius: float) -> tuple[list[Any], np.ndarray]:
    """The cameras in the frame where the sphere (``centre``, ``radius``) is the unit sphere at the
    origin, and the 4×4 similarity from that frame back to theirs (``x = radius·x' + centre``)."""
    import torch

    from sdfrecon.geometry.camera import Camera

    out = []
    for c in cameras:
        m = c.c2w.clone()
        m[:3, 3] = (m[:3, 3] - torch.as_tensor(centre, dtype=m.dtype)) / float(radius)
        out.append(Camera(c.width, c.height, c.fx, c.fy, c.cx, c.cy, m, c.distortion))
    back = np.eye(4)
    back[:3, :3] *= float(radius)
    back[:3, 3] = centre
    return out, back
