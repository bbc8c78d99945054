"""Sweep report: what a multirun found, as a table, plots and a contact sheet.

    python -m sdfrecon.report runs/sweeps/beta/<timestamp>      # also written at the sweep's end

Reads the run records of a sweep directory (``<sweep dir>/<job>/run.json``, ``metrics.jsonl``,
``eval/*.png``, ``turntable_geometry.gif``) and writes into the same directory:

* ``report.md`` -- the table of the swept parameters against the final metrics (PSNR, SSIM,
  Chamfer-L1 and the surface's signed bias as % of the ground truth's diagonal, F-score at 1%,
  training and wall time; the best job of each dataset by its task's first headline metric of
  :mod:`sdfrecon.headline` starred), the 20-views-against-all pairs (``dataset.n_views``) side by
  side with their change, failed jobs with their error, the best job per dataset, the figures;
  where the sweep repeats configurations over seeds, each configuration once ("Over seeds") as
  mean ± std over its completed jobs with its success rate ("2 of 4 completed": failed and
  collapsed jobs count), ranked by the rule of :mod:`sdfrecon.replicates`: success rate first;
* ``report.csv`` and ``report.json`` -- the same table for other tools;
* ``metrics.png`` -- PSNR and Chamfer of every job side by side;
* ``vs_beta.png`` / ``vs_s.png`` -- PSNR, Chamfer and surface bias against VolSDF's beta / NeuS's
  s (log axis; a run that learns the parameter is drawn at its final learnt value, as a star);
* ``psnr_vs_time.png`` -- held-out PSNR against training time for each job;
* ``views.png`` -- the jobs that differ in the number of training views, side by side;
* ``parallel.png`` -- parallel coordinates: each job a line through its swept parameters and
  headline metrics, coloured by the ranking metric, the best jobs bold;
* ``vs_params.png`` -- the ranking metric (and Chamfer-L1) against each other swept parameter;
* ``contact_sheet.png`` -- per job: its first evaluation render (ground truth | prediction |
  depth | normals) and a thumbnail of its mesh.

The swept parameters are found, not declared: the resolved configs' values that differ between
jobs, with a group's other keys hidden when they only follow its ``name`` (``dataset=lego``
changes ``dataset.root`` too). Nothing here imports torch.
"""
from __future__ import annotations

import argparse
import csv
import io
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

from sdfrecon.headline import Metric, best_index, metrics_for, pair_table
from sdfrecon.replicates import (REPLICATE_KEYS, ReplicateGroup, best_group, group_replicates, most_reliable, outcome,
                                 split_replicates)
from sdfrecon.runs import atomic_file, atomic_write_json, atomic_write_text, sweep_jobs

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
        """How the job counts in its configuration's statistics (:func:`sdfrecon.replicates.outcome`):
        True completed, False failed or collapsed, None still running."""
        return outcome(self.status, self.collapsed)

    def row(self, keys: Sequence[str]) -> tuple[str, dict[str, Any], dict[str, Any], bool | None]:
        """(number, values of ``keys``, summary, outcome): a row for the grouping of replicates."""
        return (self.num, {k: self.params.get(k) for k in keys}, self.summary, self.outcome)


# -- reading ------------------------------------------------------------------------------------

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


# -- the table -----------------------------------------------------------------------------------

def score_metric(jobs: Sequence[Job]) -> Metric | None:
    """The metric that ranks the jobs: the first headline metric (sdfrecon/headline.py) of their
    tasks with a direction that at least two completed jobs have (PSNR for fit_images)."""
    ok = [j for j in jobs if j.status == "completed"]
    for m in metrics_for(sorted({j.task or "fit_images" for j in jobs})):
        if m.better != "none" and sum(m.key in j.summary for j in ok) >= 2:
            return m
    return None


def contenders(jobs: Sequence[Job], keys: Sequence[str], metric: str) -> list[Job]:
    """The jobs that may be the best by summary key ``metric``: the survivors (completed, not
    collapsed) holding it and, where the sweep repeats configurations over seeds, only those of the
    configurations with the highest success rate (:func:`sdfrecon.replicates.most_reliable`): a
    configuration that fails more often never wins by its survivors."""
    ok = [j for j in jobs if j.outcome and _number(j.summary.get(metric)) is not None]
    _, groups = group_replicates([j.row(keys) for j in jobs], keys)
    if not groups:
        return ok
    allowed = {n for g in most_reliable(groups, metric) for n in g.jobs}
    return [j for j in ok if j.num in allowed]


def best_jobs(jobs: Sequence[Job], keys: Sequence[str] | None = None) -> set[str]:
    """The numbers of the best job of each dataset by :func:`score_metric`, among its
    :func:`contenders` (``keys``: the swept parameters, :func:`swept_params` when None)."""
    m = score_metric(jobs)
    if m is None:
        return set()
    keys = swept_params(jobs) if keys is None else keys
    by_ds: dict[str, list[Job]] = {}
    for j in jobs:
        by_ds.setdefault(str(j.params.get("dataset.name", "?")), []).append(j)
    out = set()
    for js in by_ds.values():
        cs = contenders(js, keys, m.key)
        i = best_index([j.summary.get(m.key) for j in cs], m.better)
        if i is not None:
            out.add(cs[i].num)
    return out


