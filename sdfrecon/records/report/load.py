"""The sweep report's reading: a sweep directory's job records as :class:`Job` rows (flattened
config, final metrics, curves, images), the swept parameters found among them
(:func:`swept_params`), and the labels and number formats every table and figure uses."""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

from sdfrecon.records.replicates import REPLICATE_KEYS, outcome
from sdfrecon.records.scan import sweep_jobs


#: config keys never shown as swept: the sweep's own bookkeeping and derived names
HIDDEN_KEYS = ("sweep_point", "sweep_points.", "runs_dir", "task.subject", "sweep_name", "progress", "min_free_mb",
               "threads", "profile", "resume")
#: config groups whose other keys follow their ``name``
GROUPS = ("dataset", "model.density", "model.sdf", "model.color", "scene", "renderer", "task", "camera")

#: (column, header, format) of the metric columns, in table order
METRICS: tuple[tuple[str, str, str], ...] = (
    ("psnr", "PSNR dB", "{:.2f}"), ("ssim", "SSIM", "{:.3f}"),
    ("chamfer_l1_pct", "Chamfer-L1 %", "{:.3f}"), ("fscore", "F@1%", "{:.3f}"),
    ("surface_bias_pct", "bias %", "{:+.3f}"), ("final_beta", "β final", "{:.4g}"),
    ("final_s", "s final", "{:.4g}"), ("n_train_views", "views", "{:d}"), ("steps", "steps", "{:d}"),
    ("train_seconds", "train s", "{:.0f}"), ("wall_time_s", "wall s", "{:.0f}"),
)


@dataclass
class Job:
    """One sweep job as the report sees it."""

    num: str
    dir: Path
    status: str
    params: dict[str, Any]            # the flattened resolved config
    metrics: dict[str, Any]
    error: str | None = None
    curve: list[tuple[float, float]] = field(default_factory=list)  # (train s, held-out PSNR)
    eval_image: Path | None = None
    mesh_thumb: Path | None = None
    task: str | None = None
    summary: dict[str, Any] = field(default_factory=dict)  # the flattened summary (headline.py keys)
    collapsed: bool = False  # summary.collapsed: the fit collapsed (recorded failed, or completed)
    collapse_reason: str | None = None  # summary.collapse_reason

    def get(self, key: str, default: Any = None) -> Any:
        return self.params.get(key, default)

    @property
    def outcome(self) -> bool | None:
        """How the job counts in its configuration's statistics (:func:`sdfrecon.records.replicates.outcome`):
        True completed, False failed or collapsed, None still running."""
        return outcome(self.status, self.collapsed)

    def row(self, keys: Sequence[str]) -> tuple[str, dict[str, Any], dict[str, Any], bool | None]:
        """(number, values of ``keys``, summary, outcome): a row for the grouping of replicates."""
        return (self.num, {k: self.params.get(k) for k in keys}, self.summary, self.outcome)


def flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    """Return ``d`` (nested dicts) as ``{"a.b.c": leaf}``; lists become JSON strings."""
    out: dict[str, Any] = {}
    if isinstance(d, dict):
        for k, v in d.items():
            out.update(flatten(v, f"{prefix}{k}."))
        return out
    key = prefix[:-1]
    out[key] = json.dumps(d) if isinstance(d, (list, tuple)) else d
    return out


def _number(v: Any) -> float | None:
    if isinstance(v, bool) or v is None:
        return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _error_line(rec: dict[str, Any]) -> str | None:
    err = rec.get("error")
    if not err:
        return None
    if isinstance(err, dict):
        msg = str(err.get("message") or "").strip().splitlines()
        return f"{err.get('type', 'Error')}: {msg[0] if msg else ''}".strip()
    return str(err).strip().splitlines()[0] if str(err).strip() else None


def _curve(run_dir: Path) -> list[tuple[float, float]]:
    out = []
    try:
        with open(run_dir / "metrics.jsonl", encoding="utf-8") as f:
            for line in f:
                try:
                    row = json.loads(line)
                except ValueError:
                    continue  # a line cut by a kill: skip it, keep the rest
                if row.get("kind") == "eval":
                    t, p = _number(row.get("train_seconds")), _number(row.get("psnr"))
                    if t is not None and p is not None:
                        out.append((t, p))
    except OSError:
        pass
    return out


