"""Run records: one directory per run holding ``run.json``, ``metrics.jsonl`` and artifacts.

This module is the single reader and writer of run records (its files are written by
:mod:`sdfrecon.records.atomic`; :mod:`sdfrecon.records.scan` finds the run directories). It imports
no torch (and nothing heavier than the standard library) so that the results service can reuse it.

Layout of a run directory::

    run.json        the record (id, task, status, overrides, config, git, times, summary, artifacts)
    metrics.jsonl   one JSON object per logged step
    <artifacts>     PNG, GIF, PLY ... listed in run.json with paths relative to the run directory
"""
from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
import traceback as tb
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Mapping

import orjson

from sdfrecon.records.atomic import _json_default, _sanitize, atomic_write_json, atomic_write_text

RECORD_NAME = "run.json"
METRICS_NAME = "metrics.jsonl"
STATUSES = ("running", "completed", "failed", "interrupted")
SCHEMA_VERSION = 1
EXPORTS_NAME = "export"
"""The folder of a run directory that holds its exports (``task=export``), one record each:
``<run>/export/<YYYYmmdd-HHMMSS>/run.json``. They belong to their run: a scan of the runs never
descends into a run directory, so they are listed on their run's page, not as runs."""


def utc_now() -> str:
    """Return the current time as an ISO-8601 UTC string with microseconds."""
    return datetime.now(timezone.utc).isoformat(timespec="microseconds")


def ray_node() -> dict[str, str] | None:
    """The Ray node this process runs on (``id``, ``ip``) when it is a Ray worker — several nodes
    of one cluster may share a host name — else None. Ray is never imported here."""
    ray = sys.modules.get("ray")
    if ray is None:
        return None
    try:
        if not ray.is_initialized():
            return None
        ctx = ray.get_runtime_context()
        return {"id": str(ctx.get_node_id()), "ip": str(ray.util.get_node_ip_address())}
    except Exception:  # an old or partial Ray: the host name still says where it ran
        return None


def git_revision(cwd: str | os.PathLike | None = None) -> dict[str, Any]:
    """Return ``{"commit": sha or None, "dirty": bool or None}`` for the repository at ``cwd``."""
    cwd = Path(cwd) if cwd else Path(__file__).resolve().parent
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True,
                             text=True, timeout=5)
        if sha.returncode != 0:
            return {"commit": None, "dirty": None}
        status = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                                cwd=cwd, capture_output=True, text=True, timeout=5)
        return {"commit": sha.stdout.strip(), "dirty": bool(status.stdout.strip())}
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}


def run_id_for(run_dir: Path, runs_root: Path) -> str:
    """Return the id of a run: its directory relative to the runs root, '/' replaced by '--'."""
    try:
        rel = run_dir.resolve().relative_to(runs_root.resolve())
    except ValueError:
        rel = Path(run_dir.name)
    return "--".join(rel.parts)


