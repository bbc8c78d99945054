"""Queries over the run index: filters, sorting, sweeps, comparisons, and their response models."""
from __future__ import annotations

import os
import time
import weakref
from dataclasses import dataclass
from typing import Any, Iterable, Sequence
from urllib.parse import quote

from sdfrecon.replicates import group_replicates
from service import models as m
from service.files import MESH_SUFFIXES, media_type_for, safe_path
from service.index import (
    MESH_KINDS,
    RunEntry,
    RunIndex,
    as_number,
    flatten,
    lookup,
    lttb_indices,
    parse_scalar,
    parse_time,
    uniform_indices,
    values_equal,
)

BUILTIN_SORTS = ("started_at", "ended_at", "wall_time_s", "id", "task", "scene", "status")


# -- urls ---------------------------------------------------------------------------------------
def run_page_url(run_id: str) -> str:
    """Return the URL of a run's HTML page."""
    return f"/runs/{quote(run_id, safe='')}"


def file_url(run_id: str, rel: str) -> str:
    """Return the API URL that serves a run's file ``rel``."""
    return f"/api/runs/{quote(run_id, safe='')}/files/{quote(rel)}"


def _split_suffix(name: str) -> tuple[str, str]:
    stem, dot, suffix = name.rpartition(".")
    if dot and "." + suffix.lower() in MESH_SUFFIXES:
        return stem, suffix.lower()
    return name, ""


def mesh_name(path: str) -> str:
    """Return the name under which a mesh artifact is served: its path without the suffix,
    '/' replaced by '--' (``meshes/final.ply`` → ``meshes--final``)."""
    return _split_suffix(path)[0].replace("/", "--")


def mesh_url(run_id: str, name: str, fmt: str) -> str:
    """Return the API URL of mesh ``name`` as ``fmt`` ("ply" or "glb")."""
    return f"/api/runs/{quote(run_id, safe='')}/meshes/{quote(name + '.' + fmt, safe='')}"


# -- filters ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RunFilter:
    """What ``GET /api/runs`` filters on; every given field must match (values within one field: any)."""

    tasks: tuple[str, ...] = ()
    scenes: tuple[str, ...] = ()
    statuses: tuple[str, ...] = ()
    sweeps: tuple[str, ...] = ()
    params: tuple[tuple[str, Any], ...] = ()
    q: str | None = None


def parse_param_filters(raw: Iterable[str]) -> tuple[tuple[str, Any], ...]:
    """Return ``((key, value), ...)`` from ``key=value`` strings; raise ValueError naming a bad one."""
    out = []
    for p in raw:
        key, sep, val = p.partition("=")
        # reject exactly what the OpenAPI pattern ^[^=]+= rejects (an all-whitespace key is
        # schema-valid: it is accepted and simply matches nothing)
        if not sep or not key:
            raise ValueError(f"param filter {p!r}: expected key=value, e.g. renderer.eps=1e-5")
        out.append((key.strip(), parse_scalar(val)))
    return tuple(out)


def matches(e: RunEntry, f: RunFilter, status: str) -> bool:
    """Return whether run ``e`` (shown with ``status``) passes filter ``f``."""
    if f.tasks and e.task not in f.tasks:
        return False
    if f.scenes and e.scene not in f.scenes:
        return False
    if f.statuses and status not in f.statuses:
        return False
    if f.sweeps and not (e.sweep_id in f.sweeps or (e.sweep_name is not None and e.sweep_name in f.sweeps)):
        return False
    if f.q and f.q.lower() not in e.id.lower():
        return False
    for key, want in f.params:
        found, have = e.param(key)
        if not found or not values_equal(have, want):
            return False
    return True


def _sort_value(e: RunEntry, key: str, status: str) -> Any:
    if key == "started_at":
        return e.started_ts
    if key == "ended_at":
        return parse_time(e.ended_at)
    if key == "wall_time_s":
        return e.wall_time_s
    if key == "status":
        return status
    if key in ("id", "task", "scene"):
        return getattr(e, key)
    return lookup(e.summary, key.removeprefix("summary."))


def sort_runs(items: list[tuple[RunEntry, str]], sort: str, descending: bool) -> list[tuple[RunEntry, str]]:
    """Return ``(entry, status)`` pairs sorted by a built-in field or any summary metric.

    Numbers sort numerically, then text; runs without the value always come last (by id).
    """
    have, missing = [], []
    for pair in items:
        v = _sort_value(pair[0], sort, pair[1])
        num = as_number(v)
        if num is not None:
            have.append(((0, num, ""), pair))
        elif isinstance(v, str):
            have.append(((1, 0.0, v), pair))
        else:
            missing.append(pair)
    have.sort(key=lambda t: (t[0], t[1][0].id), reverse=descending)
    missing.sort(key=lambda p: p[0].id)
    return [p for _, p in have] + missing


