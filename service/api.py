"""JSON API routes (``/api/...``): runs, metrics, files and meshes, sweeps, comparisons."""
from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, HTTPException, Query, Request
from fastapi.responses import Response
from pydantic import StringConstraints

from service import exports as ex
from service import models as m
from service import queries as q
from service.deps import GlbDep, IndexDep, RunDep, StateDep
from service.files import MEDIA_TYPES, file_response, media_type_for, safe_path
from service.glb import MeshConversionError

router = APIRouter(prefix="/api")

NOT_FOUND: dict[int | str, dict[str, Any]] = {404: {"model": m.ErrorOut, "description": "not found"}}
INVALID: dict[int | str, dict[str, Any]] = {422: {"model": m.ErrorOut, "description": "invalid query"}}


def _binary(media_types: list[str], what: str) -> dict[int | str, dict[str, Any]]:
    body = {mt.split(";")[0]: {"schema": {"type": "string", "format": "binary"}} for mt in media_types}
    return {
        200: {"content": body, "description": what},
        206: {"content": body, "description": "the requested byte range"},
        304: {"description": "not modified (If-None-Match matched the ETag)"},
        416: {"description": "range not satisfiable"},
        **NOT_FOUND,
        **INVALID,
    }


ParamFilter = Annotated[str, StringConstraints(pattern=r"^[^=]+=")]
MaxPoints = Annotated[int | None, Query(ge=1, le=100_000, description="downsample to at most this many points")]


@router.get("/health", tags=["meta"], response_model=m.Health, summary="Liveness and number of indexed runs")
def health(state: StateDep) -> m.Health:
    """Return ``ok`` with the runs directory and how many runs the index holds."""
    return m.Health(runs_dir=str(state.index.root), n_runs=state.index.count())


@router.get("/runs", tags=["runs"], response_model=m.RunList, responses=INVALID, summary="List and filter runs")
def list_runs(
    index: IndexDep,
    task: Annotated[list[str] | None, Query(description="task name(s), e.g. render")] = None,
    scene: Annotated[list[str] | None, Query(description="scene name(s), e.g. torus")] = None,
    status: Annotated[list[m.RunStatus] | None, Query(description="status(es) as shown")] = None,
    sweep: Annotated[list[str] | None, Query(description="sweep id(s) or name(s)")] = None,
    param: Annotated[list[ParamFilter] | None,
                     Query(description="key=value of an override or a config value, "
                                       "e.g. renderer.eps=1e-5 (numbers compared numerically)")] = None,
    q_: Annotated[str | None, Query(alias="q", description="substring of the run id")] = None,
    sort: Annotated[str, Query(description="started_at, ended_at, wall_time_s, id, task, scene, "
                                           "status, or any summary metric (dots for nesting)")] = "started_at",
    order: Annotated[Literal["asc", "desc"], Query()] = "desc",
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Annotated[int, Query(ge=0)] = 0,
) -> m.RunList:
    """Return one page of the runs that match every filter, sorted, with the total count."""
    try:
        params = q.parse_param_filters(param or ())
    except ValueError as e:
        raise HTTPException(status_code=422, detail=str(e)) from None
    f = q.RunFilter(tasks=tuple(task or ()), scenes=tuple(scene or ()), statuses=tuple(status or ()),
                    sweeps=tuple(sweep or ()), params=params, q=q_ or None)
    total, items = q.select_runs(index, f, sort, order == "desc", limit, offset)
    return m.RunList(total=total, offset=offset, limit=limit, items=items)


@router.get("/runs/{run_id}", tags=["runs"], response_model=m.RunDetail, responses=NOT_FOUND,
            summary="One run's record")
def get_run(index: IndexDep, run: RunDep) -> m.RunDetail:
    """Return the record of a run: config, overrides, status, times, summary, artifacts, meshes,
    exports."""
    return ex.run_detail(index, run)


@router.get("/runs/{run_id}/exports", tags=["runs"], response_model=m.ExportList, responses=NOT_FOUND,
            summary="A run's exports (task=export)")
def get_exports(index: IndexDep, run: RunDep) -> m.ExportList:
    """Return the exports of a run (``<run>/export/<time>/``), newest first: status, resolution,
    level, faces, components, texture size, files and the meshes the viewer shows."""
    return ex.list_exports(index, run)


@router.get("/runs/{run_id}/metrics", tags=["metrics"], response_model=m.MetricsHistory,
            responses={**NOT_FOUND, **INVALID},
            summary="A run's metric history")
def get_metrics(index: IndexDep, run: RunDep, max_points: MaxPoints = None,
                key: Annotated[list[str] | None, Query(description="only these metrics")] = None) -> m.MetricsHistory:
    """Return every numeric metric of ``metrics.jsonl`` in columns, evenly downsampled on request."""
    return q.history(index, run, key, max_points)


@router.get("/runs/{run_id}/metrics/{key:path}", tags=["metrics"], response_model=m.MetricSeries,
            responses={**NOT_FOUND, **INVALID}, summary="One metric's history")