def pairs_markdown(jobs: Sequence[Job], keys: Sequence[str], key: str = "dataset.n_views") -> str | None:
    """The jobs that differ only in ``key`` (20 training views against all) side by side: per
    configuration the headline metrics at each value and their change Δ (last − first value);
    where the sweep repeats over seeds, each value is mean ± std over its seeds and a last column
    says whether the ranking metric's Δ exceeds the seed-to-seed spread (Welch's t-test, p < 0.05; see
    :mod:`sdfrecon.replicates`). None when the sweep has no such pairs."""
    if key not in keys:
        return None
    ok = [j for j in jobs if j.outcome]
    values, rows = pair_table([j.row(keys) for j in jobs], key, keys)
    metrics = [m for m in metrics_for(sorted({j.task or "fit_images" for j in ok}))
               if m.better != "none" and any(m.key in j.summary for j in ok)][:4]
    if not rows or not metrics:
        return None
    best, score = best_jobs(jobs, keys), score_metric(jobs)
    repeated = any(r.seeds > 1 for r in rows)
    others = list(rows[0].group)
    header = [short(k) for k in others] + (["seeds"] if repeated else [])
    for m in metrics:
        header += [f"{m.label} @{v}" for v in values] + [f"{m.label} Δ"]
    if repeated and score is not None:
        header.append(f"{score.label} Δ vs seed spread")
    lines = []
    for r in rows:
        cells = [fmt(r.group.get(k)) for k in others] + ([str(r.seeds)] if repeated else [])
        for m in metrics:
            vals = [r.metrics[v].get(m.key) if v in r.metrics else None for v in values]
            star = score is not None and m.key == score.key and not repeated  # the best job, where it ranks
            for v, x in zip(values, vals):
                if v not in r.jobs:
                    cells.append(f"— ({r.completed(v)})" if v in r.failed else "—")
                    continue
                st = r.stats.get(v, {}).get(m.key)
                text = m.format(x) if st is None else st.describe(m.format)
                cells.append(text + (" ★" if star and r.jobs[v] in best else ""))
            a, b = _number(vals[0]), _number(vals[-1])
            cells.append("—" if a is None or b is None else ("+" if b >= a else "−") + m.format(abs(b - a)))
        if repeated and score is not None:
            d = r.difference(score.key, values[0], values[-1])
            cells.append("—" if d is None else d.verdict() + ("" if d.t is None else f" (t = {d.t:+.1f}, p = {d.p:.2g})"))
        lines.append(cells)
    return markdown_table(header, lines)


def pair_verdicts(jobs: Sequence[Job], keys: Sequence[str], key: str = "dataset.n_views") -> list[dict[str, Any]]:
    """Per configuration paired by ``key`` (see :func:`pairs_markdown`): the ranking metric at the
    first and the last value (mean, std, seeds) and their :class:`~sdfrecon.replicates.Difference`,
    as plain data for ``report.json`` and the findings."""
    if key not in keys:
        return []
    ok = [j for j in jobs if j.outcome]
    score = score_metric(jobs)
    values, rows = pair_table([j.row(keys) for j in jobs], key, keys)
    if score is None or not rows:
        return []
    by_num = {j.num: j for j in ok}
    out = []
    for r in rows:
        a, b = values[0], values[-1]
        sa, sb = r.stats.get(a, {}).get(score.key), r.stats.get(b, {}).get(score.key)
        if sa is None or sb is None:
            continue
        d = r.difference(score.key, a, b)
        first = by_num.get(r.jobs[a])
        out.append({"group": {k: r.group.get(k) for k in r.group}, "key": key, "metric": score.key,
                    # what the jobs are, swept or not (a one-dataset sweep still names its dataset)
                    "dataset": first.params.get("dataset.name") if first else None,
                    "density": first.params.get("model.density.name") if first else None,
                    "better": score.better, "values": [a, b],
                    "a": _stat_json(sa, r.runs.get(a, []), r.failed.get(a, [])),
                    "b": _stat_json(sb, r.runs.get(b, []), r.failed.get(b, [])),
                    "delta": d.delta if d else None, "t": d.t if d else None, "df": d.df if d else None,
                    "p": d.p if d else None,
                    "beyond_noise": d.beyond_noise if d else None,
                    # the rule: unequal success rates → the more reliable value wins, whatever the means
                    "success_differs": d.success_differs,
                    "winner": {"a": a, "b": b}.get(d.winner(score.better) or ""),
                    "text": f"{' '.join(fmt(v) for v in r.group.values())}: {score.label} at {key.rsplit('.', 1)[-1]}={b} "
                            f"{sb.describe(score.format)} against {sa.describe(score.format)}"
                            + f" at {a}: Δ {'+' if d.delta >= 0 else '−'}{score.format(abs(d.delta))}, {d.verdict()}"
                            + ("" if d.t is None else f" (Welch t = {d.t:+.1f}, p = {d.p:.2g}, {sa.n}+{sb.n} seeds)")})
    return out


def _stat_json(st: Any, jobs: Sequence[Any] | None = None, failed: Sequence[Any] | None = None) -> dict[str, Any]:
    """A :class:`~sdfrecon.replicates.Stat` for ``report.json``: mean, std, n of N, success rate
    and, given, its surviving and its failed jobs."""
    out = {"mean": st.mean, "std": st.std, "n": st.n, "total": st.total, "success_rate": st.success_rate,
           "completed": st.completed}
    return out | ({} if jobs is None else {"jobs": list(jobs)}) | ({} if failed is None else {"failed": list(failed)})


