"""Finding run directories: every run under a runs root (a sweep on a cluster, or all of ``runs/``),
including those whose record is missing or was never completed, and the jobs of one sweep.

Standard library only, like the rest of :mod:`sdfrecon.records` (the results service lists runs
through it).
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Iterable, Iterator

from sdfrecon.records.runs import METRICS_NAME, RECORD_NAME, RunInfo, read_run


def iter_run_dirs(runs_root: str | os.PathLike) -> Iterator[Path]:
    """Yield every directory under ``runs_root`` that holds a ``run.json``."""
    root = Path(runs_root)
    if not root.is_dir():
        return
    for path in sorted(root.rglob(RECORD_NAME)):
        yield path.parent


def list_runs(runs_root: str | os.PathLike) -> list[RunInfo]:
    """Read all runs under ``runs_root`` (sorted by directory path)."""
    return [read_run(d, runs_root) for d in iter_run_dirs(runs_root)]


# Files whose presence marks a directory as a run directory even when it has no (readable) record:
# the metrics log, Hydra's per-job ``.hydra/`` folder, or a temporary file of an interrupted
# atomic write of ``run.json``.
RUN_MARKERS = (RECORD_NAME, METRICS_NAME, ".hydra")


def is_run_dir_names(names: Iterable[str]) -> bool:
    """Return whether a directory holding the entries ``names`` is a run directory (a mark of
    :data:`RUN_MARKERS`, or the temporary file of an interrupted atomic write of the record)."""
    names = set(names)
    return any(m in names for m in RUN_MARKERS) or \
        any(n.startswith(f".{RECORD_NAME}.") and n.endswith(".tmp") for n in names)


def list_dir(path: str | os.PathLike) -> tuple[list[str], list[str]] | None:
    """Return ``(every entry's name, the names of the visible subdirectories that are not symbolic
    links)`` of ``path``, or None if it cannot be listed."""
    try:
        with os.scandir(path) as it:
            entries = list(it)
    except OSError:
        return None
    subdirs = []
    for e in entries:
        try:
            if not e.name.startswith(".") and e.is_dir(follow_symlinks=False):
                subdirs.append(e.name)
        except OSError:
            continue
    return [e.name for e in entries], subdirs


def scan_run_dirs(runs_root: str | os.PathLike) -> Iterator[Path]:
    """Yield every run directory under ``runs_root`` in sorted path order.

    A run directory holds ``run.json`` or, if its record is missing or was never completed,
    another mark of a run (``metrics.jsonl``, ``.hydra/``, a ``.run.json.*.tmp`` file), so that a
    reader can list it with an error status (:func:`read_run`). The search does not descend into
    run directories, hidden directories or symbolic links to directories, and never yields the
    root itself.
    """
    root = Path(runs_root)
    if not root.is_dir():
        return
    stack = [root]
    while stack:
        d = stack.pop()
        listed = list_dir(d)
        if listed is None:
            continue
        names, subdirs = listed
        if d != root and is_run_dir_names(names):
            yield d
            continue
        stack.extend(d / name for name in sorted(subdirs, reverse=True))


def sweep_jobs(sweep_dir: str | os.PathLike) -> list[dict[str, Any]]:
    """Return the run records (``run.json`` as dicts, with ``_dir`` added) of the jobs directly
    under ``sweep_dir``, in job order; a job directory without a readable record is returned as
    ``{"status": "missing", ...}`` so it is not silently dropped."""
    root = Path(sweep_dir)
    out = []
    for d in sorted((p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")),
                    key=lambda p: (not p.name.isdigit(), int(p.name) if p.name.isdigit() else 0, p.name)):
        if d.name in ("report", ".hydra"):
            continue
        rec_path = d / "run.json"
        try:
            rec = json.loads(rec_path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            if not any(d.iterdir()):
                continue
            rec = {"status": "missing", "error": {"type": "MissingRecord",
                                                   "message": f"{rec_path}: no run record"}}
        except (OSError, ValueError) as e:
            rec = {"status": "missing", "error": {"type": type(e).__name__,
                                                   "message": f"{rec_path}: unreadable record: {e}"}}
        rec["_dir"] = str(d)
        out.append(rec)
    return out
