"""The run index: discovery, broken records, stat-based invalidation, staleness, helpers."""
from __future__ import annotations

import subprocess
import sys

import pytest

from sdfrecon.records import atomic, runs, scan
from service import queries as q
from service.index import RunIndex, lttb_indices, parse_overrides, parse_scalar, uniform_indices, values_equal
from tests.service.svc_helpers import (
    CORRUPT,
    NOT_A_RECORD,
    ORPHAN,
    REPO,
    RUNNING,
    STALE,
    SWEEP,
    TORUS,
    WEIRD,
    write_run,
)


def test_scan_finds_records_and_run_dirs_without_one(runs_tree):
    found = {runs.run_id_for(d, runs_tree) for d in scan.scan_run_dirs(runs_tree)}
    assert {TORUS, RUNNING, STALE, CORRUPT, ORPHAN, NOT_A_RECORD, WEIRD} <= found
    assert {f"{SWEEP}--{j}" for j in range(3)} <= found
    # not the symlinked directory inside a run, nor folders inside a run (views/, meshes/)
    assert not any("escape" in i or i.endswith("--views") or i.endswith("--meshes") for i in found)
    assert sorted(scan.scan_run_dirs(runs_tree)) == list(scan.scan_run_dirs(runs_tree))


def test_scan_of_a_missing_root_is_empty(tmp_path):
    assert list(scan.scan_run_dirs(tmp_path / "nope")) == []


def test_broken_records_are_listed_with_an_error_status(runs_tree):
    idx = RunIndex(runs_tree, refresh_interval_s=0)
    by_id = {rid: idx.get(rid) for rid in (CORRUPT, ORPHAN, NOT_A_RECORD, WEIRD)}
    for rid, e in by_id.items():
        assert e.status == "error" and e.problem, rid
    assert "unreadable" in by_id[CORRUPT].problem
    assert "missing" in by_id[ORPHAN].problem
    assert "not a run record" in by_id[NOT_A_RECORD].problem
    assert "unknown status" in by_id[WEIRD].problem
    weird = by_id[WEIRD]  # wrong types everywhere are normalised, not raised
    assert weird.summary == {} and weird.artifacts == () and weird.config == {}
    assert weird.started_at == "12" and weird.started_ts is None and weird.wall_time_s is None
    total, listed = q.select_runs(idx, q.RunFilter(statuses=("error",)), "id", False, 100, 0)
    assert {s.id for s in listed} == {CORRUPT, ORPHAN, NOT_A_RECORD, WEIRD} and total == 4


def test_stale_running_run_is_interrupted(runs_tree):
    idx = RunIndex(runs_tree, refresh_interval_s=0, stale_after_s=600)
    assert idx.status_of(idx.get(RUNNING)) == "running"
    assert idx.status_of(idx.get(STALE)) == "interrupted"
    _, listed = q.select_runs(idx, q.RunFilter(statuses=("interrupted",)))
    assert [s.id for s in listed] == [STALE]  # the same rule in SQL
    strict = RunIndex(runs_tree, refresh_interval_s=0, stale_after_s=1)
    assert strict.status_of(strict.get(RUNNING)) == "interrupted"
    _, listed = q.select_runs(strict, q.RunFilter(statuses=("interrupted",)), "id", False)
    assert [s.id for s in listed] == [RUNNING, STALE]


def test_unchanged_records_are_not_read_again(fresh_tree):
    idx = RunIndex(fresh_tree, refresh_interval_s=0)
    idx.refresh()
    n, reads = idx.catalog.count(), idx.reads
    assert reads == n  # the first build read every record once
    idx.refresh()
    idx.refresh()
    assert idx.scans == 3
    # only the record-less directory (no run.json to stat: the orphan) is read again
    assert idx.reads - reads == 2 * 1
    assert idx.count() == n


def test_new_and_changed_runs_show_up_without_restart(fresh_tree):
    idx = RunIndex(fresh_tree, refresh_interval_s=0)
    before = idx.count()
    rid = "render--torus--20990101-000000-000000"
    write_run(fresh_tree, "render/torus/20990101-000000-000000", summary={"hit_rate": 0.1})
    assert idx.count() == before + 1
    assert idx.get(rid).summary == {"hit_rate": 0.1}
    # an atomic rewrite of a record is picked up, by the list as well as by the run's own lookup
    d = fresh_tree / "render/torus/20990101-000000-000000"
    rec = runs.read_record(d)
    rec["status"], rec["summary"] = "failed", {"hit_rate": 0.2}
    atomic.atomic_write_json(d / runs.RECORD_NAME, rec)
    _, listed = q.select_runs(idx, q.RunFilter(q=rid))
    assert [(s.status, s.summary) for s in listed] == [("failed", {"hit_rate": 0.2})]
    e = idx.get(rid)
    assert e.status == "failed" and e.summary == {"hit_rate": 0.2}
    # a record corrupted in place, then deleted run directory
    (d / runs.RECORD_NAME).write_text("{")
    assert idx.get(rid).status == "error"
    import shutil
    shutil.rmtree(d)
    assert idx.get(rid) is None
    assert idx.count() == before


def test_refresh_interval_throttles_scans_but_get_finds_new_runs(fresh_tree):
    idx = RunIndex(fresh_tree, refresh_interval_s=60)
    try:
        n = idx.count()  # starts the background sync and waits for the first build
        scans = idx.scans
        for _ in range(5):
            assert idx.count() == n
        assert idx.scans == scans == 1  # no request syncs: the thread does, once a minute
        write_run(fresh_tree, "render/torus/20990101-000000-000001")
        assert idx.get("render--torus--20990101-000000-000001") is not None  # found on disk, indexed
        assert idx.catalog.count() == n + 1
        # a run's own lookup revalidates its record even inside the interval
        d = fresh_tree / "render/torus/20990101-000000-000001"
        rec = runs.read_record(d)
        rec["status"] = "failed"
        atomic.atomic_write_json(d / runs.RECORD_NAME, rec)
        assert idx.get("render--torus--20990101-000000-000001").status == "failed"
        _, listed = q.select_runs(idx, q.RunFilter(q="20990101-000000-000001"))
        assert [s.status for s in listed] == ["failed"]  # and the index learnt it from that lookup
    finally:
        idx.close()


