"""HTML pages: runs list, run page, sweeps, sweep page, compare page (server-rendered with Jinja2;
plots and the 3-D mesh viewer are drawn in the browser from the JSON API, with local assets only)."""
from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Callable
from urllib.parse import quote, urlencode

from fastapi import APIRouter, Query, Request
from fastapi.responses import HTMLResponse
from fastapi.templating import Jinja2Templates

from service import queries as q
from service.deps import IndexDep, StateDep
from service.files import IMAGE_SUFFIXES
from service.index import as_number, flatten
from sdfrecon.headline import HEADLINES, group_metrics, headline, metrics_for

TEMPLATES = Jinja2Templates(directory=str(Path(__file__).resolve().parent / "templates"))
router = APIRouter(include_in_schema=False)
STATUSES = ("running", "completed", "failed", "interrupted", "error")


def _fmt(v: Any) -> str:
    """Format a value for a table cell: numbers with 4 significant digits, others as JSON."""
    num = as_number(v)
    if num is not None:
        if isinstance(v, int):
            return str(v)
        return f"{num:.4g}"
    if v is None:
        return "—"
    if isinstance(v, str):
        return v
    return json.dumps(v)


TEMPLATES.env.filters["fmt"] = _fmt


@dataclass(frozen=True)
class Column:
    """A metric column of the runs list: flattened summary ``key``, header ``label``, cell format."""

    key: str
    label: str
    show: Callable[[Any], str] = _fmt

    @classmethod
    def of(cls, key: str) -> "Column":
        """A headline metric's column where ``key`` is one, else the key as it is."""
        m = next((m for ms in HEADLINES.values() for m in ms if m.key == key), None)
        return cls(key, m.label, m.format) if m else cls(key, key)
TEMPLATES.env.filters["short_time"] = lambda s: (s or "—")[:19].replace("T", " ")


def error_page(request: Request, status: int, message: str) -> HTMLResponse:
    """Return an HTML error page with ``status``."""
    return TEMPLATES.TemplateResponse(request, "error.html", {"status": status, "message": message},
                                      status_code=status)


@router.get("/", response_class=HTMLResponse)
def runs_page(request: Request, index: IndexDep,
              task: Annotated[list[str] | None, Query()] = None,
              scene: Annotated[list[str] | None, Query()] = None,
              status: Annotated[list[str] | None, Query()] = None,
              sweep: Annotated[list[str] | None, Query()] = None,
              param: Annotated[list[str] | None, Query()] = None,
              q_: Annotated[str | None, Query(alias="q")] = None,
              col: Annotated[list[str] | None, Query()] = None,
              sort: str = "started_at", order: str = "desc",
              limit: Annotated[int, Query(ge=1, le=1000)] = 100,
              offset: Annotated[int, Query(ge=0)] = 0) -> HTMLResponse:
    """Return the runs list with its filter form, sortable columns and pagination."""
    clean = lambda xs: tuple(x for x in (xs or ()) if x)  # noqa: E731 - empty form fields
    error = None
    try:
        params = q.parse_param_filters(clean(param))
    except ValueError as e:
        params, error = (), str(e)
    f = q.RunFilter(tasks=clean(task), scenes=clean(scene), statuses=clean(status),
                    sweeps=clean(sweep), params=params, q=q_ or None)
    pairs = q.select_runs(index, f, sort, order != "asc")
    snap = index.snapshot()
    counts: Counter[str] = Counter()
    for e, _ in pairs:
        counts.update(k for k, v in flatten(e.summary).items() if as_number(v) is not None)
    # the headline metrics of the listed tasks that some listed run has (sdfrecon/headline.py), or
    # the columns asked for (col=…); a summary key sorted by is always shown
    picked = clean(col)
    if picked:
        columns = [Column.of(k) for k in picked]
    else:
        columns = [Column(m.key, m.label, m.format) for m in metrics_for(sorted({e.task for e, _ in pairs
                                                                                   if e.task}))
                   if counts[m.key]]
        if not columns:  # tasks without a headline: the most common numeric keys
            columns = [Column.of(k) for k, _ in counts.most_common(5)]
    if sort not in q.BUILTIN_SORTS and sort not in {c.key for c in columns}:
        columns.insert(0, Column.of(sort))
    page = pairs[offset: offset + limit]
    rows = [(e, s, q.run_summary(e, s), flatten(e.summary)) for e, s in page]

    def link(**change: Any) -> str:
        items = [(k, v) for k, v in request.query_params.multi_items() if k not in change]
        items += [(k, str(v)) for k, v in change.items() if v is not None]
        return "/?" + urlencode(items)

    return TEMPLATES.TemplateResponse(request, "runs.html", {
        "rows": rows, "total": len(pairs), "offset": offset, "limit": limit, "columns": columns,
        "sort": sort, "order": order, "link": link, "error": error,
        "tasks": sorted({e.task for e in snap.entries if e.task}),
        "scenes": sorted({e.scene for e in snap.entries if e.scene}),
        "sweeps": sorted({e.sweep_id for e in snap.entries if e.sweep_id}),
        "statuses": STATUSES, "sel": {"task": clean(task), "scene": clean(scene),
                                      "status": clean(status), "sweep": clean(sweep)},
        "params": list(clean(param)), "q": q_ or "", "picked": list(picked),
        "sort_options": list(q.BUILTIN_SORTS) + sorted(counts), "metric_keys": sorted(counts),
    })


