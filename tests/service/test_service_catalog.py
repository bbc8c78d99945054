"""The persistent run index (service/catalog.py, service/sql.py): SQL answers as the records
say, configs stored as deltas, a file that survives restarts, deletion and corruption, several
processes, and new records seen within the refresh interval."""
from __future__ import annotations

import os
import random
import shutil
import sqlite3
import subprocess
import sys
import time
import warnings
from datetime import timedelta
from pathlib import Path
from typing import Any

import pytest

from sdfrecon.records import atomic, runs, scan
from service import catalog
from service import queries as q
from service.index import RunIndex, as_number, flatten, lookup, make_entry, values_equal
from tests.service.svc_helpers import NOW, REPO, TORUS, write_run

TASKS = ("render", "fit_images", "fit_points", None)


def random_tree(root: Path, n: int, seed: int = 0) -> Path:
    """``n`` records with random tasks, statuses, summaries (numbers, text, nesting, missing),
    overrides and configs, some in sweeps."""
    rng = random.Random(seed)
    for i in range(n):
        task = rng.choice(TASKS)
        eps = rng.choice([1e-4, 1e-5, 1e-6, "1e-5"])
        summary: dict[str, Any] = {}
        if rng.random() < 0.8:
            summary["psnr"] = rng.choice([rng.uniform(10, 40), 25.0, 3])
        if rng.random() < 0.3:
            summary["psnr"] = rng.choice(["n/a", "high"])  # text sorts after numbers
        if rng.random() < 0.5:
            summary["mesh"] = {"chamfer": rng.random(), "ok": rng.random() < 0.5}
        config = {"renderer": {"eps": eps if rng.random() < 0.7 else 1e-3, "max_iters": rng.choice([64, 128])},
                  "seed": rng.randrange(3), "scene": {"name": rng.choice(["torus", "complex"])},
                  "tags": [1, 2]}
        if rng.random() < 0.2:
            config["renderer"] = "plain"  # a subtree replaced by a leaf
        status = rng.choice(["completed", "completed", "failed", "running", "running"])
        started = NOW - timedelta(seconds=rng.choice([5, 4000, 90000]) + i)  # fresh or stale for minutes
        beat = started + timedelta(seconds=rng.choice([1, 3]))
        if rng.random() < 0.4:
            rel = f"sweeps/s{i % 3}/20260101-000000-000000/{i}"
            sweep = {"name": f"s{i % 3}", "job": i}
        else:
            rel = f"{task or 'none'}/{config['scene']['name']}/2026-{i:05d}"
            sweep = None
        overrides = [f"renderer.eps={eps}"] if rng.random() < 0.5 else ["x=1"]
        d = write_run(root, rel, task=task or "render", scene=config["scene"]["name"], status=status,
                      summary=summary, overrides=overrides, config=config, sweep=sweep, started=started,
                      heartbeat=beat)
        if task is None:  # a record without a task string: normalised to None
            rec = runs.read_record(d)
            rec["task"] = 7
            atomic.atomic_write_json(d / runs.RECORD_NAME, rec)
    return root


# -- the reference: the in-memory semantics the SQL replaces ----------------------------------------
def ref_matches(e, f: q.RunFilter, status: str) -> bool:
    if f.tasks and e.task not in f.tasks:
        return False
    if f.scenes and e.scene not in f.scenes:
        return False
    if f.statuses and status not in f.statuses:
        return False
    if f.sweeps and not (e.sweep_id in f.sweeps or (e.sweep_name is not None and e.sweep_name in f.sweeps)):
        return False
    if f.q and f.q.lower() not in e.id.lower():
        return False
    for key, want in f.params:  # an override or the resolved config's value
        if not any(key in src and values_equal(src[key], want) for src in (e.params, e.flat_config)):
            return False
    return True


def ref_sort_value(e, key: str, status: str) -> Any:
    return {"started_at": e.started_ts, "ended_at": e.ended_ts, "wall_time_s": e.wall_time_s,
            "status": status, "id": e.id, "task": e.task, "scene": e.scene}[key] if key in q.BUILTIN_SORTS \
        else lookup(e.summary, key.removeprefix("summary."))


