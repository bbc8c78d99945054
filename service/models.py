"""Typed response models of the results service's JSON API (they make ``/openapi.json``)."""
from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, Field

RunStatus = Literal["running", "completed", "failed", "interrupted", "error"]
"""A run's status as served: the record's, ``interrupted`` for a ``running`` record whose heartbeat
is stale, or ``error`` when the record is missing, unreadable or not a run record."""


class Health(BaseModel):
    """Liveness of the service and the size of its index."""

    status: Literal["ok"] = "ok"
    runs_dir: str
    n_runs: int


class SweepRef(BaseModel):
    """The sweep a run belongs to."""

    id: str = Field(description="sweep id: its directory relative to the runs root, '/' → '--'")
    name: str | None = None
    job: int | str | None = None


class ArtifactOut(BaseModel):
    """One artifact listed in a run record, with the URL that serves it."""

    path: str = Field(description="path relative to the run directory")
    kind: str
    description: str | None = None
    url: str
    exists: bool
    size: int | None = None
    media_type: str | None = Field(None, description="media type served, None if not servable")


class MeshOut(BaseModel):
    """A mesh artifact of a run: the file as stored (PLY) and as GLB (converted on demand)."""

    name: str = Field(description="name used in /meshes/{name}.ply and /meshes/{name}.glb")
    path: str
    exists: bool
    size: int | None = None
    format: str | None = Field(None, description="stored format: ply, glb, obj or stl")
    url: str = Field(description="the mesh as stored")
    glb_url: str | None = Field(None, description="the mesh as binary glTF with normals")
    role: Literal["prediction", "ground_truth"] = Field(
        "prediction", description="a reconstruction (artifact kind mesh) or a ground truth (gt_mesh)")
    error_url: str | None = Field(
        None, description="float32 .npy: each vertex's distance to the ground truth, as a fraction "
                          "of its bounding-box diagonal (written at evaluation; same vertex order)")
    error_to: str | None = Field(None, description="what error_url measures to: mesh, sdf or points")
    gt_name: str | None = Field(None, description="the mesh (role ground_truth) this one was scored against")
    gt_glb_url: str | None = Field(None, description="that ground truth as binary glTF")


class ErrorInfo(BaseModel):
    """The error of a failed run."""

    type: str | None = None
    message: str | None = None
    traceback: str | None = None


class RunSummary(BaseModel):
    """One run in a listing."""

    id: str
    task: str | None = None
    scene: str | None = None
    status: RunStatus
    record_status: str | None = Field(None, description="status written in run.json")
    started_at: str | None = None
    ended_at: str | None = None
    heartbeat_at: str | None = None
    wall_time_s: float | None = None
    sweep: SweepRef | None = None
    summary: dict[str, Any] = Field(default_factory=dict)
    problem: str | None = Field(None, description="why the record could not be read")
    n_artifacts: int = 0
    n_meshes: int = 0
    url: str = Field(description="the run's page")


class RunList(BaseModel):
    """A page of runs and the number of runs matching the filters."""

    total: int
    offset: int
    limit: int
    items: list[RunSummary]


class ExportFileOut(BaseModel):
    """One file of an export (an artifact of its record), with the URL that serves it."""

    path: str = Field(description="path relative to the run directory: export/<time>/<file>")
    kind: str = Field(description="artifact kind: mesh, textured_mesh, material or texture")
    url: str
    exists: bool
    size: int | None = None
    media_type: str | None = Field(None, description="media type served, None if not servable")


class ExportOut(BaseModel):
    """One export of a run (``task=export``: ``<run>/export/<time>/`` with a record of its own):
    what it made and the files it wrote. An export belongs to its run and is not a run of the list."""

    name: str = Field(description="its directory under export/: the time it started, YYYYmmdd-HHMMSS")
    dir: str = Field(description="its directory relative to the run directory")
    record_id: str | None = Field(None, description="the id written in its run.json")
    status: RunStatus
    record_status: str | None = Field(None, description="status written in its run.json")
    problem: str | None = Field(None, description="why its record could not be read")
    started_at: str | None = None
    ended_at: str | None = None
    wall_time_s: float | None = None
    resolution: int | None = Field(None, description="marching-cubes points per axis (task.resolution)")
    level: float | None = Field(None, description="the level meshed, in the input's world units")
    level_reason: str | None = Field(None, description="how the level was chosen (task.level auto or given)")
    vertices: int | None = None
    faces: int | None = Field(None, description="faces of mesh.ply after cleaning")
    components: int | None = Field(None, description="connected components of mesh.ply")
    texture_size: int | None = Field(None, description="side of the square texture in pixels (None: untextured)")
    overrides: list[str] = Field(default_factory=list, description="its command line")
    summary: dict[str, Any] = Field(default_factory=dict)
    error: ErrorInfo | None = None
    files: list[ExportFileOut] = Field(default_factory=list)
    meshes: list[MeshOut] = Field(default_factory=list, description=(
        "what the viewer shows: mesh.ply (glb_url: converted) and textured.glb (served as stored)"))
    url: str = Field(description="where the run's page shows it")


class ExportList(BaseModel):
    """A run's exports, newest first."""

    run_id: str
    total: int
    items: list[ExportOut]


