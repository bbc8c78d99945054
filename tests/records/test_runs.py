"""Run records (sdfrecon/records/runs.py): the on-disk contract that the results service reads back."""
from __future__ import annotations

import os

import json
import math
import subprocess
import sys

import pytest

from sdfrecon.records import runs
from sdfrecon.records.atomic import atomic_write_json, atomic_write_text
from sdfrecon.records.runs import RunRecord, read_metrics, read_record, read_run
from sdfrecon.records.scan import list_runs


def _leftover_temps(directory):
    """Temporary files that an atomic write would leave behind (``.<name>.*.tmp``)."""
    return [p.name for p in directory.iterdir() if p.name.startswith(".") and p.name.endswith(".tmp")]


@pytest.fixture
def record(tmp_path):
    """A fresh running record at <tmp>/runs/render/torus/r1."""
    root = tmp_path / "runs"
    return RunRecord.create(root / "render" / "torus" / "r1", task="render", runs_root=root,
                            overrides=["scene=torus"], config={"scene": {"name": "torus"}},
                            scene="torus")


def test_importing_runs_does_not_import_torch(repo_root):
    """The results service reuses runs.py; it must not drag torch in (checked in a fresh process)."""
    code = "import sys, sdfrecon.records.runs; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], cwd=repo_root, capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def test_create_writes_running_record_with_all_fields(record):
    """A new record is on disk at once, status running, with every documented field."""
    data = json.loads((record.dir / "run.json").read_text())
    for key in ("id", "task", "status", "overrides", "config", "git", "started_at", "ended_at",
                "summary", "artifacts", "error", "sweep", "scene"):
        assert key in data, key
    assert data["id"] == "render--torus--r1"
    assert data["task"] == "render" and data["scene"] == "torus"
    assert data["status"] == "running"
    assert data["overrides"] == ["scene=torus"]
    assert data["config"] == {"scene": {"name": "torus"}}
    assert set(data["git"]) == {"commit", "dirty"}
    assert data["started_at"] and data["ended_at"] is None
    assert data["summary"] == {} and data["artifacts"] == [] and data["error"] is None


def test_finish_completed_sets_end_time_and_wall_time(record):
    """finish() closes the record: status, ended_at after started_at, a wall time."""
    record.finish()
    data = read_record(record.dir)
    assert data["status"] == "completed"
    assert data["ended_at"] >= data["started_at"]  # ISO-8601 UTC strings sort by time
    assert data["wall_time_s"] >= 0
    assert data["error"] is None


def test_failed_finish_stores_traceback(record):
    """A failed run keeps the exception type, message and full traceback for the user."""
    def explode():
        raise RuntimeError("boom at depth")

    try:
        explode()
    except RuntimeError as e:
        record.finish("failed", e)
    err = read_record(record.dir)["error"]
    assert read_record(record.dir)["status"] == "failed"
    assert err["type"] == "RuntimeError" and err["message"] == "boom at depth"
    assert "Traceback" in err["traceback"] and "explode" in err["traceback"]


def test_finish_with_string_error_and_unknown_status(record):
    """A string error is stored without traceback; an unknown status is refused."""
    with pytest.raises(ValueError, match="unknown run status"):
        record.finish("exploded")
    record.finish("interrupted", "stopped by user")
    data = read_record(record.dir)
    assert data["status"] == "interrupted"
    assert data["error"] == {"type": "Error", "message": "stopped by user", "traceback": None}


def test_log_metrics_appends_rows_with_step_and_time(record):
    """Each log_metrics call appends one JSON line with step, time and the metrics."""
    record.log_metrics(step=0, loss=1.5)
    record.log_metrics(step=1, loss=0.5, psnr=20.0)
    rows = read_metrics(record.dir)
    assert [r["step"] for r in rows] == [0, 1]
    assert rows[0]["loss"] == 1.5 and rows[1]["psnr"] == 20.0
    assert all("time" in r and r["elapsed_s"] >= 0 for r in rows)
    assert len((record.dir / "metrics.jsonl").read_text().splitlines()) == 2