def ref_select(idx: RunIndex, f: q.RunFilter, sort: str, descending: bool) -> list[str]:
    now = time.time()
    entries = [make_entry(d, idx.root) for d in scan.scan_run_dirs(idx.root)]
    pairs = [(e, e.effective_status(now, idx.stale_after_s)) for e in entries]
    pairs = [p for p in pairs if ref_matches(p[0], f, p[1])]
    have, missing = [], []
    for e, st in pairs:
        v = ref_sort_value(e, sort, st)
        num = as_number(v)
        if num is not None:
            have.append(((0, num, ""), e))
        elif isinstance(v, str):
            have.append(((1, 0.0, v), e))
        else:
            missing.append(e)
    have.sort(key=lambda t: (t[0], t[1].id), reverse=descending)
    return [e.id for _, e in have] + sorted(e.id for e in missing)


@pytest.fixture(scope="module")
def rand_index(tmp_path_factory):
    root = random_tree(tmp_path_factory.mktemp("rand") / "runs", 160)
    return RunIndex(root, refresh_interval_s=60, stale_after_s=600)


FILTERS = [q.RunFilter(), q.RunFilter(tasks=("render",)), q.RunFilter(statuses=("interrupted",)),
           q.RunFilter(statuses=("running", "failed")), q.RunFilter(scenes=("complex",), tasks=("fit_points",)),
           q.RunFilter(sweeps=("s1",)), q.RunFilter(q="SWEEPS--S2"), q.RunFilter(params=(("renderer.eps", 1e-5),)),
           q.RunFilter(params=(("renderer.eps", 0.001),)), q.RunFilter(params=(("renderer.max_iters", 64),)),
           q.RunFilter(params=(("renderer", "plain"),)), q.RunFilter(params=(("tags", [1, 2]),)),
           q.RunFilter(params=(("seed", 2), ("x", 1)))]
SORTS = ["started_at", "ended_at", "wall_time_s", "id", "task", "status", "psnr", "mesh.chamfer",
         "summary.mesh.ok", "nothing.here"]


@pytest.mark.parametrize("f", FILTERS, ids=lambda f: repr({k: v for k, v in vars(f).items() if v}))
def test_sql_filters_match_the_records(rand_index, f):
    want = ref_select(rand_index, f, "id", False)
    total, page = q.select_runs(rand_index, f, "id", False, 1000, 0)
    assert total == len(want) and [s.id for s in page] == want
    assert want or f.params  # the filters select something (the param ones may not)


@pytest.mark.parametrize("sort", SORTS)
@pytest.mark.parametrize("descending", [True, False])
def test_sql_sorting_and_paging_match_the_records(rand_index, sort, descending):
    for f in (q.RunFilter(), q.RunFilter(statuses=("completed",))):
        want = ref_select(rand_index, f, sort, descending)
        total, page = q.select_runs(rand_index, f, sort, descending, 1000, 0)
        assert [s.id for s in page] == want and total == len(want)
        # pages of 7 at every offset cross the parts (numbers, text, missing) the same way
        got = []
        for off in range(0, total + 7, 7):
            t, p = q.select_runs(rand_index, f, sort, descending, 7, off)
            assert t == total and len(p) == len(want[off: off + 7])
            got += [s.id for s in p]
        assert got == want


def test_every_listed_field_is_what_the_record_says(rand_index):
    _, page = q.select_runs(rand_index, q.RunFilter(), "id", False, 1000, 0)
    now = time.time()
    for s in page:
        e = rand_index.get(s.id)
        assert s == q.run_summary(e, e.effective_status(now, rand_index.stale_after_s))


def random_config(rng: random.Random, depth: int = 0) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k in rng.sample("abcdefgh", rng.randrange(1, 6)):
        r = rng.random()
        if r < 0.3 and depth < 3:
            out[k] = random_config(rng, depth + 1)
        elif r < 0.4:
            out[k] = {}
        else:
            out[k] = rng.choice([1, 2, 1.5, True, False, None, "x", "1", [1, 2], [], 0])
    return out


