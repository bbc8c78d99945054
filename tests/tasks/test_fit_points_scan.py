"""``task=fit_points`` on points with sensor origins (a scan): the origins orient the estimated
normals and give free-space samples on the view segments; unseen surface and the plates'
thickness are reported (sdfrecon/tasks/fit_points.py, sdfrecon/geometry/view_rays.py)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from sdfrecon.config.errors import ConfigError
from sdfrecon.data.scan_io import write_scan
from sdfrecon.geometry.carving import in_voxels
from sdfrecon.tasks.fit_points import build_fitter
from sdfrecon.tasks.points_settings import PointTrainSettings
from tests.tasks.test_fit_points import cfg_for as points_cfg


def half_sphere_scan(tmp_path: Path, n: int = 3000) -> Path:
    """Points on the cap of a unit sphere a sensor above sees (its sensor in the .ply)."""
    v = np.random.default_rng(0).normal(size=(4 * n, 3))
    p = v / np.linalg.norm(v, axis=1, keepdims=True)
    p = p[p[:, 2] > 0.3][:n]   # what a sensor at z = 4 sees of the unit sphere (z > 1/4), off its rim
    path = tmp_path / "dome.ply"
    write_scan(path, p, origins=np.tile([0.0, 0.0, 4.0], (len(p), 1)))
    return path


def cfg_for(path: Path, *extra: str):
    """The points fit's test config (tests/tasks/test_fit_points.py) on every point of ``path``."""
    return points_cfg(path, "dataset.split=none", *extra)


def test_origins_orient_the_estimated_normals_and_give_the_ray_term(tmp_path):
    f = build_fitter(cfg_for(half_sphere_scan(tmp_path)), torch.device("cpu"))
    assert f.rays is not None and f.oriented and f.noise is not None
    n, p = f.normals.numpy(), f.points.numpy() - f.norm.to_net(np.zeros((1, 3)))  # from the sphere's centre
    assert ((n * p).sum(1) / np.linalg.norm(p, axis=1) > 0.9).mean() > 0.98      # outward on the dome
    assert f.eikonal_factor() == 1.0                      # oriented normals hold the gradient
    losses = f.step()
    assert "rays" in losses and np.isfinite(losses["rays"]) and "behind" in losses and np.isfinite(losses["behind"])
    # the free voxels the segments cross were added to the carving grid
    crossed = f.rays.crossed(f.carving.resolution) & f.carving.free
    assert f.carving.grid[crossed].all()
    # the grid of offsets moves on a scan, near the data only, and is kept smooth
    grid = f.model.residual
    assert grid.is_on and 0 < grid.support_share() < 0.2 and "residual" in losses
    assert not build_fitter(cfg_for(half_sphere_scan(tmp_path), "task.train.scan.residual=false"),
                            torch.device("cpu")).model.residual.is_on


def test_the_space_under_a_dome_seen_from_above_is_hidden_and_walls_the_carvings_flood(tmp_path):
    """One sensor above a dome: beneath it nothing was seen, so with block_hidden (the default) the
    flood from the box's open underside is walled there instead of running up into the dome; with
    hidden_bound false the free-space bound leaves those voxels alone, and by default it does so
    within bound_depth spacings of the data only."""
    path = half_sphere_scan(tmp_path)
    f = build_fitter(cfg_for(path, "task.train.scan.bound_depth=0"), torch.device("cpu"))
    under, above = f.norm.to_net(np.array([[0.0, 0.0, 0.6]])), f.norm.to_net(np.array([[0.0, 0.0, 1.6]]))
    x = torch.as_tensor(np.concatenate([under, above]), dtype=torch.float32)
    assert f.carving.blocked is not None and 0 < f.describe_scan()["hidden_frac"] < 0.5
    assert in_voxels(torch.as_tensor(f.carving.blocked), x).tolist() == [True, False]
    assert f.carving.outside(x).tolist() == [False, True]
    assert f._hidden(x)["unknown"] is None  # hidden_bound true: every sample bounded
    leaky = build_fitter(cfg_for(path, "task.train.scan.block_hidden=false"), torch.device("cpu"))
    assert leaky.carving.blocked is None and "hidden_frac" not in leaky.describe_scan()
    assert leaky.carving.outside(x).tolist() == [True, True]  # the flood ran in under the dome
    g = build_fitter(cfg_for(path, "task.train.scan.hidden_bound=false"), torch.device("cpu"))
    assert g._hidden(x)["unknown"].tolist() == [True, False]
    assert np.isfinite(g.step()["free_space"])
    d = build_fitter(cfg_for(path), torch.device("cpu"))  # the default: unbound near the data only
    assert d.carving.unbounded is not None and 0 < d.carving.unbounded.sum() <= d.carving.blocked.sum()


