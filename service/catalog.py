"""A persistent SQLite index of the run records under a runs directory: one row a run.

A row holds what listing, filtering and sorting need: the run's id, task, scene, status and
times, its sweep, its summary's leaves (the headline metrics, table ``metric``), its overrides
(table ``param``) and the scalar leaves of its resolved config (table ``config_kv``, stored once
per distinct config: a sweep's jobs share most of theirs), plus the listing itself as JSON. A
page of 100,000 runs, filtered and sorted by a headline metric, is then a few indexed SQL queries
(:mod:`service.sql`). What a row holds is derived in :mod:`service.index_rows`.

The records stay the source of truth. :meth:`Catalog.sync` brings the index up to date with the
tree, reading a record only when the stat of its ``run.json`` changed:

- **containers** (directories that hold run directories: ``render/torus``, a sweep's
  ``<time>`` folder) are listed again only when their mtime changed, which is when a run
  directory is created or removed in them; an mtime younger than :data:`SETTLE_S` is not
  trusted (coarse file-system clocks) and the container is listed again next time;
- **hot runs** (``running`` or unreadable records) are stat'ed at every sync;
- **the rest** are stat'ed a slice at a time (``verify`` runs a sync), so a finished record
  rewritten in place (a resumed run, a hand edit) is seen within a full cycle, and at once on
  its own page (the service revalidates the one run it shows).

The file lives beside the records (``<runs>/.sdfrecon-index.sqlite``, WAL mode) unless the
runs directory is read-only (then under the cache directory) or a path is given. Several
processes may share it (writes are short ``BEGIN IMMEDIATE`` transactions of idempotent
upserts); deleting it makes the next sync rebuild it, and a corrupt or foreign file is moved
aside with a warning and rebuilt. WAL needs one host's shared memory: on a network file system
give the index a local path. Torch-free, like the rest of the service.
"""
from __future__ import annotations

import hashlib
import math
import os
import sqlite3
import sys
import threading
import time
import warnings
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Sequence


import orjson

from sdfrecon.records import runs, scan
from service.index_rows import (ABSENT, INSERT_RUN, Row, diff_leaves, flat_leaves, parent_of, read_rows,
                                rows_of, dumps, row_of, stored_value, value_columns)

INDEX_NAME = ".sdfrecon-index.sqlite"
FORMAT = 8
"""``PRAGMA user_version`` of the index: a file of another version is rebuilt from the records
(bump it when what a row holds, or how an entry is derived from a record, changes)."""
SETTLE_S = 2.0
"""A directory mtime younger than this is not trusted to cover every change made in it."""
BATCH = 2000
"""Records written per transaction while (re)building."""

