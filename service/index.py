"""The run records under a runs directory as the service sees them: entries and the index.

Records are read only through :mod:`sdfrecon.records.runs`, into :class:`RunEntry` (normalised, never
raising). :class:`RunIndex` keeps the persistent SQLite index of all runs
(:mod:`service.catalog`) current and reads the records of the runs a request shows, revalidated
against the stat of their ``run.json`` (inode, size, mtime, ctime) on every request.
"""
from __future__ import annotations

import json
import math
import os
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from functools import cached_property
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Iterable, Mapping, NamedTuple

from sdfrecon.records import runs, scan
from sdfrecon.records.headline import HEADLINES
from service.catalog import Catalog, SyncStats, stat_signature
from service.index_rows import flat_leaves

KNOWN_STATUSES = frozenset(runs.STATUSES)
DEFAULT_STALE_AFTER_S = 600.0


# -- small value helpers ------------------------------------------------------------------------
def clean_json(obj: Any) -> Any:
    """Return ``obj`` with non-finite floats replaced by None (strict-JSON safe)."""
    t = type(obj)  # the types json.loads makes first: cheap checks on the records' thousands of leaves
    if t is dict:
        return {k if type(k) is str else str(k): clean_json(v) for k, v in obj.items()}
    if t is list:
        return [clean_json(v) for v in obj]
    if t is str or t is int or t is bool or obj is None:
        return obj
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
    return dict(flat_leaves(obj, prefix))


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


class Artifact(NamedTuple):
    """An artifact entry of a record, normalised (a named tuple: a record has dozens)."""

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
    ended_ts: float | None = None
    heartbeat_ts: float | None = None
    wall_time_s: float | None = None
    summary: dict[str, Any] = field(default_factory=dict)
    overrides: tuple[str, ...] = ()
    config: dict[str, Any] = field(default_factory=dict)
    params: dict[str, Any] = field(default_factory=dict)
    sweep_id: str | None = None
    sweep_name: str | None = None
    sweep_job: int | str | None = None
    signature: str | None = None

    def effective_status(self, now: float, stale_after_s: float) -> str:
        """Return the status to show: ``interrupted`` for a running record with a stale heartbeat."""
        if self.status == "running":
            beat = self.heartbeat_ts if self.heartbeat_ts is not None else self.started_ts
            if beat is None or now - beat > stale_after_s:
                return "interrupted"
        return self.status

    @cached_property
    def artifacts(self) -> tuple[Artifact, ...]:
        """The record's artifacts, normalised (read when first asked: a listing needs their count)."""
        return _artifacts(self.record.get("artifacts")) if self.record else ()

    @cached_property
    def artifact_counts(self) -> tuple[int, int]:
        """``(artifacts, meshes)``: how many :attr:`artifacts` and :attr:`meshes` there are,
        counted without building them."""
        raw = self.record.get("artifacts") if self.record else None
        n = m = 0
        if type(raw) is list:
            for a in raw:
                if type(a) is dict and type(p := a.get("path")) is str and p:
                    n += 1
                    m += a.get("kind") in MESH_KINDS
        return n, m

    @cached_property
    def flat_config(self) -> dict[str, Any]:
        """The resolved config flattened (``{"renderer.eps": 1e-5, ...}``; computed when first asked:
        listing and indexing never need it)."""
        return flatten(self.config)

    @property
    def meshes(self) -> tuple[Artifact, ...]:
        """Return the mesh artifacts: kind ``mesh`` (reconstructions) and ``gt_mesh`` (their
        ground truth, :mod:`sdfrecon.evaluation.mesh_error`)."""
        return tuple(a for a in self.artifacts if a.kind in MESH_KINDS)

    def param(self, key: str) -> tuple[bool, Any]:
        """Return ``(found, value)`` of a parameter: an override, else a config value."""
        if key in self.params:
            return True, self.params[key]
        if key in self.flat_config:
            return True, self.flat_config[key]
        val = lookup(self.config, key)
        return (val is not None), val