def seed_groups(jobs: Sequence[Job], keys: Sequence[str]) -> tuple[list[str], list[ReplicateGroup]]:
    """The sweep's configurations repeated over seeds (:func:`sdfrecon.replicates.group_replicates`
    over every job with its outcome: failed and collapsed jobs count in N, running ones not yet),
    job numbers as ids; ``[]`` when none has two jobs."""
    config, groups = group_replicates([j.row(keys) for j in jobs], keys)
    return config, groups if any(g.total > 1 for g in groups) else []


def best_groups(jobs: Sequence[Job], groups: Sequence[ReplicateGroup]) -> list[int]:
    """The indices in ``groups`` of the best configuration of each dataset by :func:`score_metric`,
    by the rule of :mod:`sdfrecon.replicates` (:func:`~sdfrecon.replicates.best_group`): success
    rate first, then the survivors' mean."""
    score = score_metric(jobs)
    if score is None:
        return []
    by_num = {j.num: j for j in jobs}
    by_ds: dict[str, list[int]] = {}
    for i, g in enumerate(groups):
        first = by_num.get(next(iter(g.jobs + g.failed), None))
        by_ds.setdefault(str(first.params.get("dataset.name", "?")) if first else "?", []).append(i)
    out = []
    for idx in by_ds.values():
        b = best_group([groups[i] for i in idx], score.key, score.better)
        if b is not None:
            out.append(next(i for i in idx if groups[i] is b))
    return sorted(out)


def seeds_markdown(jobs: Sequence[Job], keys: Sequence[str]) -> str | None:
    """Each configuration of a sweep repeated over seeds (``seeds=N``) once: the seeds it ran, its
    success rate ("2 of 4 completed": failed and collapsed jobs count), its survivors' headline
    metrics as mean ± std, the best configuration of each dataset starred (:func:`best_groups`:
    success rate first). None when no configuration has two jobs."""
    config, groups = seed_groups(jobs, keys)
    if not groups:
        return None
    ok = [j for j in jobs if j.outcome]
    by_num = {j.num: j for j in jobs}
    _, reps = split_replicates(keys, list(jobs), lambda j, k: j.params.get(k))
    metrics = [m for m in metrics_for(sorted({j.task or "fit_images" for j in ok or jobs}))
               if m.better != "none" and any(m.key in j.summary for j in ok)][:5]
    score, best = score_metric(jobs), set(best_groups(jobs, groups))
    header = [short(k) for k in config] + ["seeds", "success rate"] + [m.label for m in metrics]
    lines = []
    for i, g in enumerate(groups):
        cells = [fmt(g.group.get(k)) for k in config]
        cells.append(", ".join(fmt(by_num[n].params.get(reps[0])) for n in sorted(g.jobs + g.failed, key=_job_order)))
        cells.append(f"{g.success_rate:.0%} ({g.completed})")
        for m in metrics:
            st = g.stats.get(m.key)
            text = "—" if st is None else m.format(st.mean) + (f" ± {m.format(st.std)}" if st.n > 1 else "")
            if st is not None and st.n != len(g.jobs):  # a survivor without this metric
                text += f" ({st.completed})"
            cells.append(text + (" ★" if i in best and score is not None and m.key == score.key else ""))
        lines.append(cells)
    return markdown_table(header, lines)


def _job_order(num: str) -> tuple[int, int, str]:
    return (0, int(num), "") if num.isdigit() else (1, 0, num)


