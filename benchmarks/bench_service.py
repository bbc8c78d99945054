"""Load benchmark of the results service on loopback.

Creates N synthetic run records (default 500) in a temporary directory, starts the service
(``python -m service``) on 127.0.0.1 and a free port, then fires a bounded number of requests
(default 2,000) from C concurrent clients (default 20; threads with keep-alive ``http.client``
connections), endpoint by endpoint. Prints a table (endpoint, requests, errors, req/s, p50, p99 ms)
and the time to list all runs, and writes the figures as JSON.

The scale part (``--scale 1000,10000,100000``) writes that many records copied from real ones
(``benchmarks/templates/``: a fit_images and a render record written by the tasks themselves), 70%
of them jobs of 25-job sweeps, with their own ids, times, statuses, swept overrides, configs and
metrics. For each size it times the service's first build of its index and its first answer
after a restart over the existing index, p50/p95 of list, filter and sort requests and of the
list page, the service's memory, how soon a record written while it runs is listed, and the load
test's errors over that tree.

    python benchmarks/bench_service.py --out benchmarks/results/service.json
    python benchmarks/bench_service.py --scale 1000,10000,100000 --out benchmarks/results/service.json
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

from sdfrecon.records import atomic, runs  # noqa: E402  (torch-free)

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
        atomic.atomic_write_json(d / runs.RECORD_NAME, rec)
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

    def __init__(self, root: Path, cache: Path, refresh_interval: float = 1.0, timeout_s: float = 60,
                 capture: bool = False):
        self.port = _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.started = time.perf_counter()
        self._log = tempfile.TemporaryFile("w+") if capture else None
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "service", "--runs", str(root), "--host", "127.0.0.1",
             "--port", str(self.port), "--cache-dir", str(cache), "--refresh-interval", str(refresh_interval),
             "--log-level", "warning", "--no-access-log"],
            cwd=REPO, stdout=subprocess.DEVNULL, stderr=self._log if capture else subprocess.PIPE)
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=1):
                    break
            except OSError:
                if self.proc.poll() is not None or time.monotonic() > deadline:
                    err = self.proc.stderr.read().decode() if self.proc.stderr else "\n".join(self.log_lines())
                    self.stop()
                    raise RuntimeError(f"the service did not start: {err}") from None
                time.sleep(0.05)

    def log_lines(self) -> list[str]:
        """Return what the server wrote to stderr (with ``capture``)."""
        if self._log is None:
            return []
        self._log.seek(0)
        return self._log.read().splitlines()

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
    idx = RunIndex(root, refresh_interval_s=0, index_path=root.parent / "in-process-index.sqlite")
    idx.refresh()
    build = (time.perf_counter() - t) * 1000
    t = time.perf_counter()
    idx.refresh()
    rescan = (time.perf_counter() - t) * 1000
    t = time.perf_counter()
    idx.refresh_interval_s = 60.0  # time the query alone, not a sync before it
    total, page = q.select_runs(idx, q.RunFilter(), "rays_per_second", True, limit=1000)
    items = [s.model_dump() for s in page]
    query = (time.perf_counter() - t) * 1000
    assert len(items) == min(total, 1000) and total == idx.catalog.count()
    idx.close()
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


# -- the scale part ------------------------------------------------------------------------------------
TEMPLATES = Path(__file__).resolve().parent / "templates"
SWEEP_JOBS = 25
SWEEP_SHARE = 0.7


def _templates() -> dict[str, dict[str, Any]]:
    return {p.name.split(".")[0]: json.loads(p.read_text()) for p in sorted(TEMPLATES.glob("*.run.json"))}


def _perturb(summary: Any, rng: random.Random) -> Any:
    """The summary with every float scaled by a random factor (ints and strings kept)."""
    if isinstance(summary, dict):
        return {k: _perturb(v, rng) for k, v in summary.items()}
    if isinstance(summary, float):
        return summary * rng.uniform(0.5, 1.5)
    return summary


def make_scale_runs(root: Path, n: int, seed: int = 0) -> dict[str, Any]:
    """Write ``n`` records copied from the real templates under ``root`` (see the module
    docstring); return what a probe needs (a run id, a swept value, the tasks)."""
    rng = random.Random(seed)
    tpl = _templates()
    kinds = [("fit_images", "torus", "density.beta", [0.005, 0.01, 0.05, 0.1, 0.5]),
             ("fit_images", "lego", "task.train.steps", [1000, 2000, 4000]),
             ("render", "torus", "renderer.eps", [1e-4, 1e-5, 1e-6]),
             ("render", "complex", "camera.n_views", [8, 16, 36])]
    t0 = datetime(2026, 1, 1, tzinfo=timezone.utc)
    now = datetime.now(timezone.utc)
    n_sweep = int(n * SWEEP_SHARE) // SWEEP_JOBS * SWEEP_JOBS
    metrics_line = "".join(json.dumps({"step": s, "loss": 1 / (s + 1), "psnr": 20 + s * 0.1}) + "\n" for s in range(10))
    for i in range(n):
        if i < n_sweep:
            sweep_no, job = divmod(i, SWEEP_JOBS)
            task, scene, key, values = kinds[sweep_no % len(kinds)]
            name = f"{key.split('.')[-1]}{sweep_no}"
            rel = Path("sweeps") / name / f"2026{sweep_no // 10000:04d}-{sweep_no % 10000:06d}" / str(job)
            value = values[job % len(values)]
            sweep = {"name": name, "dir": str(root / rel.parent), "job": job}
            extra = [f"{key}={value}", f"seed={job // len(values)}", f"sweep_name={name}"]
        else:
            task, scene, key, values = kinds[i % len(kinds)]
            rel = Path(task) / scene / f"2026{i // 1000000:04d}-{i % 1000000:06d}-{i:06d}"
            value, sweep = rng.choice(values), None
            extra = [f"{key}={value}"]
        d = root / rel
        d.mkdir(parents=True, exist_ok=True)
        rec = json.loads(json.dumps(tpl[task]))
        started = t0 + timedelta(seconds=30 * i)
        status = rng.choices(["completed", "failed", "running", "stale"], weights=[85, 8, 2, 5])[0]
        if status == "running":
            started = now - timedelta(seconds=60)
        rec.update(id=runs.run_id_for(d, root), scene=scene, sweep=sweep, host=f"node{i % 8}", pid=i,
                   status="running" if status == "stale" else status,
                   overrides=[f"task={task}", f"scene={scene}", *extra],
                   started_at=started.isoformat(),
                   heartbeat_at=(started + timedelta(seconds=(30 if status == "running" else 600))).isoformat(),
                   ended_at=None if status in ("running", "stale") else (started + timedelta(seconds=600)).isoformat(),
                   wall_time_s=None if status in ("running", "stale") else rng.uniform(60, 900),
                   summary=_perturb(rec["summary"], rng),
                   error={"type": "RuntimeError", "message": "collapsed"} if status == "failed" else None)
        cfg = rec["config"]
        cfg["seed"] = int(extra[1].split("=")[1]) if sweep else 0
        if sweep:
            cfg["sweep_name"] = sweep["name"]  # as Hydra resolves it: every job's config is its own
        node = cfg
        *path, leaf = key.split(".")
        for part in path:
            node = node.setdefault(part, {}) if isinstance(node.get(part, {}), dict) else {}
        node[leaf] = value
        (d / runs.RECORD_NAME).write_text(json.dumps(rec))
        (d / runs.METRICS_NAME).write_text(metrics_line)
    probe = root / "sweeps" if n_sweep else root
    return {"n": n, "swept": kinds[0][2], "value": kinds[0][3][1], "records_bytes": None, "probe": str(probe)}


def _rss_mb(pid: int) -> dict[str, float]:
    out = {}
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith(("VmRSS:", "VmHWM:")):
                out[line.split(":")[0]] = int(line.split()[1]) / 1024
    return {"rss_mb": out.get("VmRSS"), "peak_rss_mb": out.get("VmHWM")}


def _get(url: str, timeout: float = 120) -> tuple[int, bytes]:
    with urllib.request.urlopen(url, timeout=timeout) as r:
        return r.status, r.read()


def _first_answer(srv: "Server", path: str, timeout_s: float = 600) -> float:
    """Seconds from the server process's start to its first 200 answer to ``path``."""
    while True:
        try:
            status, _ = _get(srv.url + path)
            if status == 200:
                return time.perf_counter() - srv.started
        except OSError:
            pass
        if time.perf_counter() - srv.started > timeout_s:
            raise RuntimeError(f"no answer to {path} in {timeout_s} s")
        time.sleep(0.02)


