"""Settings of the service and the FastAPI dependencies that hand them (and the index) to routes."""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

from fastapi import Depends, HTTPException, Request

from service.glb import GlbCache
from service.index import DEFAULT_STALE_AFTER_S, RunEntry, RunIndex

REPO_ROOT = Path(__file__).resolve().parent.parent


def default_cache_dir() -> Path:
    """Return where converted meshes are cached: ``$XDG_CACHE_HOME/sdfrecon/glb`` or ``~/.cache/…``."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "sdfrecon" / "glb"


def default_web_modules() -> Path:
    """Return the folder of the front-end libraries installed from npm (``web/node_modules``)."""
    return Path(os.environ.get("SDFRECON_WEB_MODULES") or REPO_ROOT / "web" / "node_modules")


@dataclass
class Settings:
    """What the app serves and how: the runs directory, staleness, refresh and cache locations."""

    runs_dir: Path
    stale_after_s: float = DEFAULT_STALE_AFTER_S
    refresh_interval_s: float = 1.0
    cache_dir: Path = field(default_factory=default_cache_dir)
    index_path: Path | None = None
    """The run index's SQLite file (None: ``<runs_dir>/.sdfrecon-index.sqlite``, or under the cache
    directory where the runs directory is read-only)."""
    web_modules: Path = field(default_factory=default_web_modules)


@dataclass
class State:
    """Everything a request needs, created once per app."""

    settings: Settings
    index: RunIndex
    glb: GlbCache


def get_state(request: Request) -> State:
    """Return the app's state (settings, run index, GLB cache)."""
    return request.app.state.sdf


def get_index(request: Request) -> RunIndex:
    """Return the app's run index."""
    return request.app.state.sdf.index


def get_glb_cache(request: Request) -> GlbCache:
    """Return the app's GLB conversion cache."""
    return request.app.state.sdf.glb


IndexDep = Annotated[RunIndex, Depends(get_index)]
GlbDep = Annotated[GlbCache, Depends(get_glb_cache)]
StateDep = Annotated[State, Depends(get_state)]


def get_run(run_id: str, index: IndexDep) -> RunEntry:
    """Return the entry of the path parameter ``run_id``; 404 if there is no such run."""
    e = index.get(run_id)
    if e is None:
        raise HTTPException(status_code=404, detail=f"no run {run_id!r}")
    return e


RunDep = Annotated[RunEntry, Depends(get_run)]