def select_runs(index: RunIndex, f: RunFilter, sort: str = "started_at",
                descending: bool = True) -> list[tuple[RunEntry, str]]:
    """Return ``(entry, shown status)`` of every indexed run that passes ``f``, sorted."""
    now = time.time()
    pairs = [(e, index.status_of(e, now)) for e in index.snapshot().entries]
    return sort_runs([p for p in pairs if matches(p[0], f, p[1])], sort, descending)


# -- run models ---------------------------------------------------------------------------------
_summary_cache: "weakref.WeakKeyDictionary[RunEntry, m.RunSummary]" = weakref.WeakKeyDictionary()


def _sweep_ref(e: RunEntry) -> m.SweepRef | None:
    return m.SweepRef(id=e.sweep_id, name=e.sweep_name, job=e.sweep_job) if e.sweep_id else None


def run_summary(e: RunEntry, status: str) -> m.RunSummary:
    """Return the listing model of ``e`` shown with ``status`` (cached per entry)."""
    base = _summary_cache.get(e)
    if base is None:
        base = m.RunSummary(
            id=e.id, task=e.task, scene=e.scene, status=e.status, record_status=e.record_status,
            started_at=e.started_at, ended_at=e.ended_at, heartbeat_at=e.heartbeat_at,
            wall_time_s=e.wall_time_s, sweep=_sweep_ref(e), summary=e.summary, problem=e.problem,
            n_artifacts=len(e.artifacts), n_meshes=len(e.meshes), url=run_page_url(e.id))
        _summary_cache[e] = base
    return base if base.status == status else base.model_copy(update={"status": status})


def _file_info(e: RunEntry, rel: str) -> tuple[bool, int | None]:
    p = safe_path(e.dir, rel)
    if p is None:
        return False, None
    try:
        return True, os.stat(p).st_size
    except OSError:
        return False, None


def _error_links(e: RunEntry, stem: str, by_path: dict[str, Any]) -> dict[str, Any]:
    """The per-vertex error and ground truth of mesh ``<stem>.<ext>`` of ``e`` where its record lists
    them (``<stem>_error.npy``, kind vertex_error; ``gt_<stem>.ply``, kind gt_mesh: the naming of
    :mod:`sdfrecon.mesh_error`) and the files exist; MeshOut's error/ground-truth fields."""
    head, _, base = stem.rpartition("/")
    pre = head + "/" if head else ""
    out: dict[str, Any] = {}
    err = by_path.get(f"{stem}_error.npy")
    if err is not None and err.kind == "vertex_error" and _file_info(e, err.path)[0]:
        out["error_url"] = file_url(e.id, err.path)
        ve = e.summary.get("vertex_error") if isinstance(e.summary, dict) else None
        if isinstance(ve, dict) and ve.get("file") == err.path and ve.get("to") in ("mesh", "sdf", "points"):
            out["error_to"] = ve["to"]
    gt = next((a for p, a in by_path.items() if a.kind == "gt_mesh" and _split_suffix(p)[0] == f"{pre}gt_{base}"), None)
    if gt is not None and _file_info(e, gt.path)[0]:
        gt_name = mesh_name(gt.path)
        out.update(gt_name=gt_name, gt_glb_url=mesh_url(e.id, gt_name, "glb"))
    return out


def run_detail(index: RunIndex, e: RunEntry) -> m.RunDetail:
    """Return the full model of run ``e``: record, artifacts (with existence), meshes, metric keys."""
    status = index.status_of(e)
    rec = e.record or {}
    artifacts, meshes = [], []
    by_path = {a.path: a for a in e.artifacts}
    for a in e.artifacts:
        exists, size = _file_info(e, a.path)
        artifacts.append(m.ArtifactOut(path=a.path, kind=a.kind, description=a.description,
                                       url=file_url(e.id, a.path), exists=exists, size=size,
                                       media_type=media_type_for(a.path)))
        if a.kind in MESH_KINDS:
            name = mesh_name(a.path)
            stem, stored = _split_suffix(a.path)
            extra: dict[str, Any] = {}
            if a.kind == "mesh" and stored:
                extra = _error_links(e, stem, by_path)
            meshes.append(m.MeshOut(name=name, path=a.path, exists=exists, size=size,
                                    format=stored or None,
                                    url=mesh_url(e.id, name, stored) if stored else file_url(e.id, a.path),
                                    glb_url=mesh_url(e.id, name, "glb") if stored else None,
                                    role="ground_truth" if a.kind == "gt_mesh" else "prediction", **extra))
    err = rec.get("error")
    error = None
    if isinstance(err, dict):
        error = m.ErrorInfo(**{k: (str(err[k]) if err.get(k) is not None else None)
                               for k in ("type", "message", "traceback")})
    elif err is not None:
        error = m.ErrorInfo(message=str(err))
    git = rec.get("git") if isinstance(rec.get("git"), dict) else None
    pid = rec.get("pid") if isinstance(rec.get("pid"), int) and not isinstance(rec.get("pid"), bool) else None
    host = rec.get("host") if isinstance(rec.get("host"), str) else None
    base = run_summary(e, status)
    return m.RunDetail(**base.model_dump(), record_id=e.record_id, dir=e.rel,
                       overrides=list(e.overrides), config=e.config, git=git, host=host, pid=pid,
                       artifacts=artifacts, meshes=meshes, error=error,
                       metric_keys=list(index.metric_table(e).keys))


