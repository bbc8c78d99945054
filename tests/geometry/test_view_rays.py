"""A scan's view rays (sdfrecon/geometry/view_rays.py): noise measured from the points, free-space
samples on the segments, the voxels they cross, normals turned toward the sensor."""
from __future__ import annotations

import numpy as np
import torch

from sdfrecon.geometry.view_rays import ViewRays, estimate_noise


def plane_points(n: int = 6000, sigma: float = 0.0, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    p = np.c_[rng.uniform(-0.8, 0.8, (n, 2)), np.zeros(n)]
    p[:, 2] += rng.normal(0.0, sigma, n) if sigma else 0.0
    return p


def test_the_noise_estimate_follows_the_noise_across_the_surface():
    assert estimate_noise(plane_points()) < 1e-9
    for sigma in (0.002, 0.006):
        est = estimate_noise(plane_points(sigma=sigma))
        assert 0.7 * sigma < est < 1.3 * sigma, (sigma, est)


def test_samples_lie_on_the_trusted_part_of_their_segment_inside_the_box():
    p = plane_points(500)
    o = np.tile([0.0, 0.0, 3.0], (len(p), 1))                    # a sensor above, outside the box
    rays = ViewRays(p, o, stop=0.05)
    x = rays.sample(4000, torch.device("cpu")).double().numpy()
    assert (np.abs(x) <= 1.0 + 1e-6).all()                        # clipped to the box
    assert (x[:, 2] >= 0.05 * 0.93).all()          # stopped 0.05 short along rays at most 22° from the axis
    # the second half sits within a few stops of the point: the space just in front of the surface
    assert np.median(x[2000:, 2]) < 0.25 and np.median(x[:2000, 2]) > 0.3
    assert rays.usable == 1.0


def test_a_sensor_inside_the_noise_gives_no_segment():
    p = plane_points(100)
    rays = ViewRays(p, p + [0.0, 0.0, 0.01], stop=0.05)
    assert rays.usable == 0.0


def test_crossed_voxels_are_those_the_segments_pass_through():
    p = np.array([[0.5, 0.0, 0.0]])
    o = np.array([[-3.0, 0.0, 0.0]])                              # along +x through the box's centre
    grid = ViewRays(p, o, stop=0.0625).crossed(16)
    ii, jj, kk = np.nonzero(grid)
    assert set(jj) <= {7, 8} and set(kk) <= {7, 8}                # one row of voxels (on a voxel edge)
    assert ii.min() == 0 and ii.max() == 11                       # from the box's face to 1/16 before x = 0.5


def test_orient_turns_normals_toward_their_sensor():
    p = plane_points(50)
    o = np.where(np.arange(50)[:, None] % 2 == 0, [0.0, 0.0, 2.0], [0.0, 0.0, -2.0])
    rays = ViewRays(p, o, stop=0.01)
    n = rays.orient(np.tile([0.0, 0.0, 1.0], (50, 1)))
    assert np.array_equal(np.sign(n[:, 2]), np.where(np.arange(50) % 2 == 0, 1.0, -1.0))


def test_behind_samples_continue_the_ray_past_its_point():
    p = plane_points(300)
    o = np.tile([0.0, 0.0, 3.0], (len(p), 1))
    rays = ViewRays(p, o, stop=0.05)
    x = rays.behind(2000, torch.device("cpu"), depth=0.2).double().numpy()
    assert (x[:, 2] <= 1e-6).all() and (x[:, 2] >= -0.2 - 1e-6).all()   # below the plane, within the depth
    assert x[:, 2].min() < -0.15 and x[:, 2].max() > -0.05               # spread over it