def get_metric(index: IndexDep, run: RunDep, key: str, max_points: MaxPoints = None) -> m.MetricSeries:
    """Return the history of one metric (LTTB-downsampled to ``max_points``); 404 if never logged."""
    s = q.series(index, run, key, max_points)
    if s is None:
        raise HTTPException(status_code=404, detail=f"run {run.id!r} has no metric {key!r}")
    return m.MetricSeries(run_id=run.id, key=key, returned_points=len(s.steps), **s.model_dump())


def _serve_file(request: Request, index: IndexDep, run: RunDep, path: str) -> Response:
    target = safe_path(run.dir, path, root=index.root)
    if target is None:
        raise HTTPException(status_code=404, detail=f"run {run.id!r} has no file {path!r}")
    try:
        return file_response(request, target, media_type_for(target) or "application/octet-stream")
    except FileNotFoundError:
        raise HTTPException(status_code=404, detail=f"run {run.id!r} has no file {path!r}") from None


@router.get("/runs/{run_id}/files/{path:path}", tags=["files"], response_class=Response,
            responses=_binary(list(MEDIA_TYPES.values()), "the file"),
            summary="A file of a run (images, GIFs, meshes, metrics)")
def get_file(request: Request, index: IndexDep, run: RunDep, path: str) -> Response:
    """Return a file of the run directory (allow-listed types only) with ETag, 304 and ranges."""
    return _serve_file(request, index, run, path)


@router.get("/runs/{run_id}/meshes/{name}", tags=["files"], response_class=Response,
            responses=_binary(["application/ply", "model/gltf-binary", "model/obj", "model/stl"],
                              "the mesh: as stored (.ply) or converted to binary glTF (.glb)"),
            summary="A mesh of a run (or of one of its exports) as PLY or GLB")
def get_mesh(request: Request, index: IndexDep, glb: GlbDep, run: RunDep, name: str) -> Response:
    """Return a mesh artifact as stored, or as GLB with normals (converted once, then cached)."""
    found = q.find_mesh(run, name) or ex.find_mesh(index, run, name)
    missing = HTTPException(status_code=404, detail=f"run {run.id!r} has no mesh {name!r}")
    if found is None:
        raise missing
    rel, want, stored = found
    src = safe_path(run.dir, rel, root=index.root)
    if src is None:
        raise missing
    if want == stored:
        return file_response(request, src, media_type_for(src) or "application/octet-stream",
                             filename=src.name)
    if want != "glb":
        raise missing
    try:
        out = glb.get(src)
        return file_response(request, out, MEDIA_TYPES[".glb"], etag=f'"glb-{glb.key_for(src)[:20]}"',
                             filename=f"{q.mesh_name(rel)}.glb")
    except FileNotFoundError:
        raise missing from None
    except MeshConversionError as e:
        raise HTTPException(status_code=422, detail=str(e)) from None


@router.get("/sweeps", tags=["sweeps"], response_model=m.SweepList, summary="List sweeps")
def list_sweeps(index: IndexDep) -> m.SweepList:
    """Return every sweep (Hydra multirun), newest first, with the parameters that vary."""
    return q.list_sweeps(index)


@router.get("/sweeps/{sweep_id}", tags=["sweeps"], response_model=m.SweepDetail, responses=NOT_FOUND,
            summary="One sweep")
def get_sweep(index: IndexDep, sweep_id: str) -> m.SweepDetail:
    """Return a sweep's jobs with only the parameters that vary and their final metrics."""
    s = q.sweep_detail(index, sweep_id)
    if s is None:
        raise HTTPException(status_code=404, detail=f"no sweep {sweep_id!r}")
    return s


@router.get("/compare", tags=["metrics"], response_model=m.Comparison, responses={**NOT_FOUND, **INVALID},
            summary="Histories of several runs side by side")
def compare(index: IndexDep,
            run: Annotated[list[str], Query(min_length=1, max_length=50, description="run ids")],
            metric: Annotated[list[str] | None, Query(description="metrics (default: all)")] = None,
            max_points: MaxPoints = None,
            x: Annotated[str | None, Query(min_length=1, description="plot against this metric instead of the "
                                           "step, e.g. train_seconds (rows holding both)")] = None) -> m.Comparison:
    """Return, for each run, the final values and histories of the metrics (404 for an unknown run)."""
    entries, seen = [], set()
    for rid in run:
        if rid in seen:
            continue
        seen.add(rid)
        e = index.get(rid)
        if e is None:
            raise HTTPException(status_code=404, detail=f"no run {rid!r}")
        entries.append(e)
    return q.compare(index, entries, metric or [], max_points, x)


def add_head_routes() -> None:
    """Answer HEAD on the file routes too (headers only; not listed in the OpenAPI schema)."""
    router.add_api_route("/runs/{run_id}/files/{path:path}", get_file, methods=["HEAD"],
                         include_in_schema=False, response_class=Response)
    router.add_api_route("/runs/{run_id}/meshes/{name}", get_mesh, methods=["HEAD"],
                         include_in_schema=False, response_class=Response)


add_head_routes()