def test_only_normals_of_planar_neighbourhoods_facing_their_sensor_are_trusted(tmp_path):
    """A rod above the dome, thinner than the scan's noise: its neighbourhoods are lines, whose PCA
    normal is any direction around them, so the normal term leaves them out, as it does the dome's
    grazing rim; the rest of the dome keeps its oriented normals."""
    v = np.random.default_rng(0).normal(size=(12000, 3))
    p = v / np.linalg.norm(v, axis=1, keepdims=True)
    p = p[p[:, 2] > 0.3][:3000]
    t = np.linspace(-0.8, 0.8, 400)
    rod = np.stack([t, np.zeros(400), np.full(400, 1.3)], axis=1)
    rod[:, 1:] += np.random.default_rng(1).normal(0.0, 0.003, (400, 2))
    pts = np.concatenate([p, rod])
    path = tmp_path / "dome_rod.ply"
    write_scan(path, pts, origins=np.tile([0.0, 0.0, 4.0], (len(pts), 1)))
    f = build_fitter(cfg_for(path), torch.device("cpu"))
    w = f.normal_weight.numpy()
    on_rod = f.points.numpy()[:, 2] > f.norm.to_net(np.array([[0.0, 0.0, 1.15]]))[0, 2]
    assert on_rod.sum() == 400 and w[on_rod].mean() < 0.05
    cos = np.abs((f.normals.numpy() * f.rays.dirs).sum(1))
    sc = f.train.scan
    assert w[~on_rod & (cos < sc.normals_min_cos)].max(initial=0.0) == 0.0   # grazing: left out
    assert w[~on_rod & (cos >= sc.normals_min_cos)].mean() > 0.98          # facing and planar: kept
    assert f.describe_scan()["normals_trusted"] == pytest.approx(float(w.mean()), abs=1e-6)
    assert np.isfinite(f.step()["normal"])


def test_the_ray_term_pushes_a_surface_out_of_seen_free_space(tmp_path):
    """With the sensor's segments, samples between the sensor and the dome end up outside (f > 0)."""
    torch.manual_seed(0)
    f = build_fitter(cfg_for(half_sphere_scan(tmp_path), "task.train.steps=100"), torch.device("cpu"))
    for _ in range(100):
        f.step()
    x = f.rays.sample(2000, torch.device("cpu"))
    with torch.no_grad():
        d = f.model(x)
    assert (d > 0).float().mean() > 0.97


def test_behind_sign_rays_signs_the_bound_behind_the_points_by_the_crossed_voxels_alone(tmp_path):
    """behind_sign=rays: the bound behind the points is signed where a view segment crossed a
    free voxel, not where the flood from the box's boundary reached (it runs under a one-sided
    surface into the solid the sensor could not see into); the carving grid keeps both."""
    path = half_sphere_scan(tmp_path)
    f = build_fitter(cfg_for(path, "task.train.scan.behind_sign=rays"), torch.device("cpu"))
    crossed = f.rays.crossed(f.carving.resolution) & f.carving.free
    assert f.behind_grid is not None and np.array_equal(f.behind_grid.numpy(), crossed)
    assert f.carving.grid.sum() > crossed.sum() and f.carving.grid[crossed].all()
    assert np.isfinite(f.step()["behind"])
    g = build_fitter(cfg_for(path), torch.device("cpu"))
    assert g.behind_grid is None                           # the default: the carving's outside