def table_rows(jobs: Sequence[Job], keys: Sequence[str]) -> tuple[list[str], list[list[str]]]:
    """Return the header and the rows (strings) of the report table; empty metric columns are
    dropped; the best job of each dataset (:func:`best_jobs`) is starred."""
    used = [(c, h, f) for c, h, f in METRICS if any(j.metrics.get(c) is not None for j in jobs)]
    header = ["job", "status", *[short(k) for k in keys], *[h for _, h, _ in used]]
    best = best_jobs(jobs, keys)
    rows = [[j.num + (" ★" if j.num in best else ""), j.status + (" (collapsed)" if j.collapsed else ""),
             *[fmt(j.params.get(k)) for k in keys],
             *[fmt(j.metrics.get(c), f) for c, _, f in used]] for j in jobs]
    return header, rows


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def findings(jobs: Sequence[Job], keys: Sequence[str]) -> list[str]:
    """Plain statements read off the table: per dataset the best job by PSNR and by Chamfer (among
    the :func:`contenders`: a configuration that fails more often offers none), the bias at the
    ends of a beta or s range, the success rate of each configuration repeated over seeds that
    lost jobs, and the failed jobs."""
    out = []
    by_ds: dict[str, list[Job]] = {}
    for j in jobs:
        by_ds.setdefault(str(j.params.get("dataset.name", "?")), []).append(j)
    for ds, js in by_ds.items():
        ok = [j for j in js if j.outcome]
        for metric, better, unit in (("psnr", max, " dB"), ("chamfer_l1_pct", min, "% of the diagonal")):
            allowed = {j.num for j in contenders(js, keys, metric.replace("_pct", "_frac"))}
            scored = [j for j in ok if j.metrics.get(metric) is not None and j.num in allowed]
            if len(scored) >= 2:
                b = better(scored, key=lambda j: j.metrics[metric])
                name = "highest PSNR" if metric == "psnr" else "lowest Chamfer-L1"
                out.append(f"{ds}: {name} {b.metrics[metric]:.3g}{unit} — job {b.num} "
                           f"({job_label(b, keys, skip=('dataset.name',))})")
        for pkey, lkey, sym in (("model.density.beta", "model.density.learn_beta", "β"),
                                ("model.density.s", "model.density.learn_s", "s")):
            fixed = [j for j in ok if j.metrics.get("surface_bias_pct") is not None and _number(j.params.get(pkey))
                     and j.params.get(lkey) is False]
            if len(fixed) >= 2 and pkey in keys:
                lo = min(fixed, key=lambda j: float(j.params[pkey]))
                hi = max(fixed, key=lambda j: float(j.params[pkey]))
                out.append(f"{ds}: surface bias {lo.metrics['surface_bias_pct']:+.3f}% at {sym}={lo.params[pkey]} "
                           f"vs {hi.metrics['surface_bias_pct']:+.3f}% at {sym}={hi.params[pkey]} "
                           f"(> 0: the surface lies outside the true one)")
    _, groups = seed_groups(jobs, keys)
    for g in groups:
        if len(g.jobs) < g.total:
            label = " ".join(str(v) if k.endswith(".name") else f"{k.rsplit('.', 1)[-1]}={v}"
                             for k, v in g.group.items()) or "the configuration"
            out.append(f"{label}: {g.completed} (success rate {g.success_rate:.0%}; failed or collapsed: "
                       f"job{'s' if len(g.failed) > 1 else ''} {', '.join(g.failed)}); its mean ± std is "
                       "over the survivors, and it ranks below every configuration that fails less")
    for j in jobs:
        if j.status != "completed" or j.collapsed:
            out.append(f"job {j.num} ({job_label(j, keys)}) {j.status}{' (collapsed)' if j.collapsed else ''}: "
                       f"{j.error or j.collapse_reason or 'no error recorded'}")
    return out


# -- figures -------------------------------------------------------------------------------------

def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    _plt().close(fig)
    with atomic_file(path, "wb") as f:
        f.write(buf.getvalue())
    return path


def _panels(jobs: Sequence[Job]) -> list[tuple[str, str]]:
    panels = [("psnr", "held-out PSNR (dB)")]
    if any(j.metrics.get("chamfer_l1_pct") is not None for j in jobs):
        panels.append(("chamfer_l1_pct", "Chamfer-L1 (% of diagonal)"))
    if any(j.metrics.get("surface_bias_pct") is not None for j in jobs):
        panels.append(("surface_bias_pct", "surface bias (% of diagonal)"))
    return panels


def plot_metrics(jobs: Sequence[Job], keys: Sequence[str], path: Path) -> Path | None:
    """Horizontal bars of every completed job's PSNR (and Chamfer where measured)."""
    ok = [j for j in jobs if j.status == "completed" and j.metrics.get("psnr") is not None]
    if not ok:
        return None
    plt = _plt()
    panels = _panels(ok)[:2]
    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 0.45 * len(ok) + 1.2), squeeze=False)
    labels = [f"{j.num}: {job_label(j, keys)}" for j in ok]
    for ax, (m, title) in zip(axes[0], panels):
        vals = [j.metrics.get(m) or 0.0 for j in ok]
        ax.barh(range(len(ok)), vals, color="tab:blue" if m == "psnr" else "tab:orange")
        ax.set_yticks(range(len(ok)), labels if ax is axes[0][0] else [""] * len(ok), fontsize=8)
        ax.invert_yaxis()
        ax.set_title(title, fontsize=10)
        for i, v in enumerate(vals):
            ax.text(v, i, f" {v:.3g}", va="center", fontsize=7)
    return _save(fig, path)


def plot_against(jobs: Sequence[Job], keys: Sequence[str], param: str, densities: Sequence[str],
                 learn_key: str, final_key: str, symbol: str, path: Path) -> Path | None:
    """PSNR / Chamfer / bias against ``param`` (log x) for the jobs of ``densities``; one line
    per series (the swept keys other than the parameter), learnt runs as stars at their final value."""
    if param not in keys and learn_key not in keys:
        return None  # the parameter was not swept: a plot against it would only show noise
    sel = [j for j in jobs if j.status == "completed" and j.get("model.density.name") in densities
           and _number(j.get(param)) is not None]
    xs = {(j.metrics.get(final_key) if j.get(learn_key) else _number(j.get(param))) for j in sel}
    if len({x for x in xs if x is not None}) < 2:
        return None
    plt = _plt()
    panels = _panels(sel)
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 3.6), squeeze=False)
    skip = (param, learn_key, "sweep_point")
    series: dict[str, list[Job]] = {}
    for j in sel:
        series.setdefault(job_label(j, keys, skip=skip), []).append(j)
    for ax, (m, title) in zip(axes[0], panels):
        for i, (name, js) in enumerate(sorted(series.items())):
            color = f"C{i % 10}"
            fixed = sorted((j for j in js if not j.get(learn_key) and j.metrics.get(m) is not None),
                           key=lambda j: float(j.get(param)))
            if fixed:
                ax.plot([float(j.get(param)) for j in fixed], [j.metrics[m] for j in fixed], "o-",
                        color=color, label=f"{name} (fixed {symbol})")
            for j in js:
                if j.get(learn_key) and j.metrics.get(m) is not None and j.metrics.get(final_key):
                    ax.plot([j.metrics[final_key]], [j.metrics[m]], "*", ms=13, color=color,
                            markeredgecolor="k", label=f"{name} (learnt {symbol})")
        ax.set_xscale("log")
        ax.set_xlabel(symbol)
        ax.set_title(title, fontsize=10)
        if m == "surface_bias_pct":
            ax.axhline(0.0, color="0.5", lw=0.8)
        ax.grid(alpha=0.3)
    handles, labels = axes[0][0].get_legend_handles_labels()
    uniq = dict(zip(labels, handles))
    rows = math.ceil(len(uniq) / 4)
    fig.tight_layout(rect=(0, 0.06 * rows + 0.04, 1, 1))
    fig.legend(uniq.values(), uniq.keys(), loc="lower center", ncol=min(4, len(uniq)), fontsize=8)
    return _save(fig, path)


