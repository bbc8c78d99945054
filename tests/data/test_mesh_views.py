"""Procedural meshes (sdfrecon/data/procedural.py) and VTK renders of meshes as multi-view datasets
(sdfrecon/data/mesh_views.py): exact camera alignment, config loading, cache, ground-truth meshes."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import trimesh

from sdfrecon.config.errors import ConfigError
from sdfrecon.config.root import stem
from sdfrecon.data import mesh_views as mv
from sdfrecon.data.mesh_views import MeshRenderOptions, render_mesh_views
from sdfrecon.data.points import load_point_cloud
from sdfrecon.data.procedural import (PROCEDURAL, ROD_RADIUS_FRAC, PLANE_THICKNESS_FRAC, procedural_mesh,
                                      resolve_mesh_source)
from sdfrecon.data.split import load_multiview
from sdfrecon.geometry.camera import Camera, ray_sphere_interval
from sdfrecon.geometry.mesh import Mesh
from sdfrecon.geometry.poses import fibonacci_poses, look_at

from tests.data.test_multiview import make_blender

SPHERE_CENTER = np.array([0.1, -0.2, 0.3])
SPHERE_RADIUS = 0.8


def _sphere_mesh() -> Mesh:
    """A fine icosphere (5 subdivisions: 10242 vertices) of radius 0.8 at SPHERE_CENTER."""
    ico = trimesh.creation.icosphere(subdivisions=5, radius=SPHERE_RADIUS)
    return Mesh(np.asarray(ico.vertices) + SPHERE_CENTER, np.asarray(ico.faces, dtype=np.int64))


def _analytic_coverage(cam: Camera, s: int) -> np.ndarray:
    """Share of each pixel's s×s sub-pixel rays (Camera.rays at s× size) that hit the sphere."""
    hi = Camera(cam.width * s, cam.height * s, cam.fx * s, cam.fy * s, cam.cx * s, cam.cy * s, cam.c2w)
    o, d = hi.rays(dtype=torch.float64)
    _, _, hit = ray_sphere_interval(o, d, torch.as_tensor(SPHERE_CENTER), SPHERE_RADIUS)
    return hit.double().numpy().reshape(cam.height, s, cam.width, s).mean(axis=(1, 3))


def _centroid(w: np.ndarray) -> np.ndarray:
    """Coverage-weighted centroid (u, v) in pixels (centres at +0.5)."""
    vv, uu = np.mgrid[0:w.shape[0], 0:w.shape[1]] + 0.5
    return np.array([(w * uu).sum(), (w * vv).sum()]) / w.sum()


def test_render_aligns_with_camera_rays():
    """The coverage of a rendered sphere matches the analytic ray–sphere coverage of Camera.rays,
    supersampled the same way: the sphere is off the image centre (cameras look past it), so a
    flipped row order, a mirrored image or a half-pixel shift would all show in the centroids."""
    eyes = [(2.6, 0.4, 0.8), (-1.0, 2.3, -1.2), (0.3, -0.5, 2.9)]
    cams = [Camera.from_fov(64, 64, 40.0, look_at(e, (0.35, 0.05, 0.15), "z")) for e in eyes]
    wide = Camera.from_fov(64, 48, 40.0, look_at((2.2, -3.2, 0.1), (0.0, 0.0, 0.5), "z"))  # not square
    sphere, opts = _sphere_mesh(), MeshRenderOptions(supersample=3)
    ds = render_mesh_views(sphere, cams, opts)
    ds_wide = render_mesh_views(sphere, [wide], opts)
    views = [(cam, ds.masks[i], ds.images[i]) for i, cam in enumerate(cams)] + \
        [(wide, ds_wide.masks[0], ds_wide.images[0])]
    for i, (cam, mask, image) in enumerate(views):
        want = _analytic_coverage(cam, 3)
        got = mask.double().numpy()
        iou = np.minimum(got, want).sum() / np.maximum(got, want).sum()
        off = np.abs(_centroid(got) - _centroid(want)).max()
        print(f"view {i}: IoU {iou:.4f}, centroid offset {off:.4f} px")
        assert iou >= 0.98, (i, iou)
        assert off <= 0.2, (i, off)
        assert 0.1 < want.mean() < 0.6  # the sphere is in the frame, not filling it
        # colour: white where nothing is covered, shaded mesh colour where fully covered
        img = image.numpy()
        assert np.allclose(img[got == 0], 1.0)
        assert (img[got == 1].mean(0) < 0.95).all()


