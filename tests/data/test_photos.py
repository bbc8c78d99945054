"""``dataset=photos``: a capture made by code (sdfrecon/data/photo_capture.py: the cow textured on a
textured ground, VTK, plain JPEGs without poses) posed by structure-from-motion (sdfrecon/data/sfm.py,
pycolmap on CPU) and read as views. The poses are checked against the true cameras after the
similarity alignment; failures (too few photos, unrelated photos, mixed sizes, a crash mid-way) give
one clear error and leave nothing half written."""
from __future__ import annotations

import json
import os
import shutil

import numpy as np
import pytest
import torch

from sdfrecon.config.errors import ConfigError
from sdfrecon.data.photo_capture import PhotoCapture, make_photo_capture
from sdfrecon.data.settings import PhotosSettings
from sdfrecon.data.sfm import SfmOptions, cache_key, list_photos, run_sfm
from sdfrecon.data.split import load_multiview
from sdfrecon.evaluation.pose_error import pose_errors

pytest.importorskip("pycolmap")


@pytest.fixture(scope="module")
def posed(tmp_path_factory) -> tuple[PhotoCapture, object]:
    """24 photos of 320×240 with masks, and their SfM run (about 8 s)."""
    cap = make_photo_capture(tmp_path_factory.mktemp("photos") / "cap", n_views=24, width=320, height=240,
                             masks=True, supersample=1)
    return cap, run_sfm(cap.photos, progress=False)


def _true_and_estimated(cap: PhotoCapture, sparse) -> tuple[np.ndarray, np.ndarray]:
    from sdfrecon.data.colmap import read_model

    _, images, _, _ = read_model(sparse)
    by = {im.name: im for im in images.values()}
    names = [n for n in cap.names if n in by]
    return (np.stack([by[n].c2w("sfm") for n in names]),
            np.stack([cap.cameras[cap.names.index(n)].c2w.numpy() for n in names]))


def test_the_capture_is_plain_photos_with_the_truth_kept_apart(posed):
    cap, _ = posed
    files = sorted(p.name for p in cap.photos.iterdir())
    assert files[:24] == [f"IMG_{i:04d}.jpg" for i in range(1, 25)]
    assert set(files[24:]) == {"masks", "sfm"}  # no poses beside the photos
    assert len(list((cap.photos / "masks").iterdir())) == 24
    back = PhotoCapture.load(cap.root)
    assert back.names == cap.names and torch.allclose(back.cameras[3].c2w, cap.cameras[3].c2w)
    assert not [p for p in cap.root.parent.iterdir() if p.name.startswith(".")]  # no temporary left


def test_sfm_registers_every_photo_close_to_the_true_cameras(posed):
    cap, res = posed
    assert not res.cached and res.registered == cap.names
    assert set(res.seconds) == {"features", "matching", "mapping"}
    est, true = _true_and_estimated(cap, res.sparse)
    e = pose_errors(est, true)
    diag = 2 * json.loads((cap.root / "truth.json").read_text())["object_radius"]
    assert np.median(e.rotation_deg) < 0.5 and e.rotation_deg.max() < 2.0
    assert np.median(e.centre) / diag < 0.01
    meta = json.loads((cap.photos / "sfm" / "sfm.json").read_text())
    assert meta["registered"] == cap.names and meta["n_points3D"] > 100
    assert not [p for p in cap.photos.iterdir() if p.name.startswith(".")]