@router.get("/runs/{run_id}", response_class=HTMLResponse)
def run_page(request: Request, state: StateDep, run_id: str) -> HTMLResponse:
    """Return a run's page: record, metric curves, renders and GIFs, 3-D mesh viewer."""
    e = state.index.get(run_id)
    if e is None:
        return error_page(request, 404, f"no run {run_id!r}")
    d = q.run_detail(state.index, e)
    images = [a for a in d.artifacts if Path(a.path).suffix.lower() in IMAGE_SUFFIXES and a.exists]
    gifs = [a for a in images if a.path.lower().endswith(".gif")]
    stills = [a for a in images if a not in gifs]
    flat = flatten(d.summary)
    eval_strip = sorted((a for a in stills if a.path.startswith("eval/")), key=lambda a: a.path)
    return TEMPLATES.TemplateResponse(request, "run.html", {
        "run": d, "summary": flat, "headline": headline(d.task, flat), "eval_strip": eval_strip[:4],
        "stills": [a for a in stills if a not in eval_strip[:4]], "gifs": gifs,
        "meshes": [mm for mm in d.meshes if mm.exists and mm.glb_url],
        "config_json": json.dumps(d.config, indent=2, sort_keys=False),
        "three_ok": (state.settings.web_modules / "three" / "package.json").is_file(),
        "metrics_base": f"/api/runs/{quote(e.id, safe='')}/metrics/",
        "metric_groups": group_metrics([k for k in d.metric_keys if k not in ("step", "time")]),
    })


@router.get("/sweeps", response_class=HTMLResponse)
def sweeps_page(request: Request, index: IndexDep) -> HTMLResponse:
    """Return the list of sweeps."""
    return TEMPLATES.TemplateResponse(request, "sweeps.html", {"sweeps": q.list_sweeps(index).items})


@router.get("/sweeps/{sweep_id}", response_class=HTMLResponse)
def sweep_page(request: Request, index: IndexDep, sweep_id: str) -> HTMLResponse:
    """Return a sweep's page: the parameter table and plots of a metric against each parameter."""
    s = q.sweep_detail(index, sweep_id)
    if s is None:
        return error_page(request, 404, f"no sweep {sweep_id!r}")
    tasks = sorted({e.task for e in (index.get(j.run_id) for j in s.jobs) if e is not None and e.task})
    heads = [mm for mm in metrics_for(tasks) if mm.key in s.metrics]
    return TEMPLATES.TemplateResponse(request, "sweep.html", {
        "sweep": s, "api_url": f"/api/sweeps/{quote(s.id, safe='')}",
        # the parallel-coordinates axes beside the parameters: the tasks' headline metrics it has
        "headline_keys": [mm.key for mm in heads], "better": {mm.key: mm.better for mm in heads},
        "labels": {mm.key: mm.label + (" %" if mm.scale == 100.0 else "") for mm in heads},
        "scales": {mm.key: mm.scale for mm in heads}})


@router.get("/compare", response_class=HTMLResponse)
def compare_page(request: Request, index: IndexDep,
                 run: Annotated[list[str] | None, Query()] = None,
                 metric: Annotated[list[str] | None, Query()] = None) -> HTMLResponse:
    """Return the compare page: pick runs and metrics; their histories are overlaid."""
    chosen = [r for r in dict.fromkeys(run or ()) if r]
    found = {r: index.get(r) for r in chosen}
    entries = [e for e in found.values() if e is not None]
    unknown = [r for r, e in found.items() if e is None]
    keys: dict[str, None] = {}
    for e in entries:
        keys.update(dict.fromkeys(index.metric_table(e).keys))
    selected = [mk for mk in (metric or ()) if mk] or list(keys)[:6]
    api_url = "/api/compare?" + urlencode([("run", e.id) for e in entries] +
                                          [("metric", mk) for mk in selected] + [("max_points", 400)])
    recent = [e for e, _ in q.select_runs(index, q.RunFilter())[:50]]
    return TEMPLATES.TemplateResponse(request, "compare.html", {
        "entries": entries, "unknown": unknown, "metric_keys": list(keys), "selected": selected,
        "api_url": api_url if entries else None, "recent": recent, "chosen": [e.id for e in entries],
        "recent_ids": {e.id for e in recent},
    })