SCALE_REQUESTS = {
    "list": ["/api/runs?limit=50", "/api/runs?limit=50&offset=5000", "/api/runs?limit=50&order=asc"],
    "filter": ["/api/runs?task=render&limit=50", "/api/runs?status=interrupted&limit=50",
               "/api/runs?scene=lego&status=completed&limit=50", "/api/runs?param=density.beta=0.01&limit=50",
               "/api/runs?param=seed=1&limit=50", "/api/runs?sweep=beta0&limit=50", "/api/runs?q=beta1&limit=50"],
    "sort": ["/api/runs?sort=psnr&limit=50", "/api/runs?sort=chamfer_l1_frac&order=asc&limit=50",
             "/api/runs?sort=wall_time_s&limit=50", "/api/runs?sort=status&limit=50",
             "/api/runs?task=fit_images&sort=fscore&limit=50"],
    "page": ["/", "/?sort=psnr", "/?task=render&sort=hit_rate", "/?status=completed&offset=1000"],
    # a summary key that is no task's headline metric: sorted by a scan of the listings (not a target)
    "sort_other": ["/api/runs?sort=mesh_vertices&limit=50"],
}


def _pcts(ms: list[float]) -> dict[str, float]:
    ms = sorted(ms)
    at = lambda p: ms[min(len(ms) - 1, int(round(p / 100 * (len(ms) - 1))))]  # noqa: E731
    return {"n": len(ms), "p50_ms": at(50), "p95_ms": at(95), "max_ms": ms[-1]}


