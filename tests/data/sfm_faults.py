"""Structure-from-motion processes that fail (tests/data/test_photos.py puts them in place of
``sdfrecon.data.sfm.CHILD``): spawned children import them by name, so they live in a module."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any


def abort_mid_run(conn: Any, folder: str, names: list, opts: dict, tmp: str, progress: bool) -> None:
    """Write half a database, then die as COLMAP's failed CHECK does (SIGABRT)."""
    (Path(tmp) / "database.db").write_bytes(b"half a database")
    os.abort()


def raise_in_mapping(conn: Any, folder: str, names: list, opts: dict, tmp: str, progress: bool) -> None:
    """What the real child does when a stage raises (the mapper out of memory, say, with features,
    matches and a models folder already in ``tmp``): its type and text sent back."""
    from sdfrecon.data import sfm

    def stages(*args: Any, **kwargs: Any) -> None:
        (Path(tmp) / "database.db").write_bytes(b"features and matches")
        (Path(tmp) / "models" / "0").mkdir(parents=True)
        raise MemoryError("out of memory in the mapper")

    sfm._stages = stages
    sfm._child(conn, folder, names, opts, tmp, progress)


def bus_error(conn: Any, folder: str, names: list, opts: dict, tmp: str, progress: bool) -> None:
    """Die as SQLite does when its memory-mapped database loses its disk (SIGBUS)."""
    import signal

    (Path(tmp) / "database.db").write_bytes(b"half a database")
    os.kill(os.getpid(), signal.SIGBUS)
