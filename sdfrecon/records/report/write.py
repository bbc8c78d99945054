"""The sweep report written: ``report.md``, ``report.csv``, ``report.json`` and the figures, into
the sweep directory (see :mod:`sdfrecon.records.report`)."""
from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any, Sequence

from sdfrecon.records.atomic import atomic_write_json, atomic_write_text
from sdfrecon.records.report.load import METRICS, load_jobs, swept_params
from sdfrecon.records.report.plots import (contact_sheet, plot_against, plot_curves, plot_metrics, plot_parallel,
                                           plot_views, plot_vs_params)
from sdfrecon.records.report.tables import (_stat_json, best_groups, best_jobs, findings, markdown_table, pair_verdicts,
                                            pairs_markdown, score_metric, seed_groups, seeds_markdown, table_rows)


def write_report(sweep_dir: str | Path, jobs: Sequence[dict[str, Any]] | None = None) -> dict[str, Path]:
    """Write the report files into ``sweep_dir`` (see the module docstring); return their paths
    by kind (``markdown``, ``csv``, ``json`` and one per figure written). ``jobs`` are the
    records as :func:`sdfrecon.records.scan.sweep_jobs` returns them (read from disk if None). Raises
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
