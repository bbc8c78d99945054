"""A run's exports as the service shows them: ``task=export`` writes ``<run>/export/<time>/`` with a
record of its own (task ``export``, ``source``: the run) and ``mesh.ply``, ``textured.glb``,
``textured.obj``/``.mtl``/``.png``.

An export belongs to its run: the run index never descends into a run directory
(:mod:`service.catalog`, :func:`sdfrecon.records.scan.scan_run_dirs`), so exports are not runs of
the list; they are read here, from the run's directory, each time its page or its API asks (a run
has a few). Their files are the run's files (``/api/runs/{id}/files/export/<time>/…``, confined to
the run directory by :func:`service.files.safe_path`); ``mesh.ply`` is served as GLB by
``/api/runs/{id}/meshes/export--<time>--mesh.glb`` and ``textured.glb`` as stored. Torch-free.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from sdfrecon.records import runs, scan
from service import models as m
from service import queries as q
from service.files import media_type_for, safe_path
from service.index import MESH_KINDS, RunEntry, RunIndex, as_number, make_entry

EXPORTS = runs.EXPORTS_NAME


def export_dirs(run_dir: Path) -> list[Path]:
    """The export directories of the run at ``run_dir``: the visible subdirectories of
    ``<run_dir>/export`` that are run directories (a record or another mark of one). None where
    ``export`` leads out of the run directory (a symbolic link elsewhere): its files could not be
    served either."""
    base = run_dir / EXPORTS
    real_run, real = os.path.realpath(run_dir), os.path.realpath(base)
    if real == real_run or os.path.commonpath([real_run, real]) != real_run:
        return []
    listed = scan.list_dir(base)  # symbolic links to directories are not followed
    if listed is None:
        return []
    out = []
    for name in listed[1]:
        sub = scan.list_dir(base / name)
        if sub is not None and scan.is_run_dir_names(sub[0]):
            out.append(base / name)
    return out


def export_entries(index: RunIndex, e: RunEntry) -> list[RunEntry]:
    """The entries of run ``e``'s exports (read now, never raising), newest first: by start time,
    then by directory name (``<time>-2`` after ``<time>``)."""
    found = [make_entry(d, index.root) for d in export_dirs(e.dir)]

    def key(x: RunEntry) -> tuple[float, int, str]:
        k = x.dir.name.split("-")[2:3]  # export_dir's "-2", "-3", … of exports started in one second
        return (x.started_ts if x.started_ts is not None else float("-inf"),
                int(k[0]) if k and k[0].isdigit() else 1, x.dir.name)

    return sorted(found, key=key, reverse=True)


def _int(v: Any) -> int | None:
    f = as_number(v)
    return int(f) if f is not None and f == int(f) else None


def export_out(index: RunIndex, run: RunEntry, x: RunEntry) -> m.ExportOut:
    """The model of export ``x`` of ``run``: its record's status and what it made, its files
    (paths relative to the run directory, served through the run) and the meshes the viewer shows."""
    here = f"{EXPORTS}/{x.dir.name}"
    files, meshes = [], []
    for a in x.artifacts:
        rel = f"{here}/{a.path}"
        p = safe_path(run.dir, rel, root=index.root)  # None for a path that leaves the run
        size = None
        if p is not None:
            try:
                size = os.stat(p).st_size
            except OSError:
                p = None
        files.append(m.ExportFileOut(path=rel, kind=a.kind, url=q.file_url(run.id, rel), exists=p is not None,
                                     size=size, media_type=media_type_for(rel)))
        stored = q.split_suffix(rel)[1]
        if p is None or not stored:
            continue
        name = q.mesh_name(rel)
        if a.kind in MESH_KINDS:  # mesh.ply: as stored, and converted to GLB for the viewer
            meshes.append(m.MeshOut(name=name, path=rel, exists=True, size=size, format=stored,
                                    url=q.mesh_url(run.id, name, stored), glb_url=q.mesh_url(run.id, name, "glb")))
        elif a.kind == "textured_mesh" and stored == "glb":  # its texture embedded: served as it is
            url = q.file_url(run.id, rel)
            meshes.append(m.MeshOut(name=name, path=rel, exists=True, size=size, format=stored, url=url, glb_url=url))
    s = x.summary
    tex = _int(s.get("texture_size"))
    return m.ExportOut(
        name=x.dir.name, dir=here, record_id=x.record_id, status=index.status_of(x), record_status=x.record_status,
        problem=x.problem, started_at=x.started_at, ended_at=x.ended_at, wall_time_s=x.wall_time_s,
        resolution=_int(s.get("resolution")), level=as_number(s.get("mesh_level")),
        level_reason=s.get("mesh_level_reason") if isinstance(s.get("mesh_level_reason"), str) else None,
        vertices=_int(s.get("vertices")), faces=_int(s.get("faces")), components=_int(s.get("components")),
        texture_size=tex, overrides=list(x.overrides), summary=s, error=q.error_of(x.record or {}),
        files=files, meshes=meshes, url=f"{q.run_page_url(run.id)}#export-{x.dir.name}")


def list_exports(index: RunIndex, run: RunEntry) -> m.ExportList:
    """Run ``run``'s exports, newest first."""
    items = [export_out(index, run, x) for x in export_entries(index, run)]
    return m.ExportList(run_id=run.id, total=len(items), items=items)


def run_detail(index: RunIndex, run: RunEntry) -> m.RunDetail:
    """The full model of ``run`` (:func:`service.queries.run_detail`) with its exports."""
    return q.run_detail(index, run).model_copy(update={"exports": list_exports(index, run).items})


def find_mesh(index: RunIndex, run: RunEntry, name: str) -> tuple[str, str, str] | None:
    """Resolve ``/meshes/{name}`` of ``run`` to an export's mesh artifact: ``name`` is its served name
    (``export--<time>--mesh``, :func:`service.queries.mesh_name` of its path under the run) with the
    wanted format's suffix. Returns ``(path under the run, wanted format, stored format)`` as
    :func:`service.queries.find_mesh` does, or None."""
    stem, want = q.split_suffix(name)
    parts = stem.split("--")
    if len(parts) < 3 or parts[0] != EXPORTS:
        return None
    d = run.dir / EXPORTS / parts[1]
    if d not in export_dirs(run.dir):  # only a listed export: not any folder a name can spell
        return None
    for a in make_entry(d, index.root).meshes:
        rel = f"{EXPORTS}/{parts[1]}/{a.path}"
        if q.mesh_name(rel) == stem:
            stored = q.split_suffix(rel)[1]
            return rel, want or stored, stored
    return None
