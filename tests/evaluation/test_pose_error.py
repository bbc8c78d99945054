"""Pose errors up to a similarity (sdfrecon/evaluation/pose_error.py): Umeyama's fit recovers a known
similarity, and the rotation and centre errors measure what was done to the poses."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sdfrecon.evaluation.pose_error import pose_errors, umeyama


def _similarity(rng, scale: float) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = scale * Rotation.random(random_state=rng.integers(1 << 30)).as_matrix()
    t[:3, 3] = rng.normal(0, 3, 3)
    return t


def test_umeyama_recovers_a_similarity():
    rng = np.random.default_rng(0)
    p = rng.normal(size=(20, 3))
    t = _similarity(rng, 2.5)
    q = p @ t[:3, :3].T + t[:3, 3]
    np.testing.assert_allclose(umeyama(p, q), t, atol=1e-9)
    with pytest.raises(ValueError, match="collinear"):
        umeyama(np.outer(np.arange(5.0), [1, 2, 3]), np.outer(np.arange(5.0), [1, 0, 0]))
    with pytest.raises(ValueError, match="≥ 3"):
        umeyama(p[:2], q[:2])


def test_pose_errors_are_zero_up_to_a_similarity_and_measure_a_perturbation():
    rng = np.random.default_rng(1)
    true = np.stack([np.eye(4)] * 12)
    for m in true:
        m[:3, :3] = Rotation.random(random_state=rng.integers(1 << 30)).as_matrix()
        m[:3, 3] = rng.normal(0, 2, 3)
    s = _similarity(rng, 0.3)  # the SfM world: true = s(est)
    inv = np.linalg.inv(s)
    est = np.stack([inv @ m for m in true])
    est[:, :3, :3] /= np.cbrt(np.linalg.det(est[0, :3, :3]))  # rotations stay rotations
    e = pose_errors(est, true)
    assert e.rotation_deg.max() < 1e-6 and e.centre.max() < 1e-9
    est[4, :3, :3] = est[4, :3, :3] @ Rotation.from_euler("z", 2.0, degrees=True).as_matrix()
    e = pose_errors(est, true)
    assert math.isclose(e.rotation_deg[4], 2.0, abs_tol=1e-6) and np.delete(e.rotation_deg, 4).max() < 1e-6