_SCHEMA = """
CREATE TABLE IF NOT EXISTS runs (
    rid INTEGER PRIMARY KEY,
    rel TEXT NOT NULL UNIQUE,          -- run directory under the root, '/'-separated
    parent TEXT NOT NULL,              -- its container ('' for the root)
    id TEXT NOT NULL,                  -- the path id (runs.run_id_for)
    id_lower TEXT NOT NULL,
    record_id TEXT,                    -- the id written in run.json, where it differs
    sig TEXT,                          -- stat signature of run.json (NULL: none)
    task TEXT, scene TEXT,
    status TEXT NOT NULL,              -- normalised: error for unreadable or unknown
    started_ts REAL, ended_ts REAL, beat_ts REAL, wall_time_s REAL,
    sweep_id TEXT, sweep_name TEXT,
    cid INTEGER,                       -- config(cid)
    params TEXT NOT NULL,              -- JSON {key: value} of the overrides
    started_at TEXT,
    numeric TEXT NOT NULL,             -- JSON list of the summary's keys holding a number (key_stats)
    hot INTEGER NOT NULL               -- stat'ed at every sync
);
-- what a list shows of a run (service.models.RunSummary but the URL) as JSON: kept apart so that
-- a scan of runs reads small rows
CREATE TABLE IF NOT EXISTS listing (rid INTEGER PRIMARY KEY, data TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS keys (kid INTEGER PRIMARY KEY, key TEXT NOT NULL UNIQUE);
-- a summary leaf at a sort key (the headline metrics): num for a number, text for a string
CREATE TABLE IF NOT EXISTS metric (
    rid INTEGER NOT NULL, kid INTEGER NOT NULL, num REAL, text TEXT,
    PRIMARY KEY (rid, kid)) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS param (
    rid INTEGER NOT NULL, key TEXT NOT NULL, num REAL, text TEXT,
    PRIMARY KEY (rid, key)) WITHOUT ROWID;
-- a config's scalar leaves: all of them for a base config, only those that differ from its base
-- (kind 'x': absent here) for the others, so that a sweep's thousand configs cost a thousand
-- small deltas, not a thousand copies
CREATE TABLE IF NOT EXISTS config (cid INTEGER PRIMARY KEY, hash TEXT NOT NULL UNIQUE, base INTEGER,
                                   refs INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS config_kv (
    cid INTEGER NOT NULL, key TEXT NOT NULL, num REAL, text TEXT, kind TEXT NOT NULL,
    PRIMARY KEY (cid, key)) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS dirs (rel TEXT PRIMARY KEY, mtime INTEGER NOT NULL) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS key_stats (
    task TEXT NOT NULL, key TEXT NOT NULL, n INTEGER NOT NULL,
    PRIMARY KEY (task, key)) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT) WITHOUT ROWID;
-- run ids by trigram, for substring search (q=) without a scan
CREATE VIRTUAL TABLE IF NOT EXISTS run_ids USING fts5(id, tokenize = 'trigram');
"""
_INDEXES = """
CREATE INDEX IF NOT EXISTS runs_id ON runs(id);
CREATE INDEX IF NOT EXISTS runs_record_id ON runs(record_id) WHERE record_id IS NOT NULL;
CREATE INDEX IF NOT EXISTS runs_parent ON runs(parent);
CREATE INDEX IF NOT EXISTS runs_task ON runs(task, id);
CREATE INDEX IF NOT EXISTS runs_scene ON runs(scene, id);
CREATE INDEX IF NOT EXISTS runs_started ON runs(started_ts, id);
CREATE INDEX IF NOT EXISTS runs_ended ON runs(ended_ts, id);
CREATE INDEX IF NOT EXISTS runs_wall ON runs(wall_time_s, id);
CREATE INDEX IF NOT EXISTS runs_sweep ON runs(sweep_id) WHERE sweep_id IS NOT NULL;
CREATE INDEX IF NOT EXISTS runs_hot ON runs(hot) WHERE hot = 1;
CREATE INDEX IF NOT EXISTS metric_sort ON metric(kid, num);
CREATE INDEX IF NOT EXISTS param_key ON param(key, text);
CREATE INDEX IF NOT EXISTS config_unused ON config(cid) WHERE refs <= 0;
CREATE INDEX IF NOT EXISTS runs_status ON runs(status, id);
CREATE INDEX IF NOT EXISTS runs_cover ON runs(status, scene, task, sweep_id, beat_ts, started_ts);
CREATE INDEX IF NOT EXISTS runs_sweep_name ON runs(sweep_name) WHERE sweep_name IS NOT NULL;
CREATE INDEX IF NOT EXISTS runs_cid ON runs(cid);
CREATE INDEX IF NOT EXISTS metric_text ON metric(kid, text) WHERE text IS NOT NULL;
CREATE INDEX IF NOT EXISTS param_num ON param(key, num);
CREATE INDEX IF NOT EXISTS config_kv_text ON config_kv(key, text);
CREATE INDEX IF NOT EXISTS config_kv_num ON config_kv(key, num);
CREATE INDEX IF NOT EXISTS config_base ON config(base) WHERE base IS NOT NULL
"""
"""Secondary indexes: made after a first build (one sort each, far cheaper than keeping them
up to date row by row while 100,000 records go in), then kept up to date."""




# -- values as stored ------------------------------------------------------------------------------