def scale_case(n: int, workdir: Path, repeats: int = 10, refresh_interval: float = 1.0,
               load_requests: int = 1000, seed: int = 0) -> dict[str, Any]:
    """Measure the service over ``n`` records (see the module docstring); return the figures."""
    root = workdir / f"runs-{n}"
    t = time.perf_counter()
    info = make_scale_runs(root, n, seed)
    make_s = time.perf_counter() - t
    out: dict[str, Any] = {"n_runs": n, "make_records_s": make_s}
    index = root / ".sdfrecon-index.sqlite"
    srv = Server(root, workdir / "cache", refresh_interval=refresh_interval, capture=True, timeout_s=600)
    try:
        out["first_build_s"] = _first_answer(srv, "/api/runs?limit=50")
    finally:
        srv.stop()
    out["build_log"] = [ln for ln in srv.log_lines() if "run index" in ln][-3:]
    out["index_mb"] = sum(p.stat().st_size for p in root.glob(".sdfrecon-index.sqlite*")) / 2**20
    srv = Server(root, workdir / "cache", refresh_interval=refresh_interval, capture=True, timeout_s=120)
    try:
        out["restart_first_answer_s"] = _first_answer(srv, "/api/runs?limit=50")
        _get(srv.url + "/")  # warm the templates
        lat: dict[str, list[float]] = {k: [] for k in SCALE_REQUESTS}
        for _ in range(repeats):
            for kind, paths in SCALE_REQUESTS.items():
                for path in paths:
                    t = time.perf_counter()
                    status, body = _get(srv.url + path)
                    lat[kind].append((time.perf_counter() - t) * 1000)
                    if status != 200:
                        raise RuntimeError(f"{path}: HTTP {status}")
        out["latency"] = {k: _pcts(v) for k, v in lat.items()}
        out["latency"]["api"] = _pcts(lat["list"] + lat["filter"] + lat["sort"])
        out["per_request_p50_ms"] = {}  # each request's own median, to see which one is slow
        i = 0
        for kind, paths in SCALE_REQUESTS.items():
            for j, path in enumerate(paths):
                own = [lat[kind][r * len(paths) + j] for r in range(repeats)]
                out["per_request_p50_ms"][path] = statistics.median(own)
        total = json.loads(_get(srv.url + "/api/runs?limit=1")[1])["total"]
        assert total == n, (total, n)
        # a record written while the service runs is listed within the refresh interval
        rel = "fit_images/torus/29990101-000000-000000"
        t = time.perf_counter()
        write_one(root, rel)
        while True:
            body = json.loads(_get(srv.url + "/api/runs?q=29990101-000000-000000")[1])
            if body["total"] == 1:
                break
            if time.perf_counter() - t > 30:
                raise RuntimeError("a new record was not listed within 30 s")
            time.sleep(0.02)
        out["new_record_listed_s"] = time.perf_counter() - t
        out["refresh_interval_s"] = refresh_interval
        # the load test's mix over this tree
        ids = [it["id"] for it in json.loads(_get(srv.url + "/api/runs?limit=1000")[1])["items"]]
        rng = random.Random(seed)
        errors, samples = 0, []
        for name, share in MIX.items():
            paths = [p.replace("views/rgb_000.png", runs.METRICS_NAME) for p in  # the file every run has
                     request_paths(ids, max(1, round(load_requests * share)), name, rng)]
            res = fire(srv.url, paths, 20)
            errors += res["errors"]
            samples += res["error_samples"]
        out["load_errors"] = errors
        out["load_error_samples"] = samples[:5]
        out["load_requests"] = load_requests
        out.update(_rss_mb(srv.proc.pid))
    finally:
        srv.stop()
    shutil.rmtree(root, ignore_errors=True)
    return out


