"""Atomic writes of run outputs: a temporary file beside the target, fsynced, then renamed over it,
so a reader sees the old file or the new one, never a part; strict JSON (non-finite floats become
null); and the check, before any work, that run outputs can be written at all.

Standard library only (no torch, no numpy), like the rest of :mod:`sdfrecon.records`: every layer
writes its artifacts through it and the results service reuses it.
"""
from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import IO, Any, Iterator, Mapping


def _json_default(obj: Any) -> Any:
    # numpy scalars/arrays and paths show up in summaries; convert without importing numpy.
    if hasattr(obj, "tolist"):
        return obj.tolist()
    if hasattr(obj, "item"):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"object of type {type(obj).__name__} is not JSON serialisable")


def _sanitize(obj: Any) -> Any:
    """Replace non-finite floats by None so that the output is strict JSON."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {str(k): _sanitize(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_sanitize(v) for v in obj]
    return obj


def current_umask() -> int:
    """The process's file-mode creation mask, read without changing it where Linux says it
    (``/proc/self/status``); elsewhere by setting and restoring it."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    old = os.umask(0o022)
    os.umask(old)
    return old


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike, mode: str = "wb") -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path`` for writing; on success fsync it and rename it over
    ``path``, on any error remove it. A reader sees the old file or the new one, never a part.
    The file gets the mode a plain ``open`` would give it (0666 less the umask), not mkstemp's
    0600, so a driver, a service or a colleague under another account can read records."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~current_umask())
        with os.fdopen(fd, mode, **({} if "b" in mode else {"encoding": "utf-8"})) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def check_writable(run_dir: str | os.PathLike, min_free_mb: float = 512.0, probe_mb: float = 1.0) -> None:
    """Check, before any work, that run outputs can be written under ``run_dir``: a probe file of
    ``probe_mb`` MB is written (fsynced) and removed there, and the file system must have at least
    ``min_free_mb`` MB free (checkpoints of the grid model take ~110 MB). Raise
    :class:`~sdfrecon.config.errors.ConfigError` (field ``runs_dir``) naming the directory and the cause:
    read-only, permission denied, not a directory, disk full, a file-size limit."""
    from sdfrecon.config.errors import ConfigError

    d = Path(run_dir)
    try:
        d.mkdir(parents=True, exist_ok=True)
        with atomic_file(d / ".write-probe", "wb") as f:
            chunk = b"\0" * (1 << 20)
            left = int(probe_mb * (1 << 20))
            while left > 0:
                f.write(chunk[:left])
                left -= len(chunk)
        (d / ".write-probe").unlink(missing_ok=True)
    except OSError as e:
        raise ConfigError("runs_dir", f"{d}: run outputs cannot be written there "
                          f"({e.strerror or type(e).__name__}{' [errno %d]' % e.errno if e.errno else ''})") from e
    free_mb = shutil.disk_usage(d).free / (1 << 20)
    if free_mb < min_free_mb:
        raise ConfigError("runs_dir", f"{d}: only {free_mb:.0f} MB free on its file system, need at least "
                          f"{min_free_mb:.0f} MB (min_free_mb) for checkpoints, meshes and images")


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically (see :func:`atomic_file`)."""
    with atomic_file(path, "w") as f:
        f.write(text)


def atomic_write_json(path: str | os.PathLike, obj: Any) -> None:
    """Serialise ``obj`` as strict JSON (non-finite floats become null) and write it atomically."""
    text = json.dumps(_sanitize(json.loads(json.dumps(obj, default=_json_default))), indent=2)
    atomic_write_text(path, text + "\n")
