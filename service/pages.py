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
from markupsafe import Markup, escape

from service import exports as ex
from service import queries as q
from service.deps import IndexDep, StateDep
from service.files import IMAGE_SUFFIXES
from service.index import as_number, flatten, lookup
from sdfrecon.records.headline import HEADLINES, best_index, better_of, group_metrics, headline, metrics_for, pair_table
from sdfrecon.records.replicates import outcome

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


def up_of(config: Any) -> str | None:
    """A run's up axis for pictures (its config's ``dataset.up``, three numbers) as ``"x,y,z"``."""
    up = lookup(config, "dataset.up") if isinstance(config, dict) else None
    if isinstance(up, (list, tuple)) and len(up) == 3 and all(as_number(u) is not None for u in up):
        return ",".join(str(as_number(u)) for u in up)
    return None


def viewer_attrs(mesh: Any, config: Any = None) -> Markup:
    """The data attributes the mesh viewer (static/viewer.js) reads for a mesh (a MeshOut) of a run
    with ``config``: its GLB, per-vertex error (.npy) and what that is measured to, its ground
    truth's GLB and the data's up axis."""
    attrs = {"data-src": mesh.glb_url, "data-error": mesh.error_url, "data-error-to": mesh.error_to,
             "data-gt": mesh.gt_glb_url, "data-up": up_of(config) if config is not None else None}
    return Markup(" ".join(f'{k}="{escape(v)}"' for k, v in attrs.items() if v))


TEMPLATES.env.globals["viewer_attrs"] = viewer_attrs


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
TEMPLATES.env.filters["basename"] = lambda p: str(p).rsplit("/", 1)[-1]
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
    total, page = q.select_runs(index, f, sort, order != "asc", limit, offset)
    # the numeric summary keys of the listed tasks (kept by the index per task), for the columns
    # and the sort menu
    counts = q.summary_key_counts(index, f)
    tasks = sorted({s.task for s in page if s.task} | {t for t in counts.tasks if t})
    # the headline metrics of the listed tasks that some run of theirs has (sdfrecon/records/headline.py),
    # or the columns asked for (col=…); a summary key sorted by is always shown
    picked = clean(col)
    if picked:
        columns = [Column.of(k) for k in picked]
    else:
        columns = [Column(m.key, m.label, m.format) for m in metrics_for(tasks) if counts.n.get(m.key)]
        if not columns:  # tasks without a headline: the most common numeric keys
            columns = [Column.of(k) for k, _ in Counter(counts.n).most_common(5)]
    if sort not in q.BUILTIN_SORTS and sort not in {c.key for c in columns}:
        columns.insert(0, Column.of(sort))
    rows = [(s, flatten(s.summary)) for s in page]

    def link(**change: Any) -> str:
        items = [(k, v) for k, v in request.query_params.multi_items() if k not in change]
        items += [(k, str(v)) for k, v in change.items() if v is not None]
        return "/?" + urlencode(items)

    return TEMPLATES.TemplateResponse(request, "runs.html", {
        "rows": rows, "total": total, "offset": offset, "limit": limit, "columns": columns,
        "sort": sort, "order": order, "link": link, "error": error,
        "tasks": q.distinct(index, "task"), "scenes": q.distinct(index, "scene"),
        "sweeps": q.distinct(index, "sweep_id"),
        "statuses": STATUSES, "sel": {"task": clean(task), "scene": clean(scene),
                                      "status": clean(status), "sweep": clean(sweep)},
        "params": list(clean(param)), "q": q_ or "", "picked": list(picked),
        "sort_options": list(q.BUILTIN_SORTS) + sorted(counts.n), "metric_keys": sorted(counts.n),
    })


def _viewable(meshes: list[Any]) -> list[Any]:
    """The meshes a viewer offers: the reconstructions (their ground truth is an overlay), or the
    ground-truth meshes where a run has nothing else."""
    ok = [mm for mm in meshes if mm.exists and mm.glb_url]
    return [mm for mm in ok if mm.role == "prediction"] or ok


@router.get("/runs/{run_id}", response_class=HTMLResponse)
def run_page(request: Request, state: StateDep, run_id: str) -> HTMLResponse:
    """Return a run's page: record, metric curves, renders and GIFs, 3-D mesh viewer, exports."""
    e = state.index.get(run_id)
    if e is None:
        return error_page(request, 404, f"no run {run_id!r}")
    d = ex.run_detail(state.index, e)
    images = [a for a in d.artifacts if Path(a.path).suffix.lower() in IMAGE_SUFFIXES and a.exists]
    gifs = [a for a in images if a.path.lower().endswith(".gif")]
    stills = [a for a in images if a not in gifs]
    flat = flatten(d.summary)
    eval_strip = sorted((a for a in stills if a.path.startswith("eval/")), key=lambda a: a.path)
    lead_gifs = gifs[:2] if not eval_strip else []  # no evaluation views (fit_points): the turntables lead
    return TEMPLATES.TemplateResponse(request, "run.html", {
        "run": d, "summary": flat, "headline": headline(d.task, flat), "eval_strip": eval_strip[:4],
        "stills": [a for a in stills if a not in eval_strip[:4]], "lead_gifs": lead_gifs,
        "gifs": [a for a in gifs if a not in lead_gifs],
        # the viewer offers the run's meshes, then its exports' (newest first)
        "run_meshes": _viewable(d.meshes),
        "meshes": _viewable(d.meshes) + [mm for x in d.exports for mm in x.meshes],
        "config_json": json.dumps(d.config, indent=2, sort_keys=False),
        "three_ok": (state.settings.web_modules / "three" / "package.json").is_file(),
        "metrics_base": f"/api/runs/{quote(e.id, safe='')}/metrics/",
        "metric_groups": group_metrics([k for k in d.metric_keys if k not in ("step", "time")]),
    })