def write_one(root: Path, rel: str) -> None:
    """Write one more record (the fit_images template) at ``rel``, atomically."""
    d = root / rel
    d.mkdir(parents=True)
    rec = _templates()["fit_images"]
    rec.update(id=runs.run_id_for(d, root), status="completed", sweep=None,
               started_at=datetime.now(timezone.utc).isoformat())
    atomic.atomic_write_json(d / runs.RECORD_NAME, rec)


def print_scale(rows: list[dict[str, Any]]) -> None:
    """Print the scale table."""
    print(f"{'runs':>7} {'build s':>8} {'restart s':>9} {'api p50':>8} {'api p95':>8} {'list p95':>8} "
          f"{'filter p95':>10} {'sort p95':>8} {'page p50':>8} {'page p95':>8} {'RSS MB':>7} {'new s':>6} "
          f"{'index MB':>8} {'errors':>6}")
    for r in rows:
        la = r["latency"]
        print(f"{r['n_runs']:>7} {r['first_build_s']:>8.1f} {r['restart_first_answer_s']:>9.2f} "
              f"{la['api']['p50_ms']:>8.1f} {la['api']['p95_ms']:>8.1f} {la['list']['p95_ms']:>8.1f} "
              f"{la['filter']['p95_ms']:>10.1f} {la['sort']['p95_ms']:>8.1f} {la['page']['p50_ms']:>8.1f} "
              f"{la['page']['p95_ms']:>8.1f} {r['peak_rss_mb']:>7.0f} {r['new_record_listed_s']:>6.2f} "
              f"{r['index_mb']:>8.1f} {r['load_errors']:>6}")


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
    p.add_argument("--scale", default=None, metavar="N,N,...",
                   help="also measure the service over this many records each, e.g. 1000,10000,100000")
    p.add_argument("--scale-only", action="store_true", help="only the scale part (keeps the load test's "
                   "rows of an existing --out)")
    p.add_argument("--out", type=Path, default=None, help="write the results as JSON here")
    a = p.parse_args(argv)
    if a.scale_only and a.out and a.out.is_file():
        res = json.loads(a.out.read_text())
    elif a.scale_only:
        res = {"benchmark": "service", "errors": 0}
    else:
        res = run_benchmark(a.runs, a.requests, a.concurrency, a.seed)
        print_table(res)
    if a.scale:
        rows = []
        work = Path(tempfile.mkdtemp(prefix="sdf-bench-scale-"))
        try:
            for n in [int(x) for x in a.scale.split(",")]:
                rows.append(scale_case(n, work, seed=a.seed))
                print_scale(rows[-1:])
        finally:
            shutil.rmtree(work, ignore_errors=True)
        from benchmarks.common import cpu_model
        res["scale"] = {"date": datetime.now(timezone.utc).isoformat(timespec="seconds"), "cpu": cpu_model(),
                        "rows": rows}
        print_scale(rows)
        res["errors"] = res.get("errors", 0) + sum(r["load_errors"] for r in rows)
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(res, indent=2) + "\n")
        print(f"wrote {a.out}")
    return 1 if res["errors"] else 0


if __name__ == "__main__":
    sys.exit(main())