def find_mesh(e: RunEntry, name: str) -> tuple[str, str, str] | None:
    """Resolve ``/meshes/{name}`` of run ``e`` to ``(artifact path, wanted format, stored format)``.

    ``name`` is a mesh's served name (:func:`mesh_name`) or its file name, with the suffix of the
    wanted format (``.ply``, ``.glb``; none means the stored format). Returns None if no mesh
    artifact of ``e`` has that name.
    """
    stem, want = _split_suffix(name)
    for a in e.meshes:
        served = mesh_name(a.path)
        base_stem, stored = _split_suffix(a.path.rsplit("/", 1)[-1])
        if stem in (served, base_stem):
            return a.path, want or stored, stored
    return None


# -- metrics --------------------------------------------------------------------------------------
def history(index: RunIndex, e: RunEntry, keys: Sequence[str] | None, max_points: int | None) -> m.MetricsHistory:
    """Return the columns of ``e``'s metrics (all numeric keys or ``keys``), evenly downsampled."""
    t = index.metric_table(e)
    rows, xs = t.rows, t.steps
    chosen = [k for k in t.keys if not keys or k in keys]
    idx = uniform_indices(len(rows), max_points)
    return m.MetricsHistory(run_id=e.id, total_points=len(rows), returned_points=len(idx), keys=chosen,
                            steps=[xs[i] for i in idx],
                            series={k: [as_number(rows[i].get(k)) for i in idx] for k in chosen})


def series(index: RunIndex, e: RunEntry, key: str, max_points: int | None,
           x: str | None = None) -> m.SeriesOut | None:
    """Return ``e``'s history of ``key`` (LTTB-downsampled to ``max_points``), or None if absent.

    The x of each point is its row's step, or with ``x`` (e.g. ``train_seconds``) that column's
    value: only rows holding both are kept, in increasing x."""
    t = index.metric_table(e)
    if key not in t.keys or (x is not None and x not in t.keys):
        return None
    rows, xs = t.rows, t.steps
    ys = [as_number(r.get(key)) for r in rows]
    if x is not None:
        pairs = sorted((xv, y) for xv, y in ((as_number(r.get(x)), y) for r, y in zip(rows, ys))
                       if xv is not None and y is not None)
        if not pairs:
            return None
        xs, ys = [p[0] for p in pairs], [p[1] for p in pairs]
    idx = lttb_indices(xs, ys, max_points)
    return m.SeriesOut(total_points=sum(y is not None for y in ys),
                       steps=[xs[i] for i in idx], values=[ys[i] for i in idx])


def final_metrics(index: RunIndex, e: RunEntry) -> dict[str, float | None]:
    """Return a run's final numeric metrics: its summary's numbers, then the last logged values."""
    out: dict[str, float | None] = {}
    for k, v in flatten(e.summary).items():
        num = as_number(v)
        if num is not None:
            out[k] = num
    t = index.metric_table(e)
    rows = t.rows
    for k in t.keys:
        if k in out:
            continue
        for r in reversed(rows):
            num = as_number(r.get(k))
            if num is not None:
                out[k] = num
                break
    return out


# -- sweeps -----------------------------------------------------------------------------------------
def _job_key(e: RunEntry) -> tuple:
    j = e.sweep_job
    if isinstance(j, int):
        return (0, j, "")
    if isinstance(j, str) and j.isdigit():
        return (0, int(j), "")
    return (1, 0, str(j))


_MISSING = object()


