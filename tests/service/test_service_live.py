"""Against a live server on 127.0.0.1: raw traversal attempts, live updates, a small load test."""
from __future__ import annotations

import http.client
import importlib.util
import json
import socket

import pytest

from sdfrecon.records import runs, scan
from tests.service.svc_helpers import REPO, SECRET, TORUS, LiveServer, write_run

FILES = f"/api/runs/{TORUS}/files"

TRAVERSALS = [
    f"{FILES}/..%2f..%2f..%2f..%2f..%2fetc%2fpasswd",
    f"{FILES}/..%2F..%2F..%2F..%2Fetc%2Fpasswd",
    f"{FILES}/%2e%2e/%2e%2e/%2e%2e/%2e%2e/etc/passwd",
    f"{FILES}/%2e%2e%2f%2e%2e%2f%2e%2e%2fescape%2fsecret.png",
    f"{FILES}/../../../../../../etc/passwd",
    f"{FILES}/views/../../20260101-000000-000002/run.json",
    f"{FILES}/%2fetc%2fpasswd",
    f"{FILES}//etc/passwd",
    f"{FILES}/%252e%252e%252f%252e%252e%252fetc%252fpasswd",
    f"{FILES}/..%5c..%5c..%5cetc%5cpasswd",
    f"{FILES}/leak.png",
    f"{FILES}/escape/secret.png",
    f"{FILES}/escape/secret.txt",
    f"{FILES}/escape%2fsecret.png",
    f"{FILES}/notes.py",
    f"{FILES}/.hidden.png",
    f"{FILES}/views%00.png",
    f"/api/runs/{TORUS}/meshes/..%2f..%2f..%2fetc%2fpasswd",
    f"/api/runs/{TORUS}/meshes/%2e%2e%2fmesh.glb",
    "/api/runs/..%2f..%2f..%2f..%2fetc/files/passwd",
    "/api/runs/%2e%2e--%2e%2e--%2e%2e/files/etc/passwd",
    "/static/..%2f..%2f..%2fservice%2fapp.py",
    "/static/%2e%2e/%2e%2e/service/app.py",
    "/static/../../service/app.py",
    "/vendor/three/build/..%2f..%2f..%2f..%2fpackage.json",
    "/vendor/swagger-ui/%2e%2e/%2e%2e/%2e%2e/service/app.py",
]


def raw_get(server: LiveServer, path: str, headers: dict[str, str] | None = None) -> tuple[int, bytes]:
    """Send GET with ``path`` byte for byte (no client-side normalisation); return status and body."""
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=10)
    try:
        conn.putrequest("GET", path, skip_accept_encoding=True)
        for k, v in (headers or {}).items():
            conn.putheader(k, v)
        conn.endheaders()
        resp = conn.getresponse()
        return resp.status, resp.read()
    finally:
        conn.close()


