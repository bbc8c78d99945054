"""DTU (IDR / NeuS) layout (sdfrecon/data/dtu.py): projection decomposition, a round trip through
a moved and scaled world, resizing, and one clear error per bad file."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from sdfrecon.config.errors import ConfigError
from sdfrecon.data.dtu import decompose_projection, load_dtu, rq, write_dtu
from sdfrecon.data.multiview import MultiViewDataset
from sdfrecon.geometry.camera import Camera
from sdfrecon.geometry.poses import fibonacci_poses


def rotation(axis, angle_deg):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    t = math.radians(angle_deg)
    return np.eye(3) + math.sin(t) * k + (1 - math.cos(t)) * k @ k


def similarity(s=2.5, axis=(1.0, 2.0, 0.5), angle=37.0, shift=(10.0, -4.0, 250.0)):
    """A world the scene's unit sphere is moved into: scale ≠ 1, a rotation and a shift (DTU's
    scale_mat has no rotation; the loader must not assume so)."""
    t = np.eye(4)
    t[:3, :3] = s * rotation(axis, angle)
    t[:3, 3] = shift
    return t


def scene_views(n=6, w=20, h=16):
    """Views of a non-square size with an off-centre principal point, random images, soft masks."""
    g = torch.Generator().manual_seed(0)
    cams = [Camera(w, h, 23.0, 24.5, 9.3, 8.6, p) for p in fibonacci_poses(n, 3.0)]
    imgs = torch.rand(n, h, w, 3, generator=g)
    masks = (torch.rand(n, h, w, generator=g) > 0.5).float()
    imgs = imgs * masks[..., None] + (1 - masks[..., None])  # composited onto white, as the loader does
    return MultiViewDataset("scene", imgs, cams, [f"v{i}" for i in range(n)], masks=masks, bound_radius=1.0)


def test_rq_and_projection_decomposition_recover_camera():
    k = np.array([[800.0, 0.0, 320.0], [0.0, 780.0, 241.0], [0.0, 0.0, 1.0]])
    r = rotation((0.3, -1.0, 0.2), 71.0)
    c = np.array([0.4, -2.0, 3.0])
    p = 3.7 * k @ np.hstack([r, (-r @ c)[:, None]])  # any scale, either sign
    for sign in (1.0, -1.0):
        k2, c2w = decompose_projection(sign * p, "P")
        assert np.allclose(k2, k, atol=1e-8) and np.allclose(c2w[:3, :3], r.T, atol=1e-10)
        assert np.allclose(c2w[:3, 3], c, atol=1e-10)
    kk, rr = rq(p[:, :3])
    assert np.allclose(kk @ rr, p[:, :3]) and np.allclose(np.tril(kk, -1), 0) and (np.diag(kk) > 0).all()
    with pytest.raises(ConfigError, match="singular"):
        decompose_projection(np.zeros((3, 4)), "P")
    skewed = k.copy()
    skewed[0, 1] = 5.0
    with pytest.raises(ConfigError, match="skew of 5"):
        decompose_projection(skewed @ np.hstack([r, (-r @ c)[:, None]]), "P")


def test_round_trip_through_a_moved_scaled_world(tmp_path):
    ds = scene_views()
    t = similarity()
    write_dtu(tmp_path / "scan", ds, t)
    back = load_dtu(tmp_path / "scan", size=None, cache=False)
    assert len(back) == len(ds) and back.names == [f"{i:06d}" for i in range(len(ds))]
    assert np.allclose(back.world_from_scene, t)
    assert back.bound_radius == 1.0 and back.masks is not None
    for a, b in zip(ds.cameras, back.cameras):
        assert (b.width, b.height) == (20, 16)
        assert max(abs(a.fx - b.fx), abs(a.fy - b.fy), abs(a.cx - b.cx), abs(a.cy - b.cy)) < 1e-6
        oa, da = a.rays()
        ob, db = b.rays()
        assert torch.allclose(oa, ob, atol=1e-5) and torch.allclose(da, db, atol=1e-6)
    assert (back.images - ds.images).abs().max() <= 0.5 / 255 + 1e-6  # 8-bit PNGs
    assert torch.equal(back.masks, ds.masks)
    # without masks the images are used as they are
    raw = load_dtu(tmp_path / "scan", size=None, cache=False, use_masks=False)
    assert raw.masks is None and torch.allclose(raw.images, back.images)


def test_resize_keeps_aspect_and_scales_intrinsics(tmp_path):
    ds = scene_views()
    write_dtu(tmp_path / "scan", ds, similarity())
    half = load_dtu(tmp_path / "scan", size=10, cache_dir=tmp_path / "cache")
    assert half.images.shape == (6, 8, 10, 3) and half.masks.shape == (6, 8, 10)
    c0, c1 = ds.cameras[0], half.cameras[0]
    assert c1.fx == pytest.approx(c0.fx / 2) and c1.cy == pytest.approx(c0.cy / 2)
    # the same pixel direction: a camera's projection of a point lands at half the coordinates
    x = torch.tensor([[0.1, 0.2, -0.3]], dtype=torch.float64)
    assert torch.allclose(c1.project(x), c0.project(x) / 2, atol=1e-9)
    again = load_dtu(tmp_path / "scan", size=10, cache_dir=tmp_path / "cache")  # from the cache
    assert torch.equal(again.images, half.images)


def _broken(tmp_path, edit):
    ds = scene_views(n=3)
    root = write_dtu(tmp_path / "scan", ds, similarity())
    z = dict(np.load(root / "cameras_sphere.npz"))
    edit(root, z)
    np.savez(root / "cameras_sphere.npz", **z)
    return root


@pytest.mark.parametrize("edit,match", [
    (lambda r, z: z.pop("world_mat_2"), r"world_mat_\*: 2 cameras for 3 images"),
    (lambda r, z: z.pop("scale_mat_1"), r"scale_mat_1: missing"),
    (lambda r, z: z.__setitem__("world_mat_0", np.full((4, 4), np.nan)), r"world_mat_0: contains NaN"),
    (lambda r, z: z.__setitem__("world_mat_1", np.ones((2, 2))), r"world_mat_1: expected a 4×4"),
    (lambda r, z: z.__setitem__("world_mat_1", np.zeros((4, 4))), r"world_mat_1: the projection's .* singular"),
    (lambda r, z: z.__setitem__("scale_mat_0", np.diag([1.0, 2.0, 3.0, 1.0])), r"scale_mat_0: expected a similarity"),
    (lambda r, z: (r / "mask" / "001.png").unlink(), r"2 masks for 3 images"),
    (lambda r, z: (r / "image" / "000001.png").write_bytes(b"not a png"), r"image\[1\]: .*cannot read image"),
])
def test_bad_files_get_one_clear_error(tmp_path, edit, match):
    root = _broken(tmp_path, edit)
    with pytest.raises(ConfigError, match=match) as e:
        load_dtu(root, size=None, cache=False)
    assert "\n" not in str(e.value)


def test_missing_pieces(tmp_path):
    with pytest.raises(ConfigError, match="dataset.root: .*not found"):
        load_dtu(tmp_path / "nope")
    (tmp_path / "scan" / "image").mkdir(parents=True)
    with pytest.raises(ConfigError, match="no images"):
        load_dtu(tmp_path / "scan")
    write_dtu(tmp_path / "scan", scene_views(n=2), similarity())
    (tmp_path / "scan" / "cameras_sphere.npz").unlink()
    with pytest.raises(ConfigError, match="dataset.cameras_file: .*cameras_sphere.npz: not found"):
        load_dtu(tmp_path / "scan", cache=False)