# -- stat signatures ---------------------------------------------------------------------------------
def stat_signature(path: Path) -> str | None:
    """Return ``"inode:size:mtime_ns:ctime_ns"`` of ``path``, or None if it cannot be stat'ed."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return f"{st.st_ino}:{st.st_size}:{st.st_mtime_ns}:{st.st_ctime_ns}"


is_run_dir_names = scan.is_run_dir_names
_list_dir = scan.list_dir


def _join(parent: str, name: str) -> str:
    return f"{parent}/{name}" if parent else name




def _under(prefix: str) -> tuple[str, list[str]]:
    """SQL condition on ``rel`` for the paths strictly under ``prefix`` ('/' < '0' in byte order)."""
    return "(rel >= ? AND rel < ?)", [prefix + "/", prefix + "0"]


@dataclass
class SyncStats:
    """What one :meth:`Catalog.sync` did."""

    listed: int = 0     # containers listed
    stated: int = 0     # run records stat'ed
    read: int = 0       # records (re-)read and written
    removed: int = 0    # runs dropped
    seconds: float = 0.0

    @property
    def changed(self) -> bool:
        """Whether the index changed."""
        return bool(self.read or self.removed)












PARALLEL_MIN = 2000
"""Records to read at once from which a sync reads them in worker processes (one a core)."""
CHUNK = 250


class CorruptIndex(Exception):
    """The index file is not a usable index of this format (``ours``: one of another format)."""

    def __init__(self, message: str, ours: bool = False):
        super().__init__(message)
        self.ours = ours


class Catalog:
    """The SQLite index of the runs under ``root`` (see the module docstring).

    ``make_entry(run_dir, root)`` reads one run directory (never raising) into an object with the
    fields of :class:`service.index.RunEntry`; ``listing(entry)`` returns its listing fields as a
    JSON-able dict. Connections are per thread; every method may be called from any thread.
    """

    def __init__(self, root: Path, path: Path | None, *, make_entry: Callable[[Path, Path], Any],
                 listing: Callable[[Any], dict[str, Any]], sort_keys: Iterable[str] = (),
                 cache_dir: Path | None = None,
                 verify_fraction: float = 1 / 30, log: Callable[[str], None] | None = None):
        self.root = Path(root).resolve()
        self.path = Path(path) if path is not None else default_index_path(self.root, cache_dir)
        self.make_entry = make_entry
        self.listing = listing
        self.sort_keys = frozenset(sort_keys)  # summary keys kept as rows: sorted by an index
        self.verify_fraction = float(verify_fraction)
        self.log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
        self._local = threading.local()
        self._epoch = 0           # bumped when the file is replaced: threads reconnect
        self._ident: tuple[int, int] | None = None
        self._open_lock = threading.Lock()
        self._first_lock = threading.Lock()
        self._sync_lock = threading.Lock()
        self._verify_cursor = 0
        self._bases: dict[str, tuple[int, dict[str, Any]]] = {}  # task -> (base cid, the config)
        self._kids: dict[str, int] = {}  # summary key -> id (keys are never removed)
        self._indexed = False  # the secondary indexes are there
        self._n_runs: int | None = None
        self.reads = 0            # records read into the index (for tests and benchmarks)
        self.syncs = 0            # the file is opened at first use, not here: an app made is not started

    # -- the file ---------------------------------------------------------------------------------
    def _connect(self) -> sqlite3.Connection:
        conn = sqlite3.connect(self.path, timeout=30.0, isolation_level=None, check_same_thread=False)
        conn.execute("PRAGMA busy_timeout = 30000")
        return conn

    def _open(self) -> None:
        """Open (creating, or moving aside and recreating) the index file and check its format."""
        with self._open_lock:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            try:
                conn = self._checked()
            except CorruptIndex as e:
                if e.ours:  # an index of another format: derived data, made again
                    self.log(f"run index {self.path}: {e}; rebuilding it from the records")
                    for suffix in ("", "-wal", "-shm"):
                        Path(str(self.path) + suffix).unlink(missing_ok=True)
                else:
                    aside = self.path.with_name(f"{self.path.name}.corrupt-{time.strftime('%Y%m%d-%H%M%S')}")
                    for suffix in ("", "-wal", "-shm"):
                        src = Path(str(self.path) + suffix)
                        if src.exists():
                            os.replace(src, Path(str(aside) + suffix))
                    warnings.warn(f"run index {self.path}: {e}; moved aside to {aside.name}, rebuilding "
                                  "it from the records", RuntimeWarning, stacklevel=4)
                    self.log(f"warning: run index {self.path}: {e}; moved aside to {aside.name}, "
                             "rebuilding it from the records")
                conn = self._checked()
            st = os.stat(self.path)
            self._ident = (st.st_dev, st.st_ino)
            self._epoch += 1
            self._local.conn, self._local.epoch = conn, self._epoch

    def _checked(self) -> sqlite3.Connection:
        """Return a connection to an index of this :data:`FORMAT` (an empty one created if needed);
        raise :class:`CorruptIndex` for a file that is not one."""
        conn = None
        try:
            conn = self._connect()
            conn.execute("BEGIN")  # one snapshot: another process may be creating the schema right now
            version = conn.execute("PRAGMA user_version").fetchone()[0]
            tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}
            conn.execute("COMMIT")
            if version not in (0, FORMAT) or (version == 0 and tables):
                conn.close()
                if "meta" in tables or version:  # an older or newer index of ours: rebuild in place
                    raise CorruptIndex(f"format {version}, this service reads {FORMAT}", ours=True)
                raise CorruptIndex("not an sdfrecon run index")
            if version == 0:
                conn.execute("PRAGMA journal_mode = WAL")
                conn.execute("BEGIN IMMEDIATE")
                if conn.execute("PRAGMA user_version").fetchone()[0] == 0:  # no other process won
                    for stmt in _SCHEMA.split(";"):  # not executescript: it would commit first
                        if stmt.strip():
                            conn.execute(stmt)
                    conn.execute("INSERT OR REPLACE INTO meta VALUES ('root', ?)", (str(self.root),))
                    conn.execute(f"PRAGMA user_version = {FORMAT}")
                conn.execute("COMMIT")
            else:
                conn.execute("SELECT count(*) FROM meta").fetchone()
            conn.execute("PRAGMA synchronous = NORMAL")
            return conn
        except sqlite3.DatabaseError as e:  # "file is not a database", "malformed", ...
            if conn is not None:
                conn.close()
            raise CorruptIndex(str(e)) from None

    def conn(self) -> sqlite3.Connection:
        """Return this thread's connection (reopened after the file was replaced)."""
        if self._ident is None:
            with self._first_lock:
                if self._ident is None:
                    self._open()
        c = getattr(self._local, "conn", None)
        if c is None or getattr(self._local, "epoch", None) != self._epoch:
            if c is not None:
                c.close()
            c = self._connect()
            c.execute("PRAGMA synchronous = NORMAL")
            self._local.conn, self._local.epoch = c, self._epoch
        return c

    def _file_replaced(self) -> bool:
        if self._ident is None:
            return False
        try:
            st = os.stat(self.path)
        except OSError:
            return True
        return (st.st_dev, st.st_ino) != self._ident

    def close(self) -> None:
        """Close this thread's connection."""
        c = getattr(self._local, "conn", None)
        if c is not None:
            c.close()
            self._local.conn = None

    # -- reading --------------------------------------------------------------------------------------
    def built(self) -> bool:
        """Whether a first full build of the index has completed (by any process)."""
        row = self.conn().execute("SELECT value FROM meta WHERE key='built'").fetchone()
        return row is not None

    def count(self) -> int:
        """Return how many runs the index holds."""
        return self.conn().execute("SELECT count(*) FROM runs").fetchone()[0]

    def n_runs(self) -> int:
        """How many runs the index held at the last sync (or now, before any sync here)."""
        if self._n_runs is None:
            self._n_runs = self.count()
        return self._n_runs

    def find(self, run_id: str) -> str | None:
        """Return the ``rel`` of the run with path id ``run_id`` (else record id), or None."""
        c = self.conn()
        row = c.execute("SELECT rel FROM runs WHERE id = ?", (run_id,)).fetchone() or \
            c.execute("SELECT rel FROM runs WHERE record_id = ? ORDER BY rel LIMIT 1", (run_id,)).fetchone()
        return row[0] if row else None

    # -- syncing --------------------------------------------------------------------------------------
    def sync(self, *, verify_all: bool = False, progress: bool = False) -> SyncStats:
        """Bring the index up to date with the tree (see the module docstring); return what it did.

        ``verify_all`` stats every record (else a slice of ``verify_fraction`` of them);
        ``progress`` prints a line every few seconds while records are being read."""
        with self._sync_lock:
            if self._file_replaced():
                self.log(f"run index {self.path} was removed or replaced: rebuilding it")
                self._open()
            t0 = time.monotonic()
            stats = SyncStats()
            self.conn().execute("PRAGMA cache_size = -32768")  # 32 MiB for the writer; readers keep 2
            first = not self.built()
            if not first and not self._indexed:
                self._index()
            writer = _Writer(self, stats, progress=progress or first, bulk=first)
            self._sync_tree(writer, stats)
            self._sync_records(writer, stats, verify_all or first)
            writer.flush()
            if first:
                self._index()
            if stats.changed:  # configs no run refers to any more
                writer.ops.append(("collect", None))
                writer.flush()
            if first:
                self.conn().execute("INSERT OR REPLACE INTO meta VALUES ('built', ?)", (str(time.time()),))
                self.log(f"run index: {self.count()} runs indexed in {time.monotonic() - t0:.1f} s "
                         f"({self.path})")
            stats.seconds = time.monotonic() - t0
            self.syncs += 1
            if stats.changed or self._n_runs is None:
                self._n_runs = self.count()
            return stats

    def _index(self) -> None:
        """Make the secondary indexes and the id search table where missing (after a first build:
        each made in one pass), and the statistics the query planner picks indexes by."""
        c = self.conn()
        c.execute("BEGIN IMMEDIATE")
        try:
            for stmt in _INDEXES.split(";"):
                if stmt.strip():
                    c.execute(stmt)
            c.execute("INSERT INTO run_ids (rowid, id) SELECT rid, id FROM runs "
                      "WHERE rid NOT IN (SELECT rowid FROM run_ids)")
            if c.execute("SELECT 1 FROM meta WHERE key = 'analyzed'").fetchone() is None:
                c.execute("PRAGMA analysis_limit = 1000")  # sampled statistics: enough to pick indexes
                c.execute("ANALYZE")
                c.execute("INSERT OR REPLACE INTO meta VALUES ('analyzed', ?)", (str(time.time()),))
            c.execute("COMMIT")
        except BaseException:
            c.execute("ROLLBACK")
            raise
        self._indexed = True

    def _sync_tree(self, w: "_Writer", stats: SyncStats) -> None:
        """Find new and removed run directories: list the containers whose mtime changed."""
        c = self.conn()
        known = dict(c.execute("SELECT rel, mtime FROM dirs"))
        children: dict[str, list[str]] = {}
        for rel in known:
            if rel:
                children.setdefault(parent_of(rel), []).append(rel)
        stack = [""]
        now_ns = time.time_ns()
        while stack:
            rel = stack.pop()
            path = self.root / rel if rel else self.root
            try:
                mtime = os.stat(path).st_mtime_ns
            except OSError:
                if rel:
                    w.drop_tree(rel)
                else:
                    w.drop_all()
                continue
            if rel in known and known[rel] == mtime and mtime != 0:
                stack.extend(children.get(rel, ()))
                continue
            listed = _list_dir(path)
            stats.listed += 1
            if listed is None:
                continue
            names, subdirs = listed
            if rel and is_run_dir_names(names):  # a container became a run directory
                w.drop_tree(rel)
                w.drop_dir(rel)
                w.put(rel)
                continue
            settled = now_ns - mtime > SETTLE_S * 1e9
            w.set_dir(rel, mtime if settled else 0)
            runs_here = {r for (r,) in c.execute("SELECT rel FROM runs WHERE parent = ?", (rel,))}
            dirs_here = set(children.get(rel, ()))
            present = {_join(rel, n) for n in subdirs}
            for gone in (runs_here | dirs_here) - present:
                w.drop_tree(gone)
                w.drop_run(gone)
                w.drop_dir(gone)
            for child in sorted(present, reverse=True):
                if child in runs_here:
                    continue
                if child in dirs_here:
                    stack.append(child)
                    continue
                if os.path.isfile(self.root / child / runs.RECORD_NAME):  # one stat for most run dirs
                    w.put(child)
                    continue
                sub = _list_dir(self.root / child)
                if sub is None:
                    continue
                if is_run_dir_names(sub[0]):
                    w.put(child)
                else:
                    known.pop(child, None)
                    stack.append(child)

    def _sync_records(self, w: "_Writer", stats: SyncStats, verify_all: bool) -> None:
        """Stat the hot records and a slice of the others; re-read the changed ones."""
        c = self.conn()
        w.flush()
        rows = c.execute("SELECT rid, rel, sig FROM runs WHERE hot = 1").fetchall()
        if verify_all:
            rows += c.execute("SELECT rid, rel, sig FROM runs WHERE hot = 0").fetchall()
        else:
            n = c.execute("SELECT count(*) FROM runs WHERE hot = 0").fetchone()[0]
            k = max(256, math.ceil(n * self.verify_fraction))
            chunk = c.execute("SELECT rid, rel, sig FROM runs WHERE hot = 0 AND rid > ? ORDER BY rid LIMIT ?",
                              (self._verify_cursor, k)).fetchall()
            self._verify_cursor = chunk[-1][0] if len(chunk) == k else 0
            rows += chunk
        for _, rel, sig in rows:
            if rel in w.written:
                continue
            stats.stated += 1
            d = self.root / rel
            now = stat_signature(d / runs.RECORD_NAME)
            if now is not None and now == sig:
                continue
            if now is None:
                listed = _list_dir(d)
                if listed is None:  # gone: its container's listing drops it
                    w.drop_run(rel)
                    continue
                if not is_run_dir_names(listed[0]):  # no longer a run: a container again
                    w.drop_run(rel)
                    w.set_dir(rel, 0)
                    continue
            w.put(rel)

    def put(self, rel: str, entry: Any = None) -> None:
        """Write the run directory ``rel`` into the index now (``entry``: as already read)."""
        w = _Writer(self, SyncStats())
        w.put(rel, entry)
        w.flush()

    def _base_of(self, c: sqlite3.Connection, task: str, checked: set[int]) -> tuple[int, dict[str, Any]] | None:
        """The base config new configs of ``task`` are stored against (None: none yet); ``checked``:
        the bases known to exist in this transaction."""
        b = self._bases.get(task)
        if b is not None and (b[0] in checked or
                              c.execute("SELECT 1 FROM config WHERE cid = ?", (b[0],)).fetchone()):
            checked.add(b[0])
            return b
        self._bases.pop(task, None)
        return None

    def key_id(self, key: str) -> int | None:
        """Return the id of summary key ``key``, or None if no run was indexed with it."""
        kid = self._kids.get(key)
        if kid is None:
            row = self.conn().execute("SELECT kid FROM keys WHERE key = ?", (key,)).fetchone()
            if row is None:
                return None
            kid = self._kids[key] = row[0]
        return kid

    def key_ids(self, c: sqlite3.Connection, keys: Iterable[str]) -> dict[str, int]:
        """Return the ids of summary keys (added to table ``keys`` where new)."""
        new = [k for k in keys if k not in self._kids]
        if new:
            c.executemany("INSERT OR IGNORE INTO keys (key) VALUES (?)", [(k,) for k in new])
            marks = ", ".join("?" * len(new))
            self._kids.update(c.execute(f"SELECT key, kid FROM keys WHERE key IN ({marks})", new).fetchall())
        return self._kids

    def config_scalars(self, cid: int | None) -> dict[str, Any]:
        """Return the scalar leaves (not lists or mappings) of stored config ``cid``, flattened."""
        if cid is None:
            return {}
        c = self.conn()
        row = c.execute("SELECT base FROM config WHERE cid = ?", (cid,)).fetchone()
        if row is None:
            return {}
        out: dict[str, Any] = {}
        for part in ([row[0]] if row[0] is not None else []) + [cid]:
            for k, text, kind in c.execute("SELECT key, text, kind FROM config_kv WHERE cid = ?", (part,)):
                if kind in ("j", "x"):
                    out.pop(k, None)
                else:
                    out[k] = stored_value(text, kind)
        return out

    # -- queries --------------------------------------------------------------------------------------
    def rows(self, sql: str, args: Sequence[Any] = ()) -> list[tuple]:
        """Run a read query on this thread's connection."""
        return self.conn().execute(sql, args).fetchall()


