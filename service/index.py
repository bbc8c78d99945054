"""A cached, thread-safe index of the run records under a runs directory.

Records are read only through :mod:`sdfrecon.runs`. The index rescans the directory tree at most
every ``refresh_interval_s`` seconds (0: on every request) and re-reads a record only when the
stat of its ``run.json`` (inode, size, mtime, ctime) changed, so listing hundreds of runs costs a
few stats. A run's own endpoint revalidates that run's record on every request.
"""
from __future__ import annotations

import json
import math
import os
import threading
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Iterable, Mapping

from sdfrecon import runs

KNOWN_STATUSES = frozenset(runs.STATUSES)
DEFAULT_STALE_AFTER_S = 600.0


# -- small value helpers ------------------------------------------------------------------------
def clean_json(obj: Any) -> Any:
    """Return ``obj`` with non-finite floats replaced by None (strict-JSON safe)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {str(k): clean_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [clean_json(v) for v in obj]
    return obj


def parse_scalar(text: str) -> Any:
    """Return the value a Hydra override's text stands for: int, float, bool, None, list or str."""
    s = text.strip()
    low = s.lower()
    if low in ("true", "false"):
        return low == "true"
    if low in ("null", "none", "~"):
        return None
    for conv in (int, float):
        try:
            return conv(s)
        except ValueError:
            pass
    if len(s) >= 2 and s[0] == s[-1] and s[0] in "'\"":
        return s[1:-1]
    if s.startswith("[") or s.startswith("{"):
        try:
            return json.loads(s)
        except json.JSONDecodeError:
            pass
    return s


def values_equal(a: Any, b: Any) -> bool:
    """Return whether two parameter values are the same (numbers compared numerically)."""
    num = (int, float)
    if isinstance(a, num) and isinstance(b, num) and not isinstance(a, bool) and not isinstance(b, bool):
        return math.isclose(float(a), float(b), rel_tol=1e-12, abs_tol=0.0)
    if isinstance(a, str) or isinstance(b, str):
        return str(a) == str(b) or json.dumps(a) == json.dumps(b)
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def flatten(obj: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Return ``{"a.b.c": leaf}`` for a nested mapping (lists are leaves)."""
    out: dict[str, Any] = {}
    for k, v in obj.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping) and v:
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def parse_overrides(overrides: Iterable[Any]) -> dict[str, Any]:
    """Return ``{key: value}`` of Hydra overrides ``key=value`` (``+``/``++``/``~`` prefixes dropped)."""
    out: dict[str, Any] = {}
    for o in overrides:
        if not isinstance(o, str) or "=" not in o:
            continue
        key, val = o.split("=", 1)
        key = key.lstrip("+~").strip()
        if key:
            out[key] = parse_scalar(val)
    return out


def parse_time(value: Any) -> float | None:
    """Return the POSIX time of an ISO-8601 string (naive means UTC), or None."""
    if not isinstance(value, str):
        return None
    try:
        dt = datetime.fromisoformat(value)
    except ValueError:
        return None
    if dt.tzinfo is None:
        dt = dt.replace(tzinfo=timezone.utc)
    return dt.timestamp()


def lookup(mapping: Mapping[str, Any], dotted: str) -> Any:
    """Return ``mapping[a][b]`` for ``"a.b"`` (an exact key ``"a.b"`` wins), or None."""
    if dotted in mapping:
        return mapping[dotted]
    cur: Any = mapping
    for part in dotted.split("."):
        if not isinstance(cur, Mapping) or part not in cur:
            return None
        cur = cur[part]
    return cur


def as_number(v: Any) -> float | None:
    """Return ``v`` as a finite float if it is a real number (not a bool), else None."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    f = float(v)
    return f if math.isfinite(f) else None


def _str_or_none(v: Any) -> str | None:
    return v if isinstance(v, str) else (None if v is None else str(v))


# -- entries ------------------------------------------------------------------------------------
MESH_KINDS = ("mesh", "gt_mesh")
"""Artifact kinds served as meshes (PLY, and GLB for the viewer)."""


@dataclass(frozen=True)
class Artifact:
    """An artifact entry of a record, normalised."""

    path: str
    kind: str
    description: str | None = None


@dataclass(frozen=True, eq=False)
class RunEntry:
    """One run as indexed: the raw record (None if unreadable) and normalised fields.

    Entries are immutable and compared (and hashed) by identity: an unchanged run keeps its entry
    across rescans, so derived values can be cached per entry."""

    id: str
    dir: Path
    rel: str
    record_status: str | None
    status: str
    problem: str | None
    record: dict[str, Any] | None
    task: str | None = None
    scene: str | None = None
    record_id: str | None = None
    started_at: str | None = None
    ended_at: str | None = None
    heartbeat_at: str | None = None
    started_ts: float | None = None
    heartbeat_ts: float | None = None
    wall_time_s: float | None = None
    summary: dict[str, Any] = field(default_factory=dict)
    overrides: tuple[str, ...] = ()
    config: dict[str, Any] = field(default_factory=dict)
    params: dict[str, Any] = field(default_factory=dict)
    flat_config: dict[str, Any] = field(default_factory=dict)
    artifacts: tuple[Artifact, ...] = ()
    sweep_id: str | None = None
    sweep_name: str | None = None
    sweep_job: int | str | None = None
    signature: tuple | None = None

    def effective_status(self, now: float, stale_after_s: float) -> str:
        """Return the status to show: ``interrupted`` for a running record with a stale heartbeat."""
        if self.status == "running":
            beat = self.heartbeat_ts if self.heartbeat_ts is not None else self.started_ts
            if beat is None or now - beat > stale_after_s:
                return "interrupted"
        return self.status

    @property
    def meshes(self) -> tuple[Artifact, ...]:
        """Return the mesh artifacts: kind ``mesh`` (reconstructions) and ``gt_mesh`` (their
        ground truth, :mod:`sdfrecon.mesh_error`)."""
        return tuple(a for a in self.artifacts if a.kind in MESH_KINDS)

    def param(self, key: str) -> tuple[bool, Any]:
        """Return ``(found, value)`` of a parameter: an override, else a config value."""
        if key in self.params:
            return True, self.params[key]
        if key in self.flat_config:
            return True, self.flat_config[key]
        val = lookup(self.config, key)
        return (val is not None), val


def _stat_signature(path: Path) -> tuple | None:
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)


