"""``task=export`` (sdfrecon/tasks/export.py): a tiny real torus fit is exported by the command line
into ``<run>/export/<time>/``; the mesh lies near the torus, the GLB and OBJ load back with their
texture, the texture holds the colour net's colours, cleaning drops planted floaters, tiled meshing
matches one grid, and runs that cannot be exported are a ConfigError naming ``run``."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh
from omegaconf import OmegaConf

from sdfrecon.config.errors import ConfigError
from sdfrecon.geometry.mesh import Mesh, load_mesh
from sdfrecon.geometry.mesh_clean import drop_small_components, drop_unseen
from sdfrecon.geometry.meshing import extract_mesh, extract_tiled
from sdfrecon.models.field import vertex_colors
from sdfrecon.tasks.export import load_fitter, source_run
from sdfrecon.tasks.export_settings import ExportTaskSettings

REPO = Path(__file__).resolve().parents[2]

# the synthetic torus (R = 1, r = 0.25) from 10 views of 24×24, 30 steps: about 25 s on 2 cores
TINY_FIT = ["task=fit_images", "dataset=synthetic", "scene=torus", "dataset.camera.n_views=10",
            "dataset.camera.width=24", "dataset.camera.height=24", "dataset.eval_views=2", "dataset.n_gt_points=2000",
            "task.train.batch_rays=256", "renderer.n_coarse=16", "renderer.n_fine=8", "task.train.n_eik_uniform=128",
            "task.train.n_eik_near=128", "task.eval.resolution=32", "task.eval.every_steps=0",
            "task.eval.n_samples=2000", "task.mesh.resolution=32", "task.metrics.n_samples=2000", "task.gif.frames=0",
            "task.train.steps=30", "task.train.keep_checkpoint=weights",
            # no triplane: in 30 steps its planes, learning at the grids' rate, still tint the colours
            # (blue over green at 32² or 512²), and the colours are asserted below
            "model.color.plane_resolution=0"]
# tiles of 32 cells over a 64³ grid (8 tiles), every cleaning switch on
EXPORT = ["task=export", "task.resolution=64", "task.tile=32", "task.texture.size=256",
          "task.clean.visible_only=true", "task.clean.min_component_frac=0.1", "task.clean.decimate_faces=3000",
          # 4 new views of 24² along an orbit, a little farther than the training cameras
          "task.views.enabled=true", "task.views.frames=4", "task.views.resolution=24", "task.views.radius_factor=1.2",
          "task.views.elevation_deg=40"]
VIEW_KINDS = ("rgb", "depth", "normal")


def _cli(runs: Path, *args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-m", "sdfrecon", *args, f"runs_dir={runs}", "progress=false", "device=cpu"],
                          cwd=REPO, capture_output=True, text=True, timeout=600, env=env)


def torus_sdf(p: np.ndarray) -> np.ndarray:
    q = np.stack([np.linalg.norm(p[:, :2], axis=1) - 1.0, p[:, 2]], 1)
    return np.linalg.norm(q, axis=1) - 0.25


@pytest.fixture(scope="module")
def fitted(tmp_path_factory) -> tuple[Path, Path]:
    runs = tmp_path_factory.mktemp("runs")
    p = _cli(runs, *TINY_FIT)
    assert p.returncode == 0, p.stderr[-3000:]
    (run_dir,) = (runs / "fit_images" / "torus").iterdir()
    return runs, run_dir


@pytest.fixture(scope="module")
def exported(fitted) -> Path:
    runs, run_dir = fitted
    rid = json.loads((run_dir / "run.json").read_text())["id"]
    p = _cli(runs, *EXPORT, f"run={rid}")  # by id: runs_dir/<id with -- as />
    assert p.returncode == 0, p.stderr[-3000:]
    (out,) = (run_dir / "export").iterdir()
    return out


@pytest.fixture(scope="module")
def fitter(fitted):
    _, run_dir = fitted
    rec = json.loads((run_dir / "run.json").read_text())
    return load_fitter(OmegaConf.create(rec["config"]), "fit_images", run_dir / "checkpoint.pt", torch.device("cpu"))


def test_export_writes_its_record_linked_to_the_run(fitted, exported):
    _, run_dir = fitted
    rec = json.loads((exported / "run.json").read_text())
    src = json.loads((run_dir / "run.json").read_text())
    assert rec["status"] == "completed" and rec["task"] == "export"
    assert rec["source"]["id"] == src["id"] and Path(rec["source"]["dir"]) == run_dir.resolve()
    assert rec["id"].startswith(src["id"] + "--export--")
    s = rec["summary"]
    assert s["source_run"] == src["id"] and s["resolution"] == 64 and s["faces"] <= 3000 < s["faces_extracted"]
    assert s["mesh_level_reason"] if s["mesh_level"] == 0 else s["silhouette_error"] is not None
    kinds = {a["path"]: a["kind"] for a in rec["artifacts"]}
    views = {f"views/{k}_{i:03d}.png": "image" for k in VIEW_KINDS for i in range(4)}
    assert kinds == {"mesh.ply": "mesh", "textured.glb": "textured_mesh", "textured.obj": "textured_mesh",
                     "textured.mtl": "material", "textured.png": "texture", **views,
                     **{f"views/{k}.gif": "gif" for k in VIEW_KINDS}, **{f"views/{k}.mp4": "video" for k in VIEW_KINDS}}


def test_the_service_shows_the_export_on_its_runs_page(fitted, exported, tmp_path):
    """The real export as the results service serves it: on its run's page and API with its numbers,
    its files served as written, and not a run of the list."""
    from tests.service.svc_helpers import make_client

    runs, run_dir = fitted
    rid = json.loads((run_dir / "run.json").read_text())["id"]
    s = json.loads((exported / "run.json").read_text())["summary"]
    with make_client(runs, tmp_path / "glb") as c:
        assert [r["id"] for r in c.get("/api/runs").json()["items"]] == [rid]
        (x,) = c.get(f"/api/runs/{rid}/exports").json()["items"]
        assert x["name"] == exported.name and x["status"] == "completed"
        assert (x["resolution"], x["faces"], x["components"], x["texture_size"]) == (64, s["faces"], 1, 256)
        assert x["level"] == s["mesh_level"] and len(x["files"]) == 5 + 18 and all(f["exists"] for f in x["files"])
        mp4 = c.get(f"/api/runs/{rid}/files/export/{exported.name}/views/rgb.mp4", headers={"Range": "bytes=0-99"})
        assert mp4.status_code == 206 and mp4.headers["content-type"] == "video/mp4" and len(mp4.content) == 100
        glb = c.get(f"/api/runs/{rid}/files/export/{exported.name}/textured.glb")
        assert glb.status_code == 200 and glb.content == (exported / "textured.glb").read_bytes()
        assert c.get(f"/api/runs/{rid}/meshes/export--{exported.name}--mesh.glb").content[:4] == b"glTF"
        html = c.get(f"/runs/{rid}").text
        assert f'href="/api/runs/{rid}/files/export/{exported.name}/textured.obj"' in html


def test_mesh_lies_near_the_torus_with_its_colours(fitted, exported):
    def distance(mesh: Mesh) -> float:  # mean |exact SDF| over area-uniform samples
        return float(np.abs(torus_sdf(mesh.sample(20000, np.random.default_rng(0))[0])).mean())

    m = load_mesh(exported / "mesh.ply")
    # 30 steps from the visual hull: ~4% of R off the true surface (the bounding sphere: ~40%), and
    # decimated at twice the run's resolution no farther than the run's own mesh
    d, own = distance(m), distance(load_mesh(fitted[1] / "mesh.ply"))
    assert d < 0.06 and d < own + 0.005, (d, own)
    assert m.n_components() == 1 and m.colors is not None
    # the torus is orange (0.85, 0.45, 0.2), lit
    mean = m.colors.astype(float).mean(0)
    assert mean[0] > mean[1] > mean[2], mean


def test_glb_and_obj_load_back_with_their_texture(exported):
    g = trimesh.load(exported / "textured.glb", force="mesh")
    assert isinstance(g.visual, trimesh.visual.TextureVisuals)
    assert g.visual.material.baseColorTexture.size == (256, 256)
    assert list(g.visual.material.baseColorFactor) == [255, 255, 255, 255]  # the texture is not dimmed
    uv = np.asarray(g.visual.uv)
    assert uv.shape == (len(g.vertices), 2) and uv.min() >= 0.0 and uv.max() <= 1.0
    assert abs(g.area - load_mesh(exported / "mesh.ply").area()) < 1e-3 * g.area  # the same surface
    o = trimesh.load(exported / "textured.obj", force="mesh")
    assert isinstance(o.visual, trimesh.visual.TextureVisuals) and o.visual.material.image.size == (256, 256)
    assert "map_Kd textured.png" in (exported / "textured.mtl").read_text()


def test_texture_holds_the_colour_nets_colours(exported, fitter):
    g = trimesh.load(exported / "textured.glb", force="mesh")
    img = np.asarray(g.visual.material.baseColorTexture.convert("RGB")).astype(float)
    rng = np.random.default_rng(0)
    fi = rng.integers(0, len(g.faces), 400)
    b = rng.dirichlet([2.0, 2.0, 2.0], 400)
    tri = g.faces[fi]
    p = (g.vertices[tri] * b[..., None]).sum(1)
    n = (np.asarray(g.vertex_normals)[tri] * b[..., None]).sum(1)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    q = (np.asarray(g.visual.uv)[tri] * b[..., None]).sum(1)
    s = img.shape[0]
    texel = img[np.clip(((1 - q[:, 1]) * s).astype(int), 0, s - 1), np.clip((q[:, 0] * s).astype(int), 0, s - 1)]
    net = vertex_colors(fitter.field, Mesh(p, np.zeros((0, 3), dtype=np.int64), n), torch.device("cpu")).astype(float)
    err = np.abs(texel - net).mean()
    # a texture of another mesh or flipped rows would miss by tens of levels
    shuffled = np.abs(texel - net[rng.permutation(len(net))]).mean()
    assert err < 4.0 and err < 0.5 * shuffled, (err, shuffled)


def _trace_torus(o: np.ndarray, d: np.ndarray, world: np.ndarray | None) -> np.ndarray:
    """The distance along each ray (scene coordinates, unit directions; ``world``: world_from_scene,
    None: the same) to the exact torus, in scene units, by sphere tracing its SDF; inf for a miss."""
    a = np.eye(4) if world is None else np.asarray(world, dtype=np.float64)
    scale = abs(np.linalg.det(a[:3, :3])) ** (1 / 3)
    t = np.zeros(len(o))
    for _ in range(200):
        t += torus_sdf((o + t[:, None] * d) @ a[:3, :3].T + a[:3, 3]) / scale
    hit = np.abs(torus_sdf((o + t[:, None] * d) @ a[:3, :3].T + a[:3, 3])) < 1e-4
    return np.where(hit, t, np.inf)


def test_new_views_along_an_orbit(fitted, exported, fitter):
    """task.views: 4 views on an orbit 1.2× the training cameras' distance; each kind a PNG a frame and
    a GIF of the 4. The PNGs hold the volume renderer's views of those cameras (colour, depth on the
    path's one scale, normals), and the depth and silhouettes are the exact torus', to the accuracy a
    30-step fit has (its expected depth lies ~0.09 R behind the surface: VolSDF's β is still wide)."""
    from PIL import Image

    from sdfrecon.tasks.fit_images import turntable_cameras

    s = json.loads((exported / "run.json").read_text())["summary"]
    ds = fitter.split.train
    c = ds.bound_center.double()
    mean = float(np.mean([float((cam.center - c).norm()) for cam in ds.cameras]))
    assert s["views_frames"] == 4 and s["views_resolution"] == 24 and s["views_kinds"] == list(VIEW_KINDS)
    assert s["views_radius"] == pytest.approx(1.2 * mean)
    lo, hi = s["views_depth_range"]
    assert (lo, hi) == pytest.approx((1.2 * mean - ds.bound_radius, 1.2 * mean + ds.bound_radius))
    for k in VIEW_KINDS:
        gif = Image.open(exported / "views" / f"{k}.gif")
        assert gif.n_frames == 4 and gif.size == (24, 24)
        # the MP4 (H.264, lossy) holds the same 4 frames, to a few grey levels on average
        pngs = [np.asarray(Image.open(exported / "views" / f"{k}_{i:03d}.png").convert("RGB"), float) for i in range(4)]
        frames = _mp4_frames(exported / "views" / f"{k}.mp4")
        assert len(frames) == 4 and frames[0].shape == (24, 24, 3)
        assert max(np.abs(f - p).mean() for f, p in zip(frames, pngs)) < 8.0
    grey = (hi - lo) / (0.85 * 255)  # the distance one grey level of the depth PNGs spans
    errs, agree = [], []
    for i, cam in enumerate(turntable_cameras(fitter.split, 4, 24, (0.0, 0.0, 1.0), 40.0, 1.2)):
        rgb, depth, normal = (np.asarray(Image.open(exported / "views" / f"{k}_{i:03d}.png").convert("RGB"), float)
                              for k in VIEW_KINDS)
        view = fitter.render_camera(cam, normals=True)
        mask = view.opacity.numpy() > 0.5
        assert np.abs(rgb - 255 * view.rgb.numpy()).max() <= 1.5
        assert ((depth[..., 0] > 0) == mask).all() and (normal[~mask] == 255).all()  # black / white backgrounds
        # grey g = 0.15 + 0.85 (1 − (t − lo) / (hi − lo)) back to the distance along the ray
        t_img = lo + (1 - (depth[..., 0] / 255 - 0.15) / 0.85) * (hi - lo)
        assert np.abs(t_img - view.depth.numpy())[mask].max() <= grey
        n_img = normal / 255 * 2 - 1
        cos = (n_img * view.normal.numpy()).sum(-1)[mask] / np.linalg.norm(n_img, axis=-1)[mask]
        assert cos.min() > 0.99
        assert rgb[mask].mean(0)[0] > rgb[mask].mean(0)[1] > rgb[mask].mean(0)[2]  # the orange torus
        o, d = (x.double().numpy() for x in cam.rays())
        t = _trace_torus(o, d, fitter.split.full.world_from_scene).reshape(24, 24)
        agree.append((np.isfinite(t) == mask).mean())
        errs.append(np.abs(t_img - t)[mask & np.isfinite(t)])
    assert np.mean(agree) > 0.9, agree  # the silhouettes are the torus'
    assert np.median(np.concatenate(errs)) < 0.08 * ds.bound_radius, np.median(np.concatenate(errs))



@pytest.mark.parametrize("path", ["cameras", "train"])
def test_views_from_the_runs_own_cameras(fitted, fitter, tmp_path, path):
    """task.views.path=cameras (train): the run's held-out (training) cameras as its dataset has
    them, each PNG the volume renderer's view of that camera, the depth scale spanning them all."""
    from PIL import Image

    from sdfrecon.records.runs import RunRecord
    from sdfrecon.tasks.export import _views
    from sdfrecon.tasks.export_settings import ExportViewSettings

    _, run_dir = fitted
    src_cfg = OmegaConf.create(json.loads((run_dir / "run.json").read_text())["config"])
    out = tmp_path / "x"
    rec = RunRecord.create(out, task="export", runs_root=tmp_path)
    v = ExportViewSettings.from_config({"enabled": True, "path": path, "depth": False, "normals": False,
                                        "frames": 1, "resolution": 8})  # the orbit's keys: unused
    s = _views(fitter, v, src_cfg, out, rec, lambda it, total=None: it)
    cams = (fitter.split.eval if path == "cameras" else fitter.split.train).cameras
    assert s["views_path"] == path and s["views_frames"] == len(cams) == (2 if path == "cameras" else 8)
    assert s["views_size"] == [24, 24] and "views_resolution" not in s and s["views_kinds"] == ["rgb"]
    c, r = fitter.split.full.bound_center.double(), fitter.split.full.bound_radius
    d = [float((cam.center - c).norm()) for cam in cams]
    assert s["views_depth_range"] == pytest.approx([max(min(d) - r, 0.0), max(d) + r])
    for i, cam in enumerate(cams):
        png = np.asarray(Image.open(out / "views" / f"rgb_{i:03d}.png").convert("RGB"), float)
        assert np.abs(png - 255 * fitter.render_camera(cam).rgb.numpy()).max() <= 1.5
    assert Image.open(out / "views" / "rgb.gif").n_frames == len(cams)

def _mp4_frames(path: Path) -> list[np.ndarray]:
    """An MP4's frames (H, W, 3) float in [0, 255], read back through imageio-ffmpeg's ffmpeg."""
    import imageio_ffmpeg

    gen = imageio_ffmpeg.read_frames(str(path))
    meta = next(gen)
    w, h = meta["size"]
    return [np.frombuffer(f, np.uint8).reshape(h, w, 3).astype(float) for f in gen]


def test_views_from_another_datasets_cameras(fitted, fitter, tmp_path):
    """task.views.path=dataset: the cameras of another capture of the same world (here the run's
    held-out views written as a Blender folder), each PNG the volume renderer's view of that
    camera; an MP4 alone with video=mp4. Cameras of a dataset pass through the input's world: a
    run whose scene is the world scaled by 2 and shifted sees them scaled and shifted the other way."""
    from PIL import Image

    from sdfrecon.data.nerf_synthetic import write_nerf_synthetic
    from sdfrecon.records.runs import RunRecord
    from sdfrecon.tasks.export import _views, dataset_cameras
    from sdfrecon.tasks.export_settings import ExportViewSettings

    _, run_dir = fitted
    src_cfg = OmegaConf.create(json.loads((run_dir / "run.json").read_text())["config"])
    write_nerf_synthetic(tmp_path / "other", fitter.split.eval)
    other = {"kind": "nerf_synthetic", "root": str(tmp_path / "other"), "size": None}
    out = tmp_path / "x"
    rec = RunRecord.create(out, task="export", runs_root=tmp_path)
    v = ExportViewSettings.from_config({"enabled": True, "path": "dataset", "dataset": other, "depth": False,
                                        "normals": False, "video": "mp4"})
    s = _views(fitter, v, src_cfg, out, rec, lambda it, total=None: it)
    cams = fitter.split.eval.cameras
    assert s["views_path"] == "dataset" and s["views_frames"] == len(cams) == 2 and s["views_size"] == [24, 24]
    for i, cam in enumerate(cams):
        png = np.asarray(Image.open(out / "views" / f"rgb_{i:03d}.png").convert("RGB"), float)
        assert np.abs(png - 255 * fitter.render_camera(cam).rgb.numpy()).max() <= 1.5
    assert len(_mp4_frames(out / "views" / "rgb.mp4")) == 2 and not (out / "views" / "rgb.gif").exists()
    kinds = {a["path"]: a["kind"] for a in rec.data["artifacts"]}
    assert kinds["views/rgb.mp4"] == "video"
    world = np.diag([2.0, 2.0, 2.0, 1.0])
    world[:3, 3] = (0.5, -1.0, 0.25)  # world = 2 · scene + t: scene = (world − t) / 2
    moved = dataset_cameras(other, world)
    for a, b in zip(moved, cams):
        assert np.allclose(a.center.numpy(), (b.center.numpy() - world[:3, 3]) / 2, atol=1e-5)
        assert np.allclose(a.c2w.numpy()[:3, :3], b.c2w.numpy()[:3, :3], atol=1e-5)
    with pytest.raises(ConfigError) as e:
        dataset_cameras({"kind": "nerf_synthetic", "root": str(tmp_path / "nowhere")}, None)
    assert e.value.field.startswith("task.views.") and "nowhere" in str(e.value)


def test_cleaning_drops_planted_floaters(exported, fitter):
    m = load_mesh(exported / "mesh.ply")
    blob, _ = extract_mesh(lambda x: x.norm(dim=-1) - 0.05, 16, (-0.1,) * 3, (0.1,) * 3)
    ds = fitter.split.full
    r = ds.bound_radius
    near = blob.transformed(1.0, np.array([0.0, 0.0, 0.0]))         # in the hole of the torus: seen
    far = blob.transformed(1.0, np.array([0.0, 0.0, 1.2 * r]))      # beyond the bounding sphere
    planted = Mesh(np.concatenate([m.vertices, near.vertices, far.vertices]),
                   np.concatenate([m.faces, near.faces + m.n_vertices, far.faces + m.n_vertices + near.n_vertices]))
    assert planted.n_components() == 3
    small, dropped = drop_small_components(planted, 0.1)
    assert dropped == 2 and small.n_faces == m.n_faces
    seen = drop_unseen(planted, fitter.split.train.cameras, ds.bound_center.double().numpy(), r)
    assert seen.n_components() == 2 and seen.n_faces == m.n_faces + near.n_faces


def test_tiles_mesh_as_one_grid():
    def torus(x):
        return torch.stack([x[:, :2].norm(dim=1) - 1.0, x[:, 2]], 1).norm(dim=1) - 0.25

    one, _ = extract_mesh(torus, 65, (-1.5,) * 3, (1.5,) * 3)
    tiled, stats = extract_tiled(torus, 65, (-1.5,) * 3, (1.5,) * 3, tile=16)
    assert abs(tiled.area() - one.area()) < 1e-6 * one.area()
    assert trimesh.Trimesh(tiled.vertices, tiled.faces, process=False).is_watertight  # seams welded
    assert tiled.n_components() == 1 and stats.total_points == 65 ** 3


def _record(tmp: Path, name: str, src: Path, **change) -> Path:
    d = tmp / name
    d.mkdir()
    rec = json.loads((src / "run.json").read_text()) | change
    (d / "run.json").write_text(json.dumps(rec))
    return d


def test_runs_that_cannot_be_exported_name_run(fitted, tmp_path):
    runs, run_dir = fitted

    def check(value, *words):
        with pytest.raises(ConfigError) as e:
            source_run(OmegaConf.create({"run": None if value is None else str(value), "runs_dir": str(runs)}))
        assert e.value.field == "run" and all(w in str(e.value) for w in words), str(e.value)

    check(None, "run=<run directory or run id>")
    check(tmp_path / "nope", "neither a run directory nor the id")
    check(tmp_path, "no run.json")
    check(_record(tmp_path, "running", run_dir, status="running"), "running, not completed", "resume=")
    check(_record(tmp_path, "render", run_dir, task="render"), "a render run")
    check(_record(tmp_path, "none", run_dir), "no checkpoint.pt", "keep_checkpoint=weights")
    ok = _record(tmp_path, "ok", run_dir)
    shutil.copy(run_dir / "checkpoint.pt", ok / "checkpoint.pt")
    assert source_run(OmegaConf.create({"run": str(ok), "runs_dir": str(runs)}))[0] == ok


def test_the_command_line_refuses_a_run_without_checkpoint(fitted, tmp_path):
    runs, run_dir = fitted
    p = _cli(tmp_path, "task=export", f"run={_record(tmp_path, 'bare', run_dir)}")
    assert p.returncode == 2 and "error: invalid configuration: run:" in p.stderr and "no checkpoint.pt" in p.stderr


@pytest.mark.parametrize("key,value", [("resolution", 4), ("level", "high"), ("tile", 30), ("texture", {"size": 8}),
                                       ("clean", {"min_component_frac": 2.0}), ("clean", {"visible_only": "yes"}),
                                       ("views", {"path": "spiral"}), ("views", {"frames": 0}),
                                       ("views", {"elevation_deg": 90}), ("views", {"radius_factor": 0}),
                                       ("views", {"resolution": 5000}), ("views", {"depth": "yes"}),
                                       ("views", {"enabled": True, "rgb": False, "depth": False, "normals": False}),
                                       ("views", {"video": "avi"}), ("views", {"path": "dataset"}),
                                       ("views", {"path": "dataset", "dataset": {"root": "x"}}),
                                       ("views", {"dataset": {"kind": "nerf_synthetic", "root": "x"}})])
def test_settings_name_the_bad_key(key, value):
    with pytest.raises(ConfigError) as e:
        ExportTaskSettings.from_config({key: value})
    assert e.value.field.startswith(f"task.{key}") or e.value.field == "task.tile", e.value.field
