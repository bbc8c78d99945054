"""The benchmark commands run end to end (tiny settings) and write well-formed JSON.

No timing is asserted: this only keeps ``make bench-*`` from rotting.
"""
from __future__ import annotations

import json
import sys

import pytest

from tests.benchmarks.helpers import BUNNY, REPO, _run

# the benchmark scripts end to end: `make test-bench` (.ci/run runs it), not `make test`
pytestmark = pytest.mark.bench


def test_bench_trace_quick(tmp_path):
    path = tmp_path / "trace.json"
    _run("bench_trace.py", "--sizes", "32,40", "--brute-sizes", "32", "--frames", "1", "--out", str(path))
    data = json.loads(path.read_text())
    cases = {(r["scene"], r["size"]) for r in data["results"]}
    assert cases == {("torus", 32), ("complex", 32), ("torus", 40), ("complex", 40)}
    for r in data["results"]:
        if r["size"] == 40:  # the brute force only where asked
            assert r["brute_force"] is None and r["speedup"] is None
        else:
            assert r["speedup"] > 0 and abs(r["brute_force"]["hit_rate"] - r["accelerated"]["hit_rate"]) < 0.02
        assert r["accelerated"]["hit_rate"] > 0
        err = r["accelerated"].get("depth_err_mean", r["accelerated"].get("depth_err_mean_sphere"))
        assert err is not None and err < 1e-3
    assert data["meta"]["torch"].startswith("2.13")


@pytest.mark.skipif(not BUNNY.is_file(), reason="shared bunny data not present")
def test_bench_points_quick(tmp_path):
    path = tmp_path / "points.json"
    _run("bench_points.py", "--datasets", "bunny", "--recipes", "default", "--marks", "1",
         "--resolution", "32", "--extra", "task.mesh.resolution=32;task.mesh.cells_across=0", "--out", str(path))
    data = json.loads(path.read_text())
    (case,) = data["results"]
    (ev,) = case["evals"]
    assert case["dataset"] == "bunny" and ev["steps"] > 0
    assert 0 < ev["held_out_distance_frac"] < 1 and 0 <= ev["fscore"] <= 1


TINY_IMAGES = ["dataset.camera.width=16", "dataset.camera.height=16", "dataset.camera.n_views=8",
               "dataset.eval_views=2", "dataset.n_gt_points=2000", "task.train.batch_rays=128",
               "renderer.n_coarse=8", "renderer.n_fine=8", "renderer.occupancy.resolution=16", "task.mesh.resolution=32"]


def test_bench_volsdf_summary_compares_the_settings(tmp_path):
    path = tmp_path / "volsdf.json"
    _run("bench_volsdf.py", "--datasets", "torus", "--marks", "1,2", "--assignment-marks", "1",
         "--resolution", "32", "--extra", ";".join(TINY_IMAGES + ["task.train.pretrain_sphere_steps=5"]),
         "--out", str(path))
    data = json.loads(path.read_text())
    assert [(c["setting"], len(c["evals"])) for c in data["results"]] == [("assignment", 1), ("default", 2)]
    s = data["summary"]["torus"]
    assert s["assignment_seconds"] == 1.0 and "render_seconds_per_view" in s
    assert data["meta"]["peak_rss_mib"] > 0
    for case in data["results"]:  # every mark is a real evaluation of a fit that trained
        assert case["dataset"] == "torus"
        for ev in case["evals"]:
            assert ev["steps"] > 0 and ev["psnr"] > 0 and 0 < ev["ssim"] <= 1
    final = next(c for c in data["results"] if c["setting"] == "default")["evals"][-1]
    assert 0 < final["chamfer_l1_frac"] < 1  # the default's last mark is meshed and scored
    assert (tmp_path / "volsdf.png").stat().st_size > 1000  # the PSNR-against-time plot