def test_configs_stored_as_deltas_read_back_exactly(tmp_path):
    rng = random.Random(3)
    root = tmp_path / "runs"
    base = random_config(rng)
    configs = []
    for i in range(60):  # mostly small changes of one config (a sweep), some unrelated ones
        c = random_config(rng) if i % 10 == 9 else dict(base)
        if i % 10 != 9:
            for k in rng.sample("abcdefgh", 2):
                c[k] = random_config(rng) if rng.random() < 0.3 else rng.choice([1, "y", None, [3]])
        configs.append(c)
        write_run(root, f"render/torus/r{i:03d}", config=c)
    idx = RunIndex(root, refresh_interval_s=0)
    idx.refresh()
    cat = idx.catalog
    deltas = cat.rows("SELECT count(*) FROM config WHERE base IS NOT NULL")[0][0]
    assert deltas > 20  # the sweep-like configs were stored as deltas
    for i, c in enumerate(configs):
        (cid,) = cat.rows("SELECT cid FROM runs WHERE rel = ?", (f"render/torus/r{i:03d}",))[0]
        want = {k: v for k, v in flatten(c).items() if not isinstance(v, (list, dict))}
        assert cat.config_scalars(cid) == want, i
    # removing runs frees the configs only they used (bases kept while a delta needs them)
    shutil.rmtree(root / "render")
    idx.refresh()
    assert cat.rows("SELECT count(*) FROM config")[0][0] == 0
    assert cat.rows("SELECT count(*) FROM config_kv")[0][0] == 0
    assert cat.rows("SELECT count(*) FROM key_stats")[0][0] == 0


def test_the_index_survives_restarts_deletion_and_corruption(fresh_tree):
    idx = RunIndex(fresh_tree, refresh_interval_s=0)
    n = idx.count()
    path = fresh_tree / catalog.INDEX_NAME
    assert path.is_file() and idx.catalog.path == path
    # a restart over the existing index reads nothing but the record-less run directory
    again = RunIndex(fresh_tree, refresh_interval_s=0)
    stats = again.refresh()
    assert again.count() == n and stats.read == 1 and again.catalog.reads == 2
    # deleted while a service runs: the next sync rebuilds it, and every thread reconnects
    for suffix in ("", "-wal", "-shm"):
        Path(str(path) + suffix).unlink(missing_ok=True)
    assert again.count() == n and path.is_file()
    # a corrupt file is moved aside with a warning and rebuilt
    again.close()
    path.write_bytes(b"this is not a database" * 100)
    for suffix in ("-wal", "-shm"):
        Path(str(path) + suffix).unlink(missing_ok=True)
    third = RunIndex(fresh_tree, refresh_interval_s=0)
    with pytest.warns(RuntimeWarning, match="rebuilding"):
        assert third.count() == n
    assert list(fresh_tree.glob(catalog.INDEX_NAME + ".corrupt-*"))
    # a SQLite file of somebody else's is not ours either
    other = fresh_tree / "other.sqlite"
    sqlite3.connect(other).execute("CREATE TABLE t (x)").connection.commit()
    fourth = RunIndex(fresh_tree, refresh_interval_s=0, index_path=other)
    with pytest.warns(RuntimeWarning, match="not an sdfrecon run index"):
        assert fourth.count() == n
    # an index of another format is derived data: made again, without a warning
    fourth.catalog.conn().execute("PRAGMA user_version = 1")
    fourth.close()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fifth = RunIndex(fresh_tree, refresh_interval_s=0, index_path=other)
        assert fifth.count() == n


def test_a_read_only_runs_directory_keeps_its_index_in_the_cache(fresh_tree, tmp_path):
    if os.geteuid() == 0:  # root writes anywhere: emulate the check
        pytest.skip("running as root: a read-only directory is writable")
    os.chmod(fresh_tree, 0o555)
    try:
        idx = RunIndex(fresh_tree, refresh_interval_s=0, cache_dir=tmp_path / "cache")
        assert idx.catalog.path.parent == tmp_path / "cache" and idx.count() > 5
    finally:
        os.chmod(fresh_tree, 0o755)


def test_default_index_path_falls_back_to_the_cache(tmp_path, monkeypatch):
    monkeypatch.setattr(catalog.os, "access", lambda *_: False)
    p = catalog.default_index_path(tmp_path, tmp_path / "cache")
    assert p.parent == tmp_path / "cache" and p.suffix == ".sqlite"
    assert catalog.default_index_path(tmp_path, tmp_path / "cache") == p  # one file per root


def test_a_new_record_is_listed_within_the_refresh_interval(fresh_tree):
    idx = RunIndex(fresh_tree, refresh_interval_s=0.2)
    try:
        n = idx.count()
        write_run(fresh_tree, "sweeps/new/20990101-000000-000000/0", sweep={"name": "new", "job": 0})
        t = time.monotonic()
        while q.select_runs(idx, q.RunFilter(sweeps=("new",)))[0] != 1:
            assert time.monotonic() - t < 5, "not listed"
            time.sleep(0.02)
        assert idx.catalog.count() == n + 1
        # a whole sweep directory removed disappears as well
        shutil.rmtree(fresh_tree / "sweeps" / "new")
        t = time.monotonic()
        while idx.catalog.count() != n:
            assert time.monotonic() - t < 5, "not dropped"
            time.sleep(0.02)
    finally:
        idx.close()