def plot_curves(jobs: Sequence[Job], keys: Sequence[str], path: Path) -> Path | None:
    """Held-out PSNR against training time, one line per job, one panel per dataset."""
    with_curve = [j for j in jobs if j.curve]
    if not with_curve:
        return None
    plt = _plt()
    by_ds: dict[str, list[Job]] = {}
    for j in with_curve:
        by_ds.setdefault(str(j.get("dataset.name", "?")), []).append(j)
    fig, axes = plt.subplots(1, len(by_ds), figsize=(5.2 * len(by_ds), 3.8), squeeze=False)
    for ax, (ds, js) in zip(axes[0], sorted(by_ds.items())):
        for i, j in enumerate(js):
            t, p = zip(*j.curve)
            ax.plot(t, p, "o-" if len(t) < 12 else "-", ms=3, color=f"C{i % 10}",
                    label=f"{j.num}: {job_label(j, keys, skip=('dataset.name',))}")
        ax.set_xlabel("training time (s)")
        ax.set_ylabel("held-out PSNR (dB)")
        ax.set_title(ds, fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    return _save(fig, path)


def plot_views(jobs: Sequence[Job], keys: Sequence[str], path: Path) -> Path | None:
    """Grouped bars: each configuration (the swept keys but the view count) with 20 views against
    all of them (any view counts the sweep has), PSNR and Chamfer."""
    if "dataset.n_views" not in keys:
        return None
    ok = [j for j in jobs if j.status == "completed"]
    if not ok:
        return None
    plt = _plt()
    counts = sorted({str(j.get("dataset.n_views")) for j in ok}, key=lambda v: (v == "all", _number(v) or 0))
    groups: dict[str, dict[str, Job]] = {}
    for j in ok:
        groups.setdefault(job_label(j, keys, skip=("dataset.n_views",)), {})[str(j.get("dataset.n_views"))] = j
    panels = _panels(ok)[:2]
    fig, axes = plt.subplots(1, len(panels), figsize=(1.4 * len(groups) * len(panels) + 3, 3.8), squeeze=False)
    width = 0.8 / max(len(counts), 1)
    for ax, (m, title) in zip(axes[0], panels):
        for ci, c in enumerate(counts):
            xs, ys, ns = [], [], []
            for gi, (g, per) in enumerate(groups.items()):
                j = per.get(c)
                if j is not None and j.metrics.get(m) is not None:
                    xs.append(gi + ci * width)
                    ys.append(j.metrics[m])
                    ns.append(j.metrics.get("n_train_views"))
            label = f"{c} views" if c != "all" else "all views"
            bars = ax.bar(xs, ys, width=width, label=label, color=f"C{ci}")
            for b, n in zip(bars, ns):
                if n is not None:
                    ax.text(b.get_x() + b.get_width() / 2, b.get_height(), f"{n}", ha="center",
                            va="bottom", fontsize=7)
        ax.set_xticks([gi + 0.4 - width / 2 for gi in range(len(groups))], list(groups), fontsize=8,
                      rotation=20, ha="right")
        ax.set_title(title + " (bar labels: training views)", fontsize=9)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3, axis="y")
    return _save(fig, path)


def _axis_positions(values: Sequence[Any]) -> tuple[list[float | None], list[tuple[float, str]]]:
    """Positions in [0, 1] of one parallel-coordinates axis and its tick labels: numbers linear
    (log when positive and spanning > 20×), anything else as evenly spaced categories."""
    nums = [_number(v) for v in values]
    present = [v for v in values if v is not None]
    if present and all(_number(v) is not None for v in present):
        xs = [n for n in nums if n is not None]
        lo, hi = min(xs), max(xs)
        log = lo > 0 and hi / lo > 20
        f = math.log10 if log else (lambda x: x)
        a, b = f(lo), f(hi)
        if a == b:
            a, b = a - 0.5, b + 0.5
        pos = [None if n is None else (f(n) - a) / (b - a) for n in nums]
        return pos, [((f(lo) - a) / (b - a), f"{lo:.3g}"), ((f(hi) - a) / (b - a), f"{hi:.3g}")]
    cats = list(dict.fromkeys(str(v) for v in values))
    step = 1.0 / (len(cats) - 1) if len(cats) > 1 else 0.0
    where = {c: (i * step if len(cats) > 1 else 0.5) for i, c in enumerate(cats)}
    return [where[str(v)] for v in values], [(where[c], c) for c in cats]


