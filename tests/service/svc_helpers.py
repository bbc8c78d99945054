"""Helpers of the results-service tests: synthetic run records and trees, a live server."""
from __future__ import annotations

import io
import json
import os
import socket
import subprocess
import sys
import time
import urllib.request
from datetime import datetime, timedelta, timezone
from pathlib import Path
from typing import Any

from sdfrecon.records import atomic, runs

REPO = Path(__file__).resolve().parents[2]
SECRET = b"TOP-SECRET-OUTSIDE-THE-RUNS-DIR"


def iso(dt: datetime) -> str:
    """Return ``dt`` as the records' ISO-8601 string."""
    return dt.isoformat(timespec="microseconds")


NOW = datetime.now(timezone.utc)


def write_run(root: Path, rel: str, *, task: str = "render", scene: str | None = "torus",
              status: str = "completed", summary: dict[str, Any] | None = None,
              overrides: list[str] | None = None, config: dict[str, Any] | None = None,
              sweep: dict[str, Any] | None = None, artifacts: list[dict[str, Any]] | None = None,
              metrics: list[dict[str, Any]] | None = None, started: datetime | None = None,
              heartbeat: datetime | None = None, error: dict[str, Any] | None = None) -> Path:
    """Write a run record (the same fields as :meth:`RunRecord.create`) and its metrics; return its dir."""
    d = root / rel
    d.mkdir(parents=True, exist_ok=True)
    started = started or NOW - timedelta(minutes=5)
    rec = {
        "schema": runs.SCHEMA_VERSION, "id": runs.run_id_for(d, root), "task": task, "scene": scene,
        "status": status, "overrides": overrides or [f"task={task}", f"scene={scene}"],
        "config": config or {"task": {"name": task}, "scene": {"name": scene}, "seed": 0},
        "sweep": sweep, "git": {"commit": "abc123", "dirty": False}, "host": "test", "pid": 1,
        "started_at": iso(started), "heartbeat_at": iso(heartbeat or started + timedelta(seconds=30)),
        "ended_at": None if status == "running" else iso(started + timedelta(seconds=30)),
        "wall_time_s": None if status == "running" else 30.0, "summary": summary or {},
        "artifacts": artifacts or [], "error": error,
    }
    atomic.atomic_write_json(d / runs.RECORD_NAME, rec)
    if metrics:
        with open(d / runs.METRICS_NAME, "w", encoding="utf-8") as f:
            for row in metrics:
                f.write(json.dumps(row) + "\n")
    return d


def png_bytes(color: tuple[int, int, int] = (200, 100, 50), size: int = 16) -> bytes:
    """Return a small PNG."""
    from PIL import Image
    buf = io.BytesIO()
    Image.new("RGB", (size, size), color).save(buf, format="PNG")
    return buf.getvalue()


def gif_bytes() -> bytes:
    """Return a two-frame GIF."""
    from PIL import Image
    frames = [Image.new("RGB", (16, 16), c) for c in ((255, 0, 0), (0, 0, 255))]
    buf = io.BytesIO()
    frames[0].save(buf, format="GIF", save_all=True, append_images=frames[1:], duration=100, loop=0)
    return buf.getvalue()


TORUS = "render--torus--20260101-000000-000001"
COMPLEX_FAILED = "render--complex--20260101-000000-000002"
RUNNING = "render--torus--20260101-000000-000003"
STALE = "render--torus--20260101-000000-000004"
CORRUPT = "render--torus--corrupt"
ORPHAN = "render--torus--orphan"
NOT_A_RECORD = "render--torus--not-a-record"
WEIRD = "render--torus--weird"
SWEEP = "sweeps--eps--20260102-000000-000000"