def test_principal_point_must_be_centred():
    cam = Camera(32, 32, 40.0, 40.0, 17.0, 16.0, look_at((0, -3, 0), (0, 0, 0), "z"))
    with pytest.raises(ConfigError) as e:
        render_mesh_views(_sphere_mesh(), [cam])
    assert e.value.field.startswith("dataset.camera") and "principal point" in str(e.value)
    cam = Camera(32, 32, 40.0, 44.0, 16.0, 16.0, look_at((0, -3, 0), (0, 0, 0), "z"))
    with pytest.raises(ConfigError, match="square pixels"):
        render_mesh_views(_sphere_mesh(), [cam])


def test_vertex_colours_are_rendered():
    m = _sphere_mesh()
    m = Mesh(m.vertices, m.faces, colors=np.tile(np.array([[20, 200, 40]], np.uint8), (m.n_vertices, 1)))
    cam = Camera.from_fov(32, 32, 40.0, look_at(SPHERE_CENTER + [0, -3, 2], SPHERE_CENTER, "z"))
    ds = render_mesh_views(m, [cam], MeshRenderOptions(supersample=1, specular=0.0))
    px = ds.images[0, 16, 16].numpy()
    assert px[1] > 2 * px[0] and px[1] > 2 * px[2]
    plain = render_mesh_views(m, [cam], MeshRenderOptions(supersample=1, specular=0.0, vertex_colors=False))
    q = plain.images[0, 16, 16].numpy()
    assert q[0] > q[1] > q[2]  # the default material colour (0.8, 0.55, 0.35)



def test_textured_views_unlit_upright_and_aligned():
    """A unit quad in z = 0 whose texture is red on top, blue below, green added on the right,
    seen from +z with +y up: each quadrant its texel's colour exactly (unlit, no flip, no mirror),
    and its coverage the quad's analytic footprint (the same camera conversion as the Phong renders)."""
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    f = np.array([[0, 1, 2], [0, 2, 3]])
    tex = np.zeros((8, 8, 3), np.uint8)
    tex[:4], tex[4:] = (255, 0, 0), (0, 0, 255)
    tex[:, 4:, 1] = 255
    cam = Camera.from_fov(32, 32, 30.0, look_at((0.5, 0.5, 3.0), (0.5, 0.5, 0.0), "y"))
    img, cov = mv.render_textured_views(v, f, v[:, :2], tex, [cam], (0.0, 0.0, 0.0), supersample=1)
    i = img[0]
    for (r, c), want in (((10, 12), (1, 0, 0)), ((10, 20), (1, 1, 0)), ((22, 12), (0, 0, 1)), ((22, 20), (0, 1, 1))):
        assert np.allclose(i[r, c], want, atol=1e-6), ((r, c), i[r, c])
    o, d = cam.rays()
    t = -o[:, 2] / d[:, 2]  # where each pixel's ray meets z = 0
    hit = (o[:, :2] + t[:, None] * d[:, :2]).numpy()
    want = ((hit >= 0) & (hit <= 1)).all(1).reshape(32, 32)
    assert np.abs(cov[0] - want).sum() <= 2 * 32 * 0.6  # at most the quad's rim pixels differ
    assert np.allclose(i[~want & (cov[0] == 0)], 0.0)  # the background elsewhere
    with pytest.raises(ConfigError, match="square pixels"):
        mv.render_textured_views(v, f, v[:, :2], tex, [Camera(32, 32, 40.0, 44.0, 16.0, 16.0, cam.c2w)])

# -- procedural meshes --------------------------------------------------------------------------

@pytest.mark.parametrize("name", PROCEDURAL)
def test_procedural_mesh_is_closed_connected_outward(name):
    m = procedural_mesh(name)
    assert m.vertices.dtype == np.float64 and m.faces.dtype == np.int64
    tm = trimesh.Trimesh(m.vertices, m.faces, process=False)
    assert tm.is_watertight and tm.is_winding_consistent
    # closed with consistent winding: the signed volume is positive exactly when normals point out
    assert tm.volume > 0
    assert len(tm.split(only_watertight=False)) == 1 and m.n_components() == 1


def test_hex_nut_dimensions_and_flat_faces():
    m = procedural_mesh("hex_nut")
    lo, hi = m.vertices.min(0), m.vertices.max(0)
    assert hi[1] - lo[1] == pytest.approx(1.0)  # across flats (flats normal to ±y)
    assert hi[0] - lo[0] == pytest.approx(2 / math.sqrt(3))  # across corners
    assert hi[2] - lo[2] == pytest.approx(0.45)
    r = np.linalg.norm(m.vertices[:, :2], axis=1)
    assert r.min() == pytest.approx(0.28)
    n = m.face_normals()
    # exactly 6 + 2 flat directions for the outer surface, and none tilted
    outer = n[np.abs(n[:, 2]) < 1e-9]
    assert np.allclose(np.abs(n[np.abs(n[:, 2]) > 1e-9, 2]), 1.0)
    assert len(outer) == 2 * 48 * 2


