"""bench-geometry's scan part (issue 37) end to end at tiny settings: a file of its own, so that
``pytest -n auto --dist loadfile`` runs it beside the other geometry scripts, not after them.

No timing is asserted: this only keeps ``make bench-scans`` from rotting.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from tests.benchmarks.helpers import REPO, _run

# the benchmark scripts end to end: `make test-bench` (.ci/run runs it), not `make test`
pytestmark = pytest.mark.bench


def test_bench_geometry_scan_part(tmp_path):
    """The scan part: task=fit_points dataset=scan rows named scan:<mesh>, with the plates'
    thickness and the unseen share, their runs kept for the contact sheet, their own section."""
    path = tmp_path / "geometry.json"
    _run("bench_geometry.py", "--datasets", "scan:plane", "--scan-settings", "default,bare", "--marks", "1",
         "--resolution", "32", "--work", str(tmp_path / "work"), "--extra",
         f"dataset.camera.width=24;dataset.camera.height=24;dataset.camera.n_views=4;dataset.cache_dir={tmp_path / 'scans'};"
         "dataset.n_held_out=1000;task.mesh.resolution=32;task.mesh.cells_across=0", "--out", str(path))
    data = json.loads(path.read_text())
    rows = {(r["dataset"], r["setting"]): r for r in data["results"]}
    assert set(rows) == {("scan:plane", "default"), ("scan:plane", "bare")}
    assert "dataset.origins=false" in rows[("scan:plane", "bare")]["overrides"]
    for r in rows.values():
        (ev,) = r["evals"]
        assert ev["steps"] > 0 and 0 <= ev["fscore"] <= 1 and 0 <= ev["unseen_area_frac"] <= 1
        assert "plate_thickness_ratio" in ev and "plates_lost" in ev      # the plane has plates
        assert Path(r["mesh"]).is_file()
    assert (tmp_path / "geometry_scans.png").is_file()
    sys.path.insert(0, str(REPO / "benchmarks"))
    import report

    report.IMG.update(dir=tmp_path, prefix=".")
    text = "\n".join(report.geometry(data))
    assert "## Geometry from scans" in text and "| scan:plane | bare |" in text and "geometry_scans.png" in text
    assert "## Geometry from points" not in text