def plot_parallel(jobs: Sequence[Job], keys: Sequence[str], path: Path) -> Path | None:
    """Parallel coordinates: each completed job a line through its swept parameters and headline
    metrics (those that vary), coloured by :func:`score_metric`, the best job of each dataset bold."""
    ok = [j for j in jobs if j.status == "completed"]
    if len(ok) < 2 or not keys:
        return None
    heads = [m for m in metrics_for(sorted({j.task or "fit_images" for j in ok}))
             if len({j.summary.get(m.key) for j in ok if m.key in j.summary}) > 1]
    axes = [(short(k), [j.params.get(k) for j in ok]) for k in keys]
    axes += [(m.label + (" %" if m.scale == 100.0 else ""),
              [j.summary[m.key] * m.scale if m.key in j.summary else None for j in ok]) for m in heads]
    if len(axes) < 2:
        return None
    plt = _plt()
    score, best = score_metric(ok), best_jobs(jobs, keys)
    fig, ax = plt.subplots(figsize=(max(6.0, 1.7 * len(axes)), 3.8))
    cols = [_axis_positions(vals) for _, vals in axes]
    svals = [j.summary.get(score.key) if score else None for j in ok]
    lo = min((v for v in svals if v is not None), default=0.0)
    hi = max((v for v in svals if v is not None), default=1.0)
    cmap = plt.get_cmap("viridis")
    for i, j in enumerate(ok):
        pts = [(x, c[0][i]) for x, c in enumerate(cols) if c[0][i] is not None]
        if len(pts) < 2:
            continue
        t = 0.5 if svals[i] is None or hi == lo else (svals[i] - lo) / (hi - lo)
        if score is not None and score.better == "lower":
            t = 1 - t  # yellow is the good end either way
        bold = j.num in best
        ax.plot(*zip(*pts), "-", color="k" if bold else cmap(t), lw=2.6 if bold else 1.2,
                alpha=1.0 if bold else 0.75, zorder=3 if bold else 2, label=f"★ job {j.num}" if bold else None)
    for x, ((name, _), (_, ticks)) in enumerate(zip(axes, cols)):
        ax.axvline(x, color="0.3", lw=0.8)
        for p, label in ticks:
            ax.text(x + 0.04, p, label, fontsize=7, va="center", color="0.25")
    ax.set_xticks(range(len(axes)), [n for n, _ in axes], fontsize=8, rotation=15, ha="right")
    ax.set_yticks([])
    ax.set_xlim(-0.2, len(axes) - 0.6)
    ax.set_ylim(-0.05, 1.05)
    for s in ("left", "right", "top"):
        ax.spines[s].set_visible(False)
    title = "each job a line through its parameters and metrics"
    if score is not None:
        title += f"; colour: {score.label} (yellow best), ★ best per dataset"
    ax.set_title(title, fontsize=9)
    if best:
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    return _save(fig, path)


