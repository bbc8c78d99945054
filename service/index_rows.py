"""What the run index stores of one run, derived from its record: the row (:class:`Row`, built by
:func:`row_of`, in worker processes during a build), values as their ``(num, text, kind)``
columns and how a wanted value matches them, the summary's sortable leaves, and a config as its
differences from a base config. Pure functions of the entry; :mod:`service.catalog` writes them.
"""
from __future__ import annotations

import hashlib
import json
import math
import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping

import orjson


def dumps(obj: Any, sort_keys: bool = False) -> str:
    """Return ``obj`` as JSON text (orjson: several times the standard library's speed; the
    standard library for what orjson refuses, such as integers past 64 bits)."""
    try:
        return orjson.dumps(obj, option=orjson.OPT_SORT_KEYS if sort_keys else 0).decode()
    except TypeError:
        return json.dumps(obj, sort_keys=sort_keys, default=str)


def value_columns(v: Any) -> tuple[float | None, str, str]:
    """Return ``(num, text, kind)`` of a parameter or metric value as the index stores it.

    ``num`` is set for real numbers (not bools); ``text`` is the string itself for strings and the
    JSON text of anything else (``true``, ``null``, ``[0, 3, 2]``); ``kind`` is ``n`` (number),
    ``s`` (string), ``b`` (bool), ``z`` (null) or ``j`` (a list or mapping)."""
    t = type(v)
    if t is str:
        return None, v, "s"
    if t is float:  # repr is json.dumps' text of a finite float
        return (v, repr(v), "n") if math.isfinite(v) else (None, json.dumps(v), "n")
    if t is int:
        return float(v), str(v), "n"
    if isinstance(v, bool):
        return None, "true" if v else "false", "b"
    if isinstance(v, (int, float)):
        f = float(v)
        return (f if math.isfinite(f) else None), json.dumps(v), "n"
    if isinstance(v, str):
        return None, str(v), "s"
    if v is None:
        return None, "null", "z"
    return None, json.dumps(v, sort_keys=True, default=str), "j"


def stored_value(text: str, kind: str) -> Any:
    """Return the Python value of a stored ``(text, kind)`` (the inverse of :func:`value_columns`)."""
    if kind == "s":
        return text
    try:
        return json.loads(text)
    except ValueError:
        return text


def match_alternatives(want: Any) -> list[tuple[str, Any]]:
    """Return ``[(column, value), ...]``: a stored value equals ``want`` the way
    :func:`service.index.values_equal` compares (numbers numerically, a string against the text of
    a value) when any one of these columns holds its value. One column each, so that each
    alternative is one index search, not a scan of the key's rows."""
    num, text, kind = value_columns(want)
    if kind == "n" and num is not None:
        return [("num", num), ("text", str(want))]
    if kind == "s":
        try:
            f = float(want)
        except ValueError:
            return [("text", text)]
        return [("text", text), ("num", f)] if math.isfinite(f) else [("text", text)]
    return [("text", text)]


def parent_of(rel: str) -> str:
    return rel.rpartition("/")[0]


@dataclass(frozen=True)
class Row:
    """What the index stores of one run, derived from its entry (:func:`row_of`; picklable, so
    worker processes can read records while the main process writes)."""

    rel: str
    values: tuple          # the ``runs`` columns of _RUN_COLUMNS
    listing: str           # the listing fields as JSON
    metrics: list[tuple]   # (key, text, num) of the summary's text and numeric leaves at the sort keys
    numeric: list[str]     # the summary's keys holding a number (all of them: the list page's columns)
    params: list[tuple]    # (key, num, text) of the overrides
    task: str
    config_hash: str | None
    config_json: str | None   # the config as JSON, sorted keys (its leaves are stored once, when new)


_RUN_COLUMNS = ("rel", "parent", "id", "id_lower", "record_id", "sig", "task", "scene", "status",
                "started_ts", "ended_ts", "beat_ts", "wall_time_s", "sweep_id", "sweep_name", "params",
                "started_at", "hot")


INSERT_RUN = (f"INSERT INTO runs ({', '.join(_RUN_COLUMNS)}, cid, numeric) "
               f"VALUES ({', '.join('?' * (len(_RUN_COLUMNS) + 2))})")