def _artifacts(raw: Any) -> tuple[Artifact, ...]:
    out = []
    if isinstance(raw, list):
        for a in raw:
            if isinstance(a, Mapping) and isinstance(a.get("path"), str) and a["path"]:
                kind = a.get("kind")
                if not isinstance(kind, str) or not kind:
                    kind = Path(a["path"]).suffix.lstrip(".").lower() or "file"
                desc = a.get("description")
                out.append(Artifact(a["path"], kind, desc if isinstance(desc, str) else None))
    return tuple(out)


def sweep_id_for(run_dir: Path, root: Path, record: Mapping[str, Any] | None) -> str | None:
    """Return the id of the sweep a run belongs to (its parent directory's id), or None."""
    has_sweep = record is not None and isinstance(record.get("sweep"), Mapping)
    try:
        rel = run_dir.relative_to(root)
    except ValueError:
        rel = None
    in_sweeps = rel is not None and len(rel.parts) >= 4 and rel.parts[0] == "sweeps"
    if not (has_sweep or in_sweeps) or rel is None or len(rel.parts) < 2:
        return None
    return "--".join(rel.parts[:-1])


def make_entry(run_dir: Path, root: Path) -> RunEntry:
    """Read one run directory (never raising) and return its index entry."""
    sig = _stat_signature(run_dir / runs.RECORD_NAME)
    info = runs.read_run(run_dir, root)
    rid = runs.run_id_for(run_dir, root)
    rel = run_dir.relative_to(root).as_posix()
    rec = info.record
    if rec is None:
        parts = run_dir.relative_to(root).parts
        sweep_id = sweep_id_for(run_dir, root, None)
        return RunEntry(id=rid, dir=run_dir, rel=rel, record_status=None, status="error",
                        problem=info.problem, record=None, signature=sig, sweep_id=sweep_id,
                        sweep_name=parts[1] if sweep_id and len(parts) > 1 else None,
                        sweep_job=parts[-1] if sweep_id else None,
                        task=parts[0] if len(parts) == 3 and parts[0] not in ("sweeps", "failed") else None,
                        scene=parts[1] if len(parts) == 3 and parts[0] not in ("sweeps", "failed") else None)
    rec = clean_json(rec)
    raw_status = _str_or_none(rec.get("status"))
    status, problem = raw_status or "error", None
    if raw_status not in KNOWN_STATUSES:
        status, problem = "error", f"{runs.RECORD_NAME}: unknown status {raw_status!r}"
    summary = rec.get("summary") if isinstance(rec.get("summary"), dict) else {}
    config = rec.get("config") if isinstance(rec.get("config"), dict) else {}
    overrides = tuple(o for o in rec.get("overrides") or () if isinstance(o, str)) \
        if isinstance(rec.get("overrides"), list) else ()
    sweep = rec.get("sweep") if isinstance(rec.get("sweep"), dict) else None
    sweep_id = sweep_id_for(run_dir, root, rec)
    sweep_job = sweep.get("job") if sweep else (run_dir.name if sweep_id else None)
    if not isinstance(sweep_job, (int, str)) or isinstance(sweep_job, bool):
        sweep_job = None
    sweep_name = _str_or_none(sweep.get("name")) if sweep else None
    if sweep_id and not sweep_name:
        parts = run_dir.relative_to(root).parts
        sweep_name = parts[1] if len(parts) > 1 else None
    wall = as_number(rec.get("wall_time_s"))
    return RunEntry(
        id=rid, dir=run_dir, rel=rel, record_status=raw_status, status=status, problem=problem,
        record=rec, task=_str_or_none(rec.get("task")), scene=_str_or_none(rec.get("scene")),
        record_id=_str_or_none(rec.get("id")),
        started_at=_str_or_none(rec.get("started_at")), ended_at=_str_or_none(rec.get("ended_at")),
        heartbeat_at=_str_or_none(rec.get("heartbeat_at")),
        started_ts=parse_time(rec.get("started_at")), heartbeat_ts=parse_time(rec.get("heartbeat_at")),
        wall_time_s=wall, summary=summary, overrides=overrides, config=config,
        params=parse_overrides(overrides), flat_config=flatten(config),
        artifacts=_artifacts(rec.get("artifacts")), sweep_id=sweep_id, sweep_name=sweep_name,
        sweep_job=sweep_job, signature=sig)