def test_record_id_alias(fresh_tree):
    idx = RunIndex(fresh_tree, refresh_interval_s=0)
    d = write_run(fresh_tree, "render/torus/copied")
    rec = runs.read_record(d)
    rec["id"] = "original-id-from-elsewhere"
    atomic.atomic_write_json(d / runs.RECORD_NAME, rec)
    assert idx.get("original-id-from-elsewhere").id == "render--torus--copied"


def test_metrics_are_cached_until_the_file_changes(fresh_tree):
    idx = RunIndex(fresh_tree, refresh_interval_s=0)
    e = idx.get(TORUS)
    rows = idx.metrics(e)
    assert len(rows) == 200 and idx.metrics(e) is rows
    with open(e.dir / runs.METRICS_NAME, "a") as f:
        f.write('{"step": 200, "loss": 0.001}\n{"step": 201, "lo')  # a torn last line is skipped
    rows2 = idx.metrics(e)
    assert len(rows2) == 201 and rows2[-1]["loss"] == 0.001


def test_sweep_grouping_and_varying_params(runs_tree):
    idx = RunIndex(runs_tree, refresh_interval_s=0)
    jobs = q.sweep_entries(idx, SWEEP)
    assert len(jobs) == 3 and {e.sweep_name for e in jobs} == {"eps"}
    assert q.varying_params(jobs) == ["renderer.eps"]
    (listed,) = [s for s in q.list_sweeps(idx).items if s.id == SWEEP]
    assert listed.params == ["renderer.eps"] and listed.n_jobs == 3 and listed.statuses == {"completed": 3}
    d = q.sweep_detail(idx, SWEEP)
    assert [j.job for j in d.jobs] == [0, 1, 2]
    assert [j.params for j in d.jobs] == [{"renderer.eps": 1e-4}, {"renderer.eps": 1e-5}, {"renderer.eps": 1e-6}]
    assert d.metrics[0] == "rays_per_second"  # metrics that vary come first
    assert d.jobs[2].metrics["loss"] == pytest.approx(1 / 7)  # last logged value when not in summary


def test_varying_params_fall_back_to_config(fresh_tree):
    for job, it in enumerate((64, 128)):
        write_run(fresh_tree, f"sweeps/iters/20990101-000000-000000/{job}", overrides=["x=1"],
                  config={"renderer": {"max_iters": it, "eps": 1e-5}, "objects": [job]},
                  sweep={"name": "iters", "job": job})
    idx = RunIndex(fresh_tree, refresh_interval_s=0)
    sid = "sweeps--iters--20990101-000000-000000"
    assert q.varying_params(q.sweep_entries(idx, sid)) == ["renderer.max_iters"]  # lists are not parameters
    (listed,) = [s for s in q.list_sweeps(idx).items if s.id == sid]
    assert listed.params == ["renderer.max_iters"]  # the same from the index's stored configs


def test_parse_and_compare_values():
    assert parse_scalar("1e-5") == 1e-5 and parse_scalar("3") == 3 and parse_scalar("true") is True
    assert parse_scalar("null") is None and parse_scalar("[0,3,2]") == [0, 3, 2]
    assert parse_scalar("'quoted'") == "quoted" and parse_scalar("torus") == "torus"
    assert values_equal(1e-5, 0.00001) and values_equal(3, 3.0) and not values_equal(1, True)
    assert values_equal("torus", "torus") and not values_equal("torus", "complex")
    assert parse_overrides(["a.b=1", "+c=x", "~d=2", "bad", 5]) == {"a.b": 1, "c": "x", "d": 2}


def test_downsampling_keeps_ends_and_peaks():
    xs = [float(i) for i in range(1000)]
    ys = [0.0] * 1000
    ys[537] = 10.0
    idx = lttb_indices(xs, ys, 50)
    assert len(idx) == 50 and idx[0] == 0 and idx[-1] == 999 and 537 in idx
    assert idx == sorted(idx)
    assert lttb_indices(xs, ys, None) == list(range(1000))
    ys_gap = [None if i % 2 else float(i) for i in range(100)]
    assert all(ys_gap[i] is not None for i in lttb_indices(xs[:100], ys_gap, 10))
    assert uniform_indices(10, 3) == [0, 4, 9] or uniform_indices(10, 3) == [0, 5, 9]
    assert uniform_indices(5, None) == list(range(5)) and uniform_indices(5, 1) == [4]


def test_service_never_imports_torch(runs_tree):
    code = (
        "import sys\n"
        "from fastapi.testclient import TestClient\n"
        "from service.app import create_app\nfrom service.deps import Settings\nimport service.__main__\n"
        f"settings = Settings(runs_dir={str(runs_tree)!r}, cache_dir={str(runs_tree.parent / 'nt-cache')!r})\n"
        "c = TestClient(create_app(settings))\n"
        f"assert c.get('/api/runs').status_code == 200\n"
        f"assert c.get('/api/runs/{TORUS}').status_code == 200\n"
        f"assert c.get('/runs/{TORUS}').status_code == 200\n"
        f"assert c.get('/api/runs/{TORUS}/meshes/mesh.glb').status_code == 200\n"
        "bad = [m for m in ('torch', 'pyvista', 'vtk', 'hydra') if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