class _Writer:
    """Buffers changes of one sync and writes them in short transactions."""

    def __init__(self, cat: Catalog, stats: SyncStats, progress: bool = False, bulk: bool = False):
        self.cat = cat
        self.bulk = bulk  # a first build: the id search table is filled afterwards, in one pass
        self.stats = stats
        self.ops: list[tuple[str, Any]] = []
        self.written: set[str] = set()  # runs put by this writer
        self.pending = 0                # of which not read yet
        self.progress = progress
        self.t0 = time.monotonic()
        self.last_line = self.t0

    def put(self, rel: str, entry: Any = None) -> None:
        """Write run ``rel`` (read now, or later with the other pending reads unless ``entry``)."""
        self.written.add(rel)
        if entry is not None:
            self.ops.append(("put", row_of(rel, entry, self.cat.listing, self.cat.sort_keys)))
            self.stats.read += 1
        else:
            self.ops.append(("read", rel))
            self.pending += 1

    def _added(self, n: int) -> None:
        self.cat.reads += n
        self.stats.read += n
        if self.progress and time.monotonic() - self.last_line > 2.0:
            self.last_line = time.monotonic()
            rate = self.stats.read / max(self.last_line - self.t0, 1e-9)
            self.cat.log(f"run index: {self.stats.read} records read ({rate:.0f}/s) into {self.cat.path}")

    def drop_run(self, rel: str) -> None:
        self.ops.append(("drop_run", rel))

    def drop_tree(self, rel: str) -> None:
        self.ops.append(("drop_tree", rel))

    def drop_all(self) -> None:
        self.ops.append(("drop_all", None))

    def drop_dir(self, rel: str) -> None:
        self.ops.append(("drop_dir", rel))

    def set_dir(self, rel: str, mtime: int) -> None:
        self.ops.append(("set_dir", (rel, mtime)))

    def flush(self) -> None:
        """Read the pending records and write every buffered change, in order."""
        if not self.ops:
            return
        ops, self.ops, self.pending = self.ops, [], 0
        rels = [arg for op, arg in ops if op == "read"]
        rows = self._rows(rels)
        batch: list[tuple[str, Any]] = []
        for op, arg in ops:
            batch.append(("put", next(rows)) if op == "read" else (op, arg))
            if len(batch) >= BATCH:
                self._write(batch)
                batch = []
        self._write(batch)

    def _rows(self, rels: list[str]) -> Iterator[Row]:
        """The rows of ``rels``, in order: read here, or by worker processes when there are many."""
        root, mk, ls, sk = str(self.cat.root), self.cat.make_entry, self.cat.listing, self.cat.sort_keys
        workers = min(os.cpu_count() or 1, 8)
        if len(rels) < PARALLEL_MIN or workers < 2:
            for rel in rels:
                row = row_of(rel, mk(self.cat.root / rel, self.cat.root), ls, sk)
                self._added(1)  # before the yield: the consumer stops at the last row
                yield row
            return
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor
        from concurrent.futures.process import BrokenProcessPool

        chunks = [rels[i:i + CHUNK] for i in range(0, len(rels), CHUNK)]
        done = 0  # chunks yielded
        try:
            # spawn, not fork: the service has threads (a fork could inherit a held lock)
            with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
                window: deque = deque()  # a few chunks in flight: rows wait in memory only that long
                for i in range(len(chunks)):
                    window.append(pool.submit(read_rows, root, chunks[i], mk, ls, sk))
                    while window and (len(window) > 2 * workers or i == len(chunks) - 1):
                        rows = rows_of(window.popleft().result())
                        done += 1
                        self._added(len(rows))
                        yield from rows
        except (BrokenProcessPool, OSError, RuntimeError) as e:  # e.g. a __main__ that spawn cannot import
            self.cat.log(f"run index: worker processes failed ({type(e).__name__}: {e}); reading in this one")
            for chunk in chunks[done:]:
                rows = rows_of(read_rows(root, chunk, mk, ls, sk))
                self._added(len(rows))
                yield from rows

    def _write(self, batch: list[tuple[str, Any]]) -> None:
        if not batch:
            return
        c = self.cat.conn()
        c.execute("BEGIN IMMEDIATE")
        try:
            self.key_delta: dict[tuple[str, str], int] = {}
            self.base_refs: dict[int, int] = {}  # deltas made against each base in this batch
            self.bases_checked: set[int] = set()
            for op, arg in batch:
                getattr(self, "_" + op)(c, arg)
            c.executemany("UPDATE config SET refs = refs + ? WHERE cid = ?", [(n, b) for b, n in self.base_refs.items()])
            c.executemany("INSERT INTO key_stats VALUES (?, ?, ?) ON CONFLICT (task, key) DO UPDATE "
                          "SET n = n + excluded.n", [(t, k, n) for (t, k), n in self.key_delta.items() if n])
            c.execute("COMMIT")
        except BaseException:
            c.execute("ROLLBACK")
            raise

    # the writes (inside a transaction)
    def _remove(self, c: sqlite3.Connection, where: str, args: list[Any], replaced: bool = False) -> None:
        for rid, task, cid in c.execute(f"SELECT rid, task, cid FROM runs WHERE {where}", args).fetchall():
            (numeric,) = c.execute("SELECT numeric FROM runs WHERE rid = ?", (rid,)).fetchone()
            for key in orjson.loads(numeric):
                tk = (task or "", key)
                self.key_delta[tk] = self.key_delta.get(tk, 0) - 1
            c.execute("DELETE FROM metric WHERE rid = ?", (rid,))
            c.execute("DELETE FROM param WHERE rid = ?", (rid,))
            c.execute("DELETE FROM run_ids WHERE rowid = ?", (rid,))
            c.execute("DELETE FROM listing WHERE rid = ?", (rid,))
            if cid is not None:
                c.execute("UPDATE config SET refs = refs - 1 WHERE cid = ?", (cid,))
            c.execute("DELETE FROM runs WHERE rid = ?", (rid,))
            self.stats.removed += not replaced

    def _drop_run(self, c: sqlite3.Connection, rel: str) -> None:
        self._remove(c, "rel = ?", [rel])

    def _drop_tree(self, c: sqlite3.Connection, rel: str) -> None:
        cond, args = _under(rel)
        self._remove(c, cond, args)
        c.execute(f"DELETE FROM dirs WHERE {cond}", args)

    def _drop_all(self, c: sqlite3.Connection, _: Any) -> None:
        self._remove(c, "1", [])
        c.execute("DELETE FROM dirs")

    def _collect(self, c: sqlite3.Connection, _: Any) -> None:
        while True:  # a delta holds a reference to its base
            unused = c.execute("SELECT cid, base FROM config WHERE refs <= 0").fetchall()
            if not unused:
                break
            for cid, base in unused:
                c.execute("DELETE FROM config_kv WHERE cid = ?", (cid,))
                c.execute("DELETE FROM config WHERE cid = ?", (cid,))
                if base is not None:
                    c.execute("UPDATE config SET refs = refs - 1 WHERE cid = ?", (base,))
                self.cat._bases = {t: b for t, b in self.cat._bases.items() if b[0] != cid}
        c.execute("DELETE FROM key_stats WHERE n <= 0")

    def _drop_dir(self, c: sqlite3.Connection, rel: str) -> None:
        c.execute("DELETE FROM dirs WHERE rel = ?", (rel,))

    def _set_dir(self, c: sqlite3.Connection, arg: tuple[str, int]) -> None:
        c.execute("INSERT OR REPLACE INTO dirs VALUES (?, ?)", arg)

    def _put(self, c: sqlite3.Connection, row: Row) -> None:
        self._remove(c, "rel = ?", [row.rel], replaced=True)
        cid = self._config_id(c, row) if row.config_hash else None
        rid = c.execute(INSERT_RUN, (*row.values, cid, dumps(row.numeric))).lastrowid
        c.execute("INSERT INTO listing VALUES (?, ?)", (rid, row.listing))
        if not self.bulk:
            c.execute("INSERT INTO run_ids (rowid, id) VALUES (?, ?)", (rid, row.values[2]))
        kid = self.cat.key_ids(c, [k for k, _, _ in row.metrics])
        c.executemany("INSERT INTO metric VALUES (?,?,?,?)",
                      [(rid, kid[k], num, text) for k, text, num in row.metrics])
        for k in row.numeric:
            tk = (row.task, k)
            self.key_delta[tk] = self.key_delta.get(tk, 0) + 1
        c.executemany("INSERT OR REPLACE INTO param VALUES (?,?,?,?)", [(rid, *p) for p in row.params])

    def _config_id(self, c: sqlite3.Connection, row: Row) -> int:
        """Return the id of the row's config (stored now if new: as a delta from the base config of
        runs of its task where that is small, else as a new base)."""
        h, task = row.config_hash, row.task
        found = c.execute("SELECT cid FROM config WHERE hash = ?", (h,)).fetchone()
        if found:
            c.execute("UPDATE config SET refs = refs + 1 WHERE cid = ?", (found[0],))
            return found[0]
        config = orjson.loads(row.config_json or "{}")
        base = self.cat._base_of(c, task, self.bases_checked)
        if base is not None:
            bcid, bconfig = base
            delta = [(k, *(value_columns(v) if v is not ABSENT else (None, "", "x")))
                     for k, v in diff_leaves(config, bconfig)]
            if len(delta) <= 8 or len(delta) <= sum(1 for _ in flat_leaves(config)) // 4:
                cid = c.execute("INSERT INTO config (hash, base, refs) VALUES (?, ?, 1)", (h, bcid)).lastrowid
                self.base_refs[bcid] = self.base_refs.get(bcid, 0) + 1
                c.executemany("INSERT INTO config_kv VALUES (?,?,?,?,?)", [(cid, *d) for d in delta])
                return cid
        cid = c.execute("INSERT INTO config (hash, base, refs) VALUES (?, NULL, 1)", (h,)).lastrowid
        c.executemany("INSERT INTO config_kv VALUES (?,?,?,?,?)",
                      [(cid, k, *value_columns(v)) for k, v in flat_leaves(config)])
        self.cat._bases[task] = (cid, config)
        return cid










def default_index_path(root: Path, cache_dir: Path | None = None) -> Path:
    """Return where the index of ``root`` lives: beside the records if the directory is writable,
    else under ``cache_dir`` (or the user cache) named by a hash of the root's path."""
    if os.access(root, os.W_OK | os.X_OK):
        return root / INDEX_NAME
    base = cache_dir or Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "sdfrecon" / "index"
    h = hashlib.blake2b(str(root).encode(), digest_size=8).hexdigest()
    return Path(base) / f"{h}.sqlite"
