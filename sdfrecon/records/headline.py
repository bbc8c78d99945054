"""The few numbers that say how a run went, per task, defined once for every reader of records (the
service's list, run and sweep pages): torch-free, like :mod:`sdfrecon.records.runs`. Also the groups a run
page draws its metric curves in (:func:`metric_group`).

Each :class:`Metric` names a key of the flattened summary (``views.n_train`` for nested keys), a
label, a unit and how to print it; :func:`headline` returns a run's headline as (metric, value)
pairs for the metrics its summary has.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

from sdfrecon.records.replicates import Difference, Stat, difference, split_replicates, stat


@dataclass(frozen=True)
class Metric:
    """A headline number: summary ``key``, ``label``, ``unit``, a format spec, ``scale`` (the value
    is shown times it: 100 for a fraction shown in %) and whether higher is ``better``."""

    key: str
    label: str
    unit: str = ""
    spec: str = ".3g"
    scale: float = 1.0
    better: str = "higher"  # higher | lower | none

    def format(self, value: Any) -> str:
        """The value as shown (with its unit); ``—`` where it is missing or not a number."""
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            return "—"
        v = value * self.scale
        text = format(int(round(v)), self.spec) if self.spec.endswith("d") else format(v, self.spec)
        return f"{text} {self.unit}".rstrip() if self.unit not in ("%",) else f"{text}%"


HEADLINES: dict[str, tuple[Metric, ...]] = {
    "fit_images": (
        Metric("psnr", "PSNR", "dB", ".2f"),
        Metric("ssim", "SSIM", "", ".3f"),
        Metric("chamfer_l1_frac", "Chamfer-L1", "%", ".3f", 100.0, "lower"),
        Metric("fscore", "F@1%", "", ".3f"),
        Metric("normal_consistency", "NC", "", ".3f"),
        Metric("components", "components", "", "d", better="none"),
        Metric("beta", "β", "", ".3g", better="none"),
        Metric("s", "s", "", ".3g", better="none"),
        Metric("views.n_train", "training views", "", "d", better="none"),
        Metric("train_seconds", "train time", "s", ".0f", better="lower"),
    ),
    "fit_points": (
        # the symmetric Chamfer first: the held-out distance (points to the mesh) is completeness
        # alone, blind to floaters; accuracy (the mesh to the points) beside it says which side errs
        Metric("chamfer_l1_frac", "Chamfer-L1", "%", ".3f", 100.0, "lower"),
        Metric("accuracy_frac", "accuracy", "%", ".3f", 100.0, "lower"),
        Metric("completeness_frac", "completeness", "%", ".3f", 100.0, "lower"),
        Metric("fscore", "F@1%", "", ".3f"),
        Metric("components", "components", "", "d", better="none"),
        Metric("train_seconds", "train time", "s", ".0f", better="lower"),
    ),
    "render": (
        Metric("seconds_per_frame", "s/frame", "s", ".3g", better="lower"),
        Metric("depth_error", "depth error", "", ".3g", better="lower"),
        Metric("mean_iterations", "iterations", "", ".1f", better="lower"),
        Metric("hit_rate", "hit rate", "", ".3f", better="none"),
    ),
}


def metrics_for(tasks: Sequence[str | None]) -> list[Metric]:
    """The headline metrics of ``tasks`` (in order, each key once); unknown tasks add none."""
    out: dict[str, Metric] = {}
    for t in tasks:
        for m in HEADLINES.get(str(t), ()):
            out.setdefault(m.key, m)
    return list(out.values())


def headline(task: str | None, flat_summary: Mapping[str, Any]) -> list[tuple[Metric, Any]]:
    """A run's headline: (metric, value) for each headline metric of ``task`` its flattened
    summary holds (``fit_images`` shows β or s, whichever density it trained)."""
    return [(m, flat_summary[m.key]) for m in HEADLINES.get(str(task), ()) if m.key in flat_summary]


GROUP_ORDER = ("quality", "losses", "speed", "other")
_QUALITY = ("psnr", "ssim", "chamfer", "fscore", "precision", "recall", "normal_consistency", "accuracy",
            "completeness", "held_out", "components", "depth_error", "hit_rate", "mesh_error")
_LOSSES = ("loss", "rgb", "eikonal", "mask", "curvature", "off_surface", "surface", "normal", "batch_psnr")
_SPEED = ("seconds", "per_s", "sdf_evals", "color_evals", "lr", "iterations", "rays_per", "occupancy")


def metric_group(key: str) -> str:
    """Which group of a run page's curves ``key`` (a metrics.jsonl column) belongs to: ``quality``
    (PSNR, SSIM, Chamfer, F-score, …), ``losses`` (the loss terms), ``speed`` (times, rates,
    evaluations per ray, learning rate) or ``other`` (β, s, …)."""
    k = key.lower()
    if k.startswith("batch_psnr") or any(k == t or k.startswith(t) for t in _LOSSES):
        return "losses"
    if any(t in k for t in _QUALITY):
        return "quality"
    if any(t in k for t in _SPEED):
        return "speed"
    return "other"


def group_metrics(keys: Sequence[str]) -> dict[str, list[str]]:
    """``keys`` by :func:`metric_group`, in :data:`GROUP_ORDER` (empty groups left out)."""
    out: dict[str, list[str]] = {g: [] for g in GROUP_ORDER}
    for k in keys:
        out[metric_group(k)].append(k)
    return {g: ks for g, ks in out.items() if ks}


_LOWER = ("chamfer", "distance", "error", "loss", "seconds", "bias", "accuracy", "completeness", "nan_steps")


def better_of(key: str) -> str:
    """Whether a higher or lower value of metric ``key`` is better (``higher`` | ``lower`` |
    ``none``): a headline metric's own direction, else read off its name (distances, errors, losses
    and times are better low; PSNR, SSIM, F-scores, precision and recall high; others none)."""
    for ms in HEADLINES.values():
        for m in ms:
            if m.key == key:
                return m.better
    k = key.lower()  # the whole dotted key: vertex_error.p95 is an error
    if "psnr_empty" in k:
        return "none"
    if any(t in k for t in _LOWER):
        return "lower"
    if any(t in k for t in ("psnr", "ssim", "fscore", "precision", "recall", "normal_consistency", "hit_rate")):
        return "higher"
    return "none"


def best_index(values: Sequence[Any], better: str) -> int | None:
    """The index of the best of ``values`` (numbers, None or others ignored) by ``better``, or None
    when fewer than two are finite numbers, the direction is ``none`` or they all tie."""
    nums = [(i, float(v)) for i, v in enumerate(values)
            if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)]
    if better not in ("higher", "lower") or len(nums) < 2 or len({v for _, v in nums}) < 2:
        return None
    return (max if better == "higher" else min)(nums, key=lambda iv: iv[1])[0]


@dataclass
class PairRow:
    """One configuration of a sweep at each value of a parameter (e.g. 20 views and all): the
    other swept parameters' values (``group``) and, per value (as text), the job that stands for it
    (``jobs``: the first survivor), every surviving job of it (``runs``: one per seed where the
    sweep repeats over seeds), those that ended without a result (``failed``: failed, collapsed,
    interrupted), its metrics (``metrics``: the mean over the survivors of each number) and their
    spread (``stats``: metric key → :class:`~sdfrecon.records.replicates.Stat`, n of N = survivors of all
    ended jobs)."""

    group: dict[str, Any]
    jobs: dict[str, Any]
    metrics: dict[str, Mapping[str, Any]]
    runs: dict[str, list[Any]] = field(default_factory=dict)
    stats: dict[str, dict[str, Stat]] = field(default_factory=dict)
    failed: dict[str, list[Any]] = field(default_factory=dict)

    @property
    def seeds(self) -> int:
        """The fewest ended runs behind any value of the row, failures included (1: no repeats)."""
        values = set(self.runs) | set(self.failed)
        return min((self.total(v) for v in values), default=1)

    def total(self, value: str) -> int:
        """N at ``value``: its ended jobs, survivors and failures."""
        return len(self.runs.get(value, ())) + len(self.failed.get(value, ()))

    def completed(self, value: str) -> str:
        """``"2 of 4 completed"`` at ``value``."""
        return f"{len(self.runs.get(value, ()))} of {self.total(value)} completed"

    def difference(self, metric: str, a: str, b: str) -> Difference | None:
        """Value ``b`` against value ``a`` for ``metric`` over the seeds' survivors, with both
        success rates (:func:`~sdfrecon.records.replicates.difference`: unequal rates name the counts and
        never let the less reliable side win); None where a side lacks the metric."""
        sa, sb = self.stats.get(a, {}).get(metric), self.stats.get(b, {}).get(metric)
        return None if sa is None or sb is None else difference(sa, sb)


def _text(v: Any) -> str:
    if isinstance(v, float) and v.is_integer():
        return str(int(v))
    return str(v)


def pair_table(jobs: Sequence[Sequence[Any]], key: str,
               params: Sequence[str]) -> tuple[list[str], list[PairRow]]:
    """Pair the jobs of a sweep that differ only in parameter ``key`` (``dataset.n_views``: the
    writeup's 20 views against all). ``jobs`` are (job id, parameters, metrics[, outcome]), the
    outcome as :func:`~sdfrecon.records.replicates.outcome` gives it (True: survivor, False: ended without
    a result, None: still running, left out; a row of three is a survivor); ``params`` the swept
    parameters. Jobs that differ only in a replicate key (``seed``, and what follows it, see
    :func:`~sdfrecon.records.replicates.split_replicates`) are repeats of one configuration: their
    survivors' metrics are averaged and their spread kept, out of every ended job (n of N).
    Returns the values of ``key`` in order (numbers ascending, then the others, e.g. ``all``, as
    first seen) and one row per configuration that has at least two of them."""
    rows_in = [r for r in jobs if (True if len(r) < 4 else r[3]) is not None]
    config_keys, _ = split_replicates([p for p in params if p != key], rows_in, lambda row, k: row[1].get(k))
    rows: dict[str, PairRow] = {}
    seen: dict[str, None] = {}
    for r in rows_in:
        job, ps, ms = r[0], r[1], r[2]
        if key not in ps:
            continue
        value = _text(ps[key])
        seen.setdefault(value)
        group = {p: ps.get(p) for p in config_keys}
        row = rows.setdefault(repr(sorted((k, _text(v)) for k, v in group.items())), PairRow(group, {}, {}))
        if len(r) < 4 or r[3]:
            row.jobs.setdefault(value, job)
            row.runs.setdefault(value, []).append((job, ms))
        else:
            row.failed.setdefault(value, []).append(job)
    for row in rows.values():
        for value, runs in row.runs.items():
            n_all = len(runs) + len(row.failed.get(value, ()))
            keys = dict.fromkeys(k for _, ms in runs for k in ms)
            stats = {k: st for k in keys if (st := stat((ms.get(k) for _, ms in runs), n_all)) is not None}
            row.stats[value] = stats
            row.metrics[value] = ({k: st.mean for k, st in stats.items()} if len(runs) > 1 else runs[0][1])
        row.runs = {v: [j for j, _ in runs] for v, runs in row.runs.items()}

    def order(v: str) -> tuple[int, float, int]:
        try:
            return (0, float(v), 0)
        except ValueError:
            return (1, 0.0, list(seen).index(v))

    values = sorted(seen, key=order)
    return values, [r for r in rows.values() if len(set(r.runs) | set(r.failed)) >= 2]
