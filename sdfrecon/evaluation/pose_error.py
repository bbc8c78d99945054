"""How far estimated camera poses (structure-from-motion) are from the true ones, up to the similarity
every SfM world is free to differ by.

:func:`umeyama` fits the similarity ``x_true ≈ s·R·x_est + t`` to matched points by least squares
(Umeyama 1991, reflection excluded); :func:`pose_errors` fits it to the camera centres and reports,
per camera, the rotation error (the angle of ``R_true⁻¹ · R · R_est``, degrees) and the centre error
(the distance between the aligned and the true centre, in the true world's units).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def umeyama(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """The 4×4 similarity ``T`` (scale·rotation, translation) minimising Σ‖dst − T(src)‖² over
    matched points ``src``, ``dst`` (N, 3), N ≥ 3 not collinear. Raises ValueError otherwise."""
    a, b = np.asarray(src, np.float64).reshape(-1, 3), np.asarray(dst, np.float64).reshape(-1, 3)
    if len(a) != len(b) or len(a) < 3:
        raise ValueError(f"umeyama: need ≥ 3 matched points, got {len(a)} and {len(b)}")
    ma, mb = a.mean(0), b.mean(0)
    da, db = a - ma, b - mb
    var = float((da ** 2).sum()) / len(a)
    u, d, vt = np.linalg.svd(db.T @ da / len(a))
    if var < 1e-18 or d[1] < 1e-12 * max(d[0], 1e-300):
        raise ValueError("umeyama: the points are (nearly) collinear")
    s = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        s[2, 2] = -1.0
    r = u @ s @ vt
    scale = float(np.trace(np.diag(d) @ s)) / var
    t = np.eye(4)
    t[:3, :3] = scale * r
    t[:3, 3] = mb - scale * r @ ma
    return t


@dataclass
class PoseErrors:
    """Per-camera errors after alignment: ``rotation_deg`` (N,), ``centre`` (N,) in the true world's
    units, and ``true_from_est`` (4×4), the similarity that maps the estimated world onto the true one."""

    rotation_deg: np.ndarray
    centre: np.ndarray
    true_from_est: np.ndarray


def pose_errors(est_c2w: np.ndarray, true_c2w: np.ndarray) -> PoseErrors:
    """Errors of camera-to-world poses ``est_c2w`` (N, 4, 4, any world) against ``true_c2w``
    (N, 4, 4, matched by index; the same camera axes convention in both)."""
    e, g = np.asarray(est_c2w, np.float64), np.asarray(true_c2w, np.float64)
    t = umeyama(e[:, :3, 3], g[:, :3, 3])
    scale = float(np.cbrt(np.linalg.det(t[:3, :3])))
    r = t[:3, :3] / scale
    centres = e[:, :3, 3] @ t[:3, :3].T + t[:3, 3]
    rel = np.einsum("nji,jk,nkl->nil", g[:, :3, :3], r, e[:, :3, :3])  # R_trueᵀ · R · R_est
    # atan2(sin, cos): exact near 0° too, where arccos of the trace loses half the digits
    cos = (np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0
    sin = 0.5 * np.linalg.norm(np.stack([rel[:, 2, 1] - rel[:, 1, 2], rel[:, 0, 2] - rel[:, 2, 0],
                                         rel[:, 1, 0] - rel[:, 0, 1]], 1), axis=1)
    return PoseErrors(np.degrees(np.arctan2(sin, cos)), np.linalg.norm(centres - g[:, :3, 3], axis=1), t)
