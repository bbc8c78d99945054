"""SQL over the run index (:mod:`service.catalog`): a page of the runs list (filters, sort,
paging), the list page's facets, and the rows of the sweeps.

Semantics are those the in-memory list had, now in SQL: a run is shown ``interrupted`` when its
record says ``running`` and its heartbeat (else its start) is older than the staleness limit;
a parameter filter matches an override or a value of the resolved config (numbers compared
numerically; Hydra resolves an override into the config, so the two agree); sorting is by a built-in field or any summary leaf, numbers before text, and runs
without the value always last (by id).
"""
from __future__ import annotations

import orjson
from dataclasses import dataclass
from typing import Any, Sequence

from service.catalog import Catalog
from service.index_rows import match_alternatives

BUILTIN_SORTS = ("started_at", "ended_at", "wall_time_s", "id", "task", "scene", "status")
_BUILTIN_COLUMNS = {"started_at": "r.started_ts", "ended_at": "r.ended_ts", "wall_time_s": "r.wall_time_s",
                    "id": "r.id", "task": "r.task", "scene": "r.scene"}
_ORDER_INDEX = {"started_at": "runs_started", "ended_at": "runs_ended", "wall_time_s": "runs_wall",
                "id": "runs_id", "task": "runs_task", "scene": "runs_scene"}
"""The index that yields the runs in the order of each built-in sort (service/catalog.py)."""
SCAN_ROWS = 20_000
"""A page of a filtered list is read by walking the sort's index in order while that visits at
most about this many runs (else the filter's own index picks the rows and they are sorted)."""
_STALE = "(COALESCE(r.beat_ts, r.started_ts) IS NULL OR :now - COALESCE(r.beat_ts, r.started_ts) > :stale)"
"""A heartbeat (else the start) older than the staleness limit (RunEntry.effective_status)."""
STATUS_SQL = f"(CASE WHEN r.status = 'running' AND {_STALE} THEN 'interrupted' ELSE r.status END)"
"""The status a run is shown with (:meth:`service.index.RunEntry.effective_status`)."""


@dataclass(frozen=True)
class Where:
    """The filters of a runs query (every given field must match; values within one field: any)."""

    tasks: tuple[str, ...] = ()
    scenes: tuple[str, ...] = ()
    statuses: tuple[str, ...] = ()
    sweeps: tuple[str, ...] = ()
    params: tuple[tuple[str, Any], ...] = ()
    q: str | None = None


class _Args:
    """Named SQL arguments, numbered as they are added."""

    def __init__(self, now: float, stale_after_s: float):
        self.values: dict[str, Any] = {"now": now, "stale": stale_after_s}

    def add(self, v: Any) -> str:
        name = f"a{len(self.values)}"
        self.values[name] = v
        return ":" + name

    def many(self, vs: Sequence[Any]) -> str:
        return ", ".join(self.add(v) for v in vs)

    def matching(self, select: str, table: str, key: str, want: Any, extra: str = "") -> str:
        """``SELECT <select> FROM <table> WHERE key = <key> AND <column> = <value>`` for each way a
        stored value can equal ``want`` (:func:`match_alternatives`), joined by UNION ALL."""
        return " UNION ALL ".join(f"SELECT {select} FROM {table} WHERE key = {key}{extra} AND {col} = {self.add(v)}"
                                  for col, v in match_alternatives(want))


_SHOWN = {  # the runs shown with each status, as conditions on the stored one (an index can serve them)
    "completed": "r.status = 'completed'", "failed": "r.status = 'failed'", "error": "r.status = 'error'",
    "running": f"(r.status = 'running' AND NOT {_STALE})",
    "interrupted": f"(r.status = 'interrupted' OR (r.status = 'running' AND {_STALE}))"}
_STORED = {"completed": ("completed",), "failed": ("failed",), "error": ("error",), "running": ("running",),
           "interrupted": ("interrupted", "running")}
SHOWN_STATUSES = tuple(sorted(_SHOWN))