def load_jobs(sweep_dir: str | Path, records: Sequence[dict[str, Any]] | None = None) -> list[Job]:
    """Return the sweep's jobs (from ``records`` if given, else read from ``sweep_dir``)."""
    recs = list(records) if records is not None else sweep_jobs(sweep_dir)
    jobs = []
    for rec in recs:
        d = Path(rec["_dir"])
        s = rec.get("summary") or {}
        views = s.get("views") if isinstance(s.get("views"), dict) else {}
        m: dict[str, Any] = {k: _number(s.get(k)) for k in ("psnr", "ssim", "fscore", "train_seconds")}
        for k in ("chamfer_l1_frac", "surface_bias_frac"):
            v = _number(s.get(k))
            m[k.replace("_frac", "_pct")] = None if v is None else 100.0 * v
        m["final_beta"], m["final_s"] = _number(s.get("beta")), _number(s.get("s"))
        m["steps"] = int(s["steps"]) if _number(s.get("steps")) is not None else None
        m["n_train_views"] = int(views["n_train"]) if _number(views.get("n_train")) is not None else None
        m["wall_time_s"] = _number(rec.get("wall_time_s"))
        evals = sorted((d / "eval").glob("*.png")) if (d / "eval").is_dir() else []
        gif = d / "turntable_geometry.gif"
        sweep = rec.get("sweep") or {}
        jobs.append(Job(num=str(sweep.get("job", d.name)), dir=d, status=str(rec.get("status", "missing")),
                        params=flatten(rec.get("config") or {}), metrics=m, error=_error_line(rec),
                        curve=_curve(d), eval_image=evals[0] if evals else None,
                        mesh_thumb=gif if gif.is_file() else None, task=rec.get("task"),
                        summary={k: v for k, v in flatten(s).items() if _number(v) is not None},
                        collapsed=s.get("collapsed") is True,
                        collapse_reason=str(s["collapse_reason"]) if s.get("collapse_reason") else None))
    return jobs


def swept_params(jobs: Sequence[Job]) -> list[str]:
    """Return the config keys whose values differ between ``jobs``, in a readable order: group
    names first; a key of a group whose ``name`` differs is kept only if it also differs between
    jobs with the same name; keys equal to an earlier kept key job for job are dropped."""
    if len(jobs) < 2:
        return []
    keys: dict[str, None] = {}
    for j in jobs:
        keys.update(dict.fromkeys(j.params))
    missing = object()

    def differs(ks: str, subset: Iterable[Job]) -> bool:
        vals = [json.dumps(j.params.get(ks, None), sort_keys=True, default=str)
                if ks in j.params else missing for j in subset]
        return len({v if v is not missing else "<missing>" for v in vals}) > 1  # type: ignore[misc]

    varying = [k for k in keys if not any(k == h or (h.endswith(".") and k.startswith(h)) for h in HIDDEN_KEYS)
               and differs(k, jobs)]
    kept: list[str] = []
    # the seed before what follows it (dataset.view_seed: ${seed}): repeats are numbered by the seed
    for k in sorted(varying, key=lambda k: k not in REPLICATE_KEYS):
        group = next((g for g in sorted(GROUPS, key=len, reverse=True) if k.startswith(g + ".")), None)
        name_key = f"{group}.name" if group else None
        if group and k != name_key and name_key in varying:
            by_name: dict[str, list[Job]] = {}
            for j in jobs:
                by_name.setdefault(str(j.params.get(name_key)), []).append(j)
            if not any(differs(k, sub) for sub in by_name.values() if len(sub) > 1):
                continue
        column = [str(j.params.get(k)) for j in jobs]
        if any(column == [str(j.params.get(o)) for j in jobs] for o in kept):
            continue
        kept.append(k)
    return sorted(kept, key=lambda k: (not k.endswith(".name"), k.count("."), k))


def short(key: str) -> str:
    """A column header for config key ``key``: ``model.density.beta`` → ``density.beta``."""
    return key.removeprefix("model.")


def fmt(v: Any, spec: str = "{}") -> str:
    if v is None:
        return "—"
    try:
        return spec.format(v)
    except (ValueError, TypeError):
        return str(v)


def job_label(job: Job, keys: Sequence[str], skip: Sequence[str] = ()) -> str:
    """A short label of ``job`` from its values of ``keys`` (those in ``skip`` left out)."""
    parts = []
    for k in keys:
        if k in skip:
            continue
        v = job.params.get(k)
        name = k.rsplit(".", 1)[-1]
        parts.append(str(v) if name == "name" else f"{name}={v}")
    return " ".join(parts) or f"job {job.num}"
