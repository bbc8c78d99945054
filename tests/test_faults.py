"""Faults, end to end (subprocesses): a training run killed mid-way (SIGTERM, SIGKILL) is recorded
as interrupted (or stays ``running`` with a heartbeat the service shows as stale), its last
checkpoint loads and ``resume=true`` finishes it with the final metrics of an uninterrupted run;
files killed mid-write are the old or the new version, never a part; a runs directory that cannot
be written, or has too little space, stops the run before it starts, with a clear error."""
from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from benchmarks.stress import WRITER  # the loop of atomic writes that make stress kills too
from service.index import RunIndex
from tests.tasks.test_fit_points import sphere_file

REPO = Path(__file__).resolve().parent.parent
ENV = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
STEPS = 150  # killed at step ≥ 40 (its second checkpoint at 25 or 50 loads), resumed to the end


def fit_args(tmp_path: Path, runs: Path) -> list[str]:
    """A small fit_points run: checkpoints every 25 steps, a constant schedule (an interrupted
    run keeps its total step count, so a schedule over it would match too; constant is simplest)."""
    pts = tmp_path / "sphere.npy"
    if not pts.exists():
        sphere_file(tmp_path)
    return [sys.executable, "-m", "sdfrecon", "task=fit_points", "dataset=points", f"dataset.path={pts}",
            "progress=false", f"runs_dir={runs}", "device=cpu", "task.train.batch_points=256",
            "task.train.n_uniform=128", "task.train.n_near=128", f"task.train.steps={STEPS}",
            "task.train.checkpoint_every=25", "task.train.schedule=constant", "task.eval.every_steps=0",
            "task.eval.resolution=32", "task.mesh.resolution=40", "task.gif.frames=2", "task.gif.size=48",
            "task.metrics.n_samples=2000", "task.eval.n_samples=1000"]


