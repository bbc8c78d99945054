"""What a scan's sensors could not see (sdfrecon/geometry/visibility.py): shadows, rays seen
through, grazing losses, the carving's walls, the moving sensor refused, the enclosure that tells
a solid's unseen inside from a plate's unseen shadow."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial import cKDTree

from sdfrecon.geometry.carving import OutsideCarving, scan_carving
from sdfrecon.geometry.view_rays import ViewRays
from sdfrecon.geometry.visibility import (DIRECTIONS, MAX_SENSORS, enclosure, hidden_voxels, opposite_pairs, ray_hits,
                                          sensors_of, voxel_centres)

R = 32


def _scan(boxes: list[tuple[np.ndarray, np.ndarray]], sensor: np.ndarray, target: np.ndarray,
          fov: float = 0.5, n: int = 160) -> tuple[np.ndarray, np.ndarray]:
    """An exact depth scan of axis-aligned ``boxes`` (lo, hi) from ``sensor`` (3,) looking at
    ``target`` (3,): the nearest hit of each of n × n pinhole rays over ``fov`` rad; returns the
    points (M, 3) and their origins (M, 3)."""
    f = target - sensor
    f /= np.linalg.norm(f)
    u = np.cross(f, [0.0, 0.0, 1.0] if abs(f[2]) < 0.9 else [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(f, u)
    t = np.tan(np.linspace(-fov / 2, fov / 2, n))
    d = f + t[:, None, None] * u + t[None, :, None] * v
    d = (d / np.linalg.norm(d, axis=-1, keepdims=True)).reshape(-1, 3)
    best = np.full(len(d), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        for lo, hi in boxes:
            a, b = (lo - sensor) / d, (hi - sensor) / d
            near = np.nanmax(np.minimum(a, b), axis=1)
            far = np.nanmin(np.maximum(a, b), axis=1)
            ok = (near <= far) & (near > 0)
            best = np.where(ok & (near < best), near, best)
    hit = np.isfinite(best)
    p = sensor + d[hit] * best[hit, None]
    return p, np.tile(sensor, (len(p), 1))


def _scans(boxes, sensors, target=np.zeros(3)):
    parts = [_scan(boxes, np.asarray(s, float), target) for s in sensors]
    return np.concatenate([p for p, _ in parts]), np.concatenate([o for _, o in parts])


def _at(grid: np.ndarray, x) -> np.ndarray:
    """The grid's values at points x (M, 3) in [-1, 1]³."""
    ijk = np.floor((np.asarray(x, float) + 1) * (grid.shape[0] / 2)).astype(int)
    return grid[ijk[:, 0], ijk[:, 1], ijk[:, 2]]


BLOCK = (np.array([-0.4, -0.4, -0.3]), np.array([0.4, 0.4, 0.2]))
ABOVE = [(3.0 * np.cos(a) * np.cos(e), 3.0 * np.sin(a) * np.cos(e), 3.0 * np.sin(e))
         for a, e in zip(np.radians([0, 72, 144, 216, 288]), np.radians([15, 40, 25, 60, 30]))]


def _spacing(p: np.ndarray) -> float:
    return float(np.median(cKDTree(p).query(p, k=2)[0][:, 1]))


def test_a_solid_seen_from_above_has_its_interior_hidden_and_the_space_above_not():
    p, o = _scans([BLOCK], ABOVE)
    assert p[:, 2].min() > BLOCK[0][2] + 1e-6  # the bottom face is never seen
    h = hidden_voxels(p, o, R, _spacing(p), margin=3 ** 0.5 / R)
    assert h.shape == (R, R, R)
    inner = [[0.0, 0.0, 0.0], [0.25, -0.2, -0.2], [-0.3, 0.3, 0.1]]
    assert _at(h, inner).all()
    assert not _at(h, [[0.0, 0.0, 0.6], [0.0, 0.8, 0.4], [0.8, 0.0, 0.0]]).any()  # above, beside