def raw_socket_get(server: LiveServer, path: str) -> bytes:
    """Send a hand-written HTTP/1.1 request over a socket; return the whole raw response."""
    with socket.create_connection(("127.0.0.1", server.port), timeout=10) as s:
        s.sendall(f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n".encode())
        chunks = []
        while True:
            b = s.recv(65536)
            if not b:
                break
            chunks.append(b)
    return b"".join(chunks)


def test_legitimate_files_are_served(live_server):
    status, body = raw_get(live_server, f"{FILES}/views/rgb_000.png")
    assert status == 200 and body.startswith(b"\x89PNG")


@pytest.mark.parametrize("path", TRAVERSALS)
def test_traversal_and_disallowed_files_are_404(live_server, path):
    status, body = raw_get(live_server, path)
    assert status == 404, (path, status, body[:200])
    assert SECRET not in body and b"root:" not in body and b"create_app" not in body


def test_traversal_over_a_raw_socket(live_server):
    for path in (f"{FILES}/..%2f..%2f..%2f..%2fetc%2fpasswd", f"{FILES}/%2e%2e/%2e%2e/escape/secret.txt",
                 f"{FILES}/../../../escape/secret.txt"):
        raw = raw_socket_get(live_server, path)
        assert raw.startswith(b"HTTP/1.1 404"), raw[:100]
        assert SECRET not in raw


def test_absolute_form_request_target(live_server):
    raw = raw_socket_get(live_server, f"http://127.0.0.1:{live_server.port}{FILES}/..%2f..%2fescape%2fsecret.txt")
    assert SECRET not in raw and not raw.startswith(b"HTTP/1.1 200")


def test_new_runs_appear_without_restart(tmp_path, sphere_ply):
    root = tmp_path / "runs"
    root.mkdir()
    srv = LiveServer(root, tmp_path / "cache")
    try:
        status, body = raw_get(srv, "/api/runs")
        assert status == 200 and json.loads(body)["total"] == 0
        write_run(root, "render/torus/20990101-000000-000000", summary={"hit_rate": 0.3})
        status, body = raw_get(srv, "/api/runs")
        assert json.loads(body)["total"] == 1
        status, body = raw_get(srv, "/api/runs/render--torus--20990101-000000-000000")
        assert status == 200 and json.loads(body)["summary"] == {"hit_rate": 0.3}
        status, _ = raw_get(srv, "/runs/render--torus--20990101-000000-000000")
        assert status == 200
    finally:
        srv.stop()


def test_cli_refuses_a_missing_runs_dir(tmp_path):
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-m", "service", "--runs", str(tmp_path / "nope")], cwd=REPO,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "not a directory" in r.stderr


def load_bench():
    spec = importlib.util.spec_from_file_location("bench_service", REPO / "benchmarks" / "bench_service.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_small_load_test_has_no_errors(tmp_path):
    bench = load_bench()
    res = bench.run_benchmark(n_runs=60, n_requests=200, concurrency=10, workdir=tmp_path)
    assert res["requests"] == 200
    assert res["errors"] == 0, {k: v["error_samples"] for k, v in res["endpoints"].items()}
    assert res["list_all"]["total"] == 60
    for e in res["endpoints"].values():
        assert e["p50_ms"] is not None and e["p99_ms"] >= e["p50_ms"]  # figures exist (no timing limits)


def test_cli_binds_to_loopback_by_default():
    from service.__main__ import is_loopback, parse_args
    a = parse_args([])
    assert a.host == "127.0.0.1" and a.port == 8000 and str(a.runs) == "runs" and a.stale_after == 600
    a = parse_args(["--runs", "x", "--host", "0.0.0.0", "--port", "9", "--stale-after", "5"])
    assert (str(a.runs), a.host, a.port, a.stale_after) == ("x", "0.0.0.0", 9, 5.0)
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("example.org")


def test_scale_part_measures_what_the_issue_asks(tmp_path):
    bench = load_bench()
    r = bench.scale_case(120, tmp_path, repeats=1, load_requests=60)
    assert r["n_runs"] == 120 and r["load_errors"] == 0  # every listed run was served
    assert r["first_build_s"] > 0 and r["restart_first_answer_s"] > 0 and r["index_mb"] > 0
    assert r["new_record_listed_s"] < 30 and r["refresh_interval_s"] == 1.0
    assert all(r["latency"][k]["n"] > 0 for k in ("list", "filter", "sort", "page", "api"))
    assert set(r["per_request_p50_ms"]) == {p for ps in bench.SCALE_REQUESTS.values() for p in ps}
    assert r["peak_rss_mb"] >= r["rss_mb"] > 0
    assert any("120 runs indexed" in line for line in r["build_log"])  # the first build says so


def test_scale_records_are_the_templates_shape(tmp_path):
    bench = load_bench()
    bench.make_scale_runs(tmp_path / "runs", 60)
    dirs = list(scan.scan_run_dirs(tmp_path / "runs"))
    assert len(dirs) == 60 and sum("sweeps" in d.parts for d in dirs) == 25  # 70%, in whole sweeps of 25
    tpl = bench._templates()
    for d in dirs:
        rec = runs.read_record(d)
        assert set(rec["summary"]) == set(tpl[rec["task"]]["summary"])
        assert rec["id"] == runs.run_id_for(d, tmp_path / "runs")
