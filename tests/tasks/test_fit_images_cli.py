"""``task=fit_images`` on the command line end to end (split from tests/tasks/test_fit_images.py, so
that ``pytest -n auto --dist loadfile`` can run it on another worker): every output and the record,
resume of a finished run, bad input failing clearly, and collapsed runs failing (or warning) with
their outputs written."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from sdfrecon.geometry.mesh import load_mesh
from tests.tasks.test_fit_images import REPO, SMALL, SPHERE


def _cli(tmp_path: Path, *args: str, small: bool = True) -> subprocess.CompletedProcess:
    base = [*SPHERE, *SMALL] if small else []
    return subprocess.run([sys.executable, "-m", "sdfrecon", "task=fit_images", *base,
                           f"runs_dir={tmp_path}", "progress=false", *args],
                          cwd=REPO, capture_output=True, text=True, timeout=600)


def test_cli_end_to_end_writes_every_output(tmp_path):
    p = _cli(tmp_path, "task.train.steps=30", "task.eval.every_steps=15", "task.train.checkpoint_every=10")
    assert p.returncode == 0, p.stderr[-3000:]
    (run_dir,) = (tmp_path / "fit_images" / "ball").iterdir()
    rec = json.loads((run_dir / "run.json").read_text())
    assert rec["status"] == "completed"
    s = rec["summary"]
    for k in ("psnr", "ssim", "chamfer_l1", "chamfer_l1_frac", "fscore", "beta", "steps", "train_seconds"):
        assert k in s, k
    assert s["steps"] == 30 and 0 < s["ssim"] <= 1 and s["psnr"] > s["psnr_empty_scene"] + 1.0  # learnt something
    assert s["collapsed"] is False and "collapse_reason" not in s and s["collapse_recall"] > 0.5
    assert "mesh_level" in s and s["mesh_level_rays"] > 0  # task.mesh.level=auto: measured from the masks
    # the mesh carries the colour net's colours: the sphere is red (0.9, 0.2, 0.2)
    colors = load_mesh(run_dir / "mesh.ply").colors
    assert colors is not None and colors.shape[1] == 3
    mean = colors.astype(float).mean(0)
    assert mean[0] > 2 * mean[1] and mean[0] > 2 * mean[2], mean
    v = s["views"]
    assert v["n_train"] == 14 and v["n_eval"] == 2 and not set(v["train_views"]) & set(v["eval_views"])
    for f in ("mesh.ply", "turntable_color.gif", "turntable_geometry.gif", "checkpoint.pt"):
        assert (run_dir / f).is_file(), f
    assert len(list((run_dir / "eval").glob("*.png"))) == 2
    # each vertex's distance to the exact sphere (the viewer's error colours), consistent with the
    # sampled accuracy of the metrics; the exact surface meshed beside it as the ground-truth overlay
    from sdfrecon.evaluation.mesh_error import read_mesh_error

    err = read_mesh_error(run_dir / "mesh_error.npy", load_mesh(run_dir / "mesh.ply").n_vertices)
    assert s["vertex_error"]["to"] == "sdf" and s["vertex_error"]["gt_mesh"] == "gt_mesh.ply"
    assert abs(float(err.mean()) - s["accuracy_frac"]) < 0.5 * s["accuracy_frac"] + 1e-3, (err.mean(), s["accuracy_frac"])
    assert {a["kind"] for a in rec["artifacts"]} >= {"vertex_error", "gt_mesh"}
    assert load_mesh(run_dir / "gt_mesh.ply").n_faces > 100
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    evals = [r for r in rows if r["kind"] == "eval"]
    assert [r["at"] for r in evals] == ["step 15", "final"]
    assert all("psnr" in r and "chamfer_l1" in r for r in evals)
    assert "browse: make serve" in p.stdout

    # resuming a finished run with more steps continues it in the same directory
    p2 = _cli(tmp_path, "task.train.steps=40", f"resume={run_dir}")
    assert p2.returncode == 0, p2.stderr[-3000:]
    rec = json.loads((run_dir / "run.json").read_text())
    assert rec["status"] == "completed" and rec["summary"]["steps"] == 40


@pytest.mark.parametrize("args, small, match", [
    (["dataset=lego", "dataset.root=/nonexistent/lego"], False, "dataset.root"),
    (["dataset=nerf_synthetic"], False, "dataset.root"),
    (["dataset=colmap", f"dataset.root={REPO / 'conf'}"], False, "dataset.sparse_dir"),
    (["dataset.eval_views=0"], True, "dataset.eval_views"),
    (["dataset.n_views=0"], True, "dataset.n_views"),
    (["task.eval.fail_on_collapse=sometimes"], True, "task.eval.fail_on_collapse"),
    (["task.mesh.vertex_colors=3"], True, "task.mesh.vertex_colors"),
])
def test_cli_bad_input_fails_clearly(tmp_path, args, small, match):
    p = _cli(tmp_path, "task.train.steps=2", *args, small=small)
    assert p.returncode != 0
    assert match in p.stderr, p.stderr[-2000:]


def _only_run(tmp_path: Path) -> tuple[Path, dict]:
    (run,) = [p.parent for p in tmp_path.rglob("run.json")]
    return run, json.loads((run / "run.json").read_text())


def test_a_run_that_learns_nothing_fails_as_collapsed(tmp_path):
    """A learning rate 10⁴× too high (no NaN, just divergence) cannot beat an empty scene and
    leaves an SDF with no zero: the run fails as collapsed, says why with the figures and what to
    try, and keeps every output it could write and the empty-scene floor in the summary."""
    out = _cli(tmp_path, "task.train.steps=4", "task.eval.every_steps=0", "task.train.lr=30.0")
    assert out.returncode == 2, out.stderr[-2000:]
    assert out.stderr.startswith("error: the fit collapsed after 4 steps") and "Traceback" not in out.stderr
    for text in ("no better than the empty scene", "no mesh could be extracted", "no surface", "beta ",
                 "task.train.lr", "model.sdf.init_radius", "renderer.occupancy.enabled=false"):
        assert text in out.stderr, text
    run, rec = _only_run(tmp_path)
    assert rec["status"] == "failed" and rec["error"]["type"] == "CollapseError"
    assert "collapsed" in rec["error"]["message"]
    s = rec["summary"]
    assert s["psnr"] < s["psnr_empty_scene"] + 1.0 and s["steps"] == 4
    assert s["collapsed"] is True and "no mesh" in s["collapse_reason"]
    # nothing lost: evaluation images, the colour turntable and the checkpoint are there
    assert len(list((run / "eval").glob("*.png"))) == 2
    for f in ("turntable_color.gif", "checkpoint.pt"):
        assert (run / f).is_file(), f
    assert not (run / "mesh.ply").exists()


SPECK = ["task.train.steps=2", "task.eval.every_steps=0", "model.sdf.init_radius=0.05", "task.train.start=sphere",
         "task.mesh.vertex_colors=false"]


def test_a_speck_of_a_mesh_fails_as_collapsed_with_its_outputs_written(tmp_path):
    """Started as a sphere 5% of the bounding sphere's size and barely trained, the fit leaves a
    speck: failed as collapsed, with its (uncoloured, as asked) mesh and both GIFs written."""
    out = _cli(tmp_path, *SPECK)
    assert out.returncode == 2 and "collapsed" in out.stderr, out.stderr[-2000:]
    assert "speck" in out.stderr and "misses the true surface" in out.stderr and "vertices spanning" in out.stderr
    run, rec = _only_run(tmp_path)
    assert rec["status"] == "failed" and rec["error"]["type"] == "CollapseError"
    s = rec["summary"]
    assert s["collapsed"] is True and "speck" in s["collapse_reason"] and s["collapse_recall"] < 0.05
    for f in ("mesh.ply", "turntable_color.gif", "turntable_geometry.gif", "checkpoint.pt"):
        assert (run / f).is_file(), f
    assert {a["path"] for a in rec["artifacts"]} >= {"mesh.ply", "turntable_geometry.gif"}
    assert load_mesh(run / "mesh.ply").colors is None  # task.mesh.vertex_colors=false


def test_fail_on_collapse_false_completes_with_a_warning(tmp_path):
    out = _cli(tmp_path, *SPECK, "task.eval.fail_on_collapse=false")
    assert out.returncode == 0, out.stderr[-2000:]
    assert "warning: the fit collapsed" in out.stderr
    _, rec = _only_run(tmp_path)
    assert rec["status"] == "completed" and rec["summary"]["collapsed"] is True
    assert "speck" in rec["summary"]["collapse_reason"]
