"""``task=fit_images`` (sdfrecon/tasks/fit_images.py): a short fit of a synthetic sphere learns,
resume is exact, the NaN guard, and the command line end to end (outputs, record, bad input)."""
from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from sdfrecon.config.errors import ConfigError
from sdfrecon.config.schemas import register_resolvers
from sdfrecon.evaluation.collapse import CollapseRule
from sdfrecon.geometry.mesh import load_mesh
from sdfrecon.models.field import vertex_colors
from sdfrecon.tasks.image_fitter import build_fitter, mask_keep
from sdfrecon.tasks.images_settings import ImageEvalSettings
from sdfrecon.training.loop import TrainingError

REPO = Path(__file__).resolve().parents[2]

# a red sphere of radius 0.6, seen from 16 views of 24×24 (2 held out)
SPHERE = ["scene.name=ball", "scene.bounds=null",
          "scene.objects=[{type: sphere, center: [0.0, 0.0, 0.0], radius: 0.6, color: [0.9, 0.2, 0.2]}]",
          "scene.view.radius=2.5", "scene.view.fov_deg=50.0"]
SMALL = ["dataset.camera.n_views=16", "dataset.camera.width=24", "dataset.camera.height=24",
         "dataset.eval_views=2", "dataset.n_gt_points=2000", "task.train.batch_rays=256",
         "renderer.n_coarse=16", "renderer.n_fine=8", "task.train.n_eik_uniform=128",
         "task.train.n_eik_near=128", "task.eval.resolution=32", "task.eval.n_samples=2000",
         "task.mesh.resolution=32", "task.metrics.n_samples=2000", "task.gif.frames=2",
         "task.gif.size=16"]


def cfg_for(*extra: str):
    register_resolvers()
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        return compose("config", overrides=["task=fit_images", *SPHERE, *SMALL, *extra])


def test_short_fit_of_a_sphere_lowers_the_loss_and_raises_psnr():
    torch.manual_seed(0)
    f = build_fitter(cfg_for("task.train.steps=80", "task.train.lr=3e-3"), torch.device("cpu"))
    before, _ = f.evaluate_views()
    steps = [f.step() for _ in range(80)]
    losses = [s["rgb"] for s in steps]
    assert all("mask" in s and s["mask"] >= 0 for s in steps)  # the mask term is on by default
    after, renders = f.evaluate_views(normals=True)
    assert sum(losses[-10:]) < 0.6 * sum(losses[:10]), (losses[:10], losses[-10:])
    assert after["psnr"] > before["psnr"] + 3.0, (before["psnr"], after["psnr"])
    assert after["ssim"] > before["ssim"]
    name, gt, out = renders[0]
    assert gt.shape == out.rgb.shape == (24, 24, 3)
    assert torch.isfinite(out.normal).all() and torch.isfinite(out.depth).all()
    # the renderer skipped work: fewer SDF evaluations than samples per ray
    assert f.last_losses["sdf_evals_per_ray"] < 16 + 8


@pytest.mark.parametrize("density", ["neus", "neus_naive"])
def test_neus_densities_train_too(density):
    torch.manual_seed(0)
    f = build_fitter(cfg_for(f"model/density={density}", "task.train.steps=40", "task.train.lr=3e-3"),
                     torch.device("cpu"))
    before, _ = f.evaluate_views()
    steps = [f.step() for _ in range(40)]
    after, _ = f.evaluate_views()
    assert all(math.isfinite(s["loss"]) for s in steps) and "s" in steps[-1] and "beta" not in steps[-1]
    assert after["psnr"] > before["psnr"] + 1.0, (before["psnr"], after["psnr"])
    assert f.guard.count == 0


def test_resume_continues_exactly():
    # levels joining before and after the checkpoint (coarse to fine): the step is restored too
    cfg = cfg_for("task.train.steps=6", "model.sdf.level_steps=[0,2,4]")
    torch.manual_seed(0)
    a = build_fitter(cfg, torch.device("cpu"))
    for _ in range(6):
        a.step()
    torch.manual_seed(0)
    b = build_fitter(cfg, torch.device("cpu"))
    for _ in range(3):
        b.step()
    st = b.state()
    c = build_fitter(cfg, torch.device("cpu"))
    c.load_state(st)
    for _ in range(3):
        c.step()
    assert c.step_count == 6 and c.field.sdf_net.active_levels() == [True, True, True]
    assert b.field.sdf_net.active_levels() == [True, True, False]
    for (n, p), q in zip(a.field.state_dict().items(), c.field.state_dict().values()):
        assert torch.equal(p, q), n


def test_resume_with_another_model_is_refused():
    cfg = cfg_for("task.train.steps=2")
    st = build_fitter(cfg, torch.device("cpu")).state()
    other = build_fitter(cfg_for("model.color.hidden=32"), torch.device("cpu"))
    with pytest.raises(ConfigError, match="resume"):
        other.load_state(st)


def test_nan_steps_are_skipped_then_abort():
    f = build_fitter(cfg_for("task.train.steps=10", "task.train.max_nan_steps=2"), torch.device("cpu"))
    f.rays["rgb"][:] = float("nan")
    before = [p.detach().clone() for p in f.field.parameters()]
    f.step()
    f.step()
    assert f.guard.count == 2
    for p, q in zip(before, f.field.parameters()):
        assert torch.equal(p, q)  # skipped steps change nothing
    with pytest.raises(TrainingError, match="NaN"):
        f.step()