def test_non_finite_floats_become_null(record):
    """NaN and ±inf are not JSON; run.json and metrics.jsonl store them as null (strict JSON)."""
    record.update_summary(loss=float("nan"), best=float("inf"), nested={"x": [1.0, -math.inf]})
    record.log_metrics(step=0, loss=float("nan"))
    text = (record.dir / "run.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    summary = json.loads(text)["summary"]
    assert summary == {"loss": None, "best": None, "nested": {"x": [1.0, None]}}
    line = (record.dir / "metrics.jsonl").read_text().strip()
    assert json.loads(line, parse_constant=lambda c: pytest.fail(f"non-strict JSON {c}"))["loss"] is None


def test_numpy_like_values_are_serialised(record):
    """Objects with tolist()/item() (numpy, torch) are converted, not rejected."""
    np = pytest.importorskip("numpy")
    record.update_summary(arr=np.array([1.0, 2.0]), scalar=np.float32(0.5), count=np.int64(3))
    assert read_record(record.dir)["summary"] == {"arr": [1.0, 2.0], "scalar": 0.5, "count": 3}


def test_add_artifact_relative_paths_and_dedup(record):
    """Artifacts are stored relative to the run directory, kind from the suffix, once per path."""
    img = record.dir / "views" / "rgb_000.png"
    img.parent.mkdir()
    img.write_bytes(b"png")
    record.add_artifact(img)
    record.add_artifact(img, kind="image", description="first view")  # replaces, not duplicates
    record.add_artifact("turntable.gif")
    arts = read_record(record.dir)["artifacts"]
    assert arts == [{"path": "views/rgb_000.png", "kind": "image", "description": "first view"},
                    {"path": "turntable.gif", "kind": "gif"}]


def test_atomic_writes_leave_no_temp_files(record):
    """Many saves in a row leave exactly run.json (+ metrics), no temporary files."""
    for i in range(5):
        record.update_summary(i=i)
        record.heartbeat()
    record.finish()
    assert _leftover_temps(record.dir) == []
    assert sorted(p.name for p in record.dir.iterdir()) == ["run.json"]


@pytest.mark.parametrize("umask,want", [(0o022, 0o644), (0o002, 0o664), (0o077, 0o600)])
def test_atomic_files_get_the_mode_the_umask_gives(tmp_path, umask, want):
    """Records and artifacts are readable as a plain open() would make them (not mkstemp's 0600),
    so a driver or a service under another account can read them; the umask still rules."""
    from sdfrecon.records.atomic import atomic_file, current_umask

    old = os.umask(umask)
    try:
        assert current_umask() == umask
        atomic_write_json(tmp_path / "run.json", {"status": "running"})
        with atomic_file(tmp_path / "mesh.ply") as f:
            f.write(b"ply")
    finally:
        os.umask(old)
    for name in ("run.json", "mesh.ply"):
        assert (tmp_path / name).stat().st_mode & 0o777 == want, name


def test_remove_artifact(record):
    record.add_artifact("checkpoint.pt", "checkpoint")
    record.add_artifact("mesh.ply")
    record.remove_artifact(record.dir / "checkpoint.pt")
    assert [a["path"] for a in read_record(record.dir)["artifacts"]] == ["mesh.ply"]


def test_atomic_write_failure_keeps_old_file_and_cleans_up(tmp_path):
    """A write that fails midway leaves the previous file intact and no temp file."""
    target = tmp_path / "run.json"
    atomic_write_json(target, {"status": "running", "task": "t"})
    before = target.read_text()
    with pytest.raises(UnicodeEncodeError):
        atomic_write_text(target, "half written \ud800")  # a lone surrogate cannot be encoded
    assert target.read_text() == before
    assert _leftover_temps(tmp_path) == []


@pytest.mark.parametrize("content", ["", "{not json", '{"status": "completed"', "[1, 2]",
                                     '{"task": "render"}', "\xff\xfe"])
def test_read_run_on_corrupt_record_reports_error(tmp_path, content):
    """A corrupt run.json gives status 'error' with a problem naming the file; never raises."""
    run_dir = tmp_path / "r"
    run_dir.mkdir()
    (run_dir / "run.json").write_bytes(content.encode("latin-1"))
    info = read_run(run_dir)
    assert info.status == "error" and info.record is None
    assert "run.json" in info.problem


def test_read_run_on_missing_record_reports_error(tmp_path):
    """A directory without run.json reads back as an error, not an exception."""
    info = read_run(tmp_path)
    assert info.status == "error" and info.record is None and "missing" in info.problem


def test_read_run_of_valid_record(record):
    """A good record reads back with its id and status."""
    info = read_run(record.dir)
    assert (info.id, info.status, info.problem) == ("render--torus--r1", "running", None)
    assert info.record["task"] == "render"


def test_read_metrics_skips_torn_last_line(record):
    """A line still being written (no closing brace) is skipped; complete rows are kept."""
    record.log_metrics(step=0, loss=1.0)
    record.log_metrics(step=1, loss=0.5)
    with open(record.dir / "metrics.jsonl", "a") as f:
        f.write('{"step": 2, "lo')
    rows = read_metrics(record.dir)
    assert [r["step"] for r in rows] == [0, 1]


def test_read_metrics_without_file_is_empty(tmp_path):
    """No metrics.jsonl → no rows."""
    assert read_metrics(tmp_path) == []


def test_list_runs_finds_nested_runs_sorted_and_flags_broken(tmp_path):
    """list_runs reads every run.json below the root (sorted), broken ones as 'error'."""
    root = tmp_path / "runs"
    a = RunRecord.create(root / "render" / "torus" / "a", task="render", runs_root=root)
    a.finish()
    b = RunRecord.create(root / "sweeps" / "adhoc" / "t0" / "0", task="render", runs_root=root,
                         sweep={"name": "adhoc", "job": 0})
    broken = root / "render" / "torus" / "b"
    broken.mkdir(parents=True)
    (broken / "run.json").write_text("{")
    (root / "render" / "not_a_run").mkdir()
    infos = list_runs(root)
    assert [i.id for i in infos] == ["render--torus--a", "render--torus--b",
                                     "sweeps--adhoc--t0--0"]
    assert [i.status for i in infos] == ["completed", "error", "running"]
    assert infos[2].record["sweep"] == {"name": "adhoc", "job": 0}
    assert b.data["id"] == "sweeps--adhoc--t0--0"
    assert list_runs(tmp_path / "nowhere") == []


def test_run_id_outside_root_uses_directory_name(tmp_path):
    """A run directory outside the runs root gets its own name as id."""
    assert runs.run_id_for(tmp_path / "x" / "myrun", tmp_path / "elsewhere") == "myrun"


def test_read_record_finite_reads_non_finite_numbers_as_none(tmp_path):
    (tmp_path / "run.json").write_text('{"task": "render", "status": "completed", '
                                       '"summary": {"a": NaN, "b": Infinity, "c": 1.5}}')
    assert read_record(tmp_path, finite=True)["summary"] == {"a": None, "b": None, "c": 1.5}
    assert math.isnan(read_record(tmp_path)["summary"]["a"])  # the default keeps what json reads
    (tmp_path / "run.json").write_text('{"task": "render", "status": "compl')
    for finite in (True, False):  # a broken record names its file either way
        with pytest.raises(ValueError, match="run.json: unreadable run record"):
            read_record(tmp_path, finite=finite)
    (tmp_path / "run.json").write_bytes(b'{"task": "r\xff", "status": "completed"}')
    with pytest.raises(ValueError, match="unreadable"):
        read_record(tmp_path, finite=True)