def test_the_carvings_flood_leaks_through_the_unseen_side_unless_the_hidden_voxels_wall_it():
    p, o = _scans([BLOCK], ABOVE)
    tree, s = cKDTree(p), _spacing(p)
    inner = torch.tensor([[0.0, 0.0, 0.0], [0.2, -0.2, -0.15]])
    leaky = OutsideCarving(tree, clearance=5 * s, resolution=R)
    assert leaky.outside(inner).all()  # the open bottom lets the flood into the solid
    walled = OutsideCarving(tree, clearance=5 * s, resolution=R,
                            blocked=hidden_voxels(p, o, R, s, margin=3 ** 0.5 / R))
    assert not walled.outside(inner).any()
    assert walled.outside(torch.tensor([[0.0, 0.0, 0.7], [0.9, 0.9, 0.9]])).all()


def test_a_ray_that_went_on_to_a_point_clears_the_shadow_it_crossed():
    """A table top seen from overhead shadows the space under it; a sensor at the height of that
    space sees through it to a wall beyond, so it is not hidden."""
    top = (np.array([-0.5, -0.5, 0.3]), np.array([0.5, 0.5, 0.35]))
    wall = (np.array([0.6, -0.6, -0.6]), np.array([0.7, 0.6, 0.4]))
    under = [[0.0, 0.0, 0.0], [-0.2, 0.1, -0.1]]
    p, o = _scans([top, wall], [(0.0, 0.0, 3.0)])
    m = 3 ** 0.5 / R
    assert _at(hidden_voxels(p, o, R, _spacing(p), m), under).all()
    p2, o2 = _scans([top, wall], [(0.0, 0.0, 3.0), (-3.0, 0.0, -0.05)], target=np.array([0.0, 0.0, -0.05]))
    assert not _at(hidden_voxels(p2, o2, R, _spacing(p2), m), under).any()


def test_a_lost_grazing_return_is_not_taken_for_background():
    """A sensor 5° above the horizon loses its returns off the top face (85° from its normal,
    as simulated scans do past 80°): it says nothing about what lies behind that band, and the
    interior stays hidden; that sensor alone still hides what lies behind the side face it saw."""
    low = np.array([3.0 * np.cos(np.radians(5)), 0.0, 3.0 * np.sin(np.radians(5))])
    p, o = _scans([BLOCK], ABOVE + [tuple(low)])
    m = 3 ** 0.5 / R
    inner = [[0.0, 0.0, 0.0], [0.1, 0.1, 0.1], [-0.2, 0.2, 0.15]]
    grazing = (o == low).all(1) & (p[:, 2] > 0.2 - 1e-6)
    assert grazing.sum() > 50
    assert _at(hidden_voxels(p[~grazing], o[~grazing], R, _spacing(p), m), inner).all()
    only_low = (o == low).all(1) & ~grazing
    h = hidden_voxels(p[only_low], o[only_low], R, _spacing(p), m)
    assert _at(h, [[0.0, 0.0, -0.1]]).all()  # behind its side face


def test_a_moving_sensor_gives_no_images():
    p = np.random.default_rng(0).uniform(-0.5, 0.5, size=(MAX_SENSORS + 1, 3))
    assert hidden_voxels(p, p * 3.0, R, 0.05, 0.05) is None
    s, which = sensors_of(np.repeat(np.eye(3), 4, axis=0))
    assert len(s) == 3 and which.shape == (12,)


def test_voxel_centres_follow_the_ij_grid():
    c = voxel_centres(4)
    assert c.shape == (64, 3)
    assert np.allclose(c[0], [-0.75, -0.75, -0.75]) and np.allclose(c[1], [-0.75, -0.75, -0.25])


def test_blocked_of_the_wrong_shape_is_refused():
    p, _ = _scans([BLOCK], ABOVE[:1])
    with pytest.raises(ValueError, match="blocked voxels"):
        OutsideCarving(cKDTree(p), clearance=0.1, resolution=R, blocked=np.zeros((8, 8, 8), bool))