# -- the index ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Snapshot:
    """An immutable view of the index: entries sorted by directory, by id, and sweeps by id."""

    entries: tuple[RunEntry, ...]
    by_id: dict[str, RunEntry]
    sweeps: dict[str, tuple[RunEntry, ...]]
    taken_at: float


@dataclass(frozen=True)
class MetricTable:
    """A run's ``metrics.jsonl``: its rows, the keys holding numbers, and each row's x (step)."""

    rows: list[dict[str, Any]]
    keys: list[str]
    steps: list[float]


@dataclass
class _MetricsCache:
    signature: tuple | None
    table: MetricTable


class RunIndex:
    """Index of the runs under ``root``; thread-safe, refreshed on stat changes."""

    def __init__(self, root: str | os.PathLike, *, stale_after_s: float = DEFAULT_STALE_AFTER_S,
                 refresh_interval_s: float = 1.0):
        self.root = Path(root).resolve()
        self.stale_after_s = float(stale_after_s)
        self.refresh_interval_s = float(refresh_interval_s)
        self._lock = threading.Lock()
        self._snapshot: Snapshot | None = None
        self._metrics: dict[Path, _MetricsCache] = {}
        self._metrics_lock = threading.Lock()
        self.scans = 0  # how many rescans of the tree (for tests)
        self.reads = 0  # how many records were (re-)read

    # snapshots
    def snapshot(self) -> Snapshot:
        """Return the current snapshot, rescanning the tree if the refresh interval has passed."""
        snap = self._snapshot
        if snap is not None and time.monotonic() - snap.taken_at < self.refresh_interval_s:
            return snap
        return self.refresh(max_age_s=self.refresh_interval_s)

    def refresh(self, max_age_s: float = 0.0) -> Snapshot:
        """Rescan the runs directory unless the snapshot is younger than ``max_age_s``; re-read the
        records whose ``run.json`` changed; return the (new) snapshot."""
        with self._lock:
            snap = self._snapshot
            if snap is not None and max_age_s > 0 and time.monotonic() - snap.taken_at < max_age_s:
                return snap  # another thread refreshed while we waited
            old = {e.dir: e for e in snap.entries} if snap else {}
            entries = []
            for d in runs.scan_run_dirs(self.root):
                prev = old.get(d)
                if prev is not None and prev.signature is not None and \
                        prev.signature == _stat_signature(d / runs.RECORD_NAME):
                    entries.append(prev)
                else:
                    entries.append(make_entry(d, self.root))
                    self.reads += 1
            self.scans += 1
            self._snapshot = self._build(entries)
            return self._snapshot

    def _build(self, entries: list[RunEntry]) -> Snapshot:
        by_id: dict[str, RunEntry] = {}
        sweeps: dict[str, list[RunEntry]] = {}
        for e in entries:
            by_id[e.id] = e
            if e.sweep_id:
                sweeps.setdefault(e.sweep_id, []).append(e)
        # a record id that differs from the path id (a copied runs directory) also finds the run
        for e in entries:
            if e.record_id and e.record_id not in by_id:
                by_id[e.record_id] = e
        return Snapshot(tuple(entries), by_id, {k: tuple(v) for k, v in sweeps.items()},
                        time.monotonic())

    def get(self, run_id: str) -> RunEntry | None:
        """Return the entry of ``run_id`` with its record revalidated now, or None if unknown."""
        e = self.snapshot().by_id.get(run_id)
        if e is None and self.refresh_interval_s > 0 and self._looks_new(run_id):
            e = self.refresh().by_id.get(run_id)  # a run newer than the snapshot
        if e is None or not e.dir.is_dir():
            return None
        if e.signature is None or e.signature != _stat_signature(e.dir / runs.RECORD_NAME):
            e = make_entry(e.dir, self.root)
            self.reads += 1
        return e

    def _looks_new(self, run_id: str) -> bool:
        """Return whether ``run_id`` names a run directory on disk (so a rescan would find it)."""
        parts = run_id.split("--")
        if any(p in ("", ".", "..") or "/" in p or "\\" in p or "\x00" in p for p in parts):
            return False
        d = self.root.joinpath(*parts)
        try:
            return d.is_dir() and any((d / m).exists() for m in runs.RUN_MARKERS)
        except OSError:  # e.g. ENAMETOOLONG: pathlib only swallows "not found"-like errors
            return False

    # derived views
    def status_of(self, e: RunEntry, now: float | None = None) -> str:
        """Return the status to show for ``e`` now (stale ``running`` → ``interrupted``)."""
        return e.effective_status(time.time() if now is None else now, self.stale_after_s)

    def metric_table(self, e: RunEntry) -> MetricTable:
        """Return ``e``'s metrics with their numeric keys and steps (cached until the file changes)."""
        path = e.dir / runs.METRICS_NAME
        sig = _stat_signature(path)
        with self._metrics_lock:
            c = self._metrics.get(e.dir)
            if c is not None and c.signature == sig:
                return c.table
        rows = [clean_json(r) for r in runs.read_metrics(e.dir) if isinstance(r, dict)] \
            if sig is not None else []
        table = MetricTable(rows, metric_keys(rows), steps_of(rows))
        with self._metrics_lock:
            self._metrics[e.dir] = _MetricsCache(sig, table)
        return table

    def metrics(self, e: RunEntry) -> list[dict[str, Any]]:
        """Return the rows of ``e``'s ``metrics.jsonl`` (cached until the file changes)."""
        return self.metric_table(e).rows


