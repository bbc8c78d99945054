"""The surface benchmarks (bench-geometry, bench-layouts) run end to end at tiny settings and write
well-formed JSON: a file of their own, so that ``pytest -n auto --dist loadfile`` runs them on
another worker than the other benchmark scripts (tests/benchmarks/test_bench_scripts.py).

No timing is asserted: this only keeps ``make bench-*`` from rotting.
"""
from __future__ import annotations

import json
import sys

import pytest

from tests.benchmarks.helpers import REPO, _run  # noqa: F401  (REPO: used by some tests)

# the benchmark scripts end to end: `make test-bench` (.ci/run runs it), not `make test`
pytestmark = pytest.mark.bench


def test_bench_geometry_quick(tmp_path):
    path = tmp_path / "geometry.json"
    extra = ";".join(["dataset.camera.width=24", "dataset.camera.height=24", "dataset.camera.n_views=8",
                      "dataset.eval_views=2", "dataset.n_gt_points=2000", "dataset.supersample=1",
                      "task.train.batch_rays=128", "renderer.n_coarse=8", "renderer.n_fine=8",
                      "task.mesh.resolution=32", f"dataset.cache_dir={tmp_path / 'cache'}"])
    _run("bench_geometry.py", "--datasets", "hex_nut", "--settings", "default,baseline", "--marks", "1",
         "--resolution", "32", "--extra", extra, "--out", str(path))
    data = json.loads(path.read_text())
    # each fit is also meshed at the zero level: task.mesh.level's ablation, from the same fit
    assert sorted(r["setting"] for r in data["results"]) == ["baseline", "baseline_zero_level", "default",
                                                             "zero_level"]
    for r in data["results"]:
        (ev,) = r["evals"]
        assert r["dataset"] == "hex_nut" and ev["steps"] > 0 and 0 <= ev["fscore_05"] <= ev["fscore"] <= 1
        for k in ("chamfer_l1_frac", "accuracy_frac", "completeness_frac", "normal_consistency", "components",
                  "psnr", "mesh_level"):
            assert ev[k] is not None, k
        assert "at_zero_level" not in ev
    by = {r["setting"]: r for r in data["results"]}
    assert by["zero_level"]["evals"][0]["mesh_level"] == 0.0 and by["zero_level"]["same_fit_as"] == "default"
    assert by["zero_level"]["evals"][0]["steps"] == by["default"]["evals"][0]["steps"]
    assert "gradient=autograd" in " ".join(next(r for r in data["results"] if r["setting"] == "baseline")["overrides"])
    assert (tmp_path / "geometry.png").is_file()


def test_bench_geometry_points_part(tmp_path):
    """The points part: task=fit_points rows named points:<mesh>, one per setting, with the
    image rows' keys (PSNR empty), merged beside image rows, and their own figure."""
    path = tmp_path / "geometry.json"
    path.write_text(json.dumps({"results": [{"dataset": "cow", "setting": "default", "evals": [
        {"seconds": 1, "steps": 1, "psnr": 20.0, "chamfer_l1_frac": 0.01}]}]}))
    _run("bench_geometry.py", "--datasets", "points:hex_nut", "--points-settings", "default,raw", "--marks", "1",
         "--resolution", "32", "--extra", "dataset.n_points=1000;dataset.n_held_out=1000;task.mesh.resolution=32;"
         "task.mesh.cells_across=0", "--out", str(path))
    data = json.loads(path.read_text())
    rows = {(r["dataset"], r["setting"]): r for r in data["results"]}
    assert set(rows) == {("cow", "default"), ("points:hex_nut", "default"), ("points:hex_nut", "raw")}
    assert "dataset.use_normals=false" in rows[("points:hex_nut", "raw")]["overrides"]
    for st in ("default", "raw"):
        (ev,) = rows[("points:hex_nut", st)]["evals"]
        assert ev["steps"] > 0 and ev["psnr"] is None and 0 <= ev["fscore_05"] <= ev["fscore"] <= 1
        for k in ("chamfer_l1_frac", "accuracy_frac", "completeness_frac", "normal_consistency", "components"):
            assert ev[k] is not None, k
    assert (tmp_path / "geometry.png").is_file() and (tmp_path / "geometry_points.png").is_file()
    sys.path.insert(0, str(REPO / "benchmarks"))
    import report

    report.IMG.update(dir=tmp_path, prefix=".")
    text = "\n".join(report.geometry(data))
    assert "## Geometry from points" in text and "| points:hex_nut | raw |" in text
    assert text.index("| cow | default |") < text.index("## Geometry from points")


def test_bench_geometry_merges_rows_by_dataset_and_setting(tmp_path):
    sys.path.insert(0, str(REPO / "benchmarks"))
    from bench_geometry import merge

    path = tmp_path / "geometry.json"
    row = lambda ds, st, v: {"dataset": ds, "setting": st, "evals": [{"seconds": 1, "psnr": v}]}  # noqa: E731
    path.write_text(json.dumps({"results": [row("cow", "default", 1.0), row("cow", "baseline", 2.0)]}))
    merged = merge(path, [row("cow", "default", 3.0), row("points:cow", "default", 4.0)])
    assert {(r["dataset"], r["setting"]): r["evals"][0]["psnr"] for r in merged} == {
        ("cow", "baseline"): 2.0, ("cow", "default"): 3.0, ("points:cow", "default"): 4.0}
    path.write_text("not json")
    assert merge(path, [row("cow", "default", 5.0)]) == [row("cow", "default", 5.0)]  # a bad file is replaced


def test_bench_layouts_quick(tmp_path):
    """The cow's views written in the Blender and COLMAP layouts (tiny), each trained by the task
    in its own world: rows with the figures, the world check and the difference from Blender's."""
    path = tmp_path / "layouts.json"
    views = ";".join(["dataset.camera.width=24", "dataset.camera.height=24", "dataset.camera.n_views=10",
                      "dataset.eval_views=2", "dataset.supersample=1", f"dataset.cache_dir={tmp_path / 'cache'}"])
    extra = ";".join(["task.train.batch_rays=128", "renderer.n_coarse=8", "renderer.n_fine=8",
                      "task.mesh.resolution=32", "task.metrics.n_samples=2000", "task.eval.fail_on_collapse=false"])
    _run("bench_layouts.py", "--layouts", "blender,colmap", "--steps", "5", "--views-extra", views, "--extra", extra,
         "--work", str(tmp_path / "work"), "--out", str(path))
    data = json.loads(path.read_text())
    rows = {r["layout"]: r for r in data["results"]}
    assert set(rows) == {"blender", "colmap"} and data["meta"]["n_train"] == 8
    for r in rows.values():
        f = r["figures"]
        assert r["status"] == "completed" and f["steps"] == 5 and f["n_train"] == 8 and len(f["eval_names"]) == 2
        assert f["chamfer_l1_frac"] is not None and f["world_chamfer_frac"] is not None
    assert rows["blender"]["figures"]["delta_chamfer_frac"] == 0.0 and "within_target" in rows["colmap"]
    assert rows["colmap"]["world_from_scene"] is not None and rows["blender"]["world_from_scene"] is None
    sys.path.insert(0, str(REPO / "benchmarks"))
    import report

    assert "| colmap | completed |" in "\n".join(report.layouts(data))