@pytest.mark.parametrize("override, field", [
    ("dataset.n_views=0", "dataset.n_views"),
    ("dataset.n_views=999", "dataset.n_views"),
    ("task.train.batch_rays=0", "task.train.batch_rays"),
    ("task.train.photometric=l3", "task.train.photometric"),
    ("task.train.mask_loss=dice", "task.train.mask_loss"),
    ("+task.train.weights.smoothness=1.0", "task.train.weights"),
    ("task.train.gradient=forward", "task.train.gradient"),
    ("task.train.fd_step=0", "task.train.fd_step"),
    ("task.train.hit_fraction=1.5", "task.train.hit_fraction"),
    ("task.train.curvature_decay=[100,10]", "task.train.curvature_decay"),
    ("renderer.n_coarse=0", "renderer.n_coarse"),
    ("+renderer.bogus=1", "renderer"),
    ("model.density.beta=-1.0", "model.density.beta"),
    ("task.train.mask_edge_px=-1", "task.train.mask_edge_px"),
])
def test_bad_options_name_the_field(override, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        build_fitter(cfg_for(override), torch.device("cpu"))


def _cli(tmp_path: Path, *args: str, small: bool = True) -> subprocess.CompletedProcess:
    base = [*SPHERE, *SMALL] if small else []
    return subprocess.run([sys.executable, "-m", "sdfrecon", "task=fit_images", *base,
                           f"runs_dir={tmp_path}", "progress=false", *args],
                          cwd=REPO, capture_output=True, text=True, timeout=600)


def test_cli_end_to_end_writes_every_output(tmp_path):
    p = _cli(tmp_path, "task.train.steps=30", "task.eval.every_steps=15", "task.train.checkpoint_every=10")
    assert p.returncode == 0, p.stderr[-3000:]
    (run_dir,) = (tmp_path / "fit_images" / "ball").iterdir()
    rec = json.loads((run_dir / "run.json").read_text())
    assert rec["status"] == "completed"
    s = rec["summary"]
    for k in ("psnr", "ssim", "chamfer_l1", "chamfer_l1_frac", "fscore", "beta", "steps", "train_seconds"):
        assert k in s, k
    assert s["steps"] == 30 and 0 < s["ssim"] <= 1 and s["psnr"] > s["psnr_empty_scene"] + 1.0  # learnt something
    assert s["collapsed"] is False and "collapse_reason" not in s and s["collapse_recall"] > 0.5
    assert "mesh_level" in s and s["mesh_level_rays"] > 0  # task.mesh.level=auto: measured from the masks
    # the mesh carries the colour net's colours: the sphere is red (0.9, 0.2, 0.2)
    colors = load_mesh(run_dir / "mesh.ply").colors
    assert colors is not None and colors.shape[1] == 3
    mean = colors.astype(float).mean(0)
    assert mean[0] > 2 * mean[1] and mean[0] > 2 * mean[2], mean
    v = s["views"]
    assert v["n_train"] == 14 and v["n_eval"] == 2 and not set(v["train_views"]) & set(v["eval_views"])
    for f in ("mesh.ply", "turntable_color.gif", "turntable_geometry.gif", "checkpoint.pt"):
        assert (run_dir / f).is_file(), f
    assert len(list((run_dir / "eval").glob("*.png"))) == 2
    # each vertex's distance to the exact sphere (the viewer's error colours), consistent with the
    # sampled accuracy of the metrics; the exact surface meshed beside it as the ground-truth overlay
    from sdfrecon.evaluation.mesh_error import read_mesh_error

    err = read_mesh_error(run_dir / "mesh_error.npy", load_mesh(run_dir / "mesh.ply").n_vertices)
    assert s["vertex_error"]["to"] == "sdf" and s["vertex_error"]["gt_mesh"] == "gt_mesh.ply"
    assert abs(float(err.mean()) - s["accuracy_frac"]) < 0.5 * s["accuracy_frac"] + 1e-3, (err.mean(), s["accuracy_frac"])
    assert {a["kind"] for a in rec["artifacts"]} >= {"vertex_error", "gt_mesh"}
    assert load_mesh(run_dir / "gt_mesh.ply").n_faces > 100
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    evals = [r for r in rows if r["kind"] == "eval"]
    assert [r["at"] for r in evals] == ["step 15", "final"]
    assert all("psnr" in r and "chamfer_l1" in r for r in evals)
    assert "browse: make serve" in p.stdout

    # resuming a finished run with more steps continues it in the same directory
    p2 = _cli(tmp_path, "task.train.steps=40", f"resume={run_dir}")
    assert p2.returncode == 0, p2.stderr[-3000:]
    rec = json.loads((run_dir / "run.json").read_text())
    assert rec["status"] == "completed" and rec["summary"]["steps"] == 40


@pytest.mark.parametrize("args, small, match", [
    (["dataset=lego", "dataset.root=/nonexistent/lego"], False, "dataset.root"),
    (["dataset=nerf_synthetic"], False, "dataset.root"),
    (["dataset=colmap", f"dataset.root={REPO / 'conf'}"], False, "dataset.sparse_dir"),
    (["dataset.eval_views=0"], True, "dataset.eval_views"),
    (["dataset.n_views=0"], True, "dataset.n_views"),
    (["task.eval.fail_on_collapse=sometimes"], True, "task.eval.fail_on_collapse"),
    (["task.mesh.vertex_colors=3"], True, "task.mesh.vertex_colors"),
])
def test_cli_bad_input_fails_clearly(tmp_path, args, small, match):
    p = _cli(tmp_path, "task.train.steps=2", *args, small=small)
    assert p.returncode != 0
    assert match in p.stderr, p.stderr[-2000:]


def _only_run(tmp_path: Path) -> tuple[Path, dict]:
    (run,) = [p.parent for p in tmp_path.rglob("run.json")]
    return run, json.loads((run / "run.json").read_text())


def test_a_run_that_learns_nothing_fails_as_collapsed(tmp_path):
    """A learning rate 10⁴× too high (no NaN, just divergence) cannot beat an empty scene and
    leaves an SDF with no zero: the run fails as collapsed, says why with the figures and what to
    try, and keeps every output it could write and the empty-scene floor in the summary."""
    out = _cli(tmp_path, "task.train.steps=4", "task.eval.every_steps=0", "task.train.lr=30.0")
    assert out.returncode == 2, out.stderr[-2000:]
    assert out.stderr.startswith("error: the fit collapsed after 4 steps") and "Traceback" not in out.stderr
    for text in ("no better than the empty scene", "no mesh could be extracted", "no surface", "beta ",
                 "task.train.lr", "model.sdf.init_radius", "renderer.occupancy.enabled=false"):
        assert text in out.stderr, text
    run, rec = _only_run(tmp_path)
    assert rec["status"] == "failed" and rec["error"]["type"] == "CollapseError"
    assert "collapsed" in rec["error"]["message"]
    s = rec["summary"]
    assert s["psnr"] < s["psnr_empty_scene"] + 1.0 and s["steps"] == 4
    assert s["collapsed"] is True and "no mesh" in s["collapse_reason"]
    # nothing lost: evaluation images, the colour turntable and the checkpoint are there
    assert len(list((run / "eval").glob("*.png"))) == 2
    for f in ("turntable_color.gif", "checkpoint.pt"):
        assert (run / f).is_file(), f
    assert not (run / "mesh.ply").exists()


SPECK = ["task.train.steps=2", "task.eval.every_steps=0", "model.sdf.init_radius=0.05", "task.train.start=sphere",
         "task.mesh.vertex_colors=false"]


def test_a_speck_of_a_mesh_fails_as_collapsed_with_its_outputs_written(tmp_path):
    """Started as a sphere 5% of the bounding sphere's size and barely trained, the fit leaves a
    speck: failed as collapsed, with its (uncoloured, as asked) mesh and both GIFs written."""
    out = _cli(tmp_path, *SPECK)
    assert out.returncode == 2 and "collapsed" in out.stderr, out.stderr[-2000:]
    assert "speck" in out.stderr and "misses the true surface" in out.stderr and "vertices spanning" in out.stderr
    run, rec = _only_run(tmp_path)
    assert rec["status"] == "failed" and rec["error"]["type"] == "CollapseError"
    s = rec["summary"]
    assert s["collapsed"] is True and "speck" in s["collapse_reason"] and s["collapse_recall"] < 0.05
    for f in ("mesh.ply", "turntable_color.gif", "turntable_geometry.gif", "checkpoint.pt"):
        assert (run / f).is_file(), f
    assert {a["path"] for a in rec["artifacts"]} >= {"mesh.ply", "turntable_geometry.gif"}
    assert load_mesh(run / "mesh.ply").colors is None  # task.mesh.vertex_colors=false


def test_fail_on_collapse_false_completes_with_a_warning(tmp_path):
    out = _cli(tmp_path, *SPECK, "task.eval.fail_on_collapse=false")
    assert out.returncode == 0, out.stderr[-2000:]
    assert "warning: the fit collapsed" in out.stderr
    _, rec = _only_run(tmp_path)
    assert rec["status"] == "completed" and rec["summary"]["collapsed"] is True
    assert "speck" in rec["summary"]["collapse_reason"]


def test_collapse_rule():
    from sdfrecon.geometry.mesh import Mesh
    import numpy as np
    import pyvista as pv

    rule = CollapseRule()
    poly = pv.Sphere(radius=0.6).triangulate()
    ball = Mesh(np.asarray(poly.points, float), poly.faces.reshape(-1, 4)[:, 1:].astype(np.int64))
    assert rule.reasons(20.0, 9.0, ball, None, bound_radius=0.7) == []
    assert rule.coarse_recall(ball, ball.vertices) == 1.0
    assert "no better" in rule.reasons(9.5, 9.0, ball, None, 0.7)[0]  # within the 1 dB margin
    assert "no better" in rule.reasons(float("nan"), 9.0, ball, None, 0.7)[0]
    assert "no mesh" in rule.reasons(20.0, 9.0, None, "no surface", 0.7)[0]
    speck = ball.transformed(0.05, np.zeros(3))
    assert "speck" in rule.reasons(20.0, 9.0, speck, None, 0.7)[0]
    # a mesh of the right size away from the true surface: its coarse recall gives it away
    away = ball.transformed(1.0, np.array([3.0, 0.0, 0.0]))
    assert rule.coarse_recall(away, ball.vertices) == 0.0
    (why,) = rule.reasons(20.0, 9.0, away, None, 0.7, recall=0.0)
    assert "misses the true surface" in why
    assert ImageEvalSettings.from_config({"collapse_margin_db": 3}).collapse_rule().margin_db == 3.0
    for bad in ({"collapse_margin_db": -1}, {"collapse_min_extent": "big"}, {"collapse_min_recall": True}):
        with pytest.raises(ConfigError, match=f"task.eval.{next(iter(bad))}"):
            ImageEvalSettings.from_config(bad)


def test_the_mesh_level_comes_from_the_masks_and_is_recorded():
    """``task.mesh.level=auto`` meshes the level whose silhouettes best match the training masks
    (no worse than the zero level, within 5% of the bounding radius); a number is used as given;
    without masks the level is zero, and the record says why."""
    import numpy as np

    from sdfrecon.geometry.silhouette_level import SilhouetteLevel

    f = build_fitter(cfg_for("task.train.steps=20"), torch.device("cpu"))
    for _ in range(20):
        f.step()
    lv = f.mesh_level("auto")
    assert lv.rays > 100 and math.isfinite(lv.level) and abs(lv.level) <= 0.05 * f.split.full.bound_radius + 1e-9
    assert lv.error <= lv.error_zero or lv.clamped
    _, geo = f.evaluate_geometry(32, {}, {"n_samples": 1000})
    assert geo["mesh_level"] == pytest.approx(lv.level) and geo["silhouette_error"] == pytest.approx(lv.error)
    m0, geo0 = f.evaluate_geometry(32, {"level": 0.0}, {"n_samples": 1000})
    assert geo0["mesh_level"] == 0.0 and geo0["mesh_level_reason"] == "given"
    # the isosurface moves by the level: a mesh at +0.05 encloses more than the zero level's
    m5, _ = f.mesh(32, {}, SilhouetteLevel(0.05))
    r0 = float(np.linalg.norm(m0.vertices - f.split.full.bound_center.numpy(), axis=1).mean())
    r5 = float(np.linalg.norm(m5.vertices - f.split.full.bound_center.numpy(), axis=1).mean())
    assert r5 > r0 + 0.02, (r0, r5)
    g = build_fitter(cfg_for("task.train.steps=1", "dataset.use_masks=false", "dataset.plain_background=false"),
                     torch.device("cpu"))
    assert g.mesh_level("auto").level == 0.0 and "no masks" in g.mesh_level("auto").reason


@pytest.mark.parametrize("use_normals", [False, True])
def test_vertex_colors_are_the_colour_net_seen_head_on(use_normals):
    """Each vertex gets the colour net at the vertex, looking along −normal, with the SDF's
    features (and its normal where the net takes one); the field is left in train mode."""
    import numpy as np

    f = build_fitter(cfg_for("task.train.steps=2", f"model.color.use_normals={str(use_normals).lower()}"),
                     torch.device("cpu"))
    f.step()
    mesh, _ = f.mesh(32, {})
    colors = vertex_colors(f.field, mesh, torch.device("cpu"), chunk=100)  # several chunks
    assert colors.shape == (mesh.n_vertices, 3) and colors.dtype == np.uint8
    assert f.field.training
    i = torch.tensor([0, mesh.n_vertices // 2, mesh.n_vertices - 1])
    x = torch.as_tensor(mesh.vertices, dtype=torch.float32)[i]
    n = torch.as_tensor(mesh.normals, dtype=torch.float32)[i]
    f.field.eval()
    with torch.no_grad():
        _, feat = f.field.sdf(x)
        sdf_n = None
        if use_normals:
            _, g = f.field.sdf_net.sdf_and_gradient(f.field.to_net(x), create_graph=False)
            sdf_n = g / g.norm(dim=-1, keepdim=True)
        want = f.field.color(x, sdf_n, -n, feat)
    f.field.train()
    assert np.abs(colors[i.numpy()].astype(int) - np.rint(want.numpy() * 255)).max() <= 1
    # the view direction matters to the default colour net: looking from inside differs
    with torch.no_grad():
        f.field.eval()
        other = f.field.color(x, sdf_n, n, feat)
        f.field.train()
    assert not torch.allclose(other, want)


def test_coarse_phase_uses_fewer_samples_first(monkeypatch):
    import sdfrecon.tasks.image_fitter as fi

    seen = []
    real = fi.render_rays

    def spy(*args, **kw):
        s = kw["settings"].sampling
        seen.append((s.n_coarse, s.n_fine, torch.is_grad_enabled()))
        return real(*args, **kw)

    monkeypatch.setattr(fi, "render_rays", spy)
    f = build_fitter(cfg_for("task.train.steps=4", "renderer.coarse_phase.steps=2", "renderer.coarse_phase.n_coarse=8",
                             "renderer.coarse_phase.n_fine=32"), torch.device("cpu"))
    for _ in range(4):
        f.step()
    f.evaluate_views(1)
    # at most the phase's counts (n_fine stays at the renderer's 8), then the renderer's; evaluation never
    assert [s[:2] for s in seen[:4]] == [(8, 8), (8, 8), (16, 8), (16, 8)]
    assert all(s[:2] == (16, 8) for s in seen[4:])
    with pytest.raises(ConfigError, match="renderer.coarse_phase"):
        build_fitter(cfg_for("+renderer.coarse_phase.bogus=1"), torch.device("cpu"))
    with pytest.raises(ConfigError, match="renderer.coarse_phase.n_coarse"):
        build_fitter(cfg_for("renderer.coarse_phase.n_coarse=0"), torch.device("cpu"))


def test_the_renderer_runs_with_the_configs_values(monkeypatch):
    """Every renderer key reaches render_rays as configured (no fallback of the task's own):
    training jitters, evaluation does not; the occupancy grid is built from renderer.occupancy."""
    import sdfrecon.tasks.image_fitter as fi

    seen = []
    real = fi.render_rays

    def spy(*args, **kw):
        seen.append((kw["settings"], torch.is_grad_enabled()))
        return real(*args, **kw)

    monkeypatch.setattr(fi, "render_rays", spy)
    cfg = cfg_for("task.train.steps=2", "renderer.coarse_phase.steps=0", "renderer.skip_opacity=0.002",
                  "renderer.stop_transmittance=0.004", "renderer.conservative=false",
                  "renderer.weight_threshold=0.0003",
                  "renderer.chunk=100", "renderer.trace_iters=7", "renderer.surface_width=0.05",
                  "renderer.occupancy.resolution=16", "renderer.occupancy.dilate=2")
    f = build_fitter(cfg, torch.device("cpu"))
    assert (f.occupancy.resolution, f.occupancy.dilate) == (16, 2)
    f.step()
    f.render_camera(f.split.eval.cameras[0])
    (train, grad), (ev, no_grad) = seen[0], seen[-1]
    assert grad and not no_grad
    r = cfg.renderer
    for s in (train, ev):
        c, m = s.compositing, s.sampling
        assert (c.skip_opacity, c.stop_transmittance, c.weight_threshold) == (r.skip_opacity, r.stop_transmittance,
                                                                              r.weight_threshold)
        assert (m.conservative, m.trace_iters, m.surface_width, m.sampler) == (False, 7, 0.05, "hierarchical")
    assert train.sampling.perturb and not ev.sampling.perturb
    assert (train.sampling.n_coarse, train.sampling.n_fine, train.chunk) == (16, 8, 100)
    assert ev.chunk == r.eval_chunk_samples // 24


def test_evaluation_chunk_follows_the_sample_count_and_leaves_the_image_unchanged(monkeypatch):
    import sdfrecon.tasks.image_fitter as fi

    chunks = []
    real = fi.render_rays

    def spy(*args, **kw):
        chunks.append(kw["settings"].chunk)
        return real(*args, **kw)

    monkeypatch.setattr(fi, "render_rays", spy)
    torch.manual_seed(0)
    f = build_fitter(cfg_for("task.train.steps=10", "renderer.eval_chunk_samples=240"), torch.device("cpu"))
    for _ in range(10):
        f.step()
    cam = f.split.eval.cameras[0]
    small = f.render_camera(cam)  # 240 samples // (16 + 8) a ray = 10 rays a chunk: 58 chunks
    assert chunks[-1] == 10
    # an explicit ray count wins: the whole 24×24 view at once
    f.renderer = dataclasses.replace(f.renderer, evaluation=dataclasses.replace(f.renderer.evaluation, chunk=4096))
    whole = f.render_camera(cam)
    assert chunks[-1] == 4096 and chunks[0] == 65536  # training keeps its own chunk
    # rays are rendered independently: the chunking changes nothing but the time
    assert torch.allclose(small.rgb, whole.rgb, atol=1e-5) and torch.allclose(small.depth, whole.depth, atol=1e-4)
    for bad in ("renderer.eval_chunk_samples=0", "renderer.eval_chunk=-4"):
        with pytest.raises(ConfigError, match=bad.split("=")[0].replace(".", r"\.")):
            build_fitter(cfg_for(bad), torch.device("cpu"))


def test_mask_term_skips_pixels_next_to_a_coverage_edge():
    m = torch.zeros(1, 8, 8)
    m[0, 2:6, 2:6] = 1.0  # a 4×4 square
    keep = mask_keep(m, 1)
    assert keep.shape == m.shape and set(keep.unique().tolist()) <= {0.0, 1.0}
    # within one pixel of the square's edge, on either side, the mask term is off ...
    ring = torch.zeros(8, 8, dtype=torch.bool)
    ring[1:7, 1:7] = True
    ring[3:5, 3:5] = False
    assert torch.equal(keep[0] == 0, ring)
    # ... deep inside and far outside it applies; a soft step under 0.5 is no edge
    assert keep[0, 3, 3] == 1 and keep[0, 0, 0] == 1
    assert torch.equal(mask_keep(m * 0.4, 1), torch.ones_like(m))
    assert torch.equal(mask_keep(m, 0), torch.ones_like(m))
    assert int((mask_keep(m, 2)[0] == 0).sum()) == 64  # two pixels around the square: the whole 8×8 view
    # the fitter keeps one flag per training ray, from the dataset's masks
    f = build_fitter(cfg_for("task.train.mask_edge_px=1"), torch.device("cpu"))
    k = f.rays["mask_keep"]
    assert k.shape == f.rays["mask"].shape and 0 < float(k.mean()) < 1
    assert float(build_fitter(cfg_for("task.train.mask_edge_px=0"), torch.device("cpu")).rays["mask_keep"].mean()) == 1.0


def test_numerical_gradients_step_with_the_finest_grid_cell_and_a_curvature_term():
    torch.manual_seed(0)
    f = build_fitter(cfg_for("task.train.gradient=numerical", "task.train.weights.curvature=1e-3",
                             "task.train.curvature_decay=[2,4]", "model.sdf.level_steps=[0,0,3]"),
                     torch.device("cpu"))
    steps, cells, factors = [], [], []
    for _ in range(6):
        steps.append(f.step())
        cells.append(f.fd_step())
        factors.append(f.curvature_factor())
    assert all("eikonal" in s and math.isfinite(s["eikonal"]) for s in steps)
    assert "curvature" in steps[0] and steps[0]["curvature"] > 0
    # the step is the finest level in use: 2/(64−1) before the 128³ grid joins at step 3, then 2/127
    assert cells[0] == pytest.approx(2 / 63) and cells[-1] == pytest.approx(2 / 127)
    assert factors == [1.0, 1.0, 0.5, 0.0, 0.0, 0.0]  # linear from step 2 to 4
    # a model without a grid needs an explicit step
    with pytest.raises(ConfigError, match=r"task\.train\.fd_step"):
        build_fitter(cfg_for("task.train.gradient=numerical", "model/sdf=geometric"), torch.device("cpu")).step()
    g = build_fitter(cfg_for("task.train.gradient=numerical", "model/sdf=geometric", "task.train.fd_step=0.01"),
                     torch.device("cpu"))
    assert math.isfinite(g.step()["eikonal"])


def test_hit_rays_fill_each_batch_up_to_the_floor(monkeypatch):
    f = build_fitter(cfg_for("task.train.hit_fraction=0.9"), torch.device("cpu"))
    c = f.coverage  # the sphere covers part of the rays in its bounding sphere
    assert 0 < c < 0.9 and f.hit_draw == pytest.approx((0.9 - c) / (1 - c))
    seen = []
    real = f.render

    def spy(o, d, near, far, training, normals=None, skippable=None):
        seen.append(float((~skippable).float().mean()))
        return real(o, d, near, far, training, normals, skippable)

    monkeypatch.setattr(f, "render", spy)
    torch.manual_seed(0)
    for _ in range(3):
        f.step()
    assert min(seen) > 0.8  # about 0.9 of each batch shows the sphere (uniform: about c)
    # an object that covers more than the floor is drawn uniformly; null turns it off
    assert build_fitter(cfg_for("task.train.hit_fraction=0.01"), torch.device("cpu")).hit_draw == 0.0
    assert build_fitter(cfg_for("task.train.hit_fraction=null"), torch.device("cpu")).hit_draw == 0.0


@pytest.fixture(scope="module")
def sphere_reference():
    """The sphere fitted 60 steps from its own views: (fitter, held-out PSNR, mesh, geometry)."""
    import numpy as np

    from sdfrecon.training.loop import seed_everything

    # the bounding sphere made the unit sphere (0.6 × 5/3), the frame the capture layouts train in
    cfg = cfg_for("task.train.steps=60", "task.eval.every_steps=0", "task.gif.frames=0", "dataset.bound=truth",
                  "dataset.bound_margin=1.6666666666666667")
    seed_everything(int(cfg.seed))
    a = build_fitter(cfg, torch.device("cpu"))
    for _ in range(60):
        a.step()
    mesh, geo = a.evaluate_geometry(32, {"box": 1.0}, {"n_samples": 2000})
    return a, a.evaluate_views()[0]["psnr"], float(np.median(np.linalg.norm(mesh.vertices, axis=1))), geo


@pytest.mark.parametrize("layout", ["dtu", "nerfstudio", "colmap"])
def test_capture_layouts_reconstruct_like_the_scene_and_write_the_mesh_in_their_world(tmp_path, layout,
                                                                                       sphere_reference):
    """The sphere's views written in a capture layout under a moved, rotated and scaled world (DTU's
    scale_mat, nerfstudio's applied_transform) train with the layout's defaults to the same result
    as the scene itself (PSNR within 0.5 dB, Chamfer-L1 within 0.3% of the diagonal against the
    same true sphere, given in the user's world), and mesh.ply comes out in that world."""
    import numpy as np

    from sdfrecon.data.dtu import write_dtu
    from sdfrecon.data.nerfstudio import write_nerfstudio
    from sdfrecon.geometry.meshing import extract_mesh
    from sdfrecon.records.runs import RunRecord
    from sdfrecon.tasks.fit_images import run
    from tests.data.test_dtu import similarity

    a, psnr_a, r_a, geo_a = sphere_reference
    t = similarity(s=3.0)
    extra = []
    assert abs(a.split.full.bound_radius - 1.0) < 1e-9
    extra = ["dataset.size=null", "dataset.eval_views=2"]
    if layout == "dtu":
        write_dtu(tmp_path / "scan", a.split.full, t)
    elif layout == "nerfstudio":  # the poses are written in the applied frame: the world is its inverse
        write_nerfstudio(tmp_path / "scan", a.split.full, applied_transform=np.linalg.inv(t))
        extra += ["dataset.bound_center=[0,0,0]", "dataset.bound_radius=1.0"]
    else:  # COLMAP: the cameras in the moved world itself, the bounds given there
        from tests.data.test_colmap import write_capture

        write_capture(tmp_path / "scan", a.split.full, t, "bin", masks=True)
        extra += ["dataset.masks_dir=masks", f"dataset.bound_center=[{t[0, 3]},{t[1, 3]},{t[2, 3]}]",
                  "dataset.bound_radius=3.0"]
    sphere, _ = extract_mesh(lambda x: x.norm(dim=-1) - 0.6, resolution=64, lo=(-1,) * 3, hi=(1,) * 3)
    sphere.similarity(t).save_ply(tmp_path / "gt.ply")  # the user's ground truth, in their world
    register_resolvers()
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        cfg_b = compose("config", overrides=[
            "task=fit_images", f"dataset={layout}", f"dataset.root={tmp_path / 'scan'}", *extra,
            f"dataset.gt_mesh={tmp_path / 'gt.ply'}", "dataset.n_gt_points=2000", f"dataset.cache_dir={tmp_path / 'c'}",
            *[o for o in SMALL if not o.startswith("dataset.")], "task.train.steps=60", "task.eval.every_steps=0",
            "task.gif.frames=0", "progress=false"])
    rec = RunRecord.create(tmp_path / "run", task="fit_images", runs_root=tmp_path)
    run(cfg_b, rec)
    s = rec.data["summary"]
    print(f"\n{layout}: PSNR {s['psnr']:.3f} dB (scene {psnr_a:.3f}), Chamfer-L1 {100 * s['chamfer_l1_frac']:.3f}% "
          f"(scene {100 * geo_a['chamfer_l1_frac']:.3f}%)")  # the figures the issue asks for (pytest -s)
    assert s["views"]["eval_views"] == a.split.eval_idx
    assert abs(s["psnr"] - psnr_a) < 0.5, (s["psnr"], psnr_a)
    assert abs(s["chamfer_l1_frac"] - geo_a["chamfer_l1_frac"]) < 0.003, (s["chamfer_l1_frac"], geo_a)
    if layout == "colmap":  # COLMAP's world itself is the rotated one: only its scale and shift are undone
        assert np.allclose(s["world_from_scene"], np.block([[3.0 * np.eye(3), t[:3, 3:]], [np.zeros((1, 3)), 1.0]]))
    else:
        assert np.allclose(s["world_from_scene"], t)
    v = load_mesh(tmp_path / "run" / "mesh.ply").vertices
    r = np.linalg.norm(v - t[:3, 3], axis=1) / 3.0  # back in the scene's units: the same sphere
    assert abs(np.median(r) - r_a) < 0.01, (np.median(r), r_a)
    # the ground-truth overlay is the user's mesh again, in their world beside mesh.ply
    g = load_mesh(tmp_path / "run" / "gt_mesh.ply").vertices
    assert np.abs(np.linalg.norm(g - t[:3, 3], axis=1) / 3.0 - 0.6).max() < 0.02
    assert s["vertex_error"]["to"] == "mesh"


def test_unmasked_views_over_an_environment_learn_the_background():
    """The sphere over a textured environment, without masks: ``model.background.kind=auto`` learns
    the environment from the ray directions and beats a constant background (which can only paint
    it with geometry) in held-out PSNR; the mask term is off (nothing to compare with)."""
    from sdfrecon.training.loop import seed_everything

    base = ["dataset.environment=sky", "dataset.use_masks=false", "task.train.steps=80"]
    out = {}
    for kind in ("auto", "constant"):
        cfg = cfg_for(*base, f"model.background.kind={kind}")
        seed_everything(0)
        f = build_fitter(cfg, torch.device("cpu"))
        assert f.split.train.masks is None
        assert (f.field.background_net is not None) == (kind == "auto")
        for _ in range(80):
            losses = f.step()
        assert ("mask" in losses) == (kind == "constant")
        out[kind] = f.evaluate_views()[0]["psnr"]
    assert out["auto"] > out["constant"] + 2.0, out


def test_background_match_costs_the_optical_depth_of_pixels_the_background_explains():
    """``task.train.weights.background_match`` (no masks only): a ray whose pixel the learned
    background already explains costs its optical depth, weighted by how well it matches; the
    term is absent with masks (the mask term says the same with the truth) and at weight 0."""
    from sdfrecon.training.loop import seed_everything

    unmasked = ["dataset.environment=sky", "dataset.use_masks=false"]
    for extra, weight, present in ((unmasked, 0.01, True), (unmasked, 0.0, False), ([], 0.01, False)):
        seed_everything(0)
        f = build_fitter(cfg_for(*extra, f"task.train.weights.background_match={weight}"), torch.device("cpu"))
        losses = f.step()
        assert ("background_match" in losses) == present, (extra, weight)
        if present:
            assert math.isfinite(losses["background_match"]) and losses["background_match"] >= 0.0


def test_max_steps_trains_past_the_schedule_and_evaluations_can_score_the_zero_level_and_keep_meshes(tmp_path):
    """``task.train.max_steps`` goes on past ``steps`` (the cosine's length: the rate holds its
    floor there); ``task.eval.zero_level`` adds the same fit's zero-level figures to each
    evaluation row and ``task.eval.save_meshes`` keeps each evaluation's mesh (what the
    benchmarks read instead of driving the fitter)."""
    from sdfrecon.records.runs import RunRecord, read_metrics
    from sdfrecon.tasks.fit_images import run

    cfg = cfg_for("task.train.steps=6", "task.train.max_steps=10", "task.eval.every_steps=5",
                  "task.eval.zero_level=true", "task.eval.save_meshes=true", "task.gif.frames=0",
                  "task.eval.fail_on_collapse=false", "progress=false")
    rec = RunRecord.create(tmp_path / "run", task="fit_images", runs_root=tmp_path)
    run(cfg, rec)
    assert rec.data["summary"]["steps"] == 10
    rows = read_metrics(tmp_path / "run")
    train = [r for r in rows if r["kind"] == "train"]
    assert train[-1]["step"] == 10 and train[-1]["lr"] == pytest.approx(cfg.task.train.lr * cfg.task.train.min_lr_factor)
    (ev,) = [r for r in rows if r["kind"] == "eval" and r["at"] == "step 5"]
    for k in ("chamfer_l1_frac", "fscore", "normal_consistency"):
        assert ev[f"{k}_zero_level"] is not None and ev[k] is not None
    assert ev["eval_view_count"] == 2 and ev["sdf_evals_per_ray"] > 0
    assert load_mesh(tmp_path / "run" / "eval" / "mesh_step5.ply").n_faces > 0


def test_max_steps_must_be_a_positive_count():
    from sdfrecon.tasks.images_settings import ImageTrainSettings

    with pytest.raises(ConfigError, match="task.train.max_steps"):
        ImageTrainSettings(max_steps=0)
    assert ImageTrainSettings(steps=7).stop_steps == 7 and ImageTrainSettings(steps=7, max_steps=9).stop_steps == 9


def test_the_volume_term_presses_the_surface_inward():
    """``task.train.weights.volume``: the mean occupancy sigmoid(−d/τ) of the renderer's samples;
    absent at weight 0, and on its own (no photometric or mask term to hold the surface) it
    shrinks the solid: fewer points of the box inside after a few steps."""
    from sdfrecon.training.loop import seed_everything

    seed_everything(0)
    assert "volume" not in build_fitter(cfg_for(), torch.device("cpu")).step()
    seed_everything(0)
    f = build_fitter(cfg_for("task.train.weights.volume=1.0", "task.train.weights.rgb=0", "task.train.weights.mask=0",
                             "task.train.lr=1e-2", "task.train.volume_width=0.05"), torch.device("cpu"))
    probe = torch.rand(20000, 3, generator=torch.Generator().manual_seed(1)) * 2 - 1
    with torch.no_grad():
        before = (f.field.sdf_net(probe) < 0).float().mean().item()
    losses = [f.step()["volume"] for _ in range(30)]
    with torch.no_grad():
        after = (f.field.sdf_net(probe) < 0).float().mean().item()
    assert all(math.isfinite(v) and 0.0 <= v <= 1.0 for v in losses)
    assert before > 0.05 and after < 0.8 * before, (before, after)
    assert losses[-1] < losses[0], losses
    # with volume_decay the weight falls linearly to 0, as the curvature's over curvature_decay
    seed_everything(0)
    g = build_fitter(cfg_for("task.train.weights.volume=0.1", "task.train.volume_decay=[2,4]"), torch.device("cpu"))
    factors, present = [], []
    for _ in range(6):
        factors.append(g.volume_factor())
        present.append("volume" in g.step())
    assert factors == [1.0, 1.0, 1.0, 0.5, 0.0, 0.0]  # at steps 0…5: linear from step 2 to 4
    assert present == [True, True, True, True, False, False]


def test_the_colour_turntable_orbits_the_datasets_up_axis():
    """The turntable's ring lies at a constant height along the dataset's up, whatever it is: DTU
    and COLMAP captures have up = [0, −1, 0] (a lookup of the three positive axes orbited z)."""
    from types import SimpleNamespace

    from sdfrecon.geometry.camera import Camera
    from sdfrecon.geometry.poses import look_at
    from sdfrecon.tasks.fit_images import turntable_cameras

    cam = Camera.from_fov(32, 32, 40.0, look_at([3.0, 0.0, 0.0], [0.0, 0.0, 0.0], "z"))
    split = SimpleNamespace(train=SimpleNamespace(bound_center=torch.zeros(3), cameras=[cam]))
    for up in ([0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 1.0, 0.0], "-y"):
        cams = turntable_cameras(split, 8, 16, up, 30.0)
        u = torch.tensor([0.0, -1.0, 0.0] if up == "-y" else up, dtype=torch.float64)
        u = u / u.norm()
        height = torch.stack([c.c2w[:3, 3].double() @ u for c in cams])
        assert torch.allclose(height, torch.full_like(height, 3.0 * math.sin(math.radians(30.0))), atol=1e-5), (up, height)
        # and each frame's image up points along it (OpenCV: the camera's −y axis)
        assert all(float(-c.c2w[:3, 1].double() @ u) > 0.5 for c in cams), up