# -- metrics helpers ---------------------------------------------------------------------------
RESERVED_METRIC_KEYS = ("step", "time")


def metric_keys(rows: list[dict[str, Any]]) -> list[str]:
    """Return the keys that hold a number in some row (in order of first appearance)."""
    seen: dict[str, None] = {}
    for r in rows:
        for k, v in r.items():
            if k not in RESERVED_METRIC_KEYS and k not in seen and as_number(v) is not None:
                seen[k] = None
    return list(seen)


def steps_of(rows: list[dict[str, Any]]) -> list[float]:
    """Return the x value of every row: its ``step`` if it is a number, else the row index."""
    out = []
    for i, r in enumerate(rows):
        s = as_number(r.get("step"))
        out.append(float(i) if s is None else s)
    return out


def uniform_indices(n: int, max_points: int | None) -> list[int]:
    """Return up to ``max_points`` evenly spaced indices of ``range(n)``, first and last included."""
    if max_points is None or n <= max_points:
        return list(range(n))
    if max_points == 1:
        return [n - 1]
    return sorted({round(i * (n - 1) / (max_points - 1)) for i in range(max_points)})


def lttb_indices(xs: list[float], ys: list[float | None], max_points: int | None) -> list[int]:
    """Return indices of a Largest-Triangle-Three-Buckets downsampling to ``max_points`` points.

    Missing values (None) are skipped; the first and last points are always kept, and the shape
    (peaks, dips) of the curve is preserved far better than by striding.
    """
    idx = [i for i, y in enumerate(ys) if y is not None]
    n = len(idx)
    if max_points is None or n <= max_points or max_points < 3:
        return idx if (max_points is None or n <= max_points) else \
            [idx[j] for j in uniform_indices(n, max_points)]
    out = [idx[0]]
    bucket = (n - 2) / (max_points - 2)
    a = 0
    for b in range(max_points - 2):
        lo, hi = int(b * bucket) + 1, int((b + 1) * bucket) + 1
        nlo, nhi = hi, min(int((b + 2) * bucket) + 1, n)
        if nlo >= nhi:  # last bucket: the next "bucket" is the last point
            nlo, nhi = n - 1, n
        avg_x = sum(xs[idx[j]] for j in range(nlo, nhi)) / (nhi - nlo)
        avg_y = sum(ys[idx[j]] for j in range(nlo, nhi)) / (nhi - nlo)  # type: ignore[misc]
        ax, ay = xs[idx[a]], ys[idx[a]]
        best, best_area = lo, -1.0
        for j in range(lo, hi):
            x, y = xs[idx[j]], ys[idx[j]]
            area = abs((ax - avg_x) * (y - ay) - (ax - x) * (avg_y - ay))  # type: ignore[operator]
            if area > best_area:
                best, best_area = j, area
        out.append(idx[best])
        a = best
    out.append(idx[-1])
    return out
