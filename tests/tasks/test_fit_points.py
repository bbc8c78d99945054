"""``task=fit_points`` (sdfrecon/tasks/fit_points.py): recovering a sphere's SDF, exact resume,
the NaN guard, meshing failures (the command line end to end: tests/tasks/test_fit_points_cli.py)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir

from sdfrecon.config.schemas import register_resolvers
from sdfrecon.tasks.fit_points import build_fitter
from sdfrecon.training.loop import TrainingError

REPO = Path(__file__).resolve().parents[2]


def sphere_file(tmp_path: Path, r: float = 1.5, n: int = 2000) -> Path:
    v = np.random.default_rng(0).normal(size=(n, 3))
    v = r * v / np.linalg.norm(v, axis=1, keepdims=True) + np.array([2.0, -1.0, 0.5])
    path = tmp_path / "sphere.npy"
    np.save(path, v)
    return path


def cfg_for(path: Path, *extra: str):
    register_resolvers()
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        return compose("config", overrides=["task=fit_points", "dataset=points", f"dataset.path={path}",
                                            "task.train.batch_points=1000", "task.train.n_uniform=500",
                                            "task.train.n_near=500", *extra])


def test_fitting_a_sphere_recovers_its_sdf(tmp_path):
    """A few hundred steps on points of a sphere give its SDF (in original coordinates) to ~1%."""
    cfg = cfg_for(sphere_file(tmp_path), "task.train.steps=200", "task.train.lr=1e-3")
    torch.manual_seed(0)
    f = build_fitter(cfg, torch.device("cpu"))
    for _ in range(200):
        f.step()
    x = torch.rand(3000, 3) * 1.6 - 0.8  # normalised box
    center = f.norm.to_net(np.array([[2.0, -1.0, 0.5]]))[0]
    r_net = 1.5 * f.norm.scale
    exact = (x - torch.tensor(center, dtype=torch.float32)).norm(dim=-1) - r_net
    near = exact.abs() < 0.3
    with torch.no_grad():
        err = (f.model(x) - exact).abs()
    assert float(err[near].mean()) < 0.01 * 2 * r_net
    mesh, m = f.evaluate(64, {"box": 1.0}, {"n_samples": 3000}, 3000)
    assert m["held_out_distance_frac"] < 0.005 and m["components"] == 1
    radii = np.linalg.norm(mesh.vertices - [2.0, -1.0, 0.5], axis=1)  # original coordinates
    assert np.abs(radii - 1.5).mean() < 0.01


@pytest.mark.parametrize("sdf", ["geometric_residual", "geometric", "assignment", "grid", "hashgrid"])
def test_every_sdf_model_fits_points(tmp_path, sdf):
    """Any ``model/sdf`` trains in fit_points: the surface loss falls, grids get their own
    learning rate, coarse-to-fine levels follow the step, and the result meshes."""
    over = ["model.sdf.resolutions=[16,32]", "model.sdf.level_steps=[0,30]"] if sdf == "grid" else \
        ["model.sdf.n_levels=4", "model.sdf.max_resolution=64", "model.sdf.log2_table_size=12"] if sdf == "hashgrid" \
        else []
    cfg = cfg_for(sphere_file(tmp_path), f"model/sdf={sdf}", "task.train.steps=60", *over)
    torch.manual_seed(0)
    f = build_fitter(cfg, torch.device("cpu"))
    if sdf in ("grid", "hashgrid", "geometric_residual"):
        lrs = sorted(g["lr"] for g in f.opt.param_groups)
        assert len(lrs) == 2 and lrs[1] == pytest.approx(lrs[0] * float(cfg.model.sdf.lr_factor))
    f.pretrain_sphere()
    first = f.step()["surface"]
    for _ in range(59):
        last = f.step()["surface"]
    assert last < first
    if sdf == "grid":
        assert f.model.active_levels() == [True, True]
    if sdf == "geometric_residual":  # the default: the grid of offsets moves on a scan only (test_fit_points_scan)
        assert not f.model.residual.is_on and "residual" not in f.last_losses
        with torch.no_grad():
            assert float(f.model.residual(torch.rand(100, 3) * 2 - 1).abs().max()) == 0.0
    mesh, m = f.evaluate(48, {"box": 1.0}, {"n_samples": 2000}, 2000)
    assert mesh is not None and m["held_out_distance_frac"] < 0.05


def test_free_space_and_estimated_normals_are_used(tmp_path):
    """A raw cloud (no normals) with ``estimate_normals_k``: the normal term runs in its
    sign-agnostic form; the free-space, curvature and SAL terms are logged; bad values name
    their key."""
    cfg = cfg_for(sphere_file(tmp_path), "task.train.steps=5", "task.train.weights.normal=1",
                  "task.train.weights.free_space=1", "task.train.estimate_normals_k=12",
                  "task.train.weights.curvature=1e-3", "task.train.weights.unsigned=1")
    f = build_fitter(cfg, torch.device("cpu"))
    assert f.normals is not None and not f.oriented and f.spacing > 0
    losses = f.step()
    assert {"normal", "free_space", "curvature", "unsigned"} <= set(losses)
    assert all(np.isfinite(v) for v in losses.values())
    from sdfrecon.config.errors import ConfigError

    for key, bad in (("estimate_normals_k", "2"), ("free_space_margin", "-1")):
        with pytest.raises(ConfigError, match=f"task.train.{key}"):
            build_fitter(cfg_for(sphere_file(tmp_path), f"task.train.{key}={bad}"), torch.device("cpu"))


def test_carving_signs_the_free_space_term_outside(tmp_path):
    """With ``carve.clearance`` the free-space term asks f ≥ δ − margin (signed) in the carved
    outside: a field negative everywhere costs there, |f| alone would not; the sphere's inside is
    enclosed, not carved; bad values name their key."""
    cfg = cfg_for(sphere_file(tmp_path), "task.train.carve.clearance=5", "task.train.carve.resolution=32")
    f = build_fitter(cfg, torch.device("cpu"))
    assert f.carving is not None and f.carving.enclosed_fraction > 0.02
    from sdfrecon.training.losses import free_space_loss

    x = torch.tensor([[0.0, 0.0, 0.0], [0.95, 0.95, 0.95]])  # the sphere's centre; a corner of the box
    assert f.carving.outside(x).tolist() == [False, True]
    delta = torch.tensor([0.3, 0.5])
    d = torch.tensor([-0.3, -0.5])  # the right |f|, the wrong sign at the corner
    assert float(free_space_loss(d, delta, 0.0)) == 0.0
    assert float(free_space_loss(d, delta, 0.0, f.carving.outside(x))) == pytest.approx(0.5)
    assert "free_space" in f.step()
    from sdfrecon.config.errors import ConfigError

    for key, bad in (("carve.clearance", "-1"), ("carve.resolution", "4")):
        with pytest.raises(ConfigError, match=f"task.train.{key}"):
            build_fitter(cfg_for(sphere_file(tmp_path), f"task.train.{key}={bad}"), torch.device("cpu"))
    with pytest.raises(Exception, match="task.train.carve.clearance"):  # not a number: the schema refuses it
        cfg_for(sphere_file(tmp_path), "task.train.carve.clearance=abc")
    with pytest.raises(ConfigError, match="task.train.carve"):
        build_fitter(cfg_for(sphere_file(tmp_path), "+task.train.carve.radius=1"), torch.device("cpu"))


def test_the_final_resolution_rises_for_a_thin_part(tmp_path):
    """``task.mesh.cells_across``: points on both faces of a thin slab, fitted, probe as a thin
    part and raise the final resolution above ``task.mesh.resolution``; a ball keeps it."""
    rng = np.random.default_rng(0)
    slab = rng.uniform(-1, 1, size=(3000, 3)) * np.array([1.0, 1.0, 0.0])
    slab[:, 2] = 0.03 * np.sign(rng.normal(size=3000))  # two faces 0.06 apart (the slab 2 × 2)
    path = tmp_path / "slab.npy"
    np.save(path, slab)
    mesh_cfg = {"resolution": 64, "cells_across": 3, "max_resolution": 512, "box": 1.0}
    f = build_fitter(cfg_for(path, "task.train.steps=300"), torch.device("cpu"))
    for _ in range(300):
        f.step()
    res, thin = f.mesh_resolution(mesh_cfg)
    # 0.06 thick in input units, ×0.8/1 to network units: ≈0.048, 3 cells → ≈126 points
    assert 0.03 < thin < 0.07 and res > 64
    assert f.mesh_resolution({**mesh_cfg, "cells_across": 0}) == (64, float("inf"))
    from sdfrecon.config.errors import ConfigError

    with pytest.raises(ConfigError, match="task.mesh.cells_across"):
        f.mesh_resolution({**mesh_cfg, "cells_across": -1})
    with pytest.raises(ConfigError, match="task.mesh.max_resolution"):
        f.mesh_resolution({**mesh_cfg, "max_resolution": 4})


def test_eikonal_weight_decays_only_without_normals(tmp_path):
    """``eikonal_raw`` = [a, b, f]: a raw cloud's eikonal factor goes 1 → f linearly over steps
    a..b; oriented normals with the normal term on keep it at 1; a bad schedule names its key."""
    cfg = cfg_for(sphere_file(tmp_path), "task.train.eikonal_raw=[100,300,0.1]")
    f = build_fitter(cfg, torch.device("cpu"))
    factors = []
    for step in (0, 100, 200, 300, 1000):
        f.step_count = step
        factors.append(f.eikonal_factor())
    assert factors == pytest.approx([1.0, 1.0, 0.55, 0.1, 0.1])
    f.oriented = True  # as if the data had normals (the normal term is on by default)
    assert f.eikonal_factor() == 1.0
    from sdfrecon.config.errors import ConfigError

    with pytest.raises(ConfigError, match="task.train.eikonal_raw"):
        build_fitter(cfg_for(sphere_file(tmp_path), "task.train.eikonal_raw=[300,100,0.1]"), torch.device("cpu"))


def test_resume_continues_exactly(tmp_path):
    """20 steps, checkpoint, 20 more in a new fitter == 40 steps in one go (bit for bit)."""
    cfg = cfg_for(sphere_file(tmp_path), "task.train.steps=40")
    torch.manual_seed(0)
    a = build_fitter(cfg, torch.device("cpu"))
    for _ in range(40):
        a.step()
    torch.manual_seed(0)
    b = build_fitter(cfg, torch.device("cpu"))
    for _ in range(20):
        b.step()
    state = b.state()
    torch.manual_seed(123)  # the RNG state must come from the checkpoint, not from here
    c = build_fitter(cfg, torch.device("cpu"))
    c.load_state(state)
    for _ in range(20):
        c.step()
    assert c.step_count == 40
    for pa, pc in zip(a.model.parameters(), c.model.parameters()):
        assert torch.equal(pa, pc)
    assert c.sched.get_last_lr() == a.sched.get_last_lr()


def test_nan_steps_are_skipped_then_abort(tmp_path):
    cfg = cfg_for(sphere_file(tmp_path), "task.train.steps=10", "task.train.max_nan_steps=2")
    f = build_fitter(cfg, torch.device("cpu"))
    with torch.no_grad():
        f.model.head.bias.fill_(float("nan"))
    f.step()
    f.step()
    assert f.guard.count == 2 and f.step_count == 2
    assert torch.isnan(f.model.head.bias).all()  # skipped: Adam did not touch the weights
    with pytest.raises(TrainingError, match="NaN or Inf"):
        f.step()


def test_meshing_failure_is_reported_not_raised(tmp_path):
    cfg = cfg_for(sphere_file(tmp_path), "task.train.steps=1")
    f = build_fitter(cfg, torch.device("cpu"))
    with torch.no_grad():
        f.model.head.bias.fill_(10.0)  # the SDF is positive everywhere
    mesh, m = f.evaluate(32, {"box": 1.0}, {})
    assert mesh is None and "no surface" in m["mesh_error"]


def test_evaluations_at_the_final_resolution(tmp_path):
    """``task.eval.resolution=null`` meshes each evaluation as the final mesh is meshed (raised
    for thin parts), and the row says at what resolution."""
    from sdfrecon.records.runs import RunRecord, read_metrics
    from sdfrecon.tasks.fit_points import run

    cfg = cfg_for(sphere_file(tmp_path), "task.train.steps=20", "task.eval.every_steps=10", "task.eval.resolution=null",
                  "task.mesh.resolution=40", "task.mesh.cells_across=0", "task.gif.frames=0", "progress=false")
    rec = RunRecord.create(tmp_path / "run", task="fit_points", runs_root=tmp_path)
    run(cfg, rec)
    (ev,) = [r for r in read_metrics(tmp_path / "run") if r["kind"] == "eval" and r["at"] == "step 10"]
    assert ev["mesh_resolution"] == 40 and ev["chamfer_l1_frac"] is not None