def test_scan_carving_walls_the_flood_and_adds_the_crossed_voxels_only_when_asked():
    p, o = _scans([BLOCK], ABOVE)
    s = _spacing(p)
    rays = ViewRays(p, o, stop=3 * s)
    inner = torch.tensor([[0.0, 0.0, 0.0]])
    walled, crossed = scan_carving(cKDTree(p), 5 * s, R, rays, s, s, block_hidden=True)
    assert walled.blocked is not None and not walled.outside(inner).any()
    assert crossed is not None and walled.grid[crossed].all()
    leaky, none = scan_carving(cKDTree(p), 5 * s, R, rays, s, s, block_hidden=False, carve_rays=False)
    assert leaky.blocked is None and none is None and leaky.outside(inner).all()
    assert scan_carving(cKDTree(p), 5 * s, R, None, s, s)[1] is None
    assert scan_carving(cKDTree(p), 5 * s, R, rays, s, s)[0].blocked is not None  # walls by default
    kept, asked = scan_carving(cKDTree(p), 5 * s, R, rays, s, s, block_hidden=True, carve_rays=False, want_crossed=True)
    assert asked is not None and asked.any() and (asked == crossed).all()
    above = torch.tensor([[0.0, 0.0, 0.8]])
    assert _at(kept.blocked, inner.numpy()).all() and not kept.outside(inner).any()  # walled, not flooded
    assert not _at(walled.blocked, above.numpy()).any() and walled.outside(above).all()


def test_with_no_unknown_band_every_missing_return_is_background():
    """unknown_pixels=0: the pixels the low sensor lost off the top face count as background, so
    the interior they look into is seen and no longer hidden (scipy's 0 iterations would dilate
    the whole image instead)."""
    low = np.array([3.0 * np.cos(np.radians(5)), 0.0, 3.0 * np.sin(np.radians(5))])
    p, o = _scans([BLOCK], ABOVE + [tuple(low)])
    keep = ~((o == low).all(1) & (p[:, 2] > 0.2 - 1e-6))
    m = 3 ** 0.5 / R
    banded = hidden_voxels(p[keep], o[keep], R, _spacing(p), m)
    bare = hidden_voxels(p[keep], o[keep], R, _spacing(p), m, unknown_pixels=0)
    assert bare.sum() < banded.sum()
    assert not bare[banded].all()


def _shell(lo: int, hi: int, bottom: bool = True) -> np.ndarray:
    """The faces of the voxel box [lo, hi]³ of an R³ grid (without the bottom face z = lo if not ``bottom``)."""
    s = np.zeros((R, R, R), bool)
    s[lo:hi + 1, lo:hi + 1, lo:hi + 1] = True
    s[lo + 1:hi, lo + 1:hi, lo + 1:hi] = False
    if not bottom:
        s[lo + 1:hi, lo + 1:hi, lo] = False
    return s


def test_enclosure_of_a_closed_box_an_open_dome_and_a_plates_shadow():
    """Inside a closed shell every ray meets it; inside a dome open below most do (all but those
    leaving through the opening); under a wide plate only the rays that climb (9 of 26) do, and
    far from everything none."""
    every = np.ones((R, R, R), bool)
    assert DIRECTIONS.shape == (26, 3) and len({tuple(d) for d in DIRECTIONS}) == 26
    box = enclosure(_shell(8, 23), every)
    assert box[16, 16, 16] == 1.0 and box[12, 20, 9] == 1.0
    dome = enclosure(_shell(8, 23, bottom=False), every)
    assert 0.6 < dome[16, 16, 16] < 1.0
    plate = np.zeros((R, R, R), bool)
    plate[2:30, 2:30, 20] = True
    under = enclosure(plate, every)
    assert under[16, 16, 14] == pytest.approx(9 / 26)
    assert under[16, 16, 26] == pytest.approx(9 / 26)  # above it: the rays that fall
    assert enclosure(np.zeros((R, R, R), bool), every).max() == 0.0


