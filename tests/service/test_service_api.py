"""The JSON API through the ASGI test client: listing, filters, records, metrics, sweeps, compare."""
from __future__ import annotations

from tests.service.svc_helpers import (
    COMPLEX_FAILED,
    CORRUPT,
    NOT_A_RECORD,
    ORPHAN,
    RUNNING,
    STALE,
    SWEEP,
    TORUS,
    WEIRD,
    make_client,
    write_run,
)

N_RUNS = 11  # runs in the shared tree (see svc_helpers.build_tree)


def ids(resp) -> list[str]:
    assert resp.status_code == 200, resp.text
    return [r["id"] for r in resp.json()["items"]]


def test_list_all_runs_including_broken_ones(client):
    r = client.get("/api/runs")
    body = r.json()
    assert r.status_code == 200 and body["total"] == N_RUNS and len(body["items"]) == N_RUNS
    by_id = {i["id"]: i for i in body["items"]}
    for rid in (CORRUPT, ORPHAN, NOT_A_RECORD, WEIRD):
        assert by_id[rid]["status"] == "error" and by_id[rid]["problem"], rid
    assert by_id[STALE]["status"] == "interrupted" and by_id[STALE]["record_status"] == "running"
    assert by_id[RUNNING]["status"] == "running"
    assert by_id[TORUS]["n_meshes"] == 3 and by_id[TORUS]["url"] == f"/runs/{TORUS}"
    # default order: newest first, records without a start time last
    items = body["items"]
    assert items[0]["id"] == RUNNING
    assert {i["id"] for i in items[-4:]} == {CORRUPT, ORPHAN, NOT_A_RECORD, WEIRD}


def test_filters(client):
    assert set(ids(client.get("/api/runs?scene=complex"))) == {COMPLEX_FAILED}
    assert set(ids(client.get("/api/runs?status=failed&status=interrupted"))) == {COMPLEX_FAILED, STALE}
    assert set(ids(client.get("/api/runs?status=error"))) == {CORRUPT, ORPHAN, NOT_A_RECORD, WEIRD}
    sweep_jobs = {f"{SWEEP}--{j}" for j in range(3)}
    assert set(ids(client.get("/api/runs?sweep=eps"))) == sweep_jobs
    assert set(ids(client.get(f"/api/runs?sweep={SWEEP}"))) == sweep_jobs
    assert ids(client.get("/api/runs?param=renderer.eps=1e-5&sweep=eps")) == [f"{SWEEP}--1"]
    # numbers compare numerically, overrides and config values both count
    assert set(ids(client.get("/api/runs?param=renderer.eps=0.00001"))) == {TORUS, f"{SWEEP}--1"}
    assert ids(client.get("/api/runs?param=camera.n_views=4")) == [TORUS]
    assert ids(client.get("/api/runs?param=renderer.eps=1e-5&param=camera.n_views=4")) == [TORUS]
    assert ids(client.get("/api/runs?param=nope=1")) == []
    assert set(ids(client.get("/api/runs?task=render&scene=torus&q=torus--20260101"))) == {TORUS, RUNNING, STALE}
    # a NUL in q (which FTS5 refuses in a phrase) matches no run id rather than failing (schemathesis found it)
    for bad in ("00%00", "a%00", "%00torus"):
        r = client.get(f"/api/runs?q={bad}")
        assert r.status_code == 200 and r.json()["total"] == 0 and ids(r) == []


def test_sort_by_summary_metric_with_missing_last(client):
    asc = ids(client.get("/api/runs?sort=rays_per_second&order=asc"))
    with_metric = [COMPLEX_FAILED, f"{SWEEP}--0", f"{SWEEP}--1", f"{SWEEP}--2", RUNNING, TORUS]
    assert asc[:6] == with_metric
    desc = ids(client.get("/api/runs?sort=rays_per_second"))
    assert desc[:6] == with_metric[::-1] and set(desc[6:]) == set(asc[6:])
    nested = ids(client.get("/api/runs?sort=nested.x"))
    assert nested[0] == TORUS
    assert ids(client.get("/api/runs?sort=id&order=asc")) == sorted(ids(client.get("/api/runs")))


def test_limit_offset_and_total(client):
    full = ids(client.get("/api/runs?sort=id&order=asc"))
    r = client.get("/api/runs?sort=id&order=asc&limit=5&offset=3").json()
    assert r["total"] == N_RUNS and r["limit"] == 5 and r["offset"] == 3
    assert [i["id"] for i in r["items"]] == full[3:8]
    assert client.get("/api/runs?offset=1000").json()["items"] == []


def test_invalid_queries_are_422(client):
    for bad in ("limit=0", "limit=100000", "offset=-1", "status=bogus", "order=up", "param=noequals",
                "param==1"):
        r = client.get(f"/api/runs?{bad}")
        assert r.status_code == 422, bad
        assert "detail" in r.json()