def test_origins_unused_with_scan_null_and_unused_without_origins(tmp_path):
    f = build_fitter(cfg_for(half_sphere_scan(tmp_path), "task.train.scan=null"), torch.device("cpu"))
    assert f.rays is None and f.normals is None and not {"rays", "behind", "residual"} & set(f.step())
    assert not f.model.residual.is_on  # off a scan the network is the MLP's alone
    bare = tmp_path / "bare.xyz"
    np.savetxt(bare, np.random.default_rng(1).normal(size=(500, 3)))
    g = build_fitter(cfg_for(bare), torch.device("cpu"))
    assert g.rays is None and g.noise is None


def test_evaluation_reports_unseen_surface_and_plate_thickness(tmp_path):
    cfg = cfg_for(half_sphere_scan(tmp_path), "task.train.steps=60")
    f = build_fitter(cfg, torch.device("cpu"))
    for _ in range(60):
        f.step()
    m, res = f.evaluate(48, {"resolution": 48, "cells_across": 0}, {"n_samples": 2000})
    # the fit closes the dome's open underside: that part of the mesh is unseen
    assert m is not None and 0.1 < res["unseen_area_frac"] < 0.9
    dist, frac = f.support(m)
    assert dist.shape == (len(m.vertices),) and frac == pytest.approx(res["unseen_area_frac"])
    assert "plate_thickness_ratio" not in res              # no ground-truth mesh


@pytest.mark.parametrize("node,field", [({"normals_k": 2}, "task.train.scan.normals_k"),
                                        ({"ray_samples": -1}, "task.train.scan.ray_samples"),
                                        ({"ray_stop": 0}, "task.train.scan.ray_stop"),
                                        ({"behind_depth": -1.0}, "task.train.scan.behind_depth"),
                                        ({"ray_cap": 0.0}, "task.train.scan.ray_cap"),
                                        ({"ray_cap": "wide"}, "task.train.scan.ray_cap"),
                                        ({"behind_unsigned": "no"}, "task.train.scan.behind_unsigned"),
                                        ({"behind_sign": "flood"}, "task.train.scan.behind_sign"),
                                        ({"normals_min_planarity": 1.5}, "task.train.scan.normals_min_planarity"),
                                        ({"normals_min_cos": -0.1}, "task.train.scan.normals_min_cos"),
                                        ({"rays": 1}, "task.train.scan")])
def test_scan_settings_refuse_bad_values(node, field):
    with pytest.raises(ConfigError) as e:
        PointTrainSettings.from_config({"scan": node}) if hasattr(PointTrainSettings, "from_config") \
            else PointTrainSettings(scan=node)
    assert e.value.field == field


def test_rim_thickness_measures_a_plates_rim_and_adds_its_term(tmp_path):
    """A plate and a block scanned from above (tests/geometry/test_rim_thickness.py): with
    rim_thickness the fit keeps the trusted points a closed rim measured, reports their share and
    adds the term rim; by default neither."""
    from tests.geometry.test_rim_thickness import BLOCK
    from tests.geometry.test_visibility import ABOVE, _scans

    plate = (np.array([-0.8, -0.8, 0.40]), np.array([0.0, -0.1, 0.43]))  # ~4 spacings of the 12,000 points
    p, o = _scans([plate, BLOCK], ABOVE)
    keep = np.random.default_rng(0).permutation(len(p))[:12000]
    path = tmp_path / "plate.ply"
    write_scan(path, p[keep], origins=o[keep])
    f = build_fitter(cfg_for(path, "task.train.scan.rim_thickness=true"), torch.device("cpu"))
    pts, normals, h = f.rim
    assert len(pts) > 20 and torch.isfinite(h).all() and (h > 0).all()
    assert 0 < f.describe_scan()["rim_frac"] < 0.5
    assert torch.allclose(normals.norm(dim=1), torch.ones(len(normals)), atol=1e-4)
    assert np.isfinite(f.step()["rim"])
    plain = build_fitter(cfg_for(path), torch.device("cpu"))
    assert plain.rim is None and "rim_frac" not in plain.describe_scan() and "rim" not in plain.step()
