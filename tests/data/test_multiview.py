"""Multi-view datasets (sdfrecon/data/multiview.py): NeRF-synthetic loading, cache, splits, renders."""
from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import PIL.Image
import pytest
import torch
from PIL import Image

from sdfrecon.config.errors import ConfigError
from sdfrecon.data.multiview import MultiViewDataset
from sdfrecon.data.nerf_synthetic import load_nerf_synthetic
from sdfrecon.data.scene_bounds import BOUND_MARGIN
from sdfrecon.data.synthetic import render_synthetic_views
from sdfrecon.data.view_selection import select_views
from sdfrecon.geometry.camera import Camera
from sdfrecon.geometry.poses import look_at, orbit_poses
from sdfrecon.render.surface import SurfaceRenderOptions, render_surface

LEGO = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "lego"


def make_blender(root: Path, n: int = 3, size: int = 16, fov: float = 50.0, rgba=None,
                 split: str = "train", ext: str = ".png") -> list[Camera]:
    """Write a tiny NeRF-synthetic dataset: ``n`` views of ``size``² RGBA PNGs on an orbit of radius
    4 around the origin (z up); return the OpenCV cameras it encodes."""
    cams = [Camera.from_fov(size, size, fov, p) for p in orbit_poses(n, 4.0, 30.0, "z")]
    (root / split).mkdir(parents=True, exist_ok=True)
    frames = []
    for i, cam in enumerate(cams):
        if rgba is None:
            img = np.zeros((size, size, 4), np.uint8)
            img[..., 0] = np.arange(size)[None, :] * (255 // size)  # red grows with u
            img[..., 1] = np.arange(size)[:, None] * (255 // size)  # green grows with v
            img[..., 2] = (40 * i) % 256
            img[..., 3] = 255
        else:
            img = rgba(i)
        Image.fromarray(img, "RGBA").save(root / split / f"r_{i}.png")
        frames.append({"file_path": f"./{split}/r_{i}" + ("" if ext == ".png" else ext),
                       "rotation": 0.1, "transform_matrix": cam.blender_matrix().tolist()})
    meta = {"camera_angle_x": cams[0].camera_angle_x, "frames": frames}
    (root / f"transforms_{split}.json").write_text(json.dumps(meta))
    return cams


def test_loads_cameras_and_images(tmp_path):
    cams = make_blender(tmp_path / "ds")
    ds = load_nerf_synthetic(tmp_path / "ds", size=None, cache_dir=tmp_path / "cache")
    assert isinstance(ds, MultiViewDataset) and len(ds) == 3
    assert ds.images.shape == (3, 16, 16, 3) and ds.images.dtype == torch.float32
    assert ds.masks.shape == (3, 16, 16) and torch.all(ds.masks == 1)
    assert ds.names == ["r_0", "r_1", "r_2"]
    for got, want in zip(ds.cameras, cams):
        assert torch.allclose(got.c2w, want.c2w, atol=1e-6)
        assert got.fx == pytest.approx(want.fx) and got.cx == pytest.approx(8.0)
    # pixel (u, v) = (5, 9) of view 1: red = 5·15/255, green = 9·15/255, blue = 40/255
    assert torch.allclose(ds.images[1, 9, 5], torch.tensor([75, 135, 40]) / 255.0)
    assert float(ds.bound_radius) == 1.5 and torch.equal(ds.bound_center, torch.zeros(3, dtype=torch.float64))


@pytest.mark.parametrize("size", [None, 8, 11])
def test_pixel_rays_pass_through_projected_points(tmp_path, size):
    """Project world points into each view; the ray of the pixel they land in passes within
    that pixel's footprint of the point (also after resizing, with scaled intrinsics)."""
    make_blender(tmp_path / "ds")
    ds = load_nerf_synthetic(tmp_path / "ds", size=size, cache_dir=tmp_path / "cache")
    s = size or 16
    assert ds.images.shape[1:3] == (s, s)
    pts = torch.tensor([[0.2, -0.1, 0.3], [-0.5, 0.4, -0.2], [0.0, 0.0, 0.0]], dtype=torch.float64)
    for i, cam in enumerate(ds.cameras):
        assert cam.width == cam.height == s
        assert cam.fx == pytest.approx(0.5 * s / math.tan(math.radians(25.0)), rel=1e-6)
        o, d, rgb = ds.rays(i)
        assert o.shape == d.shape == rgb.shape == (s * s, 3)
        assert torch.allclose(d.norm(dim=-1), torch.ones(s * s), atol=1e-6)
        uv = cam.project(pts)
        for p, (u, v) in zip(pts, uv.tolist()):
            assert 0 <= u < s and 0 <= v < s
            k = int(v) * s + int(u)
            op = p.float() - o[k]
            along = float(op @ d[k])
            off = float((op - along * d[k]).norm())
            assert along > 0 and off <= along * 0.75 / cam.fx + 1e-5  # ≤ half a pixel diagonal


def test_alpha_is_composited_onto_the_background(tmp_path):
    def rgba(i):
        img = np.zeros((16, 16, 4), np.uint8)
        img[..., 0] = 255  # pure red everywhere …
        img[:, :8, 3] = 0  # … invisible on the left,
        img[:, 8:, 3] = 255  # opaque on the right,
        img[:4, 8:, 3] = 51  # 20% on a strip
        return img

    make_blender(tmp_path / "ds", n=2, rgba=rgba)
    ds = load_nerf_synthetic(tmp_path / "ds", size=None, background=(0.0, 0.0, 1.0),
                             cache_dir=tmp_path / "cache")
    img = ds.images[0]
    assert torch.allclose(img[:, :8], torch.tensor([0.0, 0.0, 1.0]).expand(16, 8, 3))
    assert torch.allclose(img[4:, 8:], torch.tensor([1.0, 0.0, 0.0]).expand(12, 8, 3))
    assert torch.allclose(img[:4, 8:], torch.tensor([0.2, 0.0, 0.8]).expand(4, 8, 3), atol=1e-6)
    assert torch.allclose(ds.masks[0, :4, 8:], torch.full((4, 8), 0.2))
    white = load_nerf_synthetic(tmp_path / "ds", size=None, cache_dir=tmp_path / "cache")
    assert torch.allclose(white.images[0, :, :8], torch.ones(16, 8, 3))


def test_resize_averages_areas(tmp_path):
    """A one-pixel checkerboard halved in size is uniformly grey (area averaging, no aliasing);
    a non-integer ratio stays in [0, 1] and keeps the mean."""
    def rgba(i):
        board = ((np.arange(16)[:, None] + np.arange(16)[None, :]) % 2 * 255).astype(np.uint8)
        return np.dstack([board, board, 255 - board, np.full_like(board, 255)])

    make_blender(tmp_path / "ds", n=2, rgba=rgba)
    half = load_nerf_synthetic(tmp_path / "ds", size=8, cache_dir=tmp_path / "cache")
    assert half.images.shape == (2, 8, 8, 3)
    assert torch.allclose(half.images, torch.full((2, 8, 8, 3), 0.5), atol=1e-6)
    odd = load_nerf_synthetic(tmp_path / "ds", size=6, cache_dir=tmp_path / "cache")
    assert odd.images.shape == (2, 6, 6, 3)
    assert odd.images.min() >= 0 and odd.images.max() <= 1
    assert float(odd.images.mean()) == pytest.approx(0.5, abs=0.03)


def test_second_load_comes_from_the_cache(tmp_path, monkeypatch):
    make_blender(tmp_path / "ds")
    cache = tmp_path / "cache"
    first = load_nerf_synthetic(tmp_path / "ds", size=8, cache_dir=cache)
    files = list(cache.glob("*.npz"))
    assert len(files) == 1 and not list(cache.glob("*.tmp"))

    def no_png(*a, **k):
        raise RuntimeError("PNG decoded although the cache holds these views")

    monkeypatch.setattr(PIL.Image, "open", no_png)
    second = load_nerf_synthetic(tmp_path / "ds", size=8, cache_dir=cache)
    assert torch.equal(first.images, second.images) and torch.equal(first.masks, second.masks)
    assert all(torch.equal(a.c2w, b.c2w) and a.fx == b.fx for a, b in zip(first.cameras, second.cameras))
    # another size or background, or an edited transforms file, is a different entry
    for kw in ({"size": 4}, {"size": 8, "background": (0.0, 0.0, 0.0)}):
        with pytest.raises(ConfigError, match="PNG decoded"):  # the loader names the file
            load_nerf_synthetic(tmp_path / "ds", cache_dir=cache, **kw)
    js = tmp_path / "ds" / "transforms_train.json"
    st = js.stat()
    os.utime(js, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    with pytest.raises(ConfigError, match="PNG decoded"):
        load_nerf_synthetic(tmp_path / "ds", size=8, cache_dir=cache)


def test_corrupt_cache_is_rebuilt_and_cache_false_writes_nothing(tmp_path):
    make_blender(tmp_path / "ds")
    cache = tmp_path / "cache"
    first = load_nerf_synthetic(tmp_path / "ds", size=8, cache_dir=cache)
    (entry,) = cache.glob("*.npz")
    entry.write_bytes(b"not a zip file")
    again = load_nerf_synthetic(tmp_path / "ds", size=8, cache_dir=cache)
    assert torch.equal(first.images, again.images)
    other = tmp_path / "other"
    load_nerf_synthetic(tmp_path / "ds", size=8, cache_dir=other, cache=False)
    assert not other.exists()


def test_train_only_dataset_is_split_deterministically(tmp_path):
    """With only transforms_train.json, frames 0, 10, 20, … are the test/val views; the train split
    keeps every frame and lists those as ``holdout`` for select_views."""
    make_blender(tmp_path / "ds", n=25, size=4)
    cache = tmp_path / "cache"
    train = load_nerf_synthetic(tmp_path / "ds", "train", size=None, cache_dir=cache)
    test = load_nerf_synthetic(tmp_path / "ds", "test", size=None, cache_dir=cache)
    val = load_nerf_synthetic(tmp_path / "ds", "val", size=None, cache_dir=cache)
    assert len(train) == 25 and train.holdout == [0, 10, 20]
    assert test.names == val.names == ["r_0", "r_10", "r_20"] and test.holdout == []
    assert torch.equal(test.images, train.images[[0, 10, 20]])
    tr, ev = select_views(len(train), "all", train.holdout)
    assert ev == [0, 10, 20] and len(tr) == 22 and not set(tr) & set(ev)
    again = load_nerf_synthetic(tmp_path / "ds", "test", size=None, cache_dir=cache)
    assert again.names == test.names
    # a real test split wins over the fallback: its frames follow train's and are the holdout
    make_blender(tmp_path / "ds", n=2, size=4, split="test")
    assert len(load_nerf_synthetic(tmp_path / "ds", "test", size=None, cache_dir=cache)) == 2
    both = load_nerf_synthetic(tmp_path / "ds", "train", size=None, cache_dir=cache)
    assert len(both) == 27 and both.holdout == [25, 26] and both.names[25:] == ["test_r_0", "test_r_1"]
    assert "transforms_test.json" in both.source
    tr, ev = select_views(len(both), "all", both.holdout)
    assert ev == [25, 26] and tr == list(range(25))
    # eval_split=holdout ignores the file; eval_split=val requires its own
    held = load_nerf_synthetic(tmp_path / "ds", "train", size=None, cache_dir=cache, eval_split="holdout")
    assert len(held) == 25 and held.holdout == [0, 10, 20]
    with pytest.raises(ConfigError, match=r"dataset.eval_split: .*transforms_val.json: not found"):
        load_nerf_synthetic(tmp_path / "ds", "train", size=None, cache_dir=cache, eval_split="val")
    with pytest.raises(ConfigError, match="dataset.eval_split"):
        load_nerf_synthetic(tmp_path / "ds", "train", size=None, cache_dir=cache, eval_split="nope")


def test_blender_scene_as_downloaded_trains_and_evaluates_on_its_test_split(tmp_path):
    """An official-layout scene (train, val and test files; the test views at another original size)
    needs no flags: dataset=nerf_synthetic evaluates on transforms_test.json, val when asked."""
    from omegaconf import OmegaConf

    from sdfrecon.data.split import load_multiview

    make_blender(tmp_path / "ds", n=6, size=8)
    make_blender(tmp_path / "ds", n=3, size=16, split="test")
    make_blender(tmp_path / "ds", n=2, size=8, split="val")
    cfg = OmegaConf.load(Path(__file__).resolve().parents[2] / "conf/dataset/nerf_synthetic.yaml")
    cfg.pop("defaults")  # the schema (Hydra's defaults list)
    cfg.root, cfg.size, cfg.cache_dir, cfg.name = str(tmp_path / "ds"), 8, str(tmp_path / "cache"), "ds"
    split = load_multiview(cfg)
    assert split.train_idx == list(range(6)) and split.eval.names == ["test_r_0", "test_r_1", "test_r_2"]
    assert split.eval.images.shape == (3, 8, 8, 3)  # resized like the train views
    assert split.eval.cameras[0].width == 8
    assert split.train.masks is not None and split.train.masks.shape == (6, 8, 8)
    cfg.use_masks = False  # the composited images alone: no masks in either split, the same pixels
    unmasked = load_multiview(cfg)
    assert unmasked.train.masks is None and unmasked.eval.masks is None
    assert torch.equal(unmasked.train.images, split.train.images)
    cfg.use_masks = True
    cfg.eval_split = "val"
    assert load_multiview(cfg).eval.names == ["val_r_0", "val_r_1"]
    # without resizing, views of another size are refused, naming the frame
    cfg.size, cfg.eval_split = None, "auto"
    with pytest.raises(ConfigError, match=r"transforms_test.json: frames\[0\].file_path: .*16×16"):
        load_multiview(cfg)


def test_rays_of_several_views_and_subset(tmp_path):
    make_blender(tmp_path / "ds", n=3, size=4)
    ds = load_nerf_synthetic(tmp_path / "ds", size=None, cache_dir=tmp_path / "cache")
    o, d, rgb = ds.rays_of([2, 0])
    assert o.shape == d.shape == rgb.shape == (32, 3)
    assert torch.equal(rgb[:16], ds.images[2].reshape(-1, 3))
    assert torch.allclose(o[16], ds.cameras[0].center.float())
    sub = ds.subset([2, 1])
    assert sub.names == ["r_2", "r_1"] and torch.equal(sub.images[0], ds.images[2])
    assert ds.rays_of()[0].shape == (48, 3)
    # rays against the r = 1.5 bounding sphere: a ray hits when its line passes within 1.5 of the
    # origin; a hit enters and leaves it at 4 ∓ ≤ 1.5 from a camera 4 away
    near, far, hit = ds.near_far(o, d)
    b = (o * d).sum(-1)
    closest = (o - b[:, None] * d).norm(dim=-1)
    assert torch.equal(hit, closest < 1.5) and 0 < hit.sum() < len(hit)
    assert torch.all((near[hit] >= 2.5 - 1e-5) & (near[hit] < 4.0) & (far[hit] > 4.0) & (far[hit] <= 5.5 + 1e-5))
    assert torch.equal(near[~hit], far[~hit])


# -- bad input ----------------------------------------------------------------------------------

def _edit(root: Path, fn) -> None:
    js = root / "transforms_train.json"
    meta = json.loads(js.read_text())
    fn(meta)
    js.write_text(json.dumps(meta))


def _other_size(root: Path) -> None:
    Image.fromarray(np.zeros((12, 16, 4), np.uint8), "RGBA").save(root / "train" / "r_2.png")


@pytest.mark.parametrize("breaker,field", [
    (lambda r: (r / "transforms_train.json").unlink(), "transforms_train.json: not found"),
    (lambda r: (r / "train" / "r_1.png").unlink(), r"frames\[1\]\.file_path: image not found"),
    (_other_size, r"frames\[2\]\.file_path: .*12 but the first frame's is 16×16"),
    (lambda r: _edit(r, lambda m: m["frames"][0].__setitem__("transform_matrix", [[1, 0, 0, 0]] * 3)),
     r"frames\[0\]\.transform_matrix: expected 4×4"),
    (lambda r: _edit(r, lambda m: m["frames"][1]["transform_matrix"][0].__setitem__(0, float("nan"))),
     r"frames\[1\]\.transform_matrix: contains NaN"),
    (lambda r: _edit(r, lambda m: m["frames"][1].pop("transform_matrix")), r"frames\[1\]\.transform_matrix: missing"),
    (lambda r: _edit(r, lambda m: m.pop("camera_angle_x")), "camera_angle_x: missing"),
    (lambda r: _edit(r, lambda m: m.__setitem__("camera_angle_x", 4.0)), "camera_angle_x: expected"),
    (lambda r: _edit(r, lambda m: m.__setitem__("frames", [])), "frames: no frames"),
    (lambda r: _edit(r, lambda m: m["frames"][0].pop("file_path")), r"frames\[0\]\.file_path: missing"),
    (lambda r: (r / "transforms_train.json").write_text("{not json"), "not valid JSON"),
    (lambda r: (r / "train" / "r_0.png").write_bytes(b"garbage"), r"frames\[0\]\.file_path: .*cannot read image"),
])
def test_bad_datasets_name_file_and_field(tmp_path, breaker, field):
    root = tmp_path / "ds"
    make_blender(root)
    breaker(root)
    with pytest.raises(ConfigError, match=field):
        load_nerf_synthetic(root, size=8, cache_dir=tmp_path / "cache")


@pytest.mark.parametrize("kw,field", [
    ({"bound_radius": 0.0}, "dataset.bound_radius"), ({"bound_radius": math.inf}, "dataset.bound_radius"),
    ({"bound_center": (0.0, 1.0)}, "dataset.bound_center"), ({"bound_center": (0.0, math.nan, 0.0)}, "dataset.bound_center"),
])
def test_bad_bounds(tmp_path, kw, field):
    """The container's own rule (a bound a loader was given or computed): the reader's other
    arguments are the settings class's to check (tests/data/test_settings.py's BAD table)."""
    make_blender(tmp_path / "ds", n=2, size=4)
    with pytest.raises(ConfigError, match=field):
        load_nerf_synthetic(tmp_path / "ds", cache_dir=tmp_path / "cache", **kw)


def test_missing_root_and_split(tmp_path):
    with pytest.raises(ConfigError, match="dataset.root"):
        load_nerf_synthetic(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConfigError, match="transforms_test.json: not found"):
        load_nerf_synthetic(tmp_path / "empty", "test")


# -- view selection -----------------------------------------------------------------------------

def test_select_views_fixed_eval_and_even_training_views():
    tr_all, ev = select_views(100, "all", 10)
    assert ev == list(range(0, 100, 10)) and len(tr_all) == 90 and not set(tr_all) & set(ev)
    tr20, ev20 = select_views(100, 20, 10)
    assert ev20 == ev and len(tr20) == 20 and set(tr20) <= set(tr_all)
    assert tr20 == sorted(tr20) and tr20 == select_views(100, 20, 10)[0]  # deterministic
    gaps = np.diff(tr20)
    assert gaps.min() >= 3 and gaps.max() <= 6  # evenly spread over the remaining 90
    shifted, ev_s = select_views(100, 20, 10, seed=1)
    assert ev_s == ev and shifted != tr20 and not set(shifted) & set(ev)
    assert select_views(10, 3, [1, 5], seed=0) == ([0, 3, 7], [1, 5])
    assert select_views(5, "all", 0) == ([0, 1, 2, 3, 4], [])
    assert select_views(4, 3, [2]) == ([0, 1, 3], [2])


@pytest.mark.parametrize("n_views,eval_views,field", [
    (0, 10, "dataset.n_views"), (-2, 10, "dataset.n_views"), (91, 10, "dataset.n_views"),
    ("most", 10, "dataset.n_views"), (2.5, 10, "dataset.n_views"), (True, 10, "dataset.n_views"),
    (None, 10, "dataset.n_views"),
    ("all", 100, "dataset.eval_views"), ("all", -1, "dataset.eval_views"), ("all", [3, 3], "dataset.eval_views"),
    ("all", [100], "dataset.eval_views"), ("all", True, "dataset.eval_views"), ("all", ["a"], "dataset.eval_views"),
])
def test_select_views_errors(n_views, eval_views, field):
    with pytest.raises(ConfigError, match=field):
        select_views(100, n_views, eval_views)


# -- analytic scenes ----------------------------------------------------------------------------

def test_render_synthetic_views(torus_scene):
    cams = [Camera.from_fov(24, 24, 60.0, p) for p in orbit_poses(2, 3.0, 30.0, "z")]
    ds = render_synthetic_views(torus_scene, cams)
    assert len(ds) == 2 and ds.images.shape == (2, 24, 24, 3) and ds.masks.shape == (2, 24, 24)
    assert 0.05 < float(ds.masks.mean()) < 0.95
    assert torch.all(ds.images[ds.masks == 0] == 1.0)  # white background
    ref = render_surface(torus_scene, cams[1], SurfaceRenderOptions(light_dir=(0.4, 0.3, 1.0), ambient=0.3))
    assert torch.equal(ds.images[1], ref.rgb)
    assert ds.bound_radius == pytest.approx(1.25 * BOUND_MARGIN)
    # the exact SDF, for numpy and torch points: the torus centre is R − r = 0.75 from the tube
    assert ds.gt_sdf(np.zeros((1, 3))).dtype == np.float64
    assert float(ds.gt_sdf(np.zeros((1, 3)))[0]) == pytest.approx(0.75)
    assert float(ds.gt_sdf(torch.tensor([[1.25, 0.0, 0.0]]))[0]) == pytest.approx(0.0, abs=1e-6)
    # a hit pixel's ray reaches the surface at the traced depth
    o, d, _ = ds.rays(1)
    k = int(ref.mask.reshape(-1).nonzero()[0])
    p = o[k] + ref.depth.reshape(-1)[k] * d[k]
    assert abs(float(ds.gt_sdf(p[None])[0])) < 1e-4


def test_supersampled_views_average_the_rays_of_each_pixel(torus_scene):
    """``supersample`` k: k×k rays a pixel box-averaged: soft masks on the silhouette only, the
    same coverage and colours as the one-ray render where a pixel is all inside or outside."""
    cams = [Camera.from_fov(24, 24, 60.0, p) for p in orbit_poses(2, 3.0, 30.0, "z")]
    one = render_synthetic_views(torus_scene, cams)
    aa = render_synthetic_views(torus_scene, cams, supersample=3)
    assert aa.images.shape == one.images.shape and aa.cameras[0].width == 24
    soft = (aa.masks > 0) & (aa.masks < 1)
    assert soft.any() and float(aa.masks.mean()) == pytest.approx(float(one.masks.mean()), abs=0.02)
    assert torch.all(aa.images[aa.masks == 0] == 1.0)
    inner = (aa.masks == 1) & (one.masks == 1)
    assert float((aa.images[inner] - one.images[inner]).abs().mean()) < 0.02
    with pytest.raises(ValueError, match="supersample must be an integer"):
        render_synthetic_views(torus_scene, cams, supersample=0)


def test_render_synthetic_views_bad_cameras(torus_scene):
    with pytest.raises(ConfigError, match="camera"):
        render_synthetic_views(torus_scene, [])
    cams = [Camera.from_fov(8, 8, 60.0, look_at((3, 0, 0))), Camera.from_fov(9, 8, 60.0, look_at((0, 3, 0)))]
    with pytest.raises(ConfigError, match="one image size"):
        render_synthetic_views(torus_scene, cams)


@pytest.mark.skipif(not (LEGO / "transforms_train.json").is_file(), reason="shared lego data not present")
def test_shared_lego(tmp_path):
    ds = load_nerf_synthetic(LEGO, size=32, cache_dir=tmp_path / "cache")
    assert len(ds) == 100 and ds.images.shape == (100, 32, 32, 3) and ds.masks.shape == (100, 32, 32)
    assert ds.images.min() >= 0 and ds.images.max() <= 1
    assert 0.05 < float(ds.masks.mean()) < 0.6  # the model covers part of each view
    dist = torch.stack([c.center for c in ds.cameras]).norm(dim=-1)
    assert torch.all((dist > 3.5) & (dist < 4.5))
    cam = ds.cameras[0]
    assert cam.width == 32 and cam.fx == pytest.approx(16 / math.tan(0.6911112070083618 / 2), rel=1e-6)
    # every camera looks at the scene: its central ray passes close to the origin
    for i in (0, 37, 99):
        o, d, _ = ds.rays(i)
        k = 16 * 32 + 16
        along = -(o[k] @ d[k])
        assert float((o[k] + along * d[k]).norm()) < 0.5
    # the scene is z-up: each image's downward axis (OpenCV +y) points down in the world
    downs = torch.stack([c.c2w[:3, 1] for c in ds.cameras])
    assert torch.all(downs[:, 2] < 0)
    assert ds.holdout == list(range(0, 100, 10))
    # the background pixels are white (alpha composited), the masks say where the model is
    assert torch.allclose(ds.images[ds.masks == 0], torch.ones(1, 3))


def _soft_views(n: int = 5, w: int = 20, h: int = 20, bg=(1.0, 1.0, 1.0)) -> MultiViewDataset:
    """Views with soft coverage (0, 1 and values between), composited onto ``bg`` as loaders do."""
    from sdfrecon.geometry.poses import fibonacci_poses

    g = torch.Generator().manual_seed(3)
    cams = [Camera.from_fov(w, h, 45.0, p) for p in fibonacci_poses(n, 3.0)]
    color = torch.rand(n, h, w, 3, generator=g)
    a = torch.rand(n, h, w, generator=g)
    a = torch.where(a < 0.3, torch.zeros_like(a), torch.where(a > 0.7, torch.ones_like(a), a))
    imgs = color * a[..., None] + (1 - a[..., None]) * torch.tensor(bg)
    return MultiViewDataset("soft", imgs, cams, [f"v{i}" for i in range(n)], masks=a, background=bg)


def test_straight_images_composite_back_to_the_views():
    ds = _soft_views(bg=(0.2, 0.5, 0.9))
    s = ds.straight_images()
    a = ds.masks[..., None]
    assert torch.allclose(s * a + (1 - a) * torch.tensor(ds.background), ds.images, atol=1e-5)
    assert torch.equal(MultiViewDataset("x", ds.images, ds.cameras, ds.names).straight_images(), ds.images)


def test_transformed_moves_cameras_and_bounds_with_the_world():
    from tests.data.test_dtu import similarity

    ds = _soft_views()
    t = similarity(s=2.0)
    moved = ds.transformed(t)
    assert moved.bound_radius == pytest.approx(2.0 * ds.bound_radius)
    assert np.allclose(moved.bound_center.numpy(), t[:3, 3])
    o, d = ds.cameras[1].rays(dtype=torch.float64)
    o2, d2 = moved.cameras[1].rays(dtype=torch.float64)
    r = torch.from_numpy(t[:3, :3] / 2.0)
    assert torch.allclose(o2, o @ (2.0 * r).T + torch.from_numpy(t[:3, 3]), atol=1e-9)
    assert torch.allclose(d2, d @ r.T, atol=1e-9)
    assert np.allclose(moved.transformed(np.linalg.inv(t)).cameras[1].c2w.numpy(), ds.cameras[1].c2w.numpy())


def test_written_blender_scene_loads_back_with_its_test_split(tmp_path):
    """write_nerf_synthetic is load_nerf_synthetic's inverse: the train and test frames, the
    cameras, and soft coverage re-composited to the same images (8-bit PNGs)."""
    from sdfrecon.data.nerf_synthetic import write_nerf_synthetic

    ds = _soft_views(n=6)
    write_nerf_synthetic(tmp_path / "scene", ds, test=[4, 5])
    assert (tmp_path / "scene" / "transforms_test.json").is_file()
    back = load_nerf_synthetic(tmp_path / "scene", size=None, cache=False)
    assert len(back) == 6 and back.holdout == [4, 5] and back.names[4] == "test_r_0"
    for a, b in zip(ds.cameras, back.cameras):
        assert torch.allclose(a.c2w, b.c2w, atol=1e-9) and abs(a.fx - b.fx) < 1e-6
    assert (back.masks - ds.masks).abs().max() <= 0.5 / 255 + 1e-6
    assert (back.images - ds.images).abs().max() <= 1.5 / 255
    off = MultiViewDataset("x", ds.images, [Camera(20, 20, 30.0, 30.0, 9.0, 10.0, c.c2w) for c in ds.cameras], ds.names)
    with pytest.raises(ValueError, match="centred principal point"):
        write_nerf_synthetic(tmp_path / "off", off)