def record(run_dir: Path) -> dict:
    return json.loads((run_dir / "run.json").read_text())


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory) -> tuple[Path, dict]:
    tmp = tmp_path_factory.mktemp("faults")
    runs = tmp / "runs-full"
    out = subprocess.run(fit_args(tmp, runs), cwd=REPO, env=ENV, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    (run_dir,) = list((runs / "fit_points" / "sphere").iterdir())
    rec = record(run_dir)
    assert rec["status"] == "completed" and rec["summary"]["steps"] == STEPS
    return tmp, rec


def start_and_kill(args: list[str], runs: Path, sig: int) -> tuple[Path, int, str]:
    """Start a run, wait for its second checkpoint, send ``sig``; return its run directory, exit
    code and stderr."""
    proc = subprocess.Popen(args, cwd=REPO, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    base = runs / "fit_points" / "sphere"
    deadline = time.monotonic() + 240
    run_dir = None
    while time.monotonic() < deadline and proc.poll() is None:
        dirs = list(base.iterdir()) if base.is_dir() else []
        if dirs and (dirs[0] / "checkpoint.pt").is_file():
            run_dir = dirs[0]
            rows = (run_dir / "metrics.jsonl").read_text().splitlines() if (run_dir / "metrics.jsonl").is_file() else []
            if any(json.loads(r).get("step", 0) >= 40 for r in rows[-3:] if r.strip().endswith("}")):
                break
        time.sleep(0.02)
    assert proc.poll() is None, f"the run ended before it could be killed: {proc.communicate()[1][-2000:]}"
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert run_dir is not None
    return run_dir, proc.returncode, err


def resume_and_compare(tmp: Path, runs: Path, run_dir: Path, full: dict) -> None:
    ckpt = torch.load(run_dir / "checkpoint.pt", map_location="cpu", weights_only=False)
    assert 0 < ckpt["step"] < STEPS and ckpt["step"] % 25 == 0  # the last checkpoint loads
    out = subprocess.run([*fit_args(tmp, runs), "resume=true"], cwd=REPO, env=ENV, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    rec = record(run_dir)
    assert rec["status"] == "completed" and rec["summary"]["steps"] == STEPS and len(rec["resumes"]) == 1
    for key in ("chamfer_l1", "held_out_distance", "fscore", "loss"):
        if key in full["summary"]:
            assert rec["summary"][key] == pytest.approx(full["summary"][key], rel=1e-4, abs=1e-7), key
    steps = [json.loads(r)["step"] for r in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert steps == sorted(steps)  # rows logged after the checkpoint were dropped, not duplicated


def test_sigterm_records_interrupted_and_resume_matches_uninterrupted(uninterrupted):
    tmp, full = uninterrupted
    runs = tmp / "runs-term"
    run_dir, rc, err = start_and_kill(fit_args(tmp, runs), runs, signal.SIGTERM)
    assert rc == 130
    rec = record(run_dir)
    assert rec["status"] == "interrupted" and "SIGTERM" in rec["error"]["message"]
    assert "resume=" in err  # the interrupted run says how to continue it
    resume_and_compare(tmp, runs, run_dir, full)


def test_sigkill_leaves_a_stale_running_record_and_resume_matches_uninterrupted(uninterrupted):
    tmp, full = uninterrupted
    runs = tmp / "runs-kill"
    run_dir, rc, _ = start_and_kill(fit_args(tmp, runs), runs, signal.SIGKILL)
    assert rc == -signal.SIGKILL
    assert record(run_dir)["status"] == "running"  # SIGKILL cannot be caught
    time.sleep(1.2)
    index = RunIndex(runs, stale_after_s=1.0)
    index.refresh()
    (rel,) = [r for (r,) in index.catalog.rows("SELECT rel FROM runs")]
    entry = index.entry(rel)
    assert index.status_of(entry) == "interrupted"  # the service shows the dead run as interrupted
    resume_and_compare(tmp, runs, run_dir, full)


@pytest.mark.parametrize("kind", ["json", "checkpoint"])
def test_killed_during_a_write_leaves_a_whole_file(tmp_path, kind):
    """SIGKILL at random moments of a loop of atomic writes: the file is always one whole version."""
    path = tmp_path / ("record.json" if kind == "json" else "checkpoint.pt")
    rng = random.Random(0)
    seen = []
    for _ in range(4):
        proc = subprocess.Popen([sys.executable, "-c", WRITER, kind, str(path)], cwd=REPO, env=ENV,
                                stdout=subprocess.PIPE, text=True)
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(0.3 + rng.random() * 0.7)
        proc.kill()
        proc.wait(30)
        if not path.exists():
            continue  # killed before the first rename: there is no file, not a partial one
        if kind == "json":
            data = json.loads(path.read_text())
            assert data["payload"] == [data["i"]] * 200_000
            seen.append(data["i"])
        else:
            data = torch.load(path, weights_only=False)
            assert bool((data["w"] == float(data["i"])).all())
            seen.append(data["i"])
    assert seen, "no write completed in any attempt"


def cli(*args: str, preexec=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sdfrecon", *args], cwd=REPO, env=ENV, capture_output=True,
                          text=True, timeout=120, preexec_fn=preexec)


def test_a_runs_dir_that_is_not_a_directory_stops_before_anything_runs(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    out = cli("task=render", f"runs_dir={blocker / 'runs'}")
    assert out.returncode == 2
    assert "runs_dir" in out.stderr and "cannot be written" in out.stderr and "nothing was run" in out.stderr


def test_too_little_free_space_stops_before_anything_runs_and_is_recorded(tmp_path):
    out = cli("task=render", f"runs_dir={tmp_path}", "min_free_mb=1e12")
    assert out.returncode == 2 and "MB free" in out.stderr
    (failed,) = list((tmp_path / "failed").iterdir())
    rec = record(failed)
    assert rec["status"] == "failed" and "min_free_mb" in rec["error"]["message"]
    assert not (tmp_path / "render").exists()


def test_a_full_disk_stops_before_anything_runs(tmp_path):
    """A file-size limit (RLIMIT_FSIZE) makes writes past 64 KB fail as on a full disk (Python
    ignores SIGXFSZ, so the write raises): the probe catches it before any work."""
    import resource

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (64 * 1024, 64 * 1024))

    out = cli("task=render", f"runs_dir={tmp_path / 'runs'}", preexec=limit)
    assert out.returncode == 2
    assert "runs_dir" in out.stderr and "File too large" in out.stderr
    assert not (tmp_path / "runs" / "render").exists()
