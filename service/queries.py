"""Queries over the run index: filters, sorting, sweeps, comparisons, and their response models."""
from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import Any, Iterable, Sequence
from urllib.parse import quote

from sdfrecon.records.headline import better_of, metrics_for
from sdfrecon.records.replicates import best_group, group_replicates, outcome, rank_groups
from service import models as m
from service import sql
from service.files import MESH_SUFFIXES, media_type_for, safe_path
from service.index import (
    MESH_KINDS,
    RunEntry,
    RunIndex,
    as_number,
    flatten,
    listing_fields,
    lttb_indices,
    parse_scalar,
    uniform_indices,
    values_equal,
)

BUILTIN_SORTS = sql.BUILTIN_SORTS


# -- urls ---------------------------------------------------------------------------------------
def run_page_url(run_id: str) -> str:
    """Return the URL of a run's HTML page."""
    return f"/runs/{quote(run_id, safe='')}"


def file_url(run_id: str, rel: str) -> str:
    """Return the API URL that serves a run's file ``rel``."""
    return f"/api/runs/{quote(run_id, safe='')}/files/{quote(rel)}"


def split_suffix(name: str) -> tuple[str, str]:
    """Return ``(name without its mesh suffix, the suffix lower-cased without the dot)``, or
    ``(name, "")`` when it has no mesh suffix (``meshes/final.PLY`` → ``("meshes/final", "ply")``)."""
    stem, dot, suffix = name.rpartition(".")
    if dot and "." + suffix.lower() in MESH_SUFFIXES:
        return stem, suffix.lower()
    return name, ""


def mesh_name(path: str) -> str:
    """Return the name under which a mesh artifact is served: its path without the suffix,
    '/' replaced by '--' (``meshes/final.ply`` → ``meshes--final``)."""
    return split_suffix(path)[0].replace("/", "--")


def mesh_url(run_id: str, name: str, fmt: str) -> str:
    """Return the API URL of mesh ``name`` as ``fmt`` ("ply" or "glb")."""
    return f"/api/runs/{quote(run_id, safe='')}/meshes/{quote(name + '.' + fmt, safe='')}"


# -- filters ------------------------------------------------------------------------------------
RunFilter = sql.Where
"""What ``GET /api/runs`` filters on (:class:`service.sql.Where`)."""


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


def select_runs(index: RunIndex, f: RunFilter, sort: str = "started_at", descending: bool = True,
                limit: int = 100, offset: int = 0) -> tuple[int, list[m.RunSummary]]:
    """Return ``(number of runs passing f, the page [offset, offset + limit) of them)``, sorted by a
    built-in field or any summary metric (numbers, then text; runs without the value last)."""
    index.fresh()
    total, page = sql.select(index.catalog, f, sort, descending, limit, offset,
                             now=time.time(), stale_after_s=index.stale_after_s)
    return total, [summary_of(r.listing, r.status) for r in page]


@dataclass(frozen=True)
class KeyCounts:
    """The tasks of the runs passing a filter and, over all runs of those tasks, how many hold a
    number at each summary key (flattened)."""

    tasks: tuple[str | None, ...]
    n: dict[str, int]


def summary_key_counts(index: RunIndex, f: RunFilter) -> KeyCounts:
    """Return the :class:`KeyCounts` of the runs passing ``f`` (kept per task by the index, so the
    cost does not grow with the number of runs)."""
    index.fresh()
    tasks = tuple(sql.tasks_of(index.catalog, f, now=time.time(),
                               stale_after_s=index.stale_after_s))
    return KeyCounts(tasks, sql.key_counts(index.catalog, tasks))


def distinct(index: RunIndex, column: str) -> list[str]:
    """Return the distinct tasks, scenes or sweep ids (``column``) of the indexed runs."""
    index.fresh()
    return sql.distinct(index.catalog, column)


def recent_runs(index: RunIndex, limit: int) -> list[RunEntry]:
    """Return the entries of the ``limit`` runs started last."""
    index.fresh()
    rels = sql.select_rels(index.catalog, sql.Where(), "started_at", True, limit,
                           now=time.time(), stale_after_s=index.stale_after_s)
    return [e for e in (index.entry(r) for r in rels) if e is not None]


# -- run models ---------------------------------------------------------------------------------
def summary_of(listing: dict[str, Any], status: str) -> m.RunSummary:
    """Return the listing model of a run from its listing fields (:func:`listing_fields`), shown
    with ``status``."""
    return m.RunSummary(**{**listing, "status": status}, url=run_page_url(listing["id"]))