def plot_vs_params(jobs: Sequence[Job], keys: Sequence[str], path: Path,
                   skip: Sequence[str] = ("model.density.beta", "model.density.s")) -> Path | None:
    """The ranking metric (:func:`score_metric`) and Chamfer-L1 against each swept parameter (β and
    s have their own figures), one point per job, the best job of each dataset starred."""
    ok = [j for j in jobs if j.status == "completed"]
    params = [k for k in keys if k not in skip]
    score = score_metric(ok)
    if not params or score is None or len(ok) < 2:
        return None
    metrics = [score] + [m for m in metrics_for(sorted({j.task or "fit_images" for j in ok}))
                         if m.key == "chamfer_l1_frac" and m.key != score.key and any(m.key in j.summary for j in ok)]
    plt = _plt()
    best = best_jobs(jobs, keys)
    fig, axes = plt.subplots(len(metrics), len(params), figsize=(3.6 * len(params) + 0.6, 2.8 * len(metrics)),
                             squeeze=False)
    for c, k in enumerate(params):
        pos, ticks = _axis_positions([j.params.get(k) for j in ok])
        numeric = all(_number(j.params.get(k)) is not None for j in ok)
        for r, m in enumerate(metrics):
            ax = axes[r][c]
            xs = [_number(j.params.get(k)) if numeric else pos[i] for i, j in enumerate(ok)]
            ys = [j.summary.get(m.key) for j in ok]
            pts = [(x, y * m.scale, j) for x, y, j in zip(xs, ys, ok) if x is not None and y is not None]
            ax.plot([p[0] for p in pts], [p[1] for p in pts], "o", color="tab:blue", ms=5)
            for x, y, j in pts:
                if j.num in best:
                    ax.plot([x], [y], "*", ms=14, color="gold", markeredgecolor="k", zorder=3)
            if numeric:
                if all(x > 0 for x, _, _ in pts) and max(p[0] for p in pts) / min(p[0] for p in pts) > 20:
                    ax.set_xscale("log")
            else:
                ax.set_xticks([p for p, _ in ticks], [t for _, t in ticks], fontsize=8)
                ax.set_xlim(-0.2, 1.2)
            ax.set_xlabel(short(k), fontsize=8)
            ax.set_ylabel(m.label + (" %" if m.scale == 100.0 else (f" {m.unit}" if m.unit else "")), fontsize=8)
            ax.grid(alpha=0.3)
    fig.suptitle("against each swept parameter (★ best job of its dataset by " + score.label + ")", fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def contact_sheet(jobs: Sequence[Job], keys: Sequence[str], path: Path, height: int = 128) -> Path | None:
    """One row per job: its label and metrics, its first evaluation render (ground truth |
    prediction | depth | normals) and the first frame of its mesh turntable; a failed job shows
    its error instead."""
    from PIL import Image, ImageDraw, ImageFont

    if not jobs:
        return None
    try:
        font = ImageFont.load_default(size=13)
    except TypeError:  # Pillow < 10.1
        font = ImageFont.load_default()

    def load(p: Path | None) -> Image.Image | None:
        if p is None:
            return None
        try:
            with Image.open(p) as im:
                im.seek(0)
                im = im.convert("RGB")
                w = max(1, round(im.width * height / im.height))
                return im.resize((w, height), Image.Resampling.LANCZOS)
        except (OSError, ValueError):
            return None

    rows = []
    for j in jobs:
        ev, mesh = load(j.eval_image), load(j.mesh_thumb)
        lines = [f"job {j.num}: {j.status}"]
        label = job_label(j, keys)
        lines += [label[i:i + 40] for i in range(0, len(label), 40)][:3]
        met = [f"{h} {fmt(j.metrics.get(c), f)}" for c, h, f in METRICS[:5] if j.metrics.get(c) is not None]
        lines += [", ".join(met[i:i + 2]) for i in range(0, len(met), 2)]
        if j.status != "completed" and j.error:
            lines += [j.error[i:i + 40] for i in range(0, min(len(j.error), 120), 40)]
        rows.append((lines, ev, mesh, j.status))
    text_w = 310
    ev_w = max((r[1].width for r in rows if r[1] is not None), default=height * 4)
    mesh_w = max((r[2].width for r in rows if r[2] is not None), default=height)
    pad = 6
    sheet = Image.new("RGB", (text_w + ev_w + mesh_w + 4 * pad, len(rows) * (height + pad) + pad), "white")
    draw = ImageDraw.Draw(sheet)
    for i, (lines, ev, mesh, status) in enumerate(rows):
        y = pad + i * (height + pad)
        color = (0, 0, 0) if status == "completed" else (190, 20, 20)
        for li, line in enumerate(lines[:9]):
            draw.text((pad, y + 2 + 14 * li), line, fill=color, font=font)
        for img, x, w in ((ev, text_w + pad, ev_w), (mesh, text_w + ev_w + 2 * pad, mesh_w)):
            if img is not None:
                sheet.paste(img, (x, y))
            else:
                draw.rectangle((x, y, x + w - 1, y + height - 1), fill=(235, 235, 235))
                draw.text((x + 8, y + height // 2 - 7), "no image", fill=(120, 120, 120), font=font)
    buf = io.BytesIO()
    sheet.save(buf, format="PNG")
    with atomic_file(path, "wb") as f:
        f.write(buf.getvalue())
    return path


# -- the report ----------------------------------------------------------------------------------

def write_report(sweep_dir: str | Path, jobs: Sequence[dict[str, Any]] | None = None) -> dict[str, Path]:
    """Write the report files into ``sweep_dir`` (see the module docstring); return their paths
    by kind (``markdown``, ``csv``, ``json`` and one per figure written). ``jobs`` are the
    records as :func:`sdfrecon.runs.sweep_jobs` returns them (read from disk if None). Raises
    FileNotFoundError when ``sweep_dir`` holds no job."""
    root = Path(sweep_dir)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: not a directory")
    js = load_jobs(root, jobs)
    if not js:
        raise FileNotFoundError(f"{root}: no sweep jobs (numbered directories with a run.json)")
    keys = swept_params(js)
    header, rows = table_rows(js, keys)
    out: dict[str, Path] = {}
    figs = {
        "metrics": plot_metrics(js, keys, root / "metrics.png"),
        "vs_beta": plot_against(js, keys, "model.density.beta", ("volsdf",), "model.density.learn_beta",
                                "final_beta", "β", root / "vs_beta.png"),
        "vs_s": plot_against(js, keys, "model.density.s", ("neus_naive", "neus"), "model.density.learn_s",
                             "final_s", "s", root / "vs_s.png"),
        "psnr_vs_time": plot_curves(js, keys, root / "psnr_vs_time.png"),
        "views": plot_views(js, keys, root / "views.png"),
        "parallel": plot_parallel(js, keys, root / "parallel.png"),
        "vs_params": plot_vs_params(js, keys, root / "vs_params.png"),
        "contact_sheet": contact_sheet(js, keys, root / "contact_sheet.png"),
    }
    counts: dict[str, int] = {}
    for j in js:
        counts[j.status] = counts.get(j.status, 0) + 1
    captions = {"metrics": "Final metrics of every job", "vs_beta": "Against VolSDF's β",
                "vs_s": "Against NeuS's s", "psnr_vs_time": "Held-out PSNR against training time",
                "views": "20 views against all", "parallel": "Parallel coordinates",
                "vs_params": "Against each swept parameter", "contact_sheet": "Contact sheet: evaluation render "
                "(ground truth | prediction | depth | normals) and mesh of each job"}
    md = [f"# Sweep report: {root}", "",
          f"{len(js)} jobs: " + ", ".join(f"{n} {s}" for s, n in sorted(counts.items()))
          + (f"; {n_collapsed} collapsed" if (n_collapsed := sum(j.collapsed for j in js)) else "") + ".",
          "Swept: " + (", ".join(f"`{k}`" for k in keys) or "nothing varies between the jobs") + ".",
          "Metrics are the final evaluation of each job: PSNR/SSIM on its held-out views; Chamfer-L1, "
          "F-score at 1% and the surface's signed bias (mean exact SDF on the mesh) against the exact "
          "surface where the dataset has one, as % of its bounding-box diagonal.", "",
          markdown_table(header, rows), ""]
    score = score_metric(js)
    if score is not None and best_jobs(js, keys):
        md += [f"★ the best job of its dataset by {score.label} ({score.better} is better)"
               + (", from the configurations with the highest success rate." if seed_groups(js, keys)[1] else ".")
               , ""]
    seeds = seeds_markdown(js, keys)
    if seeds:
        md += ["## Over seeds", "",
               "Each configuration once: its success rate (n of N completed: a failed or collapsed job "
               "counts in N) and the mean ± sample standard deviation of its completed runs over "
               "the seeds listed (`seeds=N` repeats every configuration with seed = 0 … N−1)."
               + (f" ★ the best configuration of its dataset by {score.label}: the highest success rate "
                  "first, then the mean — one that fails more often never wins by its survivors."
                  if score is not None else ""), "", seeds, ""]
    pairs = pairs_markdown(js, keys)
    if pairs:
        md += ["## 20 views against all", "",
               "Each configuration at each number of training views (`dataset.n_views`); Δ = the last "
               "count's value minus the first's."
               + (" Values are mean ± std over seeds (with n of N completed where jobs failed); a Δ is "
                  "*beyond seed noise* when Welch's t-test puts it outside the seed-to-seed spread "
                  "(two-sided p < 0.05); where the two success rates differ the verdict says so and the "
                  "side that fails more often does not win."
                  if seeds else ""), "", pairs, ""]
    verdicts = pair_verdicts(js, keys)
    f = findings(js, keys) + [v["text"] for v in verdicts]
    if f:
        md += ["## Findings", "", *[f"- {x}" for x in f], ""]
    for k, p in figs.items():
        if p is not None:
            out[k] = p
            md += [f"## {captions[k]}", "", f"![{k}]({p.name})", ""]
    md += ["Job directories:", "", *[f"- {j.num}: `{j.dir}`" for j in js], ""]
    atomic_write_text(root / "report.md", "\n".join(md))
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["job", "status", *keys, *[c for c, _, _ in METRICS], "error", "dir"])
    for j in js:
        w.writerow([j.num, j.status, *[j.params.get(k) for k in keys],
                    *[j.metrics.get(c) for c, _, _ in METRICS], j.error or "", str(j.dir)])
    atomic_write_text(root / "report.csv", buf.getvalue())
    _, groups = seed_groups(js, keys)
    best_g = set(best_groups(js, groups))
    atomic_write_json(root / "report.json", {
        "sweep_dir": str(root), "swept": keys, "counts": counts, "findings": f,
        "figures": {k: p.name for k, p in out.items()}, "pairs": verdicts,
        "seed_groups": [{"group": g.group, "jobs": g.jobs, "failed": g.failed, "n": len(g.jobs), "total": g.total,
                         "success_rate": g.success_rate, "completed": g.completed, "best": i in best_g,
                         "metrics": {k: _stat_json(st) for k, st in g.stats.items()}}
                        for i, g in enumerate(groups)],
        "jobs": [{"job": j.num, "status": j.status, "dir": str(j.dir), "error": j.error,
                  "params": {k: j.params.get(k) for k in keys}, "metrics": j.metrics,
                  "curve": j.curve} for j in js]})
    out.update(markdown=root / "report.md", csv=root / "report.csv", json=root / "report.json")
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m sdfrecon.report <sweep dir> [...]``: write each sweep's report; print the table."""
    ap = argparse.ArgumentParser(prog="python -m sdfrecon.report", description=__doc__.split("\n\n")[0])
    ap.add_argument("sweep_dirs", nargs="+", type=Path, help="sweep directories (runs/sweeps/<name>/<time>)")
    args = ap.parse_args(argv)
    rc = 0
    for d in args.sweep_dirs:
        try:
            paths = write_report(d)
        except FileNotFoundError as e:
            print(f"error: {e}", file=sys.stderr)
            rc = 2
            continue
        data = json.loads(paths["json"].read_text(encoding="utf-8"))
        print(paths["markdown"].read_text(encoding="utf-8").split("\n## ")[0].strip())
        print(f"\nwritten: {', '.join(str(p) for p in paths.values())}")
        if data["counts"].get("completed", 0) != sum(data["counts"].values()):
            rc = max(rc, 1)
    return rc


if __name__ == "__main__":
    sys.exit(main())
