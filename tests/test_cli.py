"""The command line (``python -m sdfrecon``, sdfrecon/__main__.py), run as a subprocess.

Tiny settings (2 views of 32×32) keep each run to a couple of seconds. Every run, good or bad,
must leave a run record; bad input exits non-zero with one clear line naming the field.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from PIL import Image

from sdfrecon.records.runs import read_metrics, read_record

TINY = ["camera.n_views=2", "scene.view.width=32", "scene.view.height=32", "progress=false",
        "device=cpu"]


def run_cli(repo_root: Path, runs_dir: Path, *args: str) -> subprocess.CompletedProcess:
    """Run ``python -m sdfrecon <args> runs_dir=<runs_dir>`` from the repository root."""
    # one intra-op thread: the renders are tiny and a busy 2-core machine is otherwise oversubscribed
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-m", "sdfrecon", *args, f"runs_dir={runs_dir}"],
                          cwd=repo_root, capture_output=True, text=True, timeout=300, env=env)


def only_record(root: Path) -> Path:
    """The single run directory (holding run.json) below ``root``."""
    found = sorted(p.parent for p in root.rglob("run.json"))
    assert len(found) == 1, found
    return found[0]


@pytest.fixture(scope="module")
def torus_run(repo_root, tmp_path_factory):
    """One successful tiny `task=render scene=torus` run: (process, run directory, runs dir)."""
    runs_dir = tmp_path_factory.mktemp("runs_torus")
    proc = run_cli(repo_root, runs_dir, "task=render", "scene=torus", *TINY)
    return proc, runs_dir


def test_render_torus_exits_zero_and_completes(torus_run):
    """The run succeeds and is recorded as completed under runs_dir/render/torus/<time>/."""
    proc, runs_dir = torus_run
    assert proc.returncode == 0, proc.stderr
    run_dir = only_record(runs_dir)
    assert run_dir.parent == runs_dir / "render" / "torus"
    assert f"run completed: {run_dir}" in proc.stdout
    rec = read_record(run_dir)
    assert rec["status"] == "completed" and rec["task"] == "render" and rec["scene"] == "torus"
    assert rec["error"] is None and rec["ended_at"] is not None
    assert "camera.n_views=2" in rec["overrides"]
    assert rec["config"]["camera"]["width"] == 32  # the resolved config is stored
    assert rec["id"] == "--".join(run_dir.relative_to(runs_dir).parts)


def test_render_torus_artifacts_exist(torus_run):
    """Views and the turntable are listed as artifacts and exist as valid images."""
    _, runs_dir = torus_run
    run_dir = only_record(runs_dir)
    arts = {a["path"]: a["kind"] for a in read_record(run_dir)["artifacts"]}
    for path in ("views/rgb_000.png", "views/rgb_001.png", "views/depth_000.png", "turntable.gif"):
        assert path in arts, arts
    assert arts["turntable.gif"] == "gif" and arts["views/rgb_000.png"] == "image"
    for path in arts:
        with Image.open(run_dir / path) as im:
            assert im.size == (32, 32)
            im.verify()


def test_render_torus_metrics_and_summary(torus_run):
    """metrics.jsonl has one row per view; the summary holds the timing and hit statistics."""
    _, runs_dir = torus_run
    run_dir = only_record(runs_dir)
    rows = read_metrics(run_dir)
    assert [r["step"] for r in rows] == [0, 1]
    for r in rows:
        assert r["seconds"] > 0 and r["rays_per_second"] > 0
        assert 0 < r["hit_rate"] < 1 and r["mean_iterations"] >= 1
    s = read_record(run_dir)["summary"]
    for key in ("seconds_per_frame", "rays_per_second", "mean_iterations", "hit_rate"):
        assert isinstance(s[key], float) and s[key] > 0, key
    assert s["n_primitives"] == 1 and s["primitives"] == {"torus": 1}
    assert (s["n_views"], s["width"], s["height"], s["device"]) == (2, 32, 32, "cpu")
    assert s["hit_rate"] == pytest.approx(sum(r["hit_rate"] for r in rows) / 2)


def test_render_complex_scene(repo_root, tmp_path):
    """The 158-primitive scene renders with the same tiny settings."""
    proc = run_cli(repo_root, tmp_path, "task=render", "scene=complex", *TINY)
    assert proc.returncode == 0, proc.stderr
    rec = read_record(only_record(tmp_path / "render" / "complex"))
    assert rec["status"] == "completed"
    assert rec["summary"]["n_primitives"] == 158
    assert rec["summary"]["primitives"] == {"torus": 12, "sphere": 144, "link": 2}
    assert len(read_metrics(only_record(tmp_path))) == 2


BAD_INPUTS = [
    pytest.param(["scene=nope"], "scene/nope", "failed", id="unknown-scene"),
    pytest.param(["renderer.max_iters=0"], "renderer.max_iters", "render/torus", id="max-iters-0"),
    pytest.param(["renderer.max_iters=-3"], "renderer.max_iters", "render/torus", id="max-iters-neg"),
    pytest.param(["scene.objects.0.r=-1"], "scene.objects[0].r", "render/torus", id="negative-radius"),
    pytest.param(["scene.objects=[]"], "scene.objects", "render/torus", id="empty-scene"),
    pytest.param(["scene.objects.0.type=blob"], "scene.objects[0].type", "render/torus", id="unknown-type"),
    pytest.param(["renderer.shading=toon"], "renderer.shading", "render/torus", id="bad-shading"),
    pytest.param(["scene.view.fov_deg=200.0"], "scene.view.fov_deg", "render/torus", id="bad-view"),
    pytest.param(["camera.focal=-5.0"], "camera.focal", "render/torus", id="negative-focal"),
    pytest.param(["+camera.bogus=1"], "camera: unknown option(s) ['bogus']", "render/torus", id="unknown-camera-key"),
]


@pytest.mark.parametrize("override,field,where", BAD_INPUTS)
def test_bad_input_fails_cleanly_with_a_record(repo_root, tmp_path, override, field, where):
    """Exit status non-zero, one 'error:' line naming the field (no Python traceback on the
    terminal), and a run.json with status failed whose error keeps the traceback."""
    proc = run_cli(repo_root, tmp_path, "task=render", *TINY, *override)
    assert proc.returncode != 0
    assert proc.stderr.startswith("error: "), proc.stderr
    assert field in proc.stderr
    assert "Traceback" not in proc.stderr
    run_dir = only_record(tmp_path)
    assert run_dir.parent == tmp_path / where
    assert str(run_dir / "run.json") in proc.stderr  # tells the user where the record is
    rec = read_record(run_dir)
    assert rec["status"] == "failed" and rec["ended_at"] is not None
    assert rec["error"]["message"] and "Traceback" in rec["error"]["traceback"]
    assert override[0] in rec["overrides"]
    if where != "failed":
        assert rec["error"]["type"] == "ConfigError" and field in rec["error"]["message"]


def test_multirun_sweep_writes_one_completed_job_per_value(repo_root, tmp_path):
    """`-m scene=torus,complex` runs two jobs under runs_dir/sweeps/adhoc/<time>/{0,1}, each a
    completed record with its sweep field."""
    proc = run_cli(repo_root, tmp_path, "-m", "task=render", "scene=torus,complex", *TINY)
    assert proc.returncode == 0, proc.stderr
    sweeps = list((tmp_path / "sweeps" / "adhoc").iterdir())
    assert len(sweeps) == 1 and sweeps[0].is_dir()
    jobs = sorted(p.parent for p in sweeps[0].rglob("run.json"))
    assert [j.name for j in jobs] == ["0", "1"]
    scenes = []
    for num, job in enumerate(jobs):
        rec = read_record(job)
        assert rec["status"] == "completed"
        assert rec["sweep"] == {"name": "adhoc", "dir": str(sweeps[0]), "job": num}
        assert rec["id"] == f"sweeps--adhoc--{sweeps[0].name}--{num}"
        assert (job / "turntable.gif").is_file()
        scenes.append(rec["scene"])
    assert scenes == ["torus", "complex"]


def test_a_failed_sweep_job_does_not_stop_the_others(repo_root, tmp_path):
    """Job 0 has a bad value (max_iters=0): it is recorded as failed with its error, job 1 still
    runs and completes, and the sweep exits non-zero naming the failed job."""
    proc = run_cli(repo_root, tmp_path, "-m", "task=render", "scene=torus", "renderer.max_iters=0,64", *TINY)
    assert proc.returncode == 1
    (sweep,) = list((tmp_path / "sweeps" / "adhoc").iterdir())
    recs = [read_record(sweep / str(i)) for i in (0, 1)]
    assert [r["status"] for r in recs] == ["failed", "completed"]
    assert recs[0]["error"]["type"] == "ConfigError" and "renderer.max_iters" in recs[0]["error"]["message"]
    assert "sweep job 0 failed" in proc.stderr and "1 sweep job(s) failed" in proc.stderr


def test_run_json_is_strict_json(torus_run):
    """run.json parses with a strict parser (no NaN/Infinity literals)."""
    _, runs_dir = torus_run
    text = (only_record(runs_dir) / "run.json").read_text()
    json.loads(text, parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))


def _blender_with(root: Path, breaker) -> Path:
    from tests.data.test_multiview import make_blender

    make_blender(root, n=3, size=8)
    breaker(root)
    return root


def _nan_matrix(root: Path) -> None:
    meta = json.loads((root / "transforms_train.json").read_text())
    meta["frames"][1]["transform_matrix"][0][3] = float("nan")
    (root / "transforms_train.json").write_text(json.dumps(meta))


def _wrong_type(root: Path) -> None:
    meta = json.loads((root / "transforms_train.json").read_text())
    meta["camera_angle_x"] = "wide"
    (root / "transforms_train.json").write_text(json.dumps(meta))


def _truncated_png(root: Path) -> None:
    p = root / "train" / "r_2.png"
    p.write_bytes(p.read_bytes()[:40])


def _empty_points(root: Path) -> None:
    root.mkdir(parents=True, exist_ok=True)
    (root / "cloud.xyz").write_text("")


def _wrong_shape(root: Path) -> None:
    import numpy as np

    root.mkdir(parents=True, exist_ok=True)
    np.save(root / "cloud.npy", np.zeros((10, 2)))


FUZZED_CLI = [
    pytest.param("images", _nan_matrix, "frames[1].transform_matrix", id="nan-camera-matrix"),
    pytest.param("images", _wrong_type, "camera_angle_x", id="json-wrong-type"),
    pytest.param("images", _truncated_png, "frames[2].file_path", id="truncated-png"),
    pytest.param("points", _empty_points, "cloud.xyz", id="empty-point-file"),
    pytest.param("points", _wrong_shape, "cloud.npy", id="wrong-array-shape"),
    pytest.param("config", ["task.train.bogus=1"], "bogus", id="unknown-config-key"),
    pytest.param("config", ["task.train.steps=many"], "task.train.steps", id="wrong-value-type"),
    pytest.param("config", ["dataset=mesh", "dataset.n_points=3"], "dataset.n_points", id="too-few-points"),
    pytest.param("config", ["+dataset.bogus=1"], "dataset: unknown option(s) ['bogus']", id="unknown-dataset-key"),
    pytest.param("config", ["task.mesh.largest_component=yes"], "task.mesh.largest_component: must be true or false",
                 id="flag-written-yes"),
]


@pytest.mark.parametrize("kind,breaker,names", FUZZED_CLI)
def test_malformed_input_fails_clearly_through_the_cli(repo_root, tmp_path, kind, breaker, names):
    """Malformed datasets and configs through the command line: a non-zero exit, one ``error:``
    line naming the file or field, no traceback on the terminal, a ``failed`` record."""
    runs = tmp_path / "runs"
    if kind == "images":
        root = _blender_with(tmp_path / "ds", breaker)
        args = ["task=fit_images", "dataset=nerf_synthetic", f"dataset.root={root}", "dataset.size=null",
                "dataset.cache=false", "task.train.steps=2"]
    elif kind == "points":
        breaker(tmp_path / "pts")
        (path,) = list((tmp_path / "pts").iterdir())
        args = ["task=fit_points", "dataset=points", f"dataset.path={path}", "task.train.steps=2"]
    else:
        args = ["task=fit_points", *breaker]
    proc = run_cli(repo_root, runs, *args, "progress=false", "device=cpu")
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert proc.stderr.startswith("error: ") and names in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr
    rec = read_record(only_record(runs))
    assert rec["status"] == "failed" and names in rec["error"]["message"]