def run_summary(e: RunEntry, status: str) -> m.RunSummary:
    """Return the listing model of ``e`` shown with ``status``."""
    return summary_of(listing_fields(e), status)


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
    :mod:`sdfrecon.evaluation.mesh_error`) and the files exist; MeshOut's error/ground-truth fields."""
    head, _, base = stem.rpartition("/")
    pre = head + "/" if head else ""
    out: dict[str, Any] = {}
    err = by_path.get(f"{stem}_error.npy")
    if err is not None and err.kind == "vertex_error" and _file_info(e, err.path)[0]:
        out["error_url"] = file_url(e.id, err.path)
        ve = e.summary.get("vertex_error") if isinstance(e.summary, dict) else None
        if isinstance(ve, dict) and ve.get("file") == err.path and ve.get("to") in ("mesh", "sdf", "points"):
            out["error_to"] = ve["to"]
    gt = next((a for p, a in by_path.items() if a.kind == "gt_mesh" and split_suffix(p)[0] == f"{pre}gt_{base}"), None)
    if gt is not None and _file_info(e, gt.path)[0]:
        gt_name = mesh_name(gt.path)
        out.update(gt_name=gt_name, gt_glb_url=mesh_url(e.id, gt_name, "glb"))
    return out


def error_of(rec: dict[str, Any]) -> m.ErrorInfo | None:
    """Return the error of record ``rec`` (a mapping of type, message and traceback, or a plain
    message), or None if it has none."""
    err = rec.get("error")
    if isinstance(err, dict):
        return m.ErrorInfo(**{k: (str(err[k]) if err.get(k) is not None else None)
                              for k in ("type", "message", "traceback")})
    return None if err is None else m.ErrorInfo(message=str(err))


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
            stem, stored = split_suffix(a.path)
            extra: dict[str, Any] = {}
            if a.kind == "mesh" and stored:
                extra = _error_links(e, stem, by_path)
            meshes.append(m.MeshOut(name=name, path=a.path, exists=exists, size=size,
                                    format=stored or None,
                                    url=mesh_url(e.id, name, stored) if stored else file_url(e.id, a.path),
                                    glb_url=mesh_url(e.id, name, "glb") if stored else None,
                                    role="ground_truth" if a.kind == "gt_mesh" else "prediction", **extra))
    error = error_of(rec)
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
    stem, want = split_suffix(name)
    for a in e.meshes:
        served = mesh_name(a.path)
        base_stem, stored = split_suffix(a.path.rsplit("/", 1)[-1])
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
    if len(jobs) < 2:
        return []
    found = _differing([e.params for e in jobs])
    if found:
        return found
    scalars = [{k: v for k, v in e.flat_config.items() if not isinstance(v, (list, dict))} for e in jobs]
    return _differing(scalars)


def _differing(per_job: list[dict[str, Any]]) -> list[str]:
    """The keys whose values are not the same in every one of ``per_job`` (or missing in some)."""
    keys: dict[str, None] = {}
    for p in per_job:
        keys.update(dict.fromkeys(p))
    out = []
    for k in keys:
        vals = [p.get(k, _MISSING) for p in per_job]
        if any(v is _MISSING for v in vals) or any(not values_equal(vals[0], v) for v in vals[1:]):
            out.append(k)
    return out



def _sweep_base(sid: str, rows: Sequence[sql.SweepRow], params: list[str]) -> dict[str, Any]:
    statuses: dict[str, int] = {}
    for r in rows:
        statuses[r.status] = statuses.get(r.status, 0) + 1
    starts = [(r.started_ts, r.started_at) for r in rows if r.started_ts is not None]
    name = next((r.sweep_name for r in rows if r.sweep_name), None)
    return dict(id=sid, name=name, n_jobs=len(rows), statuses=statuses,
                started_at=min(starts)[1] if starts else None, params=params,
                url=f"/sweeps/{quote(sid, safe='')}")


def _varying(index: RunIndex, rows: Sequence[sql.SweepRow]) -> list[str]:
    """The parameters that differ between a sweep's jobs (:func:`varying_params` on the index)."""
    if len(rows) < 2:
        return []
    found = _differing([r.params for r in rows])
    if found:
        return found
    configs: dict[int | None, dict[str, Any]] = {}
    for r in rows:
        if r.cid not in configs:
            configs[r.cid] = index.catalog.config_scalars(r.cid)
    return _differing([configs[r.cid] for r in rows])


def _sweep_rows(index: RunIndex, sweep_id: str | None = None) -> dict[str, list[sql.SweepRow]]:
    index.fresh()
    out: dict[str, list[sql.SweepRow]] = {}
    for r in sql.sweep_rows(index.catalog, now=time.time(), stale_after_s=index.stale_after_s,
                            sweep_id=sweep_id):
        out.setdefault(r.sweep_id, []).append(r)
    return out


def list_sweeps(index: RunIndex) -> m.SweepList:
    """Return every sweep of the index, newest first."""
    items = [m.SweepSummary(**_sweep_base(sid, rows, _varying(index, rows)))
             for sid, rows in _sweep_rows(index).items()]
    items.sort(key=lambda s: (s.started_at or "", s.id), reverse=True)
    return m.SweepList(total=len(items), items=items)