def test_a_finished_record_rewritten_in_place_is_seen_by_the_verify_cycle(fresh_tree):
    idx = RunIndex(fresh_tree, refresh_interval_s=60, verify_fraction=1.0)
    idx.refresh()
    d = fresh_tree / "render/torus/20260101-000000-000001"
    rec = runs.read_record(d)
    rec["summary"] = {"rays_per_second": 1.0}
    (d / runs.RECORD_NAME).write_text(runs.json.dumps(rec))  # not atomic: same inode
    idx.catalog.sync()  # a background sync (not verify_all) with the whole slice
    (row,) = [s for s in q.select_runs(idx, q.RunFilter(q=TORUS))[1]]
    assert row.summary == {"rays_per_second": 1.0}


def test_directories_that_change_kind(fresh_tree):
    idx = RunIndex(fresh_tree, refresh_interval_s=0)
    n = idx.count()
    d = fresh_tree / "render/torus/later"
    (d / "sub").mkdir(parents=True)  # not a run yet: a container with a folder in it
    assert idx.count() == n
    write_run(fresh_tree, "render/torus/later")  # now it is one
    assert idx.count() == n + 1 and idx.get("render--torus--later") is not None
    (d / runs.RECORD_NAME).unlink()  # no marker left: not a run any more
    assert idx.count() == n and idx.get("render--torus--later") is None


def test_two_processes_share_one_index(fresh_tree):
    code = (
        "import sys, time\n"
        "from service.index import RunIndex\n"
        f"idx = RunIndex({str(fresh_tree)!r}, refresh_interval_s=0)\n"
        "t = time.monotonic()\n"
        "while time.monotonic() - t < 4:\n"
        "    idx.refresh()\n"
        "print(idx.count())\n"
    )
    other = subprocess.Popen([sys.executable, "-c", code], cwd=REPO, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    idx = RunIndex(fresh_tree, refresh_interval_s=0)
    for i in range(40):  # records written and indexed while the other process syncs too
        write_run(fresh_tree, f"sweeps/busy/20990101-000000-000000/{i}", sweep={"name": "busy", "job": i})
        if i % 5 == 0:
            idx.refresh()
    out, err = other.communicate(timeout=60)
    assert other.returncode == 0, err
    idx.refresh()
    n = idx.count()
    assert int(out.strip()) <= n
    assert q.select_runs(idx, q.RunFilter(sweeps=("busy",)))[0] == 40
    rows = idx.catalog.rows("SELECT rel, count(*) FROM runs GROUP BY rel HAVING count(*) > 1")
    assert rows == []  # one row a run, whoever wrote it
    assert idx.catalog.rows("SELECT sum(n) FROM key_stats")[0][0] == \
        idx.catalog.rows("SELECT sum(json_array_length(numeric)) FROM runs")[0][0]  # counted once a run


def test_many_records_are_read_by_worker_processes_to_the_same_rows(tmp_path, monkeypatch):
    root = random_tree(tmp_path / "runs", 120, seed=5)
    seq = RunIndex(root, refresh_interval_s=0, index_path=tmp_path / "seq.sqlite")
    seq.refresh()
    monkeypatch.setattr(catalog, "PARALLEL_MIN", 10)
    monkeypatch.setattr(catalog, "CHUNK", 16)
    par = RunIndex(root, refresh_interval_s=0, index_path=tmp_path / "par.sqlite")
    par.refresh()
    cols = "rel, id, task, scene, status, started_ts, sweep_id, params, data, hot"
    sql = f"SELECT {cols} FROM runs JOIN listing USING (rid) ORDER BY rel"
    assert par.catalog.rows(sql) == seq.catalog.rows(sql)
    assert par.catalog.reads == seq.catalog.reads == 120


def test_list_page_is_paged_on_the_server(client):
    r = client.get("/?limit=2&sort=id&order=asc")
    assert r.status_code == 200
    assert r.text.count('name="run" value=') == 2 and "more →" in r.text
    total = client.get("/api/runs?limit=1").json()["total"]
    r2 = client.get(f"/?limit=2&sort=id&order=asc&offset={total - 1}")
    assert r2.text.count('name="run" value=') == 1 and "newer" in r2.text and "more →" not in r2.text
    assert f"of {total}" in r2.text