def _artifacts(raw: Any) -> tuple[Artifact, ...]:
    out = []
    if type(raw) is list:
        for a in raw:
            if type(a) is dict and type(a.get("path")) is str and a["path"]:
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
    sig = stat_signature(run_dir / runs.RECORD_NAME)
    info = runs.read_run(run_dir, finite=True)  # NaN and infinities read as None: strict-JSON safe
    try:  # runs.run_id_for without resolving: run_dir was found under the (resolved) root
        rel_path = run_dir.relative_to(root)
    except ValueError:
        rel_path = run_dir.resolve().relative_to(root.resolve())
    rid = "--".join(rel_path.parts)
    rel = rel_path.as_posix()
    rec = info.record
    if rec is None:
        parts = rel_path.parts
        sweep_id = sweep_id_for(run_dir, root, None)
        return RunEntry(id=rid, dir=run_dir, rel=rel, record_status=None, status="error",
                        problem=info.problem, record=None, signature=sig, sweep_id=sweep_id,
                        sweep_name=parts[1] if sweep_id and len(parts) > 1 else None,
                        sweep_job=parts[-1] if sweep_id else None,
                        task=parts[0] if len(parts) == 3 and parts[0] not in ("sweeps", "failed") else None,
                        scene=parts[1] if len(parts) == 3 and parts[0] not in ("sweeps", "failed") else None)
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
        started_ts=parse_time(rec.get("started_at")), ended_ts=parse_time(rec.get("ended_at")),
        heartbeat_ts=parse_time(rec.get("heartbeat_at")),
        wall_time_s=wall, summary=summary, overrides=overrides, config=config,
        params=parse_overrides(overrides),
        sweep_id=sweep_id, sweep_name=sweep_name,
        sweep_job=sweep_job, signature=sig)


# -- the index ------------------------------------------------------------------------------------
SORT_KEYS = frozenset(m.key for ms in HEADLINES.values() for m in ms)
"""Summary keys the index sorts by an index (the tasks' headline metrics); any other key sorts by
a scan of the listings."""

def listing_fields(e: RunEntry) -> dict[str, Any]:
    """Return what a runs list shows of ``e`` (the fields of ``service.models.RunSummary`` but the
    URL, with the status as recorded), as stored in the index."""
    return {"id": e.id, "task": e.task, "scene": e.scene, "status": e.status,
            "record_status": e.record_status, "started_at": e.started_at, "ended_at": e.ended_at,
            "heartbeat_at": e.heartbeat_at, "wall_time_s": e.wall_time_s,
            "sweep": {"id": e.sweep_id, "name": e.sweep_name, "job": e.sweep_job} if e.sweep_id else None,
            "summary": e.summary, "problem": e.problem, "n_artifacts": e.artifact_counts[0],
            "n_meshes": e.artifact_counts[1]}


@dataclass(frozen=True)
class MetricTable:
    """A run's ``metrics.jsonl``: its rows, the keys holding numbers, and each row's x (step)."""

    rows: list[dict[str, Any]]
    keys: list[str]
    steps: list[float]


class _LRU:
    """A small thread-safe least-recently-used map."""

    def __init__(self, size: int):
        self.size = size
        self._d: OrderedDict[Any, Any] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: Any) -> Any:
        with self._lock:
            v = self._d.get(key)
            if v is not None:
                self._d.move_to_end(key)
            return v

    def put(self, key: Any, value: Any) -> None:
        with self._lock:
            self._d[key] = value
            self._d.move_to_end(key)
            while len(self._d) > self.size:
                self._d.popitem(last=False)