def _param_rids(key: str, want: Any, a: _Args) -> str:
    """SELECT of the runs with an override ``key`` equal to ``want``, or whose resolved config's
    value at ``key`` is (the config's own row, else its base's where the delta does not name it)."""
    k = a.add(key)
    own = a.matching("cid", "config_kv", k, want, " AND kind != 'x'")
    inherited = (f"SELECT cf.cid FROM config cf WHERE cf.base IN ({a.matching('cid', 'config_kv', k, want)})"
                 f" AND NOT EXISTS (SELECT 1 FROM config_kv d WHERE d.cid = cf.cid AND d.key = {k})")
    return (f"{a.matching('rid', 'param', k, want)} UNION ALL "
            f"SELECT r.rid FROM runs r WHERE r.cid IN ({own} UNION ALL {inherited})")


def _pick(cat: Catalog, params: Sequence[tuple[str, Any]], now: float, stale_after_s: float) -> str:
    """Find the runs passing every parameter filter once, into this connection's temporary table
    ``picked`` (the count and the page then look runs up there instead of evaluating the filters
    twice); return the condition that selects them."""
    c = cat.conn()
    c.execute("CREATE TEMP TABLE IF NOT EXISTS picked (rid INTEGER PRIMARY KEY)")
    c.execute("DELETE FROM temp.picked")
    for i, (key, want) in enumerate(params):
        a = _Args(now, stale_after_s)
        found = _param_rids(key, want, a)
        if i == 0:
            c.execute(f"INSERT OR IGNORE INTO temp.picked {found}", a.values)
        else:
            c.execute(f"DELETE FROM temp.picked WHERE rid NOT IN ({found})", a.values)
    return "r.rid IN (SELECT rid FROM temp.picked)"


def _where(w: Where, a: _Args, picked: str | None = None) -> str:
    """The SQL condition of ``w`` (``picked``: the condition :func:`_pick` returned for its
    parameter filters)."""
    parts = []
    if w.tasks:
        parts.append(f"r.task IN ({a.many(w.tasks)})")
    if w.scenes:
        parts.append(f"r.scene IN ({a.many(w.scenes)})")
    if w.statuses:
        wanted = [s for s in dict.fromkeys(w.statuses) if s in _SHOWN]
        stored = sorted({x for s in wanted for x in _STORED[s]})
        # the leading IN lets the status index pick the rows; the rest decides staleness
        parts.append(f"(r.status IN ({a.many(stored)}) AND ({' OR '.join(_SHOWN[s] for s in wanted)}))"
                     if wanted else "0")
    if w.sweeps:
        names = a.many(w.sweeps)
        parts.append(f"(r.sweep_id IN ({names}) OR r.sweep_name IN ({names}))")
    if w.q:
        if "\x00" in w.q:  # no run id holds a NUL, and FTS5 refuses one in a phrase
            parts.append("0")
        elif len(w.q) >= 3:  # the trigram table finds substrings of three characters or more
            phrase = a.add('"' + w.q.replace('"', '""') + '"')
            parts.append(f"r.rid IN (SELECT rowid FROM run_ids WHERE run_ids MATCH {phrase})")
        else:
            parts.append(f"instr(r.id_lower, {a.add(w.q.lower())}) > 0")
    if w.params:
        if picked is None:
            raise ValueError("parameter filters are picked first (_pick)")
        parts.append(picked)
    return " AND ".join(parts) if parts else "1"