class RunDetail(RunSummary):
    """The full record of a run."""

    record_id: str | None = Field(None, description="the id written in run.json")
    dir: str = Field(description="run directory relative to the runs root")
    overrides: list[str] = Field(default_factory=list)
    config: dict[str, Any] = Field(default_factory=dict)
    git: dict[str, Any] | None = None
    host: str | None = None
    pid: int | None = None
    artifacts: list[ArtifactOut] = Field(default_factory=list)
    meshes: list[MeshOut] = Field(default_factory=list)
    error: ErrorInfo | None = None
    metric_keys: list[str] = Field(default_factory=list, description="numeric keys of metrics.jsonl")
    exports: list[ExportOut] = Field(default_factory=list, description=(
        "its exports (task=export), newest first; also at /api/runs/{run_id}/exports"))


class MetricsHistory(BaseModel):
    """A run's metric history in columns: ``series[key][i]`` was logged at ``steps[i]``."""

    run_id: str
    total_points: int = Field(description="rows in metrics.jsonl")
    returned_points: int
    keys: list[str]
    steps: list[float]
    series: dict[str, list[float | None]]


class MetricSeries(BaseModel):
    """One metric's history: ``values[i]`` at ``steps[i]``."""

    run_id: str
    key: str
    total_points: int
    returned_points: int
    steps: list[float]
    values: list[float | None]


class SweepSummary(BaseModel):
    """A sweep (a Hydra multirun) in a listing."""

    id: str
    name: str | None = None
    n_jobs: int
    statuses: dict[str, int]
    started_at: str | None = None
    params: list[str] = Field(description="the parameters that vary between its jobs")
    url: str


class SweepList(BaseModel):
    """All sweeps, newest first."""

    total: int
    items: list[SweepSummary]


class SweepJob(BaseModel):
    """One job of a sweep: its varying parameters and final metrics."""

    run_id: str
    job: int | str | None = None
    status: RunStatus
    params: dict[str, Any]
    metrics: dict[str, float | None]
    collapsed: bool = Field(False, description="the fit collapsed (summary.collapsed), whatever its status")
    survived: bool = Field(False, description=(
        "completed and not collapsed: the job counts in its configuration's statistics (n); a job "
        "that ended otherwise counts only in N"))
    group: int | None = Field(None, description="its configuration: an index into seed_groups (None if none)")


class MetricStat(BaseModel):
    """A metric over a configuration's seeds: mean ± std over its survivors, n of N."""

    mean: float = Field(description="over the n survivors")
    std: float = Field(description="sample standard deviation (0 for one run)")
    n: int = Field(description="runs that completed (not collapsed) with a finite value")
    total: int = Field(description="N: every ended job of the configuration, failed and collapsed ones included")
    success_rate: float = Field(description="n / N")
    completed: str = Field(description='"n of N completed"')


class SeedGroup(BaseModel):
    """One configuration of a sweep repeated over seeds (``seeds=N``): its parameters (the varying
    ones less the seed), its completed and its failed jobs, its success rate and each final
    metric's mean ± std over the survivors; its rank among the configurations by the sweep's
    ``rank_metric`` — success rate first, then the mean: one that fails more often never ranks
    above one that fails less, whatever its survivors' mean."""

    params: dict[str, Any]
    jobs: list[int | str | None] = Field(description="the survivors: completed, not collapsed")
    failed: list[int | str | None] = Field(default_factory=list, description=(
        "the jobs that ended without a result: failed (a collapsed fit included), interrupted, unreadable"))
    n_jobs: int = Field(0, description="N: its ended jobs (a running one is not counted until it ends)")
    n_completed: int = Field(0, description="n: its survivors")
    success_rate: float = Field(0.0, description="n / N")
    completed: str = Field("", description='"n of N completed"')
    metrics: dict[str, MetricStat]
    rank: int | None = Field(None, description="1 = best by rank_metric (success rate first); None without one")
    best: bool = Field(False, description="the best configuration by rank_metric (no tie with the next)")


class SweepDetail(SweepSummary):
    """A sweep's jobs, only the parameters that vary, and their final metrics."""

    metrics: list[str] = Field(description="numeric final metrics of its jobs")
    jobs: list[SweepJob]
    seed_groups: list[SeedGroup] = Field(default_factory=list, description=(
        "the jobs by configuration, with their success rate and mean ± std over the survivors; "
        "empty unless the sweep repeats configurations over seeds"))
    rank_metric: str | None = Field(None, description=(
        "the metric that ranks jobs and configurations (the tasks' first headline metric with a "
        "direction); configurations rank by success rate first, then by it"))
    rank_better: Literal["higher", "lower"] | None = None


class SeriesOut(BaseModel):
    """A metric history without its run id (inside a comparison)."""

    total_points: int
    steps: list[float]
    values: list[float | None]


class CompareRun(BaseModel):
    """One run of a comparison: final values and histories of the compared metrics."""

    run_id: str
    task: str | None = None
    scene: str | None = None
    status: RunStatus
    final: dict[str, float | None]
    series: dict[str, SeriesOut]


class Comparison(BaseModel):
    """Histories of several runs side by side."""

    metrics: list[str]
    runs: list[CompareRun]
    x: str = Field("step", description="what the series' steps are: the step, or the metric asked for as x")


class ErrorOut(BaseModel):
    """An error: a message, or FastAPI's list of validation problems (422)."""

    detail: str | list[dict[str, Any]]