class RunIndex:
    """The runs under ``root``: a persistent SQLite index (:mod:`service.catalog`) kept up to date
    from the records, and the records themselves for the runs a request shows.

    ``refresh_interval_s`` > 0: a background thread syncs the index that often, and requests never
    wait for it (only the very first build of a new index is waited for); 0: every request syncs
    first (small trees, tests). Entries and metric tables of recently shown runs are cached (at
    most ``cache_size``) and revalidated against their files' stat on every use.
    """

    def __init__(self, root: str | os.PathLike, *, stale_after_s: float = DEFAULT_STALE_AFTER_S,
                 refresh_interval_s: float = 1.0, index_path: str | os.PathLike | None = None,
                 cache_dir: str | os.PathLike | None = None, verify_fraction: float = 1 / 30,
                 cache_size: int = 256, log: Any = None):
        self.root = Path(root).resolve()
        self.stale_after_s = float(stale_after_s)
        self.refresh_interval_s = float(refresh_interval_s)
        self.catalog = Catalog(self.root, Path(index_path) if index_path else None, make_entry=make_entry,
                               listing=listing_fields, sort_keys=SORT_KEYS, cache_dir=Path(cache_dir) if cache_dir else None,
                               verify_fraction=verify_fraction, log=log)
        self._entries = _LRU(cache_size)
        self._metrics = _LRU(cache_size)
        self._thread: threading.Thread | None = None
        self._thread_lock = threading.Lock()
        self._stop = threading.Event()
        self._ready = threading.Event()
        self.last_sync: SyncStats | None = None
        self.sync_error: str | None = None
        self.entry_reads = 0  # records read to show a run

    @property
    def reads(self) -> int:
        """How many records were read, into the index or to show a run."""
        return self.catalog.reads + self.entry_reads

    @property
    def scans(self) -> int:
        """How many syncs of the index with the tree ran in this process."""
        return self.catalog.syncs

    # keeping the index fresh
    def refresh(self) -> SyncStats:
        """Sync the index with the tree now, stat'ing every record; return what it did."""
        self.last_sync = self.catalog.sync(verify_all=True)
        self._ready.set()
        return self.last_sync

    def fresh(self) -> None:
        """Make the index current enough for a request (see the class docstring)."""
        if self.refresh_interval_s <= 0:
            self.refresh()
            return
        self.start()
        if not self._ready.is_set():
            self._ready.wait()

    def start(self) -> None:
        """Start the background sync thread (once)."""
        with self._thread_lock:
            if self._thread is not None:
                return
            if self.catalog.built():
                self._ready.set()  # serve the existing index while the first sync runs
            self._thread = threading.Thread(target=self._loop, name="run-index-sync", daemon=True)
            self._thread.start()

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                self.last_sync = self.catalog.sync()
                self.sync_error = None
            except Exception as e:  # keep serving the index as it is; say why it is not current
                self.sync_error = f"{type(e).__name__}: {e}"
                self.catalog.log(f"run index: sync failed: {self.sync_error}")
            self._ready.set()
            self._stop.wait(self.refresh_interval_s)
        self.catalog.close()

    def close(self) -> None:
        """Stop the background thread."""
        self._stop.set()
        t = self._thread
        if t is not None and t is not threading.current_thread():
            t.join(timeout=30)
        self.catalog.close()

    # runs
    def count(self) -> int:
        """Return how many runs the index holds."""
        self.fresh()
        return self.catalog.count()

    def get(self, run_id: str) -> RunEntry | None:
        """Return the entry of ``run_id`` (a path id or a record's id) read now, or None if unknown."""
        self.fresh()
        rel = self.catalog.find(run_id)
        if rel is None and self._looks_new(run_id):  # a run newer than the last sync
            rel = "/".join(run_id.split("--"))
        if rel is None:
            return None
        return self.entry(rel)

    def entry(self, rel: str) -> RunEntry | None:
        """Return the entry of run directory ``rel`` (cached while its record's stat is unchanged);
        a record that changed since the index read it is written into the index too."""
        d = self.root / rel
        if not d.is_dir():
            return None
        sig = stat_signature(d / runs.RECORD_NAME)
        e = self._entries.get(rel)
        if e is None or e.signature is None or e.signature != sig:
            e = make_entry(d, self.root)
            self.entry_reads += 1
            self._entries.put(rel, e)
            stored = self.catalog.rows("SELECT sig FROM runs WHERE rel = ?", (rel,))
            if not stored or stored[0][0] != e.signature:
                self.catalog.put(rel, e)
        return e

    def _looks_new(self, run_id: str) -> bool:
        """Return whether ``run_id`` names a run directory on disk (so a rescan would find it)."""
        parts = run_id.split("--")
        if any(p in ("", ".", "..") or p.startswith(".") or "/" in p or "\\" in p or "\x00" in p
               for p in parts):
            return False
        d = self.root.joinpath(*parts)
        try:
            if not (d.is_dir() and any((d / m).exists() for m in scan.RUN_MARKERS)):
                return False
            # a run directory inside another one (an export: <run>/export/<time>/) belongs to that
            # run's page, as the index, which never descends into a run directory, has it
            return not any(any((self.root.joinpath(*parts[:k]) / m).exists() for m in scan.RUN_MARKERS)
                           for k in range(1, len(parts)))
        except OSError:  # e.g. ENAMETOOLONG: pathlib only swallows "not found"-like errors
            return False

    # derived views
    def status_of(self, e: RunEntry, now: float | None = None) -> str:
        """Return the status to show for ``e`` now (stale ``running`` → ``interrupted``)."""
        return e.effective_status(time.time() if now is None else now, self.stale_after_s)

    def metric_table(self, e: RunEntry) -> MetricTable:
        """Return ``e``'s metrics with their numeric keys and steps (cached until the file changes)."""
        path = e.dir / runs.METRICS_NAME
        sig = stat_signature(path)
        c = self._metrics.get(e.dir)
        if c is not None and c[0] == sig:
            return c[1]
        rows = [clean_json(r) for r in runs.read_metrics(e.dir) if isinstance(r, dict)] \
            if sig is not None else []
        table = MetricTable(rows, metric_keys(rows), steps_of(rows))
        self._metrics.put(e.dir, (sig, table))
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
