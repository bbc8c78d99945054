"""The sweep report's figures (matplotlib, Agg): metrics per job, against β and s, PSNR against
training time, 20 views against all, parallel coordinates, the ranking metric against each swept
parameter, and the contact sheet of evaluation renders and meshes (PIL). Each is written
atomically and returns its path, or None when the sweep has nothing to show in it."""
from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Any, Sequence

from sdfrecon.records.atomic import atomic_file
from sdfrecon.records.headline import metrics_for
from sdfrecon.records.report.load import METRICS, Job, _number, fmt, job_label, short
from sdfrecon.records.report.tables import best_jobs, score_metric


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
