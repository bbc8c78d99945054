"""Load benchmark of the results service on loopback.

Creates N synthetic run records (default 500) in a temporary directory, starts the service
(``python -m service``) on 127.0.0.1 and a free port, then fires a bounded number of requests
(default 2,000) from C concurrent clients (default 20; threads with keep-alive ``http.client``
connections), endpoint by endpoint. Prints a table (endpoint, requests, errors, req/s, p50, p99 ms)
and the time to list all runs, and writes the figures as JSON.

    python benchmarks/bench_service.py --out benchmarks/results/service.json
"""
from __future__ import annotations

import argparse
import http.client
import json
import os
import platform
import random
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from datetime import datetime, timedelta, timezone
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from sdfrecon import runs  # noqa: E402  (torch-free)

# share of the requests per endpoint (they add up to 1)
MIX = {"list": 0.35, "list-all": 0.05, "run": 0.35, "metrics": 0.125, "file": 0.125}


def _tiny_png() -> bytes:
    import io

    from PIL import Image
    buf = io.BytesIO()
    Image.new("RGB", (32, 32), (217, 119, 58)).save(buf, format="PNG")
    return buf.getvalue()


def make_synthetic_runs(root: Path, n: int = 500, metrics_rows: int = 50, seed: int = 0) -> list[str]:
    """Write ``n`` run records (render tasks and sweeps, all statuses) under ``root``; return their ids."""
    rng = random.Random(seed)
    t0 = datetime(2026, 1, 1, tzinfo=timezone.utc)
    png = _tiny_png()
    ids = []
    for i in range(n):
        scene = rng.choice(["torus", "complex"])
        eps = rng.choice([1e-4, 1e-5, 1e-6])
        if i % 5 == 0:  # every fifth run is a job of one of 20 sweeps
            rel = Path("sweeps") / f"s{i % 20}" / "20260101-000000-000000" / str(i // 20)
            sweep = {"name": f"s{i % 20}", "dir": str(root / rel.parent), "job": i // 20}
        else:
            rel = Path("render") / scene / f"20260101-{i // 10000:02d}{i % 10000:04d}-{i:06d}"
            sweep = None
        d = root / rel
        d.mkdir(parents=True, exist_ok=True)
        started = t0 + timedelta(seconds=37 * i)
        status = rng.choices(["completed", "failed", "running"], weights=[8, 1, 1])[0]
        rec = {
            "schema": runs.SCHEMA_VERSION, "id": runs.run_id_for(d, root), "task": "render",
            "scene": scene, "status": status,
            "overrides": [f"scene={scene}", f"renderer.eps={eps}", "camera.n_views=8"],
            "config": {"task": {"name": "render"}, "scene": {"name": scene, "objects": [{"type": "torus"}] * 4},
                       "renderer": {"eps": eps, "max_iters": 128}, "camera": {"n_views": 8}},
            "sweep": sweep, "git": {"commit": "0" * 40, "dirty": False}, "host": "bench", "pid": i,
            "started_at": started.isoformat(), "heartbeat_at": (started + timedelta(seconds=20)).isoformat(),
            "ended_at": None if status == "running" else (started + timedelta(seconds=20)).isoformat(),
            "wall_time_s": None if status == "running" else 20.0,
            "summary": {"rays_per_second": rng.uniform(1e5, 1e7), "hit_rate": rng.random(),
                        "mean_iterations": rng.uniform(5, 50), "seconds_per_frame": rng.uniform(0.01, 1)},
            "artifacts": [{"path": "views/rgb_000.png", "kind": "image"}], "error": None,
        }
        runs.atomic_write_json(d / runs.RECORD_NAME, rec)
        (d / "views").mkdir(exist_ok=True)
        (d / "views" / "rgb_000.png").write_bytes(png)
        with open(d / runs.METRICS_NAME, "w", encoding="utf-8") as f:
            for s in range(metrics_rows):
                f.write(json.dumps({"step": s, "loss": 1 / (s + 1), "psnr": 20 + s * 0.1}) + "\n")
        ids.append(rec["id"])
    return ids


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """The service in a subprocess on 127.0.0.1."""

    def __init__(self, root: Path, cache: Path, refresh_interval: float = 1.0, timeout_s: float = 60):
        self.port = _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "service", "--runs", str(root), "--host", "127.0.0.1",
             "--port", str(self.port), "--cache-dir", str(cache), "--refresh-interval", str(refresh_interval),
             "--log-level", "warning", "--no-access-log"],
            cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=1):
                    break
            except OSError:
                if self.proc.poll() is not None or time.monotonic() > deadline:
                    err = self.proc.stderr.read().decode() if self.proc.stderr else ""
                    self.stop()
                    raise RuntimeError(f"the service did not start: {err}") from None
                time.sleep(0.05)

    def stop(self) -> None:
        """Stop the server process."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)


def request_paths(ids: list[str], n: int, endpoint: str, rng: random.Random) -> list[str]:
    """Return ``n`` request paths for ``endpoint`` (varied filters, sorts and runs)."""
    out = []
    for _ in range(n):
        rid = rng.choice(ids)
        if endpoint == "list":
            out.append(rng.choice([
                "/api/runs?limit=50",
                f"/api/runs?limit=50&offset={rng.randrange(0, 400)}",
                "/api/runs?scene=torus&sort=rays_per_second&limit=50",
                "/api/runs?status=completed&sort=hit_rate&order=asc&limit=50",
                "/api/runs?param=renderer.eps=1e-5&limit=50",
            ]))
        elif endpoint == "list-all":
            out.append("/api/runs?limit=1000")
        elif endpoint == "run":
            out.append(f"/api/runs/{rid}")
        elif endpoint == "metrics":
            out.append(f"/api/runs/{rid}/metrics?max_points=20")
        elif endpoint == "file":
            out.append(f"/api/runs/{rid}/files/views/rgb_000.png")
        else:
            raise ValueError(endpoint)
    return out


def fire(url: str, paths: list[str], concurrency: int, timeout_s: float = 30.0) -> dict[str, Any]:
    """Send ``paths`` from ``concurrency`` threads (one keep-alive connection each); return stats."""
    host, port = url.removeprefix("http://").split(":")
    lock = threading.Lock()
    queue = list(reversed(paths))
    latencies: list[float] = []
    errors: list[str] = []

    def worker() -> None:
        conn = http.client.HTTPConnection(host, int(port), timeout=timeout_s)
        while True:
            with lock:
                if not queue:
                    break
                path = queue.pop()
            t = time.perf_counter()
            try:
                conn.request("GET", path)
                resp = conn.getresponse()
                resp.read()
                ok = resp.status == 200
                if not ok:
                    with lock:
                        errors.append(f"{resp.status} {path}")
            except (OSError, http.client.HTTPException) as e:
                with lock:
                    errors.append(f"{type(e).__name__} {path}")
                conn.close()
                conn = http.client.HTTPConnection(host, int(port), timeout=timeout_s)
                continue
            dt = time.perf_counter() - t
            with lock:
                latencies.append(dt)
        conn.close()

    threads = [threading.Thread(target=worker, daemon=True) for _ in range(concurrency)]
    t0 = time.perf_counter()
    for th in threads:
        th.start()
    for th in threads:
        th.join(timeout_s * len(paths))
    wall = time.perf_counter() - t0
    lat_ms = sorted(x * 1000 for x in latencies)

    def pct(p: float) -> float | None:
        if not lat_ms:
            return None
        return lat_ms[min(len(lat_ms) - 1, int(round(p / 100 * (len(lat_ms) - 1))))]

    return {"requests": len(paths), "errors": len(errors), "error_samples": errors[:5],
            "wall_s": wall, "req_per_s": len(paths) / wall if wall > 0 else None,
            "p50_ms": pct(50), "p99_ms": pct(99), "mean_ms": statistics.fmean(lat_ms) if lat_ms else None}


def time_list_all(url: str, repeats: int = 5) -> dict[str, float]:
    """Return the latency of listing every run: the first request (cold index) and the median after."""
    times = []
    for _ in range(repeats + 1):
        t = time.perf_counter()
        with urllib.request.urlopen(url + "/api/runs?limit=1000", timeout=60) as r:
            body = json.load(r)
        times.append((time.perf_counter() - t) * 1000)
    return {"cold_ms": times[0], "warm_median_ms": statistics.median(times[1:]), "total": body["total"]}


def in_process_timings(root: Path) -> dict[str, float]:
    """Return milliseconds to build the index of ``root`` from scratch, rescan it, and list it."""
    from service import queries as q
    from service.index import RunIndex

    t = time.perf_counter()
    idx = RunIndex(root, refresh_interval_s=0)
    snap = idx.refresh()
    build = (time.perf_counter() - t) * 1000
    t = time.perf_counter()
    idx.refresh()
    rescan = (time.perf_counter() - t) * 1000
    t = time.perf_counter()
    pairs = q.select_runs(idx, q.RunFilter(), "rays_per_second", True)
    items = [q.run_summary(e, s).model_dump() for e, s in pairs]
    query = (time.perf_counter() - t) * 1000
    assert len(items) == len(snap.entries)
    return {"index_build_ms": build, "rescan_unchanged_ms": rescan, "filter_sort_serialise_ms": query}


def run_benchmark(n_runs: int = 500, n_requests: int = 2000, concurrency: int = 20, seed: int = 0,
                  workdir: Path | None = None) -> dict[str, Any]:
    """Run the whole benchmark and return its results (see the module docstring)."""
    tmp = Path(workdir) if workdir else Path(tempfile.mkdtemp(prefix="sdf-bench-service-"))
    root = tmp / "runs"
    try:
        t = time.perf_counter()
        ids = make_synthetic_runs(root, n_runs, seed=seed)
        make_s = time.perf_counter() - t
        srv = Server(root, tmp / "cache")
        try:
            list_all = time_list_all(srv.url)
            rng = random.Random(seed)
            endpoints = {}
            for name, share in MIX.items():
                paths = request_paths(ids, max(1, round(n_requests * share)), name, rng)
                fire(srv.url, paths[: min(20, len(paths))], concurrency)  # warm-up, not counted
                endpoints[name] = fire(srv.url, paths, concurrency)
        finally:
            srv.stop()
        in_proc = in_process_timings(root)
    finally:
        if workdir is None:
            shutil.rmtree(tmp, ignore_errors=True)
    total_req = sum(e["requests"] for e in endpoints.values())
    total_wall = sum(e["wall_s"] for e in endpoints.values())
    return {
        "benchmark": "service", "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()},
        "n_runs": n_runs, "concurrency": concurrency, "requests": total_req,
        "errors": sum(e["errors"] for e in endpoints.values()),
        "overall_req_per_s": total_req / total_wall if total_wall else None,
        "make_records_s": make_s, "list_all": list_all, "in_process": in_proc, "endpoints": endpoints,
    }


def print_table(res: dict[str, Any]) -> None:
    """Print the per-endpoint table and the listing times."""
    print(f"results service, {res['n_runs']} runs, {res['requests']} requests, "
          f"{res['concurrency']} concurrent clients, {res['machine']['cpus']} CPUs")
    print(f"{'endpoint':<10} {'requests':>8} {'errors':>6} {'req/s':>8} {'p50 ms':>8} {'p99 ms':>8}")
    for name, e in res["endpoints"].items():
        print(f"{name:<10} {e['requests']:>8} {e['errors']:>6} {e['req_per_s']:>8.0f} "
              f"{e['p50_ms']:>8.1f} {e['p99_ms']:>8.1f}")
    print(f"{'all':<10} {res['requests']:>8} {res['errors']:>6} {res['overall_req_per_s']:>8.0f}")
    la, ip = res["list_all"], res["in_process"]
    print(f"list all {la['total']} runs over HTTP: first (cold index) {la['cold_ms']:.0f} ms, "
          f"then {la['warm_median_ms']:.1f} ms (median)")
    print(f"in process: build index {ip['index_build_ms']:.0f} ms, rescan unchanged "
          f"{ip['rescan_unchanged_ms']:.1f} ms, filter+sort+serialise all {ip['filter_sort_serialise_ms']:.1f} ms")


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark from the command line; return the exit status (1 if any request failed)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=500, help="synthetic run records (default 500)")
    p.add_argument("--requests", type=int, default=2000, help="requests in all (default 2000)")
    p.add_argument("--concurrency", type=int, default=20, help="concurrent clients (default 20)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None, help="write the results as JSON here")
    a = p.parse_args(argv)
    res = run_benchmark(a.runs, a.requests, a.concurrency, a.seed)
    print_table(res)
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(res, indent=2) + "\n")
        print(f"wrote {a.out}")
    return 1 if res["errors"] else 0


if __name__ == "__main__":
    sys.exit(main())