def build_tree(root: Path, sphere: Path, outside: Path) -> Path:
    """Populate ``root`` with every kind of run the service must cope with; return ``root``."""
    t0 = NOW - timedelta(hours=2)
    metrics = [{"step": i, "time": iso(t0), "loss": 1.0 / (i + 1), "psnr": 10 + i * 0.5,
                "label": "text"} for i in range(200)]
    metrics[100]["loss"] = 5.0  # a spike that downsampling must keep
    d = write_run(root, "render/torus/20260101-000000-000001", started=t0,
                  summary={"rays_per_second": 1000.0, "hit_rate": 0.5, "nested": {"x": 1}},
                  overrides=["task=render", "scene=torus", "renderer.eps=1e-5"],
                  config={"task": {"name": "render"}, "scene": {"name": "torus"},
                          "renderer": {"eps": 1e-5, "max_iters": 128}, "camera": {"n_views": 4}},
                  metrics=metrics,
                  artifacts=[{"path": "views/rgb_000.png", "kind": "image"},
                             {"path": "turntable.gif", "kind": "gif"},
                             {"path": "mesh.ply", "kind": "mesh"},
                             {"path": "meshes/coarse.ply", "kind": "mesh"},
                             {"path": "missing.png", "kind": "image"},
                             {"path": "broken.ply", "kind": "mesh"},
                             {"path": "leak.png", "kind": "image"}])
    (d / "views").mkdir()
    (d / "views" / "rgb_000.png").write_bytes(png_bytes())
    (d / "turntable.gif").write_bytes(gif_bytes())
    (d / "mesh.ply").write_bytes(sphere.read_bytes())
    (d / "meshes").mkdir()
    (d / "meshes" / "coarse.ply").write_bytes(sphere.read_bytes())
    (d / "broken.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 3\nend_header\n1 2\n")
    (d / "notes.py").write_text("print('not served')\n")
    (d / ".hidden.png").write_bytes(png_bytes())
    (d / "leak.png").symlink_to(outside / "secret.png")
    (d / "escape").symlink_to(outside, target_is_directory=True)

    write_run(root, "render/complex/20260101-000000-000002", scene="complex", status="failed",
              started=t0 + timedelta(minutes=1), summary={"rays_per_second": 10.0},
              error={"type": "RuntimeError", "message": "boom", "traceback": "Traceback ...\nRuntimeError: boom"})
    write_run(root, "render/torus/20260101-000000-000003", status="running",
              started=NOW - timedelta(seconds=20), heartbeat=NOW - timedelta(seconds=5),
              summary={"rays_per_second": 500.0}, metrics=[{"step": 0, "loss": 1.0}])
    write_run(root, "render/torus/20260101-000000-000004", status="running",
              started=NOW - timedelta(hours=3), heartbeat=NOW - timedelta(hours=2))
    for job, eps in enumerate(["0.0001", "1e-05", "1e-06"]):
        write_run(root, f"sweeps/eps/20260102-000000-000000/{job}", started=t0 + timedelta(minutes=10 + job),
                  overrides=["scene=torus", f"renderer.eps={eps}", "camera.n_views=2", "sweep_name=eps"],
                  config={"task": {"name": "render"}, "scene": {"name": "torus"},
                          "renderer": {"eps": float(eps)}, "sweep_name": "eps"},
                  sweep={"name": "eps", "dir": "/elsewhere/sweeps/eps/20260102-000000-000000", "job": job},
                  summary={"rays_per_second": 100.0 * (job + 1), "hit_rate": 0.25},
                  metrics=[{"step": s, "loss": 1.0 / (s + 1 + job)} for s in range(5)])
    c = root / "render/torus/corrupt"
    c.mkdir(parents=True)
    (c / runs.RECORD_NAME).write_text('{"status": "comp')
    o = root / "render/torus/orphan"
    o.mkdir(parents=True)
    (o / runs.METRICS_NAME).write_text('{"step": 0, "loss": 1}\n')
    n = root / "render/torus/not-a-record"
    n.mkdir(parents=True)
    (n / runs.RECORD_NAME).write_text("[1, 2, 3]")
    w = root / "render/torus/weird"
    w.mkdir(parents=True)
    (w / runs.RECORD_NAME).write_text(json.dumps({
        "task": "render", "status": "bogus", "summary": "not a dict", "artifacts": 5,
        "overrides": None, "config": [1], "started_at": 12, "sweep": "x", "wall_time_s": "slow",
        "error": "plain string", "pid": True}))
    return root


def make_client(root: Path, cache: Path, **settings: Any):
    """Return a TestClient of the app over ``root`` (rescanning on every request)."""
    from fastapi.testclient import TestClient

    from service.app import create_app
    from service.deps import Settings
    settings.setdefault("refresh_interval_s", 0.0)
    return TestClient(create_app(Settings(runs_dir=root, cache_dir=cache, **settings)))


def free_port() -> int:
    """Return a TCP port that is free on 127.0.0.1 now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LiveServer:
    """``python -m service`` in a subprocess on 127.0.0.1 and a free port."""

    def __init__(self, root: Path, cache: Path, *extra: str):
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.log = open(cache.parent / f"server-{self.port}.log", "w+")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "service", "--runs", str(root), "--host", "127.0.0.1",
             "--port", str(self.port), "--cache-dir", str(cache), "--refresh-interval", "0",
             "--log-level", "warning", "--no-access-log", *extra],
            cwd=REPO, env=env, stdout=self.log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 30
        while True:
            try:
                with urllib.request.urlopen(self.url + "/api/health", timeout=2) as r:
                    if r.status == 200:
                        break
            except OSError:
                pass
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.stop()
                self.log.seek(0)
                raise RuntimeError(f"the service did not start:\n{self.log.read()}")
            time.sleep(0.1)

    def stop(self) -> None:
        """Stop the server."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)
        self.log.close()
