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
    """The real stages, with the mapper raising once features and matches are in the database."""
    import pycolmap

    from sdfrecon.data import sfm

    def boom(*args: Any, **kwargs: Any) -> None:
        raise MemoryError("out of memory in the mapper")

    pycolmap.incremental_mapping = boom
    sfm._child(conn, folder, names, opts, tmp, progress)