def test_opposite_pairs_tell_a_solids_inside_from_the_wedge_under_a_plate_beside_a_wall():
    """Inside a closed shell all 13 lines meet it both ways, inside a dome open below 12 (not the
    vertical); under a plate none. Under a plate beside a wall (the root of a wing on a body) 15
    of the 26 rays meet a face, more than half, but only the 3 lines slanting down to the wall
    meet faces both ways."""
    every = np.ones((R, R, R), bool)
    assert opposite_pairs(ray_hits(_shell(8, 23), every))[16, 16, 16] == 13
    assert opposite_pairs(ray_hits(_shell(8, 23, bottom=False), every))[16, 16, 16] == 12
    plate = np.zeros((R, R, R), bool)
    plate[2:30, 2:30, 20] = True
    assert opposite_pairs(ray_hits(plate, every))[16, 16, 14] == 0
    wedge = plate.copy()
    wedge[8, 2:30, 2:21] = True
    hits = ray_hits(wedge, every)
    assert hits.shape == (26, R, R, R) and hits.mean(0)[16, 16, 14] == pytest.approx(15 / 26)
    assert opposite_pairs(hits)[16, 16, 14] == 3 and opposite_pairs(hits)[10, 16, 17] == 3
    assert np.allclose(enclosure(wedge, every), hits.mean(0))


def test_a_ray_that_enters_a_seen_voxel_is_open():
    """The rays meet the shell only through transparent (hidden) voxels: with the inside of the box
    seen, a voxel next to a face is enclosed by that face alone."""
    shell = _shell(8, 23)
    hidden = np.zeros((R, R, R), bool)
    e = enclosure(shell, hidden)
    assert e[9, 16, 16] == pytest.approx(9 / 26)  # the 9 rays whose first step lands on the face x = 8
    assert e[16, 16, 16] == 0.0
    with pytest.raises(ValueError, match="same"):
        enclosure(shell, hidden[:8])


def _block_and_plate() -> tuple[np.ndarray, float, ViewRays]:
    """A block and a wide thin plate beside it, scanned from above: the points, their spacing, the rays."""
    plate = (np.array([-0.9, -0.9, 0.55]), np.array([0.9, -0.45, 0.6]))
    block = (np.array([-0.4, 0.0, -0.3]), np.array([0.4, 0.8, 0.2]))
    p, o = _scans([block, plate], ABOVE)
    s = _spacing(p)
    return p, s, ViewRays(p, o, stop=3 * s)


def _near_walls(p: np.ndarray, s: float, rays: ViewRays, mode: str):
    """The scan's carving with enclosed walls, the bound lifted within 0.15, ``near_walls=mode``."""
    return scan_carving(cKDTree(p), 5 * s, R, rays, s, s, block_hidden=True, hidden_enclosed=0.5, carve_rays=False,
                        bound_depth=0.15, near_walls=mode)[0]


def _band(p: np.ndarray, s: float) -> np.ndarray:
    """(R, R, R) bool: the voxels within the carving's clearance (5 spacings, at least a voxel) of the data."""
    return cKDTree(p).query(voxel_centres(R))[0].reshape(R, R, R) <= max(5 * s, 2.0 / R)


def test_the_shadow_of_a_plate_is_released_from_the_walls_but_not_a_solids_inside():
    """A block and a wide thin plate scanned from above: every hidden voxel a wall
    (hidden_enclosed=0) keeps the flood from the plate's shadow; at 0.5 the shadow is flooded,
    the block's inside stays walled."""
    p, s, rays = _block_and_plate()
    every, _ = scan_carving(cKDTree(p), 5 * s, R, rays, s, s, block_hidden=True, hidden_enclosed=0, carve_rays=False)
    enclosed, _ = scan_carving(cKDTree(p), 5 * s, R, rays, s, s, block_hidden=True, hidden_enclosed=0.5,
                               carve_rays=False)
    c = voxel_centres(R).reshape(R, R, R, 3)
    shadow = (c[..., 1] < -0.5) & (c[..., 1] > -0.85) & (c[..., 2] < 0.5) & (np.abs(c[..., 0]) < 0.8)
    inside = (np.abs(c[..., 0]) < 0.35) & (c[..., 1] > 0.05) & (c[..., 1] < 0.75) & (np.abs(c[..., 2] + 0.05) < 0.2)
    walled = every.blocked & shadow
    assert walled.sum() > 100 and not every.grid[walled].any()        # the low sensors see under its rim only
    assert not (enclosed.blocked & shadow).any() and enclosed.grid[shadow].all()
    assert every.blocked[inside].all() and enclosed.blocked[inside].all()
    assert not every.grid[inside].any() and not enclosed.grid[inside].any()
    assert enclosed.blocked.sum() < every.blocked.sum()


