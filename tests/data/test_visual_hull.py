"""The masks' visual hull (sdfrecon/data/visual_hull.py): what it keeps, what it carves, its
signed distance and its bound."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from sdfrecon.config.errors import ConfigError
from sdfrecon.data.visual_hull import visual_hull
from sdfrecon.geometry.camera import Camera
from sdfrecon.geometry.poses import fibonacci_poses

#: two balls apart (world units): a scene of two separate parts with empty space between them
BALLS = [((0.45, 0.0, 0.0), 0.2), ((-0.45, 0.1, 0.0), 0.15)]


def _cameras(n: int = 24, size: int = 48) -> list[Camera]:
    return [Camera.from_fov(size, size, 40.0, p) for p in fibonacci_poses(n, 3.5)]


def _masks(cams: list[Camera]) -> torch.Tensor:
    """Exact coverage of the balls (a pixel's centre ray hits one)."""
    out = []
    for c in cams:
        o, d = c.rays(dtype=torch.float64)
        hit = torch.zeros(o.shape[0], dtype=torch.bool)
        for centre, r in BALLS:
            oc = o - torch.tensor(centre, dtype=torch.float64)
            b = (oc * d).sum(-1)
            hit |= b * b - ((oc * oc).sum(-1) - r * r) >= 0
        out.append(hit.reshape(c.height, c.width).float())
    return torch.stack(out)


def _inside_balls(p: np.ndarray) -> np.ndarray:
    return np.any([np.linalg.norm(p - np.array(c), axis=1) < r for c, r in BALLS], axis=0)


def test_the_hull_holds_every_part_and_carves_the_space_between():
    cams = _cameras()
    hull = visual_hull(cams, _masks(cams), (0.0, 0.0, 0.0), 1.0, resolution=48)
    r = hull.resolution
    lin = np.linspace(-1, 1, r)
    pts = np.stack(np.meshgrid(lin, lin, lin, indexing="ij"), -1).reshape(-1, 3)
    inside = hull.inside.reshape(-1)
    truth = _inside_balls(pts)
    assert inside[truth].all()                     # conservative: no point of the object is carved
    assert inside.sum() < 3.0 * truth.sum()        # a pixel's dilation (here 5% of the box) wider
    strict = visual_hull(cams, _masks(cams), (0.0, 0.0, 0.0), 1.0, resolution=48, min_votes=1, dilate_px=0)
    # without the dilation the hull is tight but cuts into the object where a voxel's pixel centre
    # misses it: why the default dilates by a pixel
    assert 0.6 * truth.sum() < strict.inside.sum() < 1.2 * truth.sum()
    assert not strict.inside.reshape(-1)[truth].all()
    between = np.argmin(np.linalg.norm(pts - [0.0, 0.05, 0.0], axis=1))
    assert not inside[between]                     # the two parts stay apart
    d = hull.signed_distance()
    idx = lambda p: tuple(np.round((np.array(p) + 1) / hull.spacing).astype(int))  # noqa: E731
    assert d[idx(BALLS[0][0])] < -0.1 and d[idx(BALLS[1][0])] < -0.08   # deep inside each ball
    assert d[idx((0.0, 0.05, 0.0))] > 0.1 and d[idx((0.0, 0.0, 0.9))] > 0.5
    c, rad = hull.bounding_sphere(margin=1.0)      # about both balls, not the whole box
    assert np.linalg.norm(c - [0.0, 0.05, 0.0]) < 0.1 and 0.6 < rad < 0.8


def test_one_bad_mask_does_not_carve_the_object_with_two_votes():
    cams = _cameras()
    masks = _masks(cams)
    masks[3] = 0.0  # a mask that lost the object
    strict = visual_hull(cams, masks, (0.0, 0.0, 0.0), 1.0, resolution=32, min_votes=1)
    voted = visual_hull(cams, masks, (0.0, 0.0, 0.0), 1.0, resolution=32, min_votes=2)
    assert not strict.inside.any()
    lin = np.linspace(-1, 1, 32)
    pts = np.stack(np.meshgrid(lin, lin, lin, indexing="ij"), -1).reshape(-1, 3)
    assert voted.inside.reshape(-1)[_inside_balls(pts)].all()  # every point of the object kept
    with pytest.raises(ConfigError, match="visual hull is empty"):
        strict.signed_distance()


def test_a_one_pixel_leg_survives_the_dilation():
    """A rod thinner than a pixel, each view's mask the pixels its axis projects into at 0.3
    coverage (what a sub-pixel rod leaves in a soft mask): the threshold and the dilation keep it
    in the hull, and little else."""
    cams = _cameras(16, 64)
    axis = torch.zeros(2001, 3, dtype=torch.float64)
    axis[:, 2] = torch.linspace(-0.5, 0.5, 2001)
    masks = []
    for c in cams:
        uv = c.project(axis).floor().long()
        m = torch.zeros(c.height, c.width)
        ok = (uv[:, 0] >= 0) & (uv[:, 0] < c.width) & (uv[:, 1] >= 0) & (uv[:, 1] < c.height)
        m[uv[ok, 1], uv[ok, 0]] = 0.3
        masks.append(m)
    hull = visual_hull(cams, torch.stack(masks), (0.0, 0.0, 0.0), 1.0, resolution=64)
    lin = np.linspace(-1, 1, 64)
    on_axis = [np.argmin(abs(lin - z)) for z in (-0.4, -0.2, 0.0, 0.2, 0.4)]
    centre = np.argmin(abs(lin))
    assert all(hull.inside[centre, centre, k] or hull.inside[centre - 1, centre - 1, k] for k in on_axis)
    assert not hull.inside[:, :, np.argmin(abs(lin - 0.7))].any()  # nothing beyond the rod's end
    assert hull.fraction < 0.005


def test_bad_input_is_named():
    cams = _cameras(4, 8)
    with pytest.raises(ConfigError, match="one mask per camera"):
        visual_hull(cams, torch.zeros(3, 8, 8), (0, 0, 0), 1.0)
    with pytest.raises(ConfigError, match="resolution"):
        visual_hull(cams, torch.zeros(4, 8, 8), (0, 0, 0), 1.0, resolution=4)