def _parts(cat: Catalog, sort: str, descending: bool, a: _Args) -> list[tuple[str, str, str]]:
    """Return the parts a sorted list is made of, in order, as ``(join, condition, order by)``:
    the runs with a number for the sort key, those with a text, those without (always last, by
    id). Each part is ordered by an index where one exists (``runs(started_ts, id)``,
    ``metric(kid, num)``), so a page costs what it shows, not a sort of every run."""
    d = "DESC" if descending else "ASC"
    if sort == "status":  # one part a status, in the order of their names
        order = SHOWN_STATUSES[::-1] if descending else SHOWN_STATUSES
        return [("", _SHOWN[st], f"r.id {d}") for st in order]
    if sort in _BUILTIN_COLUMNS:
        col = _BUILTIN_COLUMNS[sort]
        return [("", f"{col} IS NOT NULL", f"{col} {d}, r.id {d}"), ("", f"{col} IS NULL", "r.id ASC")]
    key = sort.removeprefix("summary.")
    if key not in cat.sort_keys:  # not kept as rows: read from the listings (a scan)
        exact = a.add('$.summary."' + key.replace('"', '\\"') + '"')
        nested = a.add("$.summary." + ".".join('"' + p.replace('"', '\\"') + '"' for p in key.split(".")))
        tp = f"COALESCE(json_type(l.data, {exact}), json_type(l.data, {nested}))"
        v = f"COALESCE(json_extract(l.data, {exact}), json_extract(l.data, {nested}))"
        grp = f"(CASE WHEN {tp} IN ('integer', 'real') THEN 0 WHEN {tp} = 'text' THEN 1 ELSE 2 END)"
        return [("JOIN listing l ON l.rid = r.rid", "1",
                 f"({grp} = 2), {grp} {d}, (CASE WHEN {grp} < 2 THEN {v} END) {d}, "
                 f"(CASE WHEN {grp} = 2 THEN r.id END) ASC, r.id {d}")]
    kid = cat.key_id(key)
    if kid is None:  # no run has it
        return [("", "1", "r.id ASC")]
    k = a.add(kid)
    numbers = (f"JOIN metric ms ON ms.rid = r.rid AND ms.kid = {k} AND ms.num IS NOT NULL", "1",
               f"ms.num {d}, r.id {d}")
    texts = (f"JOIN metric ms ON ms.rid = r.rid AND ms.kid = {k} AND ms.text IS NOT NULL", "1",
             f"ms.text {d}, r.id {d}")
    missing = ("", f"NOT EXISTS (SELECT 1 FROM metric mx WHERE mx.rid = r.rid AND mx.kid = {k})", "r.id ASC")
    return [texts, numbers, missing] if descending else [numbers, texts, missing]


def _page(cat: Catalog, what: str, w: Where, sort: str, descending: bool, limit: int, offset: int,
          a: _Args, total: int | None = None, picked: str | None = None) -> list[tuple]:
    """Rows ``what`` of the page [offset, offset + limit) of the runs matching ``w`` (``total`` of
    them, where known), sorted: each part fetched in turn, a part counted only when the page runs
    past it."""
    where = _where(w, a, picked)
    out: list[tuple] = []
    skip = offset
    parts = _parts(cat, sort, descending, a)
    # the planner's statistics are sampled: where the matching runs are many, walk the sort's index
    # (a page then visits about (offset + limit) * all / matching runs) rather than sort them all
    hint = ""
    if sort in _ORDER_INDEX and total and where != "1":
        n = cat.n_runs()
        if (offset + limit) * n / total <= SCAN_ROWS:
            hint = f"INDEXED BY {_ORDER_INDEX[sort]}"
    for i, (join, cond, order) in enumerate(parts):
        need = limit - len(out)
        rows = cat.rows(f"SELECT {what} FROM runs r {hint if i == 0 else ''} {join} WHERE {where} AND {cond} "
                        f"ORDER BY {order} LIMIT {a.add(int(need))} OFFSET {a.add(int(skip))}", a.values)
        out += rows
        if len(out) >= limit or i == len(parts) - 1:
            break
        if skip:
            n = cat.rows(f"SELECT count(*) FROM runs r {join} WHERE {where} AND {cond}", a.values)[0][0]
            skip = max(0, skip - n)
    return out


@dataclass(frozen=True)
class Listed:
    """A run of a page: its listing fields (as stored) and the status it is shown with."""

    listing: dict[str, Any]
    status: str