def test_the_open_shadow_is_the_hidden_space_left_unwalled_and_caps_the_bound_there():
    """A block and a plate seen from above: the open shadow is exactly the hidden voxels the
    enclosure released from the walls, under the plate and not in the block's walled inside;
    hidden_terms caps the bound there alone (inf elsewhere), says nothing is unbounded without
    bound_depth, and a carving without sensors has no shadow."""
    p, s, rays = _block_and_plate()
    kw = dict(block_hidden=True, carve_rays=False)
    every, _ = scan_carving(cKDTree(p), 5 * s, R, rays, s, s, hidden_enclosed=0, **kw)
    carving, _ = scan_carving(cKDTree(p), 5 * s, R, rays, s, s, hidden_enclosed=0.5, **kw)
    assert (carving.shadow == (every.blocked & ~carving.blocked)).all() and (every.shadow == 0).all()
    c = voxel_centres(R).reshape(R, R, R, 3)
    under = (c[..., 1] < -0.45) & (c[..., 2] < 0.55) & (np.abs(c[..., 0]) < 0.9)
    inside = (np.abs(c[..., 0]) < 0.35) & (c[..., 1] > 0.05) & (c[..., 1] < 0.75) & (np.abs(c[..., 2] + 0.05) < 0.2)
    assert (carving.shadow & under).sum() > 100 and not carving.shadow[inside].any()
    x_shadow = c[tuple(np.argwhere(carving.shadow & under)[0])]
    x = torch.tensor(np.stack([x_shadow, [0.0, 0.4, -0.05], [0.0, -0.7, 0.9], [0.0, 0.0, 1.5]]), dtype=torch.float32)
    assert carving.in_shadow(x).tolist() == [True, False, False, False]  # under the plate, in the block, above, beyond
    terms = carving.hidden_terms(x, 0.02)
    assert terms["unknown"] is None and terms["cap"].tolist() == [pytest.approx(0.02)] + [float("inf")] * 3
    assert carving.hidden_terms(x, None)["cap"] is None
    assert OutsideCarving(cKDTree(p), 5 * s, R).in_shadow(x).tolist() == [False] * 4


def test_the_bound_is_lifted_only_in_walls_within_bound_depth_of_the_data():
    """bound_depth: 0 keeps the free-space bound in every wall, inf lifts it in all of them, 0.15
    only within 0.15 of the data (the block's deep inside keeps it, the rim under its faces not)."""
    p, o = _scans([BLOCK], ABOVE)
    s = _spacing(p)
    rays = ViewRays(p, o, stop=3 * s)
    deep, rim = torch.tensor([[0.0, 0.0, -0.1]]), torch.tensor([[0.0, 0.0, 0.12]])
    kw = dict(block_hidden=True, hidden_enclosed=0.5, carve_rays=False)
    bounded, _ = scan_carving(cKDTree(p), 5 * s, R, rays, s, s, **kw)
    assert bounded.unbounded is None and not bounded.unbound(deep).any()
    lifted, _ = scan_carving(cKDTree(p), 5 * s, R, rays, s, s, bound_depth=np.inf, **kw)
    assert (lifted.unbounded == lifted.blocked).all() and lifted.unbound(torch.cat([deep, rim])).all()
    part, _ = scan_carving(cKDTree(p), 5 * s, R, rays, s, s, bound_depth=0.15, **kw)
    assert part.unbound(rim).all() and not part.unbound(deep).any()
    assert not (part.unbounded & ~part.blocked).any() and 0 < part.unbounded.sum() < part.blocked.sum()