def test_plane_has_thin_plates():
    m = procedural_mesh("plane")
    diag = m.bbox_diagonal()
    v = m.vertices
    wing = v[np.abs(v[:, 1]) > 0.3]  # only the main wings reach this far out
    assert np.ptp(wing[:, 2]) == pytest.approx(PLANE_THICKNESS_FRAC * diag, rel=1e-3)
    fin = v[v[:, 2] > 0.2]  # only the fin rises this high
    assert np.ptp(fin[:, 1]) == pytest.approx(PLANE_THICKNESS_FRAC * diag, rel=1e-3)
    assert np.ptp(v[:, 0]) == pytest.approx(2.0, abs=1e-6) and np.ptp(v[:, 1]) == pytest.approx(1.8, abs=1e-6)


def test_rods_are_thin():
    m = procedural_mesh("rods")
    diag = m.bbox_diagonal()
    v = m.vertices
    feet = v[v[:, 2] < 1e-9]  # the legs' bottom caps: rims at the rod radius from the leg axes
    d = np.linalg.norm(np.abs(feet[:, :2]) - 0.38, axis=1)
    assert d.max() == pytest.approx(ROD_RADIUS_FRAC * diag, rel=1e-3)
    assert ROD_RADIUS_FRAC * diag < 0.03


def test_resolve_mesh_source():
    assert resolve_mesh_source("procedural:rods").n_faces == procedural_mesh("rods").n_faces
    with pytest.raises(ConfigError) as e:
        resolve_mesh_source("procedural:teapot")
    assert e.value.field == "dataset.path" and "hex_nut" in str(e.value)
    with pytest.raises(ConfigError) as e:
        resolve_mesh_source("no/such/mesh.obj", "dataset.gt_mesh")
    assert e.value.field == "dataset.gt_mesh" and "not found" in str(e.value)
    assert stem("procedural:hex_nut") == "hex_nut" and stem("../shared/data/cow.obj") == "cow"


def test_points_dataset_accepts_procedural():
    pc = load_point_cloud({"kind": "mesh", "name": "plane", "path": "procedural:plane", "n_points": 500,
                           "n_held_out": 200})
    assert pc.points.shape == (500, 3) and pc.gt_mesh is not None and pc.source == "procedural:plane"
    with pytest.raises(ConfigError, match="dataset.path"):
        load_point_cloud({"kind": "mesh", "path": "procedural:nope"})


def test_fibonacci_poses():
    tgt = [0.5, -1.0, 2.0]
    poses = fibonacci_poses(40, 3.0, -20.0, 60.0, "y", tgt)
    eye = poses[:, :3, 3] - torch.tensor(tgt, dtype=torch.float64)
    assert torch.allclose(eye.norm(dim=1), torch.full((40,), 3.0, dtype=torch.float64))
    el = torch.rad2deg(torch.asin(eye[:, 1] / 3.0))
    assert el.min() > -20.0 and el.max() < 60.0
    fwd = poses[:, :3, 2]  # every camera looks at the target
    assert torch.allclose(fwd, -eye / 3.0, atol=1e-9)
    down = poses[:, :3, 1]  # image up (−y) leans towards the world's up
    assert (down[:, 1] < 0).all()


# -- from config -----------------------------------------------------------------------------------

def _cfg(tmp_path, **kw) -> dict:
    cfg = {"kind": "mesh_views", "path": "procedural:hex_nut", "name": "hex_nut",
           "camera": {"kind": "fibonacci", "n_views": 8, "width": 32, "height": 32, "fov_deg": 40.0,
                      "radius_factor": 3.0},
           "supersample": 2, "n_views": "all", "eval_views": 2, "n_gt_points": 2000,
           "cache": True, "cache_dir": str(tmp_path / "cache"), "up": [0.0, 0.0, 1.0]}
    cfg.update(kw)
    return cfg


