"""Masks from a plain background (sdfrecon/data/plain_background.py): found where the views' borders
show one colour (exact, noisy, crossed by the object in places), refused where they do not (a
textured or graded background, no object, an object's own colour everywhere), and applied by
``dataset.plain_background`` through ``load_multiview``."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from sdfrecon.config.errors import ConfigError
from sdfrecon.data.multiview import MultiViewDataset
from sdfrecon.data.plain_background import detect_plain_background, with_plain_background
from sdfrecon.data.settings import NerfSyntheticSettings
from sdfrecon.data.split import load_multiview
from sdfrecon.geometry.camera import Camera
from sdfrecon.geometry.poses import orbit_poses


def _views(n: int = 6, size: int = 48, bg=(1.0, 1.0, 1.0), noise: float = 0.0, seed: int = 0):
    """``n`` views of a hard-edged orange disc (its radius and centre vary by view) and a 1-px
    rod on a ``bg`` background, with Gaussian noise of ``noise`` per channel; and the true masks."""
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[:size, :size]
    imgs, masks = [], []
    for i in range(n):
        r, cx, cy = size * (0.15 + 0.02 * i), size * (0.45 + 0.01 * i), size * 0.5
        m = (u - cx) ** 2 + (v - cy) ** 2 <= r * r
        m |= (u == size // 2 + 8) & (v > size // 4) & (v < 3 * size // 4)  # a rod one pixel wide
        img = np.where(m[..., None], np.array([0.8, 0.5, 0.3]), np.array(bg))
        img = np.clip(img + rng.normal(0.0, noise, img.shape), 0.0, 1.0)
        imgs.append(img)
        masks.append(m)
    return torch.tensor(np.stack(imgs), dtype=torch.float32), np.stack(masks)


def test_an_exact_background_gives_the_exact_masks():
    images, truth = _views()
    found = detect_plain_background(images)
    assert found.plain and found.color == pytest.approx((1.0, 1.0, 1.0)) and found.border_fraction == 1.0
    assert found.masks is not None and (found.masks.numpy() == truth).all()  # hard edges: exactly 0 or 1
    assert found.coverage == pytest.approx(truth.mean())
    rec = found.as_record()
    assert rec["plain"] and rec["color"] == [1.0, 1.0, 1.0] and "match one colour" in rec["reason"]


def test_antialiased_edges_get_their_coverage():
    """A disc drawn with 8×8 sub-samples a pixel (coverage known) in two colours on white: the masks
    hold each edge pixel's coverage to within 0.1 (95% of them; not 1 at every touched pixel), 1 inside,
    0 outside."""
    size, k = 40, 8
    v, u = (np.mgrid[:size * k, :size * k] + 0.5) / k
    inside = (u - 20.3) ** 2 + (v - 19.6) ** 2 <= 9.5 ** 2
    cover = inside.reshape(size, k, size, k).mean((1, 3))
    col = np.where((u < 20)[..., None], [0.1, 0.4, 0.8], [0.7, 0.2, 0.1]).reshape(size, k, size, k, 3).mean((1, 3))
    img = cover[..., None] * col + (1 - cover[..., None]) * 1.0  # premultiplied: the colours mix at the seam
    found = detect_plain_background(torch.tensor(np.stack([img] * 3), dtype=torch.float32))
    m = found.masks[0].numpy()
    edge = (cover > 0) & (cover < 1)
    err = np.abs(m - cover)[edge]
    # where the two colours meet on the edge a pixel's neighbour may be the other colour: off by < 0.4
    assert found.plain and edge.sum() > 40 and np.quantile(err, 0.95) < 0.1 and err.max() < 0.4
    full = m[cover == 1]  # the seam meets the silhouette at two places: a pixel or two there read partial
    assert (full > 0.99).mean() > 0.99 and full.min() > 0.5 and (m[cover == 0] == 0).all()


def test_noise_widens_the_tolerance_and_the_masks_stay_right():
    """σ = 2/255 sensor noise on a grey background: the tolerance follows the noise, the masks miss
    no object pixel (the disc is far from grey) and take almost no background pixel."""
    images, truth = _views(bg=(0.5, 0.5, 0.5), noise=2.0 / 255.0)
    found = detect_plain_background(images)
    assert found.plain and found.color == pytest.approx((0.5, 0.5, 0.5), abs=2e-3)
    assert 4.0 / 255.0 <= found.tolerance < 20.0 / 255.0
    m = found.masks.numpy() > 0.5
    assert m[truth].all() and m[~truth].mean() < 1e-3


def test_an_object_crossing_the_border_in_places_is_still_plain():
    images, truth = _views()
    images[0, :, :10] = torch.tensor([0.8, 0.5, 0.3])  # one view's left edge covered by the object
    found = detect_plain_background(images)
    assert found.plain and found.border_fraction < 1.0
    assert found.masks[0, :, :10].eq(1).all()


def test_backgrounds_that_are_not_plain_give_no_masks():
    rng = np.random.default_rng(1)
    textured = torch.tensor(rng.random((4, 32, 32, 3)), dtype=torch.float32)
    found = detect_plain_background(textured)
    assert not found.plain and found.masks is None and "border pixels vary" in found.reason
    images, _ = _views()
    images[:, :, :12] = torch.tensor([0.8, 0.5, 0.3])  # the object over every view's left edge
    crossed = detect_plain_background(images)
    assert not crossed.plain and crossed.masks is None and "border pixels match one colour (< 90%)" in crossed.reason
    graded = torch.linspace(0.0, 1.0, 32)[None, :, None, None].expand(4, 32, 32, 3).contiguous()  # a sky's ramp
    g = detect_plain_background(graded)
    assert not g.plain and "vary" in g.reason
    empty = torch.ones(4, 32, 32, 3)
    e = detect_plain_background(empty)
    assert not e.plain and "no object" in e.reason
    with pytest.raises(ValueError, match="border_px"):
        detect_plain_background(empty, border_px=16)


def _dataset(images: torch.Tensor, masks=None) -> MultiViewDataset:
    n, h = images.shape[:2]
    cams = [Camera.from_fov(h, h, 40.0, p) for p in orbit_poses(n, 4.0, 30.0, "z")]
    return MultiViewDataset("discs", images, cams, [f"v{i}" for i in range(n)], masks=masks, background=(0.0, 0.0, 0.0),
                            source="/data/discs")


def test_the_modes_of_dataset_plain_background():
    images, truth = _views(bg=(0.2, 0.4, 0.6))
    ds = _dataset(images)
    got, found = with_plain_background(ds, "auto")
    assert found.plain and got.masks is not None and got.background == pytest.approx((0.2, 0.4, 0.6))
    assert with_plain_background(ds, False) == (ds, None)
    given = _dataset(images, torch.zeros(images.shape[:3]))
    assert with_plain_background(given, True) == (given, None)  # the masks it has are kept
    textured = _dataset(torch.rand(4, 32, 32, 3, generator=torch.Generator().manual_seed(0)))
    kept, miss = with_plain_background(textured, "auto")
    assert kept is textured and kept.masks is None and not miss.plain
    with pytest.raises(ConfigError) as e:
        with_plain_background(textured, True)
    assert e.value.field == "dataset.plain_background" and "/data/discs" in str(e.value)


@pytest.mark.parametrize("value", ["yes", 1, None, "sometimes"])
def test_the_setting_refuses_other_values(value):
    with pytest.raises(ConfigError) as e:
        NerfSyntheticSettings.from_config({"root": "x", "plain_background": value})
    assert e.value.field == "dataset.plain_background"


def test_the_sky_environment_is_not_plain():
    """The textured sky the learned background is tested on (torus_sky) keeps its learned background."""
    base = {"kind": "synthetic", "use_masks": False, "eval_views": 2, "n_gt_points": 500, "environment": "sky",
            "camera": {"kind": "sphere", "n_views": 6, "radius": 3.0, "width": 24, "height": 24, "fov_deg": 60.0}}
    split = load_multiview(base, TORUS)
    assert split.full.masks is None and not split.plain_background.plain
    assert "vary" in split.describe()["plain_background"]["reason"]


TORUS = {"name": "torus", "objects": [{"type": "torus", "center": [0.0, 0.0, 0.0], "R": 1.0, "r": 0.25,
                                       "color": [0.85, 0.45, 0.2]}]}


def test_load_multiview_takes_the_masks_of_an_unmasked_white_capture():
    """The synthetic torus with its hit masks dropped: its white background gives them back (the
    split's record says so), unless plain_background=false."""
    base = {"kind": "synthetic", "use_masks": False, "eval_views": 2, "n_gt_points": 500,
            "camera": {"kind": "sphere", "n_views": 6, "radius": 3.0, "width": 24, "height": 24, "fov_deg": 60.0}}
    scene = {"name": "torus", "objects": [{"type": "torus", "center": [0.0, 0.0, 0.0], "R": 1.0, "r": 0.25,
                                           "color": [0.85, 0.45, 0.2]}]}
    split = load_multiview(base, scene)
    assert split.full.masks is not None and split.train.masks is not None
    d = split.describe()
    assert d["has_masks"] and d["plain_background"]["plain"] and d["plain_background"]["color"] == [1.0, 1.0, 1.0]
    bare = load_multiview({**base, "plain_background": False}, scene)
    assert bare.full.masks is None and "plain_background" not in bare.describe()