class RunRecord:
    """Writer of one run's record. Every change of ``run.json`` is written atomically."""

    def __init__(self, run_dir: str | os.PathLike, data: dict[str, Any]):
        self.dir = Path(run_dir)
        self.data = data
        self._t0 = time.monotonic()

    # -- creation -------------------------------------------------------------------------
    @classmethod
    def create(cls, run_dir: str | os.PathLike, *, task: str, runs_root: str | os.PathLike,
               overrides: list[str] | None = None, config: Mapping[str, Any] | None = None,
               scene: str | None = None, sweep: Mapping[str, Any] | None = None) -> "RunRecord":
        """Create ``run_dir`` (if needed) and write a ``running`` record; return its writer."""
        run_dir = Path(run_dir)
        run_dir.mkdir(parents=True, exist_ok=True)
        if not os.access(run_dir, os.W_OK):
            raise PermissionError(f"run directory {run_dir} is not writable")
        data: dict[str, Any] = {
            "schema": SCHEMA_VERSION,
            "id": run_id_for(run_dir, Path(runs_root)),
            "task": task,
            "scene": scene,
            "status": "running",
            "overrides": list(overrides or []),
            "config": dict(config or {}),
            "sweep": dict(sweep) if sweep else None,
            "git": git_revision(),
            "host": socket.gethostname(),
            "node": ray_node(),
            "pid": os.getpid(),
            "started_at": utc_now(),
            "heartbeat_at": utc_now(),
            "ended_at": None,
            "wall_time_s": None,
            "summary": {},
            "artifacts": [],
            "error": None,
        }
        rec = cls(run_dir, data)
        rec.save()
        return rec

    @classmethod
    def reopen(cls, run_dir: str | os.PathLike, overrides: list[str] | None = None) -> "RunRecord":
        """Reopen an existing run to resume it: status back to ``running``, the resume noted."""
        run_dir = Path(run_dir)
        data = read_record(run_dir)
        data["status"] = "running"
        data["ended_at"] = None
        data["error"] = None
        data["pid"] = os.getpid()
        data.setdefault("resumes", []).append({"at": utc_now(), "overrides": list(overrides or [])})
        rec = cls(run_dir, data)
        rec._t0 -= float(data.get("wall_time_s") or 0.0)  # wall time keeps counting from before
        rec.heartbeat()
        return rec

    # -- updates --------------------------------------------------------------------------
    def save(self) -> None:
        """Write ``run.json`` atomically."""
        atomic_write_json(self.dir / RECORD_NAME, self.data)

    def heartbeat(self) -> None:
        """Refresh ``heartbeat_at`` so a reader can tell a live run from a dead one."""
        self.data["heartbeat_at"] = utc_now()
        self.save()

    def log_metrics(self, step: int | None = None, **metrics: Any) -> None:
        """Append one JSON line ``{"step": step, "time": ..., **metrics}`` to ``metrics.jsonl``."""
        row = {"step": step, "time": utc_now(), "elapsed_s": time.monotonic() - self._t0}
        row.update(metrics)
        line = json.dumps(_sanitize(json.loads(json.dumps(row, default=_json_default))))
        with open(self.dir / METRICS_NAME, "a", encoding="utf-8") as f:
            f.write(line + "\n")
            f.flush()

    def truncate_metrics(self, after_step: int) -> None:
        """Drop rows logged after ``after_step`` (a resumed run repeats those steps), atomically."""
        rows = [r for r in read_metrics(self.dir) if r.get("step") is None or r["step"] <= after_step]
        atomic_write_text(self.dir / METRICS_NAME, "".join(json.dumps(r) + "\n" for r in rows))

    def update_summary(self, **summary: Any) -> None:
        """Merge ``summary`` into the record's summary metrics and save."""
        self.data["summary"].update(summary)
        self.save()

    def add_artifact(self, path: str | os.PathLike, kind: str | None = None,
                     description: str | None = None) -> None:
        """List a file of the run directory as an artifact (path stored relative to the run)."""
        p = Path(path)
        rel = p.resolve().relative_to(self.dir.resolve()) if p.is_absolute() else p
        kind = kind or rel.suffix.lstrip(".").lower()
        entry = {"path": rel.as_posix(), "kind": kind}
        if description:
            entry["description"] = description
        self.data["artifacts"] = [a for a in self.data["artifacts"] if a["path"] != entry["path"]]
        self.data["artifacts"].append(entry)
        self.save()

    def remove_artifact(self, path: str | os.PathLike) -> None:
        """Drop a file from the artifacts (the file itself is the caller's to delete)."""
        p = Path(path)
        rel = (p.resolve().relative_to(self.dir.resolve()) if p.is_absolute() else p).as_posix()
        self.data["artifacts"] = [a for a in self.data["artifacts"] if a["path"] != rel]
        self.save()

    def finish(self, status: str = "completed", error: BaseException | str | None = None) -> None:
        """Close the record with ``status``; an exception is stored with its traceback."""
        if status not in STATUSES:
            raise ValueError(f"unknown run status {status!r}; expected one of {STATUSES}")
        self.data["status"] = status
        self.data["ended_at"] = utc_now()
        self.data["heartbeat_at"] = self.data["ended_at"]
        self.data["wall_time_s"] = time.monotonic() - self._t0
        if isinstance(error, BaseException):
            self.data["error"] = {
                "type": type(error).__name__,
                "message": str(error),
                "traceback": "".join(tb.format_exception(type(error), error, error.__traceback__)),
            }
        elif error is not None:
            self.data["error"] = {"type": "Error", "message": str(error), "traceback": None}
        self.save()


# -- reading -----------------------------------------------------------------------------
@dataclass
class RunInfo:
    """A run as read back from disk. ``record`` is None when ``run.json`` is missing or corrupt,
    in which case ``status`` is ``"error"`` and ``problem`` says why."""

    dir: Path
    id: str
    status: str
    record: dict[str, Any] | None
    problem: str | None = None


def _no_constant(_: str) -> None:
    return None


def read_record(run_dir: str | os.PathLike, *, finite: bool = False) -> dict[str, Any]:
    """Return the parsed ``run.json`` of ``run_dir``; raise ValueError naming the file if invalid.

    ``finite``: read ``NaN`` and ``±Infinity`` (which Python's json writes and reads, but strict
    JSON has not) as None; a strict-JSON record is then parsed by orjson, several times faster
    (the results service's index reads 100,000 of them)."""
    path = Path(run_dir) / RECORD_NAME
    try:
        if finite:
            raw = path.read_bytes()
            try:
                data = orjson.loads(raw)
            except orjson.JSONDecodeError:  # NaN, or not JSON: the standard library says which
                data = json.loads(raw.decode("utf-8"), parse_constant=_no_constant)
        else:
            data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: unreadable run record ({e})") from e
    if not isinstance(data, dict) or "status" not in data or "task" not in data:
        raise ValueError(f"{path}: not a run record (missing 'status' or 'task')")
    return data


def read_run(run_dir: str | os.PathLike, runs_root: str | os.PathLike | None = None, *,
             finite: bool = False) -> RunInfo:
    """Read one run directory without ever raising for a broken record (``finite``: as
    :func:`read_record`)."""
    run_dir = Path(run_dir)
    rid = run_id_for(run_dir, Path(runs_root)) if runs_root else run_dir.name
    try:
        rec = read_record(run_dir, finite=finite)
    except FileNotFoundError:
        return RunInfo(run_dir, rid, "error", None, f"{run_dir / RECORD_NAME}: missing")
    except ValueError as e:
        return RunInfo(run_dir, rid, "error", None, str(e))
    return RunInfo(run_dir, str(rec.get("id", rid)), str(rec.get("status")), rec)


def read_metrics(run_dir: str | os.PathLike) -> list[dict[str, Any]]:
    """Return the rows of ``metrics.jsonl`` (empty if absent); a torn last line is skipped."""
    path = Path(run_dir) / METRICS_NAME
    rows: list[dict[str, Any]] = []
    try:
        with open(path, encoding="utf-8") as f:
            for line in f:
                line = line.strip()
                if not line:
                    continue
                try:
                    rows.append(json.loads(line))
                except json.JSONDecodeError:
                    continue  # a line being written when we read; the next read gets it
    except FileNotFoundError:
        pass
    return rows