def test_run_record(client):
    r = client.get(f"/api/runs/{TORUS}")
    assert r.status_code == 200
    d = r.json()
    assert d["config"]["renderer"]["eps"] == 1e-5 and "renderer.eps=1e-5" in d["overrides"]
    assert d["summary"]["rays_per_second"] == 1000.0 and d["dir"] == "render/torus/20260101-000000-000001"
    arts = {a["path"]: a for a in d["artifacts"]}
    assert arts["views/rgb_000.png"]["exists"] and arts["views/rgb_000.png"]["media_type"] == "image/png"
    assert arts["views/rgb_000.png"]["url"] == f"/api/runs/{TORUS}/files/views/rgb_000.png"
    assert not arts["missing.png"]["exists"] and not arts["leak.png"]["exists"]
    meshes = {m["name"]: m for m in d["meshes"]}
    assert set(meshes) == {"mesh", "meshes--coarse", "broken"}
    assert meshes["mesh"]["glb_url"] == f"/api/runs/{TORUS}/meshes/mesh.glb"
    assert meshes["meshes--coarse"]["url"] == f"/api/runs/{TORUS}/meshes/meshes--coarse.ply"
    assert d["metric_keys"] == ["loss", "psnr"]
    failed = client.get(f"/api/runs/{COMPLEX_FAILED}").json()
    assert failed["status"] == "failed" and failed["error"]["message"] == "boom"
    weird = client.get(f"/api/runs/{WEIRD}").json()
    assert weird["status"] == "error" and weird["error"]["message"] == "plain string"
    corrupt = client.get(f"/api/runs/{CORRUPT}").json()
    assert corrupt["status"] == "error" and corrupt["config"] == {} and "unreadable" in corrupt["problem"]


def test_unknown_run_is_404(client):
    for path in ("/api/runs/nope", "/api/runs/nope/metrics", "/api/runs/nope/metrics/loss",
                 "/api/runs/nope/files/a.png", "/api/runs/nope/meshes/mesh.glb", "/api/runs/..--..--etc"):
        r = client.get(path)
        assert r.status_code == 404, path
        assert "no run" in r.json()["detail"]


def test_metrics_history_and_downsampling(client):
    h = client.get(f"/api/runs/{TORUS}/metrics").json()
    assert h["total_points"] == 200 and h["returned_points"] == 200 and h["keys"] == ["loss", "psnr"]
    assert h["steps"][:3] == [0, 1, 2] and h["series"]["loss"][100] == 5.0
    d = client.get(f"/api/runs/{TORUS}/metrics?max_points=20&key=psnr").json()
    assert d["returned_points"] == 20 and list(d["series"]) == ["psnr"]
    assert d["steps"][0] == 0 and d["steps"][-1] == 199
    s = client.get(f"/api/runs/{TORUS}/metrics/loss?max_points=10").json()
    assert s["key"] == "loss" and s["total_points"] == 200 and s["returned_points"] == 10
    assert 5.0 in s["values"]  # the spike survives downsampling
    assert client.get(f"/api/runs/{TORUS}/metrics/label").status_code == 404  # not numeric
    assert client.get(f"/api/runs/{TORUS}/metrics/nope").status_code == 404
    assert client.get(f"/api/runs/{TORUS}/metrics?max_points=0").status_code == 422
    empty = client.get(f"/api/runs/{STALE}/metrics").json()
    assert empty["total_points"] == 0 and empty["keys"] == []


def test_sweeps(client):
    lst = client.get("/api/sweeps").json()
    assert lst["total"] == 1
    s = lst["items"][0]
    assert s["id"] == SWEEP and s["name"] == "eps" and s["n_jobs"] == 3 and s["params"] == ["renderer.eps"]
    assert s["statuses"] == {"completed": 3} and s["url"] == f"/sweeps/{SWEEP}"
    d = client.get(f"/api/sweeps/{SWEEP}").json()
    assert [j["params"] for j in d["jobs"]] == [{"renderer.eps": 1e-4}, {"renderer.eps": 1e-5},
                                                {"renderer.eps": 1e-6}]
    assert [j["metrics"]["rays_per_second"] for j in d["jobs"]] == [100.0, 200.0, 300.0]
    assert "hit_rate" in d["metrics"]
    assert client.get("/api/sweeps/nope").status_code == 404


