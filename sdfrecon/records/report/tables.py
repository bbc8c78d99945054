"""The sweep report's tables: the jobs against their metrics, the best job of each dataset, the
configurations repeated over seeds, the pairs that differ only in the number of views, and the
findings read off them (:mod:`sdfrecon.records.replicates` ranks: success rate first)."""
from __future__ import annotations

from typing import Any, Sequence

from sdfrecon.records.headline import Metric, best_index, metrics_for, pair_table
from sdfrecon.records.replicates import ReplicateGroup, best_group, group_replicates, most_reliable, split_replicates
from sdfrecon.records.report.load import METRICS, Job, _number, fmt, job_label, short, swept_params


def score_metric(jobs: Sequence[Job]) -> Metric | None:
    """The metric that ranks the jobs: the first headline metric (sdfrecon/records/headline.py) of their
    tasks with a direction that at least two completed jobs have (PSNR for fit_images)."""
    ok = [j for j in jobs if j.status == "completed"]
    for m in metrics_for(sorted({j.task or "fit_images" for j in jobs})):
        if m.better != "none" and sum(m.key in j.summary for j in ok) >= 2:
            return m
    return None


def contenders(jobs: Sequence[Job], keys: Sequence[str], metric: str) -> list[Job]:
    """The jobs that may be the best by summary key ``metric``: the survivors (completed, not
    collapsed) holding it and, where the sweep repeats configurations over seeds, only those of the
    configurations with the highest success rate (:func:`sdfrecon.records.replicates.most_reliable`): a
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
    :mod:`sdfrecon.records.replicates`). None when the sweep has no such pairs."""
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
    first and the last value (mean, std, seeds) and their :class:`~sdfrecon.records.replicates.Difference`,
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
    """A :class:`~sdfrecon.records.replicates.Stat` for ``report.json``: mean, std, n of N, success rate
    and, given, its surviving and its failed jobs."""
    out = {"mean": st.mean, "std": st.std, "n": st.n, "total": st.total, "success_rate": st.success_rate,
           "completed": st.completed}
    return out | ({} if jobs is None else {"jobs": list(jobs)}) | ({} if failed is None else {"failed": list(failed)})


def seed_groups(jobs: Sequence[Job], keys: Sequence[str]) -> tuple[list[str], list[ReplicateGroup]]:
    """The sweep's configurations repeated over seeds (:func:`sdfrecon.records.replicates.group_replicates`
    over every job with its outcome: failed and collapsed jobs count in N, running ones not yet),
    job numbers as ids; ``[]`` when none has two jobs."""
    config, groups = group_replicates([j.row(keys) for j in jobs], keys)
    return config, groups if any(g.total > 1 for g in groups) else []


def best_groups(jobs: Sequence[Job], groups: Sequence[ReplicateGroup]) -> list[int]:
    """The indices in ``groups`` of the best configuration of each dataset by :func:`score_metric`,
    by the rule of :mod:`sdfrecon.records.replicates` (:func:`~sdfrecon.records.replicates.best_group`): success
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