def test_load_multiview_mesh_views_and_cache(tmp_path, monkeypatch):
    split = load_multiview(_cfg(tmp_path), seed=0)
    ds = split.full
    assert len(ds) == 8 and (len(split.train_idx), len(split.eval_idx)) == (6, 2)
    assert ds.images.shape == (8, 32, 32, 3) and ds.images.dtype == torch.float32
    assert float(ds.masks.min()) >= 0.0 and float(ds.masks.max()) <= 1.0
    assert ((ds.masks > 0) & (ds.masks < 1)).any()  # soft edges from supersampling
    assert ds.names[0] == "view_000" and ds.source == "mesh:procedural:hex_nut" and ds.gt_sdf is None
    nut = procedural_mesh("hex_nut")
    # the bound comes from the training views (dataset.bound=views): a sphere around their masks'
    # visual hull that holds the whole nut, inside the cameras' ring
    c, r = ds.bound_center.numpy(), float(ds.bound_radius)
    assert np.linalg.norm(nut.vertices - c, axis=1).max() <= r
    assert r < 3.0 * nut.bbox_diagonal() / 2
    for cam in ds.cameras:  # radius_factor × half-diagonal from the mesh's centre
        assert float(cam.center.norm()) == pytest.approx(3.0 * nut.bbox_diagonal() / 2)
    truth = load_multiview(_cfg(tmp_path, bound="truth"), seed=0).full  # the true mesh's sphere × 1.15
    assert np.allclose(truth.bound_center.numpy(), 0.0, atol=1e-12)
    assert truth.bound_radius == pytest.approx(nut.bbox_diagonal() / 2 * 1.15)
    assert split.gt_mesh is not None and split.gt_mesh.n_faces == nut.n_faces
    assert split.gt_points.shape == (2000, 3) and split.gt_normals.shape == (2000, 3)
    assert split.describe()["gt_mesh"] == "procedural:hex_nut" and split.describe()["has_geometry"]
    assert len(list((tmp_path / "cache").glob("*.npz"))) == 1

    def no_render(*a, **k):
        raise AssertionError("rendered again instead of reading the cache")

    monkeypatch.setattr(mv, "_render_arrays", no_render)
    again = load_multiview(_cfg(tmp_path), seed=0)
    assert torch.equal(again.full.images, ds.images) and torch.equal(again.full.masks, ds.masks)
    with pytest.raises(AssertionError, match="rendered again"):  # any option changes the key
        load_multiview(_cfg(tmp_path, specular=0.5), seed=0)


def test_mesh_views_bad_inputs(tmp_path):
    with pytest.raises(ConfigError) as e:
        load_multiview(_cfg(tmp_path, path="procedural:teapot"))
    assert e.value.field == "dataset.path"
    with pytest.raises(ConfigError) as e:
        load_multiview(_cfg(tmp_path, path=str(tmp_path / "missing.obj")))
    assert e.value.field == "dataset.path" and "not found" in str(e.value)
    with pytest.raises(ConfigError) as e:
        load_multiview(_cfg(tmp_path, camera={"kind": "spiral", "width": 32, "height": 32}))
    assert e.value.field == "dataset.camera.kind"
    with pytest.raises(ConfigError) as e:
        load_multiview(_cfg(tmp_path, supersample=0))
    assert e.value.field == "dataset.supersample"
    with pytest.raises(ConfigError) as e:
        load_multiview(_cfg(tmp_path, color=[1.0, 2.0, 0.0]))
    assert e.value.field == "dataset.color"


def test_gt_mesh_on_a_nerf_synthetic_scene(tmp_path):
    make_blender(tmp_path / "ds", n=4, size=16)
    cfg = {"kind": "nerf_synthetic", "root": str(tmp_path / "ds"), "size": None, "cache": False,
           "eval_views": 1, "gt_mesh": "procedural:rods", "n_gt_points": 1000}
    split = load_multiview(cfg, seed=3)
    assert split.gt_mesh is not None and split.gt_mesh.n_faces == procedural_mesh("rods").n_faces
    assert split.gt_points.shape == (1000, 3) and split.describe()["gt_mesh"] == "procedural:rods"
    again = load_multiview(cfg, seed=3)
    assert np.array_equal(again.gt_points, split.gt_points)  # seeded
    assert load_multiview({**cfg, "gt_mesh": None}).gt_points is None
    with pytest.raises(ConfigError) as e:
        load_multiview({**cfg, "gt_mesh": "procedural:teapot"})
    assert e.value.field == "dataset.gt_mesh"


def test_config_file_composes_with_a_procedural_name():
    from hydra import compose, initialize_config_dir

    from sdfrecon.config.root import PROJECT_ROOT, to_plain
    from sdfrecon.config.schemas import register_resolvers

    register_resolvers()
    with initialize_config_dir(config_dir=str(PROJECT_ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["task=fit_images", "dataset=mesh_views",
                                                       "dataset.path=procedural:hex_nut"])
    d = to_plain(cfg.dataset)
    assert d["name"] == "hex_nut" and d["kind"] == "mesh_views" and d["camera"]["n_views"] == 70
    assert (d["camera"]["width"], d["eval_views"], d["n_views"], d["supersample"]) == (128, 10, "all", 3)
    from sdfrecon.data.view_selection import select_views

    train, ev = select_views(d["camera"]["n_views"], d["n_views"], d["eval_views"])
    assert (len(train), len(ev)) == (60, 10)
