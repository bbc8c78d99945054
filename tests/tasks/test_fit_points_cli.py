"""``task=fit_points`` (sdfrecon/tasks/fit_points.py) on the command line end to end: mesh, GIFs,
checkpoint and eval rows written, resume matching an uninterrupted run, bad input failing clearly.
A file of its own (from tests/tasks/test_fit_points.py), so that ``pytest -n auto --dist loadfile``
can run these subprocess tests on another worker than the in-process fits."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from sdfrecon.records.atomic import current_umask
from tests.tasks.test_fit_points import REPO, sphere_file


def _cli(*args: str, cwd: Path = REPO) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sdfrecon", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=300)


def _record(d: Path) -> dict:
    return json.loads((d / "run.json").read_text())


def test_cli_fit_then_resume_matches_uninterrupted(tmp_path):
    """The command line writes mesh, GIFs, checkpoint and eval rows; resume=<dir> finishes the same
    run directory with the same final metrics as an uninterrupted run of the same seed."""
    pts = sphere_file(tmp_path)
    common = ["task=fit_points", "dataset=points", f"dataset.path={pts}", "progress=false",
              f"runs_dir={tmp_path / 'runs'}", "task.train.batch_points=500", "task.train.n_uniform=256",
              "task.train.n_near=256", "task.eval.every_steps=10", "task.eval.resolution=32",
              "task.mesh.resolution=48", "task.gif.frames=2", "task.gif.size=64", "task.train.checkpoint_every=10",
              "task.metrics.n_samples=2000", "task.eval.n_samples=1000",
              # a schedule that depends on the total step count would differ between a 20-step
              # run and a 40-step one; an interrupted run keeps its total, so emulate it with this
              "task.train.schedule=constant"]
    full = _cli(*common, "task.train.steps=40")
    assert full.returncode == 0, full.stderr[-2000:]
    runs = sorted((tmp_path / "runs" / "fit_points" / "sphere").iterdir())
    rec = _record(runs[0])
    assert rec["status"] == "completed" and rec["summary"]["steps"] == 40
    for name in ("mesh.ply", "turntable.gif", "points.gif", "checkpoint.pt"):
        assert (runs[0] / name).is_file()
        assert (runs[0] / name).stat().st_mode & 0o777 == 0o666 & ~current_umask(), name  # not mkstemp's 0600
    assert torch.load(runs[0] / "checkpoint.pt", weights_only=False)["weights_only"]  # keep_checkpoint=weights
    assert {a["path"] for a in rec["artifacts"]} >= {"mesh.ply", "turntable.gif", "points.gif"}
    rows = [json.loads(l) for l in (runs[0] / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows if r.get("kind") == "eval"] == [10, 20, 30, 40]
    for key in ("chamfer_l1", "chamfer_l2", "fscore", "held_out_distance", "components", "chamfer_l1_frac"):
        assert key in rec["summary"]
    # per-vertex distance to the held-out points (the viewer's error colours) and those points as
    # the ground-truth overlay
    from sdfrecon.evaluation.mesh_error import read_mesh_error
    from sdfrecon.geometry.mesh import load_mesh

    err = read_mesh_error(runs[0] / "mesh_error.npy", load_mesh(runs[0] / "mesh.ply").n_vertices)
    assert rec["summary"]["vertex_error"]["to"] == "points" and 0 < float(np.median(err)) < 0.05
    assert (runs[0] / "gt_mesh.ply").is_file() and {a["kind"] for a in rec["artifacts"]} >= {"vertex_error", "gt_mesh"}

    part = _cli(*common, "task.train.steps=20", "task.train.keep_checkpoint=full")  # exact continuation
    assert part.returncode == 0, part.stderr[-2000:]
    run_dir = sorted((tmp_path / "runs" / "fit_points" / "sphere").iterdir())[-1]
    again = _cli(*common, "task.train.steps=40", f"resume={run_dir}")
    assert again.returncode == 0, again.stderr[-2000:]
    rec2 = _record(run_dir)
    assert rec2["status"] == "completed" and rec2["summary"]["steps"] == 40 and len(rec2["resumes"]) == 1
    for key in ("chamfer_l1", "held_out_distance", "fscore"):
        assert rec2["summary"][key] == pytest.approx(rec["summary"][key], rel=1e-4, abs=1e-7)
    steps = [json.loads(l)["step"] for l in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert steps == sorted(steps)  # rows after the checkpoint were not duplicated


@pytest.mark.parametrize("args,match", [
    (["dataset=points", "dataset.path=/nonexistent/cloud.npy"], "not found"),
    (["dataset=bunny", "dataset.key=nope"], "nope"),
    (["dataset=points"], "dataset.path"),
    (["task.train.lr=-1"], "train.lr"),
    (["resume=/nonexistent/run"], "resume"),
    (["task.mesh.cells_across=-1"], "task.mesh.cells_across"),
    (["task.train.carve.clearance=-2"], "task.train.carve.clearance"),
])
def test_cli_bad_input_fails_clearly(tmp_path, args, match):
    out = _cli("task=fit_points", "progress=false", f"runs_dir={tmp_path}", *args)
    assert out.returncode != 0
    assert match in out.stderr
    assert "Traceback" not in out.stderr
    assert "steps" not in json.dumps(_record(next(tmp_path.rglob("run.json")).parent).get("summary", {}))  # before training
    recs = list(tmp_path.rglob("run.json"))
    assert recs and all(_record(r.parent)["status"] == "failed" for r in recs)