def test_bench_volsdf_time_to_reach():
    sys.path.insert(0, str(REPO / "benchmarks"))
    from bench_volsdf import time_to_reach  # noqa: E402

    ev = [{"seconds": 10, "psnr": 18.0}, {"seconds": 20, "psnr": 22.0}, {"seconds": 40, "psnr": 24.0}]
    assert time_to_reach(ev, 20.0) == pytest.approx(15.0)
    assert time_to_reach(ev, 17.0) == 10.0 and time_to_reach(ev, 30.0) is None


def test_bench_volsdf_summary_names_each_assignment_recipe():
    """The plain assignment and the one with the default's supervision each get their speed-up."""
    sys.path.insert(0, str(REPO / "benchmarks"))
    from bench_volsdf import summarize  # noqa: E402

    def case(setting: str, marks: list[tuple[float, float]]) -> dict:
        return {"dataset": "lego", "setting": setting, "evals": [
            {"seconds": t, "psnr": p, "render_seconds_per_view": 0.1} for t, p in marks]}

    s = summarize([case("assignment", [(600, 22.0)]), case("assignment_supervised", [(600, 24.0)]),
                   case("default", [(10, 20.0), (20, 23.0), (40, 25.0)])])
    lego = s["lego"]
    assert lego["speedup"] == pytest.approx(600 / (10 + 10 * 2 / 3))
    assert lego["supervised_assignment_final_psnr"] == 24.0
    assert lego["supervised_speedup"] == pytest.approx(600 / 30.0)
    assert any("default's supervision" in line and "20.0× faster" in line for line in s["lines"])


def test_bench_skips_quick(tmp_path):
    path = tmp_path / "skips.json"
    # a fixed number of steps, not seconds: the variants' agreement must not depend on the machine's load
    _run("bench_skips.py", "--dataset", "torus", "--train-steps", "20", "--views", "1", "--steps", "1",
         "--extra", ";".join(TINY_IMAGES + ["renderer.occupancy.enabled=true"]), "--out", str(path))
    data = json.loads(path.read_text())
    names = [r["variant"] for r in data["results"]]
    assert names[0] == "no skip" and "all skips" in names and "no occupancy grid" in names
    ref = data["results"][0]
    assert ref["render_speedup"] == 1.0 and ref["psnr_vs_no_skip"] is None  # identical to itself
    for r in data["results"]:
        assert r["psnr_vs_no_skip"] is None or r["psnr_vs_no_skip"] > 30.0, r  # within tolerance


def test_stress_kill_write_quick(tmp_path):
    path = tmp_path / "stress.json"
    _run("stress.py", "--quick", "--only", "kill-write", "--out", str(path))
    data = json.loads(path.read_text())
    (case,) = data["cases"]
    assert case["name"] == "kill-write" and case["tried"] == 8 and case["lost"] == 0 and case["failures"] == 0


def test_report_renders_tables(tmp_path, monkeypatch):
    sys.path.insert(0, str(REPO / "benchmarks"))
    import report  # noqa: E402

    results = tmp_path / "results"
    results.mkdir()
    for name in ("trace.json", "points.json", "volsdf.json", "hashgrid.json", "service.json", "skips.json",
                 "stress.json", "geometry.json", "threads.json", "disk.json", "sweep.json"):
        src = REPO / "benchmarks" / "results" / name
        assert src.is_file(), f"{src} is committed: the report is tested on the project's own results"
        (results / name).write_text(src.read_text())
    report.main(["--results", str(results), "--out", str(tmp_path / "BENCHMARKS.md")])
    text = (tmp_path / "BENCHMARKS.md").read_text()
    assert text.startswith("# Benchmarks")
    assert "| complex | 256² |" in text
    assert "| lego | default | 600 |" in text
    # error-against-time plots next to the JSON they come from, linked relative to the report
    for name in ("trace", "points", "skips"):
        assert (results / f"{name}.png").stat().st_size > 1000
        assert f"](results/{name}.png)" in text
    # its own section, from make bench-hashgrid
    assert "## Hash-grid encoding against the dense grids" in text
    assert "hash grid against the dense grids" in text
    assert (results / "volsdf_geometry.png").stat().st_size > 1000  # torus Chamfer against time
    # rows of several runs say when each was measured
    assert "## Geometry from images" in text and "| cow | default | 2026-" in text
    assert "## Fits sharing the cores" in text and "| PASSIVE | beside an image fit |" in text
    assert "## Disk per job" in text and "| checkpoint.pt |" in text and "| **total** |" in text
    assert "## Sweeps that answer" in text and "| torus | volsdf |" in text and "seed noise |" in text
    # a section whose JSON is not there yet says so (bench-export's)
    assert "## Export of a finished run" in text and "Results: not yet run (`make bench-export`" in text


