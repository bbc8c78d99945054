"""``task=fit_images`` (sdfrecon/tasks/fit_images.py): a short fit of a synthetic sphere learns,
resume is exact, the NaN guard, the collapse rule, the renderer's and the terms' settings. The
command line end to end (outputs, record, bad input, collapsed runs) is in
tests/tasks/test_fit_images_cli.py, the capture layouts, backgrounds and later terms in
tests/tasks/test_fit_images_layouts.py: files of their own, so that ``pytest -n auto --dist
loadfile`` spreads this long module's fits over the workers."""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from sdfrecon.config.errors import ConfigError
from sdfrecon.config.schemas import register_resolvers
from sdfrecon.evaluation.collapse import CollapseRule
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

    # view_ramp null: the view direction counts from step 0 (the default's ramp holds it at 0 early)
    f = build_fitter(cfg_for("task.train.steps=2", "task.train.view_ramp=null",
                             f"model.color.use_normals={str(use_normals).lower()}"),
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


def test_the_view_ramp_holds_the_colour_view_independent_then_lets_the_direction_in():
    """view_ramp [2, 4]: the colour net's view weight is 0 for steps 0–2, 0.5 at 3, 1 from 4; at 0 the
    colour of a point is the same from every direction; without a ramp (null) it is 1 from step 0."""
    torch.manual_seed(0)
    f = build_fitter(cfg_for("task.train.view_ramp=[2,4]"), torch.device("cpu"))
    net = f.field.color_net
    assert net.use_view_dirs
    weights = []
    for _ in range(6):
        f.step()
        weights.append(float(net.view_weight))
    assert weights == [0.0, 0.0, 0.0, 0.5, 1.0, 1.0]
    net.set_view_weight(0.0)
    x = torch.rand(5, 3) * 2 - 1
    _, feat = f.field.sdf_net.forward_with_features(x)
    d = torch.nn.functional.normalize(torch.randn(5, 3), dim=-1)
    with torch.no_grad():
        torch.testing.assert_close(net(x, view_dirs=d, features=feat), net(x, view_dirs=-d, features=feat))
    g = build_fitter(cfg_for("task.train.view_ramp=null"), torch.device("cpu"))
    g.step()
    assert float(g.field.color_net.view_weight) == 1.0
    with pytest.raises(ConfigError, match=r"task\.train\.view_ramp"):
        build_fitter(cfg_for("task.train.view_ramp=[4,2]"), torch.device("cpu"))


def test_the_curvature_weight_falls_to_its_floor():
    """curvature_decay [2, 4] with curvature_floor 0.2: 1 until step 2, then linear to 0.2 at 4, held."""
    torch.manual_seed(0)
    f = build_fitter(cfg_for("task.train.gradient=numerical", "task.train.curvature_decay=[2,4]",
                             "task.train.curvature_floor=0.2"), torch.device("cpu"))
    factors = []
    for _ in range(6):
        f.step()
        factors.append(f.curvature_factor())
    assert factors == pytest.approx([1.0, 1.0, 0.6, 0.2, 0.2, 0.2])
    with pytest.raises(ConfigError, match=r"task\.train\.curvature_floor"):
        build_fitter(cfg_for("task.train.curvature_floor=1.5"), torch.device("cpu"))
