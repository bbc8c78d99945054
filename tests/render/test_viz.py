"""Pictures (sdfrecon/render/viz.py): PNG and GIF files that PIL reads back, written atomically."""
from __future__ import annotations

import numpy as np

from sdfrecon.records.atomic import atomic_file
import pytest
import torch
from PIL import Image

from sdfrecon.render import viz
from sdfrecon.render.viz import colorize, save_gif, save_png, to_uint8


def _temps(directory):
    """Hidden temporary files left by an interrupted atomic write (``.<name>.*``)."""
    return [p.name for p in directory.iterdir() if p.name.startswith(".")]


def test_to_uint8_rounds_and_clips():
    """Floats in [0, 1] map to 0…255 with rounding; out-of-range values clip, NaN becomes 0."""
    a = to_uint8(np.array([0.0, 0.5, 1.0, 2.0, -1.0, np.nan]))
    assert a.tolist() == [0, 128, 255, 255, 0, 0] and a.dtype == np.uint8
    u = np.arange(6, dtype=np.uint8)
    assert to_uint8(u) is u
    assert to_uint8(torch.ones(2, 2)).tolist() == [[255, 255], [255, 255]]


@pytest.mark.parametrize("image", [
    torch.rand(12, 16, 3),                        # float tensor, RGB
    np.random.default_rng(0).random((12, 16)),    # float array, grey
    np.full((12, 16, 3), 7, dtype=np.uint8),      # already uint8
])
def test_save_png_round_trip(tmp_path, image):
    """save_png writes a PNG of the same size whose pixels are to_uint8(image)."""
    path = save_png(tmp_path / "sub" / "img.png", image)
    assert path == tmp_path / "sub" / "img.png"
    with Image.open(path) as im:
        assert im.format == "PNG" and im.size == (16, 12)
        assert np.array_equal(np.asarray(im), to_uint8(image))
    assert _temps(path.parent) == []


def test_save_png_overwrites_atomically(tmp_path):
    """Writing twice replaces the file; no temporary file is left."""
    path = tmp_path / "img.png"
    save_png(path, np.zeros((4, 4, 3)))
    save_png(path, np.ones((4, 4, 3)))
    with Image.open(path) as im:
        assert np.asarray(im).min() == 255
    assert sorted(p.name for p in tmp_path.iterdir()) == ["img.png"]


def test_failed_write_leaves_no_temp_and_keeps_old_file(tmp_path):
    """If saving fails midway, the previous file is intact and the temp file is removed."""
    path = tmp_path / "img.png"
    save_png(path, np.zeros((4, 4, 3)))
    before = path.read_bytes()

    with pytest.raises(OSError, match="disk full"):
        with atomic_file(path) as f:  # the writer save_png and save_gif use
            f.write(b"\x89PNG half")
            raise OSError("disk full")
    assert path.read_bytes() == before
    assert _temps(tmp_path) == []


def test_save_gif_has_one_frame_per_distinct_image(tmp_path):
    """A GIF of n distinct frames has n frames, loops, and lasts n / fps seconds."""
    frames = [np.full((10, 12, 3), v, dtype=np.float32) * np.array([1.0, 0.5, 0.25])
              for v in np.linspace(0.1, 0.9, 5)]
    path = save_gif(tmp_path / "turn.gif", frames, fps=10.0)
    with Image.open(path) as im:
        assert im.format == "GIF" and im.size == (12, 10)
        assert im.n_frames == 5 and im.is_animated
        assert im.info.get("loop") == 0
        total = 0
        for i in range(im.n_frames):
            im.seek(i)
            total += im.info["duration"]
    assert total == 500
    assert _temps(tmp_path) == []


def test_save_gif_needs_frames(tmp_path):
    """An empty frame list is an error naming the file, and writes nothing."""
    with pytest.raises(ValueError, match="no frames"):
        save_gif(tmp_path / "empty.gif", [])
    assert list(tmp_path.iterdir()) == []


def test_colorize_depth():
    """Near is bright, far is dark, the background is black; output is (H, W, 3) in [0, 1]."""
    depth = torch.tensor([[1.0, 2.0], [3.0, 0.0]])
    mask = torch.tensor([[True, True], [True, False]])
    g = colorize(depth, mask)
    assert g.shape == (2, 2, 3) and g.min() >= 0 and g.max() <= 1
    assert g[0, 0, 0] > g[0, 1, 0] > g[1, 0, 0] > 0 and g[1, 1, 0] == 0
    assert np.all(colorize(depth, torch.zeros(2, 2, dtype=torch.bool)) == 0)