def test_the_model_is_reused_until_a_photo_or_an_option_changes(posed):
    cap, res = posed
    again = run_sfm(cap.photos, progress=False)
    assert again.cached and again.registered == res.registered and again.seconds == res.seconds
    names = list_photos(cap.photos)
    key = cache_key(cap.photos, names, SfmOptions())
    assert cache_key(cap.photos, names, SfmOptions(max_features=4096)) != key
    copy = cap.photos.parent / "copy"
    shutil.copytree(cap.photos, copy)
    st = (copy / names[0]).stat()
    os.utime(copy / names[0], ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    assert cache_key(copy, names, SfmOptions()) != cache_key(cap.photos, names, SfmOptions())


def test_photos_load_as_views_in_the_sfm_world(posed):
    cap, res = posed
    split = load_multiview({"kind": "photos", "root": str(cap.photos), "masks_dir": "masks", "size": 64})
    d = split.describe()
    assert d["n_total"] == 24 and d["has_masks"] and d["size"] == [48, 64]
    assert "24 of 24 registered" in d["source"] and "cached" in d["source"]
    assert d["eval_views"] == [0, 8, 16]  # holdout_every 8, in name order
    # the views' cameras, mapped back by world_from_scene, are the SfM model's
    est, _ = _true_and_estimated(cap, res.sparse)
    w = split.full.world_from_scene
    centres = np.stack([c.c2w.numpy()[:3, 3] for c in split.full.cameras]) @ w[:3, :3].T + w[:3, 3]
    np.testing.assert_allclose(centres, est[:, :3, 3], atol=1e-6 * np.abs(est[:, :3, 3]).max())
    # the masks are the object's: most of each view's border is background
    m = split.full.masks.numpy()
    assert 0.01 < m.mean() < 0.5 and m[:, 0, :].mean() < 0.05
    # the cache is a COLMAP model: dataset=colmap reads it as it is
    colmap = load_multiview({"kind": "colmap", "root": str(cap.photos), "sparse_dir": "sfm/sparse/0",
                             "images_dir": ".", "size": 64, "plain_background": False})
    np.testing.assert_allclose(colmap.full.world_from_scene, w)
    assert colmap.full.names == split.full.names


def _unrelated(folder) -> None:
    from PIL import Image
    from skimage import data

    folder.mkdir()
    for n in ("astronaut", "coffee", "rocket"):
        Image.fromarray(getattr(data, n)()).resize((320, 240)).save(folder / f"{n}.jpg")


def test_unrelated_photos_fail_with_how_many_registered_and_why(tmp_path):
    _unrelated(tmp_path / "u")
    with pytest.raises(ConfigError) as e:
        run_sfm(tmp_path / "u", progress=False)
    msg = str(e.value)
    assert e.value.field == "dataset.root" and "registered 0 of 3 photos" in msg and "verified matches" in msg
    assert "\n" not in msg
    assert sorted(p.name for p in (tmp_path / "u").iterdir()) == ["astronaut.jpg", "coffee.jpg", "rocket.jpg"]


def test_folders_sfm_cannot_start_on_are_refused(tmp_path):
    from PIL import Image

    (tmp_path / "two").mkdir()
    for i in range(2):
        Image.new("RGB", (32, 24)).save(tmp_path / "two" / f"{i}.png")
    with pytest.raises(ConfigError, match="2 photo\\(s\\).*at least 3"):
        run_sfm(tmp_path / "two", progress=False)
    Image.new("RGB", (24, 32)).save(tmp_path / "two" / "2.png")
    with pytest.raises(ConfigError, match="share one size.*0.png is 32×24, 2.png is 24×32"):
        run_sfm(tmp_path / "two", progress=False)
    (tmp_path / "two" / "2.png").unlink()
    (tmp_path / "two" / "3.jpg").write_bytes(b"not a jpeg")
    with pytest.raises(ConfigError, match="3.jpg: not a readable image"):
        run_sfm(tmp_path / "two", progress=False)
    with pytest.raises(ConfigError, match="not a directory"):
        run_sfm(tmp_path / "nowhere", progress=False)


@pytest.mark.parametrize("child, error", [("abort_mid_run", "process died \\(signal 6\\)"),
                                          ("raise_in_mapping", "failed: MemoryError: out of memory in the mapper"),
                                          ("bus_error", r"signal 7, SIGBUS: .*most often that disk ran full \(\d+ MB free")])
def test_a_failed_or_crashed_run_keeps_the_previous_model_and_leaves_no_temporary(posed, tmp_path, monkeypatch,
                                                                                  child, error):
    """SfM runs in a process of its own: a native abort there (COLMAP's failed CHECKs abort) or an
    error is this process's RuntimeError, and nothing of the new run is left."""
    from sdfrecon.data import sfm
    from tests.data import sfm_faults

    cap, _ = posed
    folder = tmp_path / "photos"
    shutil.copytree(cap.photos, folder)
    before = (folder / "sfm" / "sfm.json").read_text()
    monkeypatch.setattr(sfm, "CHILD", getattr(sfm_faults, child))
    with pytest.raises(RuntimeError, match=error):
        run_sfm(folder, SfmOptions(max_features=1024), progress=False)  # another option: a new run
    assert (folder / "sfm" / "sfm.json").read_text() == before
    assert not [p for p in folder.iterdir() if p.name.startswith(".")]
    assert run_sfm(folder, progress=False).cached  # the previous model is still the cache


def test_photos_settings_check_the_sfm_node():
    s = PhotosSettings.from_config({"kind": "photos", "root": "x", "sfm": {"matcher": "sequential", "overlap": 5}})
    assert s.sfm == SfmOptions(matcher="sequential", overlap=5)
    for node, field in (({"matcher": "vocab"}, "dataset.sfm.matcher"), ({"camera_model": "FISHEYE"},
                        "dataset.sfm.camera_model"), ({"min_registered": 0}, "dataset.sfm.min_registered"),
                        ({"max_features": 10}, "dataset.sfm.max_features"), ({"bogus": 1}, "dataset.sfm")):
        with pytest.raises(ConfigError) as e:
            PhotosSettings.from_config({"kind": "photos", "root": "x", "sfm": node})
        assert e.value.field == field
