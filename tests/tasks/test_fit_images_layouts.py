"""``task=fit_images`` in other worlds and with its later terms (split from
tests/tasks/test_fit_images.py, so that ``pytest -n auto --dist loadfile`` can run it on another
worker): the capture layouts reconstruct like the scene and write the mesh in their world, unmasked
views over an environment learn the background, the background-match term, max_steps, the volume
term and the colour turntable's axis."""
from __future__ import annotations

import math

import pytest
import torch
from hydra import compose, initialize_config_dir

from sdfrecon.config.errors import ConfigError
from sdfrecon.config.schemas import register_resolvers
from sdfrecon.geometry.mesh import load_mesh
from sdfrecon.tasks.image_fitter import build_fitter
from tests.tasks.test_fit_images import REPO, SMALL, cfg_for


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