def sweep_entries(index: RunIndex, sid: str) -> tuple[RunEntry, ...]:
    """Return the entries of sweep ``sid``'s jobs (read now), in job order."""
    index.fresh()
    found = (index.entry(r) for r in sql.sweep_rels(index.catalog, sid))
    return tuple(sorted((e for e in found if e is not None), key=_job_key))


def sweep_detail(index: RunIndex, sid: str) -> m.SweepDetail | None:
    """Return sweep ``sid``: its jobs with only the varying parameters and final metrics, or None."""
    jobs = sweep_entries(index, sid)
    if not jobs:
        return None
    now = time.time()
    rows = [sql.SweepRow(sid, e.sweep_name, index.status_of(e, now), e.started_ts, e.started_at, e.params, None)
            for e in jobs]
    base = _sweep_base(sid, rows, varying_params(jobs))
    metric_names: dict[str, None] = {}
    out_jobs = []
    for e in jobs:
        fm = final_metrics(index, e)
        metric_names.update(dict.fromkeys(fm))
        params = {}
        for k in base["params"]:
            found, v = e.param(k)
            params[k] = v if found else None
        status = index.status_of(e, now)
        collapsed = isinstance(e.summary, dict) and e.summary.get("collapsed") is True
        out_jobs.append(m.SweepJob(run_id=e.id, job=e.sweep_job, status=status, params=params, metrics=fm,
                                   collapsed=collapsed, survived=outcome(status, collapsed) is True))
    def varies(k: str) -> bool:
        vals = [j.metrics.get(k) for j in out_jobs]
        return any(v is None or not values_equal(v, vals[0]) for v in vals[1:])

    names = sorted(metric_names, key=lambda k: not varies(k))  # varying metrics first (stable)
    score = score_key([e.task for e in jobs], names)
    better = better_of(score) if score else None
    # every job with its outcome (failed and collapsed ones count in N, running ones not yet), by index
    _, groups = group_replicates([(i, j.params, j.metrics, outcome(j.status, j.collapsed))
                                  for i, j in enumerate(out_jobs)], base["params"])
    seed_groups: list[m.SeedGroup] = []
    if any(g.total > 1 for g in groups):
        ranked = rank_groups(groups, score, better) if score and better in ("higher", "lower") else []
        top = best_group(groups, score, better) if score and better else None
        for gi, g in enumerate(groups):
            for i in g.jobs + g.failed:
                out_jobs[i].group = gi
            seed_groups.append(m.SeedGroup(
                params=g.group, jobs=[out_jobs[i].job for i in g.jobs], failed=[out_jobs[i].job for i in g.failed],
                n_jobs=g.total, n_completed=len(g.jobs), success_rate=g.success_rate, completed=g.completed,
                metrics={k: m.MetricStat(mean=st.mean, std=st.std, n=st.n, total=st.total,
                                         success_rate=st.success_rate, completed=st.completed)
                         for k, st in g.stats.items()},
                rank=next((r + 1 for r, x in enumerate(ranked) if x is g), None), best=g is top))
    return m.SweepDetail(**base, metrics=names, jobs=out_jobs, seed_groups=seed_groups, rank_metric=score,
                         rank_better=better if better in ("higher", "lower") else None)


def score_key(tasks: Iterable[str | None], metrics: Sequence[str]) -> str | None:
    """The metric that ranks a sweep's jobs: the first headline metric of its ``tasks`` with a
    direction among ``metrics``, else the first of ``metrics`` with one (:func:`better_of`)."""
    heads = [mm.key for mm in metrics_for(sorted({t for t in tasks if t})) if mm.key in metrics and mm.better != "none"]
    return next(iter(heads), None) or next((k for k in metrics if better_of(k) != "none"), None)


def contenders(s: m.SweepDetail, metric: str) -> list[int]:
    """The indices of ``s.jobs`` that may be its best job by ``metric``: survivors (completed, not
    collapsed) with a finite value and, where the sweep repeats configurations over seeds, only
    those of the configurations with the highest success rate for it
    (:func:`sdfrecon.records.replicates.most_reliable`): one that fails more often never wins by its survivors."""
    ok = [i for i, j in enumerate(s.jobs) if j.survived and as_number(j.metrics.get(metric)) is not None]
    if not s.seed_groups:
        return ok
    rates = {gi: g.metrics[metric].success_rate for gi, g in enumerate(s.seed_groups) if metric in g.metrics}
    top = max(rates.values(), default=None)
    allowed = {gi for gi, r in rates.items() if r == top}
    ok = [i for i in ok if s.jobs[i].group in allowed]
    return ok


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