def test_bench_sweep_reads_the_verdicts_back_and_compares_rankings(tmp_path):
    """bench_sweep's reading side on a report written from hand-made records (the sweep itself
    is tests/launch/test_sweep.py's): per configuration the means, spread and verdict; against a
    reference, whether each ranks 20 views against all the same way."""
    sys.path.insert(0, str(REPO / "benchmarks"))
    import bench_sweep  # noqa: E402
    import report as bench_report  # noqa: E402

    from sdfrecon.records.report.write import write_report
    from tests.records.test_report import SEEDED_PSNR, write_seeded_views_sweep

    def sweep(root, psnr):
        write_report(write_seeded_views_sweep(root, psnr))
        return bench_sweep.read_sweep(root)

    ours = sweep(tmp_path / "a", SEEDED_PSNR)
    ref = sweep(tmp_path / "b", {("volsdf", 20): [27.0], ("volsdf", "all"): [28.0],
                                 ("neus", 20): [27.5], ("neus", "all"): [27.0]})
    by = {bench_sweep.key(p): p for p in ours["pairs"]}
    assert by["torus/volsdf"]["beyond_noise"] is True and by["torus/neus"]["beyond_noise"] is False
    assert by["torus/volsdf"]["a"]["n"] == 3 and by["torus/volsdf"]["delta"] == pytest.approx(1.967, abs=1e-3)
    assert {bench_sweep.key(p): p["beyond_noise"] for p in ref["pairs"]} == {"torus/volsdf": None, "torus/neus": None}
    agree = {a["config"]: a["same_ranking"] for a in bench_sweep.agreement(ours, ref)}
    assert agree == {"torus/volsdf": True, "torus/neus": False}
    result = {"label": "x", "command": "python -m sdfrecon +sweep=views", "wall_s": 600.0, **ours,
              "reference": "ref", "agreement": bench_sweep.agreement(ours, ref)}
    text = bench_sweep.table(result)
    assert "beyond seed noise" in text and "RANKING DIFFERS" in text
    md = "\n".join(bench_report.sweep({"meta": {"benchmark": "bench_sweep", "time": "t", "torch": "2.13.0",
                                                "threads": 1, "cpu_count": 2, "cpu": "cpu"}, "results": [result]}))
    assert "| torus | volsdf | 24.07 ± 0.31 dB (3) | 26.03 ± 0.25 dB (3) | +1.97 dB |" in md
    assert "the ranking differs" in md


def test_bench_disk_measures_a_completed_run_by_artifact(tmp_path):
    """``--run`` measures a run directory as it lies: each top-level file, each folder summed."""
    from sdfrecon.records.runs import RunRecord

    run = tmp_path / "run"
    rec = RunRecord.create(run, task="fit_images", runs_root=tmp_path,
                           config={"task": {"train": {"keep_checkpoint": "none"}}})
    (run / "mesh.ply").write_bytes(b"\0" * 3000)
    (run / "eval").mkdir()
    for i in range(3):
        (run / "eval" / f"{i}.png").write_bytes(b"\0" * 1000)
    rec.finish()
    out = tmp_path / "disk.json"
    _run("bench_disk.py", "--run", str(run), "--out", str(out))
    (row,) = json.loads(out.read_text())["results"]
    assert row["mode"] == "none" and row["status"] == "completed"
    sizes = row["by_artifact"]
    assert sizes["mesh.ply"] == 3000 and sizes["eval/"] == 3000 and "run.json" in sizes
    assert row["total_bytes"] == sum(sizes.values())