def varying_params(jobs: Sequence[RunEntry]) -> list[str]:
    """Return the parameters that differ between a sweep's jobs.

    The overrides of the jobs are compared first (a Hydra sweep's swept keys are there); if none
    differ, the scalar values of the resolved configs are compared.
    """
    def differing(per_job: list[dict[str, Any]]) -> list[str]:
        keys: dict[str, None] = {}
        for p in per_job:
            keys.update(dict.fromkeys(p))
        out = []
        for k in keys:
            vals = [p.get(k, _MISSING) for p in per_job]
            if any(v is _MISSING for v in vals) or \
                    any(not values_equal(vals[0], v) for v in vals[1:]):
                out.append(k)
        return out

    if len(jobs) < 2:
        return []
    found = differing([e.params for e in jobs])
    if found:
        return found
    scalars = [{k: v for k, v in e.flat_config.items() if not isinstance(v, (list, dict))} for e in jobs]
    return differing(scalars)



def _sweep_base(index: RunIndex, sid: str, jobs: Sequence[RunEntry], now: float) -> dict[str, Any]:
    statuses: dict[str, int] = {}
    for e in jobs:
        s = index.status_of(e, now)
        statuses[s] = statuses.get(s, 0) + 1
    starts = [(e.started_ts, e.started_at) for e in jobs if e.started_ts is not None]
    name = next((e.sweep_name for e in jobs if e.sweep_name), None)
    return dict(id=sid, name=name, n_jobs=len(jobs), statuses=statuses,
                started_at=min(starts)[1] if starts else None, params=varying_params(jobs),
                url=f"/sweeps/{quote(sid, safe='')}")


def list_sweeps(index: RunIndex) -> m.SweepList:
    """Return every sweep of the index, newest first."""
    snap, now = index.snapshot(), time.time()
    items = [m.SweepSummary(**_sweep_base(index, sid, jobs, now)) for sid, jobs in snap.sweeps.items()]
    items.sort(key=lambda s: (s.started_at or "", s.id), reverse=True)
    return m.SweepList(total=len(items), items=items)


def sweep_detail(index: RunIndex, sid: str) -> m.SweepDetail | None:
    """Return sweep ``sid``: its jobs with only the varying parameters and final metrics, or None."""
    jobs = index.snapshot().sweeps.get(sid)
    if not jobs:
        return None
    jobs = tuple(index.get(e.id) or e for e in sorted(jobs, key=_job_key))
    now = time.time()
    base = _sweep_base(index, sid, jobs, now)
    metric_names: dict[str, None] = {}
    out_jobs = []
    for e in jobs:
        fm = final_metrics(index, e)
        metric_names.update(dict.fromkeys(fm))
        params = {}
        for k in base["params"]:
            found, v = e.param(k)
            params[k] = v if found else None
        out_jobs.append(m.SweepJob(run_id=e.id, job=e.sweep_job, status=index.status_of(e, now),
                                   params=params, metrics=fm))
    def varies(k: str) -> bool:
        vals = [j.metrics.get(k) for j in out_jobs]
        return any(v is None or not values_equal(v, vals[0]) for v in vals[1:])

    names = sorted(metric_names, key=lambda k: not varies(k))  # varying metrics first (stable)
    _, groups = group_replicates([(j.job, j.params, j.metrics) for j in out_jobs if j.status == "completed"],
                                 base["params"])
    seed_groups = [m.SeedGroup(params=g.group, jobs=g.jobs,
                               metrics={k: m.MetricStat(mean=st.mean, std=st.std, n=st.n) for k, st in g.stats.items()})
                   for g in groups] if any(len(g.jobs) > 1 for g in groups) else []
    return m.SweepDetail(**base, metrics=names, jobs=out_jobs, seed_groups=seed_groups)


# -- comparisons --------------------------------------------------------------------------------------
def compare(index: RunIndex, entries: Sequence[RunEntry], metrics: Sequence[str],
            max_points: int | None, x: str | None = None) -> m.Comparison:
    """Return histories of ``metrics`` (all numeric metrics of the runs if empty) for each run,
    against the step or, with ``x``, against that metric (see :func:`series`)."""
    if not metrics:
        names: dict[str, None] = {}
        for e in entries:
            names.update(dict.fromkeys(index.metric_table(e).keys))
        metrics = list(names)
    out = []
    for e in entries:
        fm = final_metrics(index, e)
        ser = {}
        for key in metrics:
            s = series(index, e, key, max_points, x)
            if s is not None:
                ser[key] = s
        out.append(m.CompareRun(run_id=e.id, task=e.task, scene=e.scene, status=index.status_of(e),
                                final={k: fm.get(k) for k in metrics}, series=ser))
    return m.Comparison(metrics=list(metrics), runs=out, x=x or "step")