def row_of(rel: str, e: Any, listing: Callable[[Any], dict[str, Any]], sort_keys: frozenset[str]) -> Row:
    """Return the :class:`Row` of run directory ``rel`` read as entry ``e`` (summary leaves kept as
    rows for the keys of ``sort_keys``)."""
    hot = e.status == "running" or e.record is None or e.status == "error"
    values = (rel, parent_of(rel), e.id, e.id.lower(), e.record_id if e.record_id != e.id else None,
              e.signature, e.task, e.scene, e.status, e.started_ts, e.ended_ts, e.heartbeat_ts,
              e.wall_time_s, e.sweep_id, e.sweep_name, dumps(e.params, sort_keys=True), e.started_at, int(hot))
    leaves: list[tuple] = []
    _summary_leaves(e.summary, "", leaves)
    metrics = [m for m in leaves if m[0] in sort_keys]
    numeric = [m[0] for m in leaves if m[2] is not None]
    params = [(k, *value_columns(v)[:2]) for k, v in e.params.items()]
    h = text = None
    if e.config:
        text = dumps(e.config, sort_keys=True)
        h = hashlib.blake2b(text.encode(), digest_size=16).hexdigest()
    return Row(rel, values, dumps(listing(e)), metrics, numeric, params, e.task or "", h, text)


def read_rows(root: str, rels: list[str], make_entry: Callable[[Path, Path], Any],
               listing: Callable[[Any], dict[str, Any]], sort_keys: frozenset[str]) -> bytes:
    """Read the runs ``rels`` under ``root`` into rows, pickled (in a worker process: one object
    crosses the pipe, not thousands)."""
    r = Path(root)
    return pickle.dumps([row_of(rel, make_entry(r / rel, r), listing, sort_keys) for rel in rels], protocol=5)


def rows_of(packed: bytes) -> list[Row]:
    return pickle.loads(packed)


ABSENT = object()


def diff_leaves(new: dict[str, Any], base: dict[str, Any], prefix: str = "") -> Iterator[tuple[str, Any]]:
    """Yield ``(flat key, leaf of new)`` where the flattened leaves of ``new`` differ from those of
    ``base``, and ``(flat key, ABSENT)`` for base's leaves that ``new`` lacks. Equal subtrees are
    skipped whole (one C-level comparison), so a sweep job's config costs its few changes."""
    for k, v in new.items():
        key = f"{prefix}{k}"
        b = base.get(k, ABSENT)
        v_tree, b_tree = type(v) is dict and bool(v), type(b) is dict and bool(b)
        if v_tree and b_tree:
            if v != b:
                yield from diff_leaves(v, b, key + ".")
            continue
        if v_tree:
            yield from flat_leaves(v, key + ".")
        elif not (type(v) is type(b) and v == b):
            yield key, v
        if b_tree:
            yield from ((bk, ABSENT) for bk, _ in flat_leaves(b, key + "."))
        elif v_tree and b is not ABSENT:
            yield key, ABSENT
    for k, b in base.items():
        if k not in new:
            key = f"{prefix}{k}"
            if type(b) is dict and b:
                yield from ((bk, ABSENT) for bk, _ in flat_leaves(b, key + "."))
            else:
                yield key, ABSENT


def _summary_leaves(obj: dict[str, Any], prefix: str, out: list[tuple]) -> None:
    """Append ``(flat key, text, num)`` of the text and finite numeric leaves of a summary."""
    for k, v in obj.items():
        t = type(v)
        if t is float:
            if math.isfinite(v):
                out.append((prefix + k, None, v))
        elif t is int:
            out.append((prefix + k, None, float(v)))
        elif t is str:
            out.append((prefix + k, v, None))
        elif t is dict:
            if v:
                _summary_leaves(v, f"{prefix}{k}.", out)
        elif isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
            out.append((prefix + k, None, float(v)))
        elif isinstance(v, str):
            out.append((prefix + k, str(v), None))


def flat_leaves(obj: Any, prefix: str = "") -> Iterator[tuple[str, Any]]:
    """Yield ``("a.b.c", leaf)`` of a nested mapping (lists and empty mappings are leaves; nothing
    for what is not a mapping)."""
    if not isinstance(obj, Mapping):
        return
    for k, v in obj.items():
        key = f"{prefix}{k}"
        if (type(v) is dict or isinstance(v, Mapping)) and v:
            yield from flat_leaves(v, key + ".")
        else:
            yield key, v