@router.get("/sweeps", response_class=HTMLResponse)
def sweeps_page(request: Request, index: IndexDep) -> HTMLResponse:
    """Return the list of sweeps."""
    return TEMPLATES.TemplateResponse(request, "sweeps.html", {"sweeps": q.list_sweeps(index).items})


PAIR_KEYS = ("dataset.n_views",)  # parameters whose values a sweep page sets side by side (20 views vs all)


def _delta(m: Any, a: Any, b: Any) -> tuple[str, str]:
    """``b − a`` for headline metric ``m`` as shown (with its unit) and whether it is a gain
    (``good``), a loss (``bad``) or neither (``""``)."""
    x, y = as_number(a), as_number(b)
    if x is None or y is None:
        return "—", ""
    d = y - x
    text = m.format(abs(d))
    sign = "+" if d > 0 else ("−" if d < 0 else "±")
    kind = "" if d == 0 or m.better == "none" else ("good" if (d > 0) == (m.better == "higher") else "bad")
    return sign + text, kind


@router.get("/sweeps/{sweep_id}", response_class=HTMLResponse)
def sweep_page(request: Request, index: IndexDep, sweep_id: str) -> HTMLResponse:
    """Return a sweep's page: the parameter table and plots of a metric against each parameter."""
    s = q.sweep_detail(index, sweep_id)
    if s is None:
        return error_page(request, 404, f"no sweep {sweep_id!r}")
    tasks = sorted({e.task for e in (index.get(j.run_id) for j in s.jobs) if e is not None and e.task})
    heads = [mm for mm in metrics_for(tasks) if mm.key in s.metrics]
    # the metrics to pick from: the headline first (the first one scores the best job), then the rest
    head_keys = [mm.key for mm in heads if mm.better != "none"]
    ordered = head_keys + [k for k in s.metrics if k not in head_keys]
    columns = [mm.key for mm in heads] + [k for k in s.metrics if k not in {mm.key for mm in heads}]
    better = {k: better_of(k) for k in s.metrics}
    score = s.rank_metric  # the first of ordered with a direction (q.score_key)
    # the best job: among the contenders only (survivors; of the most reliable configurations
    # where the sweep repeats them over seeds: one that fails more often never wins by its survivors)
    cands = q.contenders(s, score) if score else []
    i = best_index([s.jobs[c].metrics.get(score) for c in cands], better[score]) if score else None
    best = None if i is None else cands[i]
    pairs = None
    for key in PAIR_KEYS:
        if key in s.params:
            values, rows = pair_table([(j.job, j.params, j.metrics, outcome(j.status, j.collapsed)) for j in s.jobs],
                                      key, s.params)
            shown = [mm for mm in heads if mm.better != "none"][:4]
            if rows and shown:
                pairs = {"key": key, "values": values, "rows": rows, "metrics": shown,
                         "others": list(rows[0].group), "repeated": any(r.seeds > 1 for r in rows)}
            break
    seeds = None
    if s.seed_groups:
        seeds = {"keys": list(s.seed_groups[0].params), "groups": s.seed_groups,
                 "metrics": [mm for mm in heads if mm.better != "none"][:5]}
    return TEMPLATES.TemplateResponse(request, "sweep.html", {
        "sweep": s, "seeds": seeds, "api_url": f"/api/sweeps/{quote(s.id, safe='')}", "ordered": ordered,
        "all_better": better, "best_job": None if best is None else s.jobs[best].job, "score": score,
        "score_label": next((mm.label for mm in heads if mm.key == score), score),
        "pairs": pairs, "delta": _delta, "columns": columns,
        "column_labels": {mm.key: mm.label + (" %" if mm.scale == 100.0 else "") for mm in heads},
        "column_metric": {mm.key: mm for mm in heads},
        # the parallel-coordinates axes beside the parameters: the tasks' headline metrics it has
        "headline_keys": [mm.key for mm in heads], "better": {mm.key: mm.better for mm in heads},
        "labels": {mm.key: mm.label + (" %" if mm.scale == 100.0 else "") for mm in heads},
        "scales": {mm.key: mm.scale for mm in heads}})


