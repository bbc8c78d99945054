"""The export benchmark (issue 33, benchmarks/bench_export.py) end to end at a tiny size: one cow
fit of a few steps at 24², exported textured (its GLB rendered from the held-out cameras and
scored), plain and cleaned, and at one resolution; the JSON holds every part with finite figures,
and its BENCHMARKS.md section is written (and says "not yet run" without results).

No figure is held to the issue's targets here: a fit of 10 steps at 24² cannot meet them."""
from __future__ import annotations

import json
import math
import sys

import pytest

from tests.benchmarks.helpers import REPO

sys.path.insert(0, str(REPO / "benchmarks"))

import bench_export as be  # noqa: E402

# the benchmark scripts end to end: `make test-bench` (.ci/run runs it), not `make test`
pytestmark = pytest.mark.bench

TINY = ["dataset.camera.n_views=8", "dataset.camera.width=24", "dataset.camera.height=24", "dataset.eval_views=2",
        "dataset.n_gt_points=2000", "dataset.supersample=1", "task.train.batch_rays=256", "renderer.n_coarse=16",
        "renderer.n_fine=8", "task.train.n_eik_uniform=128", "task.train.n_eik_near=128", "task.eval.resolution=32",
        "task.eval.n_samples=2000", "task.mesh.resolution=32", "task.metrics.n_samples=2000", "task.train.steps=10",
        "task.eval.fail_on_collapse=false"]


def test_scoped_overrides_pick_their_dataset():
    extra = ["a=1", "cow:b=2", "lego:c=3", "dataset.path=procedural:hex_nut"]
    assert be.scoped(extra, "cow") == ["a=1", "b=2", "dataset.path=procedural:hex_nut"]
    assert be.scoped(extra, "lego") == ["a=1", "c=3", "dataset.path=procedural:hex_nut"]


def test_a_fit_is_reused_only_when_it_is_the_same_completed_one(tmp_path):
    """--reuse-fits: a completed run of exactly the overrides that kept its checkpoint, nothing else."""
    ov = ["task=fit_images", "dataset=lego", "task.train.max_seconds=600"]
    d = tmp_path / "lego"
    d.mkdir()
    assert be.reusable(d, ov) is None  # no run there
    rec = {"status": "completed", "overrides": [*ov, "progress=false"], "wall_time_s": 630.5,
           "summary": {"steps": 3100, "psnr": 28.7}}
    (d / "run.json").write_text(json.dumps(rec))
    assert be.reusable(d, ov) is None  # no checkpoint
    (d / "checkpoint.pt").write_bytes(b"x")
    got = be.reusable(d, ov)
    assert got["reused"] and got["status"] == "completed" and got["wall_s"] == 630.5 and got["summary"]["steps"] == 3100
    assert be.reusable(d, [*ov[:-1], "task.train.max_seconds=300"]) is None  # another recipe
    (d / "run.json").write_text(json.dumps({**rec, "status": "failed"}))
    assert be.reusable(d, ov) is None


def test_the_script_runs_every_part_tiny(tmp_path):
    out, md = tmp_path / "export.json", tmp_path / "BENCHMARKS.md"
    md.write_text("# Benchmarks\n\n## Other\n\nx\n")
    fit_extra = ";".join([*TINY, f"cow:dataset.cache_dir={tmp_path / 'cache'}"])
    rc = be.main(["--datasets", "cow", "--floaters-dataset", "cow", "--resolution-dataset", "cow",
                  "--resolutions", "24", "--seconds", "30", "--supersample", "1", "--n-samples", "2000",
                  "--work", str(tmp_path / "work"), "--out", str(out), "--md", str(md),
                  "--fit-extra", fit_extra, "--export-extra", "task.resolution=32;task.texture.size=64"])
    assert rc == 0
    data = json.loads(out.read_text())
    assert data["meta"]["benchmark"] == "export" and data["meta"]["cpu"] and data["meta"]["seconds"] == 30
    (f,) = data["fits"]
    assert f["dataset"] == "cow" and f["status"] == "completed" and f["steps"] == 10 and not f["reused"]
    assert "task.train.keep_checkpoint=weights" in f["overrides"] and "task.train.max_seconds=30" in f["overrides"]

    (t,) = data["textured"]
    assert t["views"] == 2 and t["image_size"] == [24, 24] and len(t["psnr_textured_views"]) == 2
    assert math.isfinite(t["psnr_textured"]) and t["psnr_textured"] > 5  # (an all-wrong image scores ~0 dB)
    assert t["psnr_gap"] == t["psnr_volume"] - t["psnr_textured"] and t["psnr_volume"] == f["psnr"]
    assert 0.05 < t["coverage"] < 0.9 and 0.3 < t["mask_iou"] <= 1  # the mesh in frame, over the cow's pixels
    e = t["export"]
    assert e["status"] == "completed" and e["texture_size"] == 64 and e["faces"] > 100 and e["peak_rss_mib"] > 100
    assert (tmp_path / "work" / "textured_cow.png").stat().st_size > 100

    (fl,) = data["floaters"]
    before, after = fl["before"], fl["after"]
    assert before["components"] >= 1 and after["components"] >= 1 and after["faces"] <= before["faces"]
    assert "faces_visible" in after and "faces_visible" not in before  # the cleaning ran on one only
    for m in (before, after):
        assert 0 < m["accuracy_frac"] < 1 and 0 < m["chamfer_l1_frac"] < 1 and m["peak_rss_mib"] > 0
    assert math.isclose(fl["accuracy_rise"], after["accuracy_frac"] / before["accuracy_frac"] - 1)
    assert isinstance(fl["target_met"], bool)

    (r,) = data["resolution"]
    assert r["resolution"] == 24 and r["status"] == "completed" and r["peak_rss_mib"] > 100 and r["wall_s"] > 0
    assert "texture_size" not in r and "target_met" not in r  # the texture off; a target at 1024 only
    assert data["targets_met"]["resolution"] == []

    text = md.read_text()
    assert text.count(be.MD_HEADING) == 1 and "## Other" in text and "not yet run" not in text
    assert "| cow | 2 |" in text and "| cow | 24³ |" in text
    # only --md-only: the section in place from the JSON; and "not yet run" without one
    assert be.main(["--md-only", "--md", str(md), "--out", str(out)]) == 0
    assert md.read_text().count(be.MD_HEADING) == 1
    assert be.main(["--md-only", "--md", str(md), "--out", str(tmp_path / "none.json")]) == 0
    assert "Results: not yet run" in md.read_text() and md.read_text().count(be.MD_HEADING) == 1