def test_compare(client):
    r = client.get(f"/api/compare?run={SWEEP}--0&run={SWEEP}--2&metric=loss&max_points=3")
    assert r.status_code == 200
    c = r.json()
    assert c["metrics"] == ["loss"] and [x["run_id"] for x in c["runs"]] == [f"{SWEEP}--0", f"{SWEEP}--2"]
    steps = c["runs"][0]["series"]["loss"]["steps"]
    assert len(steps) == 3 and steps[0] == 0 and steps[-1] == 4
    assert c["runs"][1]["final"]["loss"] == 1 / 7
    every = client.get(f"/api/compare?run={TORUS}&run={STALE}").json()
    assert every["metrics"] == ["loss", "psnr"] and every["runs"][1]["series"] == {}
    assert client.get(f"/api/compare?run={TORUS}&run=nope").status_code == 404
    assert client.get("/api/compare").status_code == 422


def test_listing_survives_every_kind_of_breakage(fresh_tree, tmp_path):
    (fresh_tree / "render/torus/half").mkdir(parents=True)
    (fresh_tree / "render/torus/half/.run.json.abc.tmp").write_text('{"status": "runn')
    (fresh_tree / "render/torus/binary").mkdir(parents=True)
    (fresh_tree / "render/torus/binary/run.json").write_bytes(b"\xff\xfe\x00garbage")
    (fresh_tree / "render/torus/nan").mkdir(parents=True)
    (fresh_tree / "render/torus/nan/run.json").write_text(
        '{"task": "render", "status": "completed", "summary": {"x": NaN, "y": Infinity}}')
    write_run(fresh_tree, "render/torus/20990101-000000-000009",
              artifacts=[{"path": "gone.png", "kind": "image"}, {"nope": 1}, "str"])
    with make_client(fresh_tree, tmp_path / "cache") as c:
        r = c.get("/api/runs?limit=1000")
        assert r.status_code == 200
        by_id = {i["id"]: i for i in r.json()["items"]}
        assert by_id["render--torus--half"]["status"] == "error"
        assert by_id["render--torus--binary"]["status"] == "error"
        assert by_id["render--torus--nan"]["summary"] == {"x": None, "y": None}
        for rid in by_id:
            assert c.get(f"/api/runs/{rid}").status_code == 200, rid
            assert c.get(f"/runs/{rid}").status_code == 200, rid
        assert c.get("/api/runs/render--torus--20990101-000000-000009/files/gone.png").status_code == 404


def test_openapi_schema(client):
    s = client.get("/openapi.json").json()
    paths = s["paths"]
    for p in ("/api/runs", "/api/runs/{run_id}", "/api/runs/{run_id}/metrics", "/api/runs/{run_id}/metrics/{key}",
              "/api/runs/{run_id}/files/{path}", "/api/runs/{run_id}/meshes/{name}", "/api/sweeps",
              "/api/sweeps/{sweep_id}", "/api/compare"):
        assert p in paths, p
    schemas = s["components"]["schemas"]
    for name in ("RunList", "RunSummary", "RunDetail", "MetricsHistory", "MetricSeries", "SweepList",
                 "SweepDetail", "Comparison", "ErrorOut"):
        assert name in schemas, name
    assert paths["/api/runs"]["get"]["responses"]["200"]["content"]["application/json"]["schema"] == \
        {"$ref": "#/components/schemas/RunList"}
    assert "image/png" in paths["/api/runs/{run_id}/files/{path}"]["get"]["responses"]["200"]["content"]
    assert not any(p.startswith("/runs") or p == "/" for p in paths)  # pages are not API


def test_sparse_metrics_between_other_rows(fresh_tree, tmp_path):
    rows = []
    for s in range(300):
        rows.append({"step": s, "kind": "train", "loss": 1 / (s + 1)})
        if s % 50 == 0:
            rows.append({"step": s, "kind": "eval", "chamfer": 0.1 / (s + 1), "at": f"step{s}"})
    write_run(fresh_tree, "fit_points/bunny/20990101-000000-000000", task="fit_points", metrics=rows)
    with make_client(fresh_tree, tmp_path / "cache") as c:
        rid = "fit_points--bunny--20990101-000000-000000"
        assert c.get(f"/api/runs/{rid}").json()["metric_keys"] == ["loss", "chamfer"]  # text fields left out
        s = c.get(f"/api/runs/{rid}/metrics/chamfer?max_points=100").json()
        assert s["total_points"] == 6 and s["steps"] == [0, 50, 100, 150, 200, 250]
        assert None not in s["values"]
        loss = c.get(f"/api/runs/{rid}/metrics/loss?max_points=50").json()
        assert loss["total_points"] == 300 and loss["returned_points"] == 50 and None not in loss["values"]


def test_schema_edge_cases_found_by_schemathesis(client):
    """Regressions: an all-whitespace filter key is schema-valid (accepted, matches nothing), and
    a run id longer than the file system's name limit is a plain 404, not a 500."""
    r = client.get("/api/runs", params={"param": "\x0b\x1f=1"})
    assert r.status_code == 200 and r.json()["total"] == 0
    assert client.get("/api/runs/" + "0" * 300 + "\u0130" * 200).status_code == 404