def test_near_walls_bounded_keeps_the_bound_in_the_walls_within_the_clearance():
    """near_walls=bounded: the walls within the clearance of the data (where a plate's unseen
    underside lies) keep the bound; those between it and bound_depth are still lifted, and the
    walls and the flood are the same."""
    p, o = _scans([BLOCK], ABOVE)
    s = _spacing(p)
    rays = ViewRays(p, o, stop=3 * s)
    part, near = (_near_walls(p, s, rays, m) for m in ("lifted", "bounded"))
    assert (near.blocked == part.blocked).all() and (near.grid == part.grid).all()
    band = _band(p, s)
    assert (part.unbounded & band).sum() > 10                 # lifted there by default (lifted)
    assert not (near.unbounded & band).any()
    assert (near.unbounded == (part.unbounded & ~band)).all() and near.unbounded.any()
    for x in np.argwhere(part.unbounded & band)[:3]:
        xt = torch.as_tensor(voxel_centres(R).reshape(R, R, R, 3)[tuple(x)][None], dtype=torch.float32)
        assert part.unbound(xt).all() and not near.unbound(xt).any()


def test_near_walls_shadow_lifts_the_bound_over_a_solids_inside_not_under_a_plate():
    """near_walls=shadow: a block and a plate seen from above; the band under the block's top
    borders its walled inside and stays lifted, the band under the plate (its open shadow
    below) keeps the bound."""
    p, s, rays = _block_and_plate()
    lifted, shadow = (_near_walls(p, s, rays, m) for m in ("lifted", "shadow"))
    assert (shadow.blocked == lifted.blocked).all() and (shadow.grid == lifted.grid).all()
    c, band = voxel_centres(R).reshape(R, R, R, 3), _band(p, s)
    under_plate = band & (c[..., 1] < -0.5) & (c[..., 1] > -0.85) & (c[..., 2] < 0.55) & (np.abs(c[..., 0]) < 0.8)
    under_top = band & (np.abs(c[..., 0]) < 0.3) & (c[..., 1] > 0.1) & (c[..., 1] < 0.7) & (c[..., 2] < 0.2)
    assert (lifted.unbounded & under_plate).sum() >= 3 and not (shadow.unbounded & under_plate).any()
    assert (lifted.unbounded & under_top).sum() > 5
    assert (shadow.unbounded & under_top).sum() == (lifted.unbounded & under_top).sum()
    assert not (shadow.unbounded & ~lifted.unbounded).any()


def test_near_walls_layer_bounds_only_the_layer_over_a_plates_open_shadow():
    """near_walls=layer: under a plate seen from above, the layer of walls just beyond the band
    (next to the flooded shadow) keeps the bound; the band itself and the block's inside stay
    lifted as by default."""
    p, s, rays = _block_and_plate()
    lifted, layer = (_near_walls(p, s, rays, m) for m in ("lifted", "layer"))
    c, band = voxel_centres(R).reshape(R, R, R, 3), _band(p, s)
    under = (c[..., 1] < -0.5) & (c[..., 1] > -0.85) & (c[..., 2] < 0.55) & (np.abs(c[..., 0]) < 0.8)
    assert (lifted.unbounded & under & ~band).sum() > 10 and not (layer.unbounded & under & ~band).any()
    assert ((layer.unbounded & band) == (lifted.unbounded & band)).all()
    inside = (np.abs(c[..., 0]) < 0.3) & (c[..., 1] > 0.1) & (c[..., 1] < 0.7) & (c[..., 2] < 0.2)
    kept = (layer.unbounded & inside).sum()                  # the block's layer at its faces is bounded too
    assert not (layer.unbounded & ~lifted.unbounded).any() and kept >= 0.6 * (lifted.unbounded & inside).sum() > 0