SIDE_BY_SIDE = 4  # runs shown in columns (headline, images, meshes); histories overlay them all
# overrides that say where or how a run was kept, not what it computed: not shown as differences
BOOKKEEPING = ("runs_dir", "progress", "sweep", "profile", "threads", "min_free_mb", "resume", "hydra", "task.gif")


def _param_text(v: Any) -> Any:
    """A parameter's value for a table cell: a config group (a dict) by its name, other
    containers as short JSON."""
    if isinstance(v, dict):
        return v.get("name", json.dumps(v)[:40] + "…")
    if isinstance(v, list):
        text = json.dumps(v)
        return text if len(text) <= 40 else text[:39] + "…"
    return v
# plotted against training time where logged: key → (axis title, scale of the shown value)
TIME_METRICS = {"psnr": ("PSNR (dB)", 1.0), "chamfer_l1_frac": ("Chamfer-L1 (% of the diagonal)", 100.0),
                "held_out_distance_frac": ("held-out distance (% of the diagonal)", 100.0)}


def best_shown(m: Any, values: list[Any]) -> int | None:
    """The index of the best of ``values`` by headline metric ``m`` (:func:`best_index`), None
    where the best looks like another as shown (11 s against 11 s is no win to mark)."""
    i = best_index(values, m.better)
    if i is None:
        return None
    shown = m.format(values[i])
    return None if any(j != i and m.format(v) == shown for j, v in enumerate(values)) else i


def _eval_images(d: Any) -> dict[str, Any]:
    """A run's evaluation images by view name (``eval/<view>.png`` → ``<view>``)."""
    return {Path(a.path).stem: a for a in d.artifacts
            if a.path.startswith("eval/") and a.exists and Path(a.path).suffix.lower() in IMAGE_SUFFIXES}


@router.get("/compare", response_class=HTMLResponse)
def compare_page(request: Request, state: StateDep,
                 run: Annotated[list[str] | None, Query()] = None,
                 metric: Annotated[list[str] | None, Query()] = None) -> HTMLResponse:
    """Return the compare page: 2–4 runs side by side (headline table with the best marked, the
    parameters that differ, evaluation images aligned by view, synchronised mesh viewers) and the
    histories of every chosen run overlaid (the headline quality against training time, then the
    picked metrics against the step)."""
    index = state.index
    chosen = [r for r in dict.fromkeys(run or ()) if r]
    found = {r: index.get(r) for r in chosen}
    entries = [e for e in found.values() if e is not None]
    unknown = [r for r, e in found.items() if e is None]
    keys: dict[str, None] = {}
    for e in entries:
        keys.update(dict.fromkeys(index.metric_table(e).keys))
    selected = [mk for mk in (metric or ()) if mk] or [k for k in keys if k not in ("step", "time")][:6]
    runs_q = [("run", e.id) for e in entries]
    api_url = "/api/compare?" + urlencode(runs_q + [("metric", mk) for mk in selected] + [("max_points", 400)])
    time_keys = [k for k in TIME_METRICS if k in keys]
    time_url = ("/api/compare?" + urlencode(runs_q + [("metric", k) for k in time_keys] +
                                            [("x", "train_seconds"), ("max_points", 400)])) \
        if time_keys and "train_seconds" in keys else None
    recent = q.recent_runs(index, 50)
    side = entries[:SIDE_BY_SIDE]
    details = [q.run_detail(index, e) for e in side]
    flats = [flatten(e.summary) for e in side]
    rows = []
    for mm in metrics_for([e.task for e in side]):
        vals = [f.get(mm.key) for f in flats]
        if any(as_number(v) is not None for v in vals):
            rows.append((mm, vals, best_shown(mm, vals)))
    differs = [k for k in (q.varying_params(side) if len(side) > 1 else [])
               if not k.lstrip("+~").startswith(BOOKKEEPING)]
    params = [(k, [_param_text(e.param(k)[1]) for e in side]) for k in differs[:8]]
    images = [_eval_images(d) for d in details]
    views = sorted(set().union(*images)) if images else []
    shared = [v for v in views if all(v in im for im in images)] or views
    meshes = [(_viewable(d.meshes) or [None])[0] for d in details]
    return TEMPLATES.TemplateResponse(request, "compare.html", {
        "entries": entries, "unknown": unknown, "metric_keys": list(keys), "selected": selected,
        "api_url": api_url if entries else None, "time_url": time_url if entries else None,
        "time_axes": {k: {"title": TIME_METRICS[k][0], "scale": TIME_METRICS[k][1]} for k in time_keys},
        "recent": recent, "chosen": [e.id for e in entries], "recent_ids": {e.id for e in recent},
        "side": side, "more": len(entries) - len(side), "headline_rows": rows, "params": params,
        "views": shared[:4], "n_views": len(shared), "images": images, "meshes": meshes,
        "three_ok": (state.settings.web_modules / "three" / "package.json").is_file(),
    })