def select(cat: Catalog, w: Where, sort: str, descending: bool, limit: int, offset: int, *,
           now: float, stale_after_s: float) -> tuple[int, list[Listed]]:
    """Return ``(number of matching runs, the page [offset, offset + limit) of them, sorted)``."""
    picked = _pick(cat, w.params, now, stale_after_s) if w.params else None
    a = _Args(now, stale_after_s)
    total = cat.rows(f"SELECT count(*) FROM runs r WHERE {_where(w, a, picked)}", a.values)[0][0]
    if total <= offset:
        return total, []
    rows = _page(cat, f"r.rid, {STATUS_SQL}", w, sort, descending, limit, offset, a, total, picked)
    if not rows:
        return total, []
    data = dict(cat.rows(f"SELECT rid, data FROM listing WHERE rid IN ({', '.join('?' * len(rows))})",
                         [rid for rid, _ in rows]))
    return total, [Listed(orjson.loads(data[rid]), status) for rid, status in rows]


def select_rels(cat: Catalog, w: Where, sort: str, descending: bool, limit: int, *,
                now: float, stale_after_s: float) -> list[str]:
    """Return the run directories (``rel``) of the first ``limit`` matching runs, sorted."""
    picked = _pick(cat, w.params, now, stale_after_s) if w.params else None
    return [r for (r,) in _page(cat, "r.rel", w, sort, descending, limit, 0, _Args(now, stale_after_s),
                                picked=picked)]


# -- facets of the list page -------------------------------------------------------------------------
def distinct(cat: Catalog, column: str) -> list[str]:
    """Return the distinct non-null values of ``task``, ``scene`` or ``sweep_id``, sorted."""
    if column not in ("task", "scene", "sweep_id"):
        raise ValueError(column)
    return [v for (v,) in cat.rows(f"SELECT DISTINCT {column} FROM runs WHERE {column} IS NOT NULL "
                                   f"ORDER BY {column}")]


def tasks_of(cat: Catalog, w: Where, *, now: float, stale_after_s: float) -> list[str | None]:
    """Return the tasks (None: runs without one) of the runs matching ``w``."""
    picked = _pick(cat, w.params, now, stale_after_s) if w.params else None
    a = _Args(now, stale_after_s)
    return [t for (t,) in cat.rows(f"SELECT DISTINCT r.task FROM runs r WHERE {_where(w, a, picked)}", a.values)]


def key_counts(cat: Catalog, tasks: Sequence[str | None]) -> dict[str, int]:
    """Return ``{summary key: number of runs holding a number there}`` over the runs of ``tasks``."""
    names = [t or "" for t in tasks]
    if not names:
        return {}
    marks = ", ".join("?" * len(names))
    return dict(cat.rows(f"SELECT key, sum(n) FROM key_stats WHERE task IN ({marks}) AND n > 0 "
                         "GROUP BY key ORDER BY key", names))


# -- sweeps ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SweepRow:
    """One job of a sweep as the index holds it."""

    sweep_id: str
    sweep_name: str | None
    status: str
    started_ts: float | None
    started_at: str | None
    params: dict[str, Any]
    cid: int | None


def sweep_rows(cat: Catalog, *, now: float, stale_after_s: float, sweep_id: str | None = None) -> list[SweepRow]:
    """Return the jobs of every sweep (or of ``sweep_id``), by sweep then directory."""
    a = _Args(now, stale_after_s)
    cond = f"r.sweep_id = {a.add(sweep_id)}" if sweep_id is not None else "r.sweep_id IS NOT NULL"
    rows = cat.rows(f"SELECT r.sweep_id, r.sweep_name, {STATUS_SQL}, r.started_ts, "
                    f"r.started_at, r.params, r.cid FROM runs r WHERE {cond} "
                    "ORDER BY r.sweep_id, r.rel", a.values)
    return [SweepRow(sid, name, st, ts, at, orjson.loads(params), cid)
            for sid, name, st, ts, at, params, cid in rows]


def sweep_rels(cat: Catalog, sweep_id: str) -> list[str]:
    """Return the run directories of sweep ``sweep_id``."""
    return [r for (r,) in cat.rows("SELECT rel FROM runs WHERE sweep_id = ? ORDER BY rel", (sweep_id,))]
