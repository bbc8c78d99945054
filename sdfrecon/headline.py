"""The few numbers that say how a run went, per task, defined once for every reader of records (the
service's list, run and sweep pages): torch-free, like :mod:`sdfrecon.runs`. Also the groups a run
page draws its metric curves in (:func:`metric_group`).

Each :class:`Metric` names a key of the flattened summary (``views.n_train`` for nested keys), a
label, a unit and how to print it; :func:`headline` returns a run's headline as (metric, value)
pairs for the metrics its summary has.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence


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
        Metric("held_out_distance", "held-out distance", "", ".4g", better="lower"),
        Metric("chamfer_l1_frac", "Chamfer-L1", "%", ".3f", 100.0, "lower"),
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
