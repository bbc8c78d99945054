"""The photos benchmark (issue 34, benchmarks/bench_photos.py): its scoring cuts the ground away
from a mesh and the truth alike, its SfM and unrelated-photo parts run end to end on a small
capture, and its BENCHMARKS.md section is written (and says "not yet run" without results).

No figure is held to the issue's targets here beyond what a 24-photo capture of 320×240 reaches."""
from __future__ import annotations

import json
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from tests.benchmarks.helpers import REPO

sys.path.insert(0, str(REPO / "benchmarks"))

import bench_photos as bp  # noqa: E402

# the benchmark scripts end to end: `make test-bench` (.ci/run runs it), not `make test`
pytestmark = pytest.mark.bench

pytest.importorskip("pycolmap")
COW = REPO.parent / "shared" / "data" / "cow.obj"


def test_the_score_cuts_the_ground_from_mesh_and_truth_alike(tmp_path):
    """The true cow on a ground square scores as the cow itself: Chamfer ≈ 0, F = 1; moved away by
    the world's similarity it is moved back."""
    from sdfrecon.geometry.mesh import Mesh, load_mesh

    cow = load_mesh(COW)
    lo = cow.vertices.min(0)
    ground = np.array([[-3, lo[1] - 1e-4, -3], [3, lo[1] - 1e-4, -3], [3, lo[1] - 1e-4, 3], [-3, lo[1] - 1e-4, 3]])
    scene = Mesh(np.concatenate([cow.vertices, ground]),
                 np.concatenate([cow.faces, np.array([[0, 1, 2], [0, 2, 3]]) + len(cow.vertices)]))
    world = np.diag([2.0, 2.0, 2.0, 1.0])
    world[:3, 3] = [1.0, -3.0, 0.5]  # the mesh as written in another world …
    scene.similarity(world).save_ply(tmp_path / "mesh.ply")
    cap = SimpleNamespace(mesh_path=COW, up=(0.0, 1.0, 0.0))
    r = bp.score(tmp_path / "mesh.ply", np.linalg.inv(world), cap, n_samples=20000)  # … and mapped back
    assert r["chamfer_l1_pct"] < 0.01 and r["fscore"] > 0.999
    assert r["faces_in_box"] <= cow.n_faces  # the ground square is gone


def test_sfm_and_unrelated_parts_run_and_write_the_section(tmp_path):
    out, md = tmp_path / "photos.json", tmp_path / "BENCHMARKS.md"
    md.write_text("# Benchmarks\n\n## Other\n\ntext\n")
    assert bp.main(["--only", "sfm,unrelated", "--views", "20", "--width", "320", "--height", "240",
                    "--work", str(tmp_path / "work"), "--out", str(out), "--md", str(md)]) == 0
    data = json.loads(out.read_text())
    s = data["sfm"]
    # the benchmark's target (≥ 95%): the mapper's threads make which photo it leaves out, if any,
    # vary between runs (19 of 20 was seen once in 2026-12-24's runs, 20 in the others)
    assert s["registered"] >= 19 and s["registered_frac"] >= bp.TARGET["registered"]
    assert s["rotation_deg_median"] < 0.5 and s["centre_pct_median"] < 1.0 and s["target_met"]
    assert set(s["seconds"]) == {"features", "matching", "mapping"} and s["n_points3D"] > 100
    u = data["unrelated"]
    assert u["returncode"] != 0 and u["error_lines"] == 1 and "registered 0 of 3" in u["error"] and u["target_met"]
    text = md.read_text()
    assert text.count(bp.MD_HEADING) == 1 and "## Other" in text and f"| 20 (320×240) | {s['registered']} ({100 * s['registered_frac']:.0f}%)" in text
    assert bp.section(None)[-2].startswith("Results: not yet run")
