"""Benchmark of VolSDF volume rendering: error against wall time, two settings, one run.

On lego at 128×128 (all 90 training views; the 10 held-out frames scored by PSNR and SSIM) and
on the synthetic torus (PSNR, SSIM on its evaluation views; Chamfer-L1 and F-score at 1% of the
diagonal against the exact surface), for the assignment's setting (``+experiment=images_assignment``:
128 stratified samples a ray, 1024 rays a step, α = 10, β = 0.05, the reference networks) and the
project's default (``task=fit_images``), training is paused at equal training times (evaluation
excluded; default 2, 5 and 10 minutes) to evaluate. Prints a table, writes JSON and plots PSNR
against time into a PNG.

    python benchmarks/bench_volsdf.py --out benchmarks/results/volsdf.json    (make bench-volsdf)
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common import compose_cfg, machine_meta  # noqa: E402
from sdfrecon.config import to_plain  # noqa: E402
from sdfrecon.runs import atomic_write_json  # noqa: E402
from sdfrecon.tasks.fit_images import build_fitter  # noqa: E402
from sdfrecon.train import seed_everything, start_training, train_until  # noqa: E402

SETTINGS = {"assignment": ["task=fit_images", "+experiment=images_assignment"], "default": ["task=fit_images"]}
DATASETS = {"lego": ["dataset=lego"], "torus": ["dataset=synthetic", "scene=torus"]}
MARKS = {"lego": "120,300,600", "torus": "60,120,300"}
TARGETS = {  # the targets on this machine
    "lego": "held-out PSNR ≥ 25 dB within 600 s (128×128, all training views)",
    "torus": "Chamfer-L1 ≤ 1% of the bounding-box diagonal within 300 s",
}


def sharpness(row: dict) -> str:
    """The density's sharpness at an evaluation: VolSDF's β or NeuS's s."""
    return " ".join(f"{'β' if k == 'beta' else k} {row[k]:.4g}" for k in ("beta", "s") if k in row)


def run_case(overrides: list[str], marks: list[float], geometry: bool, resolution: int,
             n_eval_views: int | None) -> list[dict]:
    cfg = compose_cfg(overrides)
    seed_everything(int(cfg.seed))
    fitter = build_fitter(cfg, torch.device("cpu"))
    mesh_cfg, metrics_cfg = to_plain(cfg.task.mesh), to_plain(cfg.task.metrics)
    start_training(fitter)
    rows = []
    for mark in marks:
        train_until(fitter, mark)  # steps are ignored: only the clock stops a setting
        m, _ = fitter.evaluate_views(n_eval_views)
        row = {"seconds": mark, "train_seconds": fitter.train_seconds, "steps": fitter.step_count,
               "psnr": m["psnr"], "ssim": m["ssim"], **fitter.field.density.log_values(),
               "sdf_evals_per_ray": fitter.last_losses.get("sdf_evals_per_ray"),
               "eval_render_seconds": m["eval_render_seconds"]}
        if geometry:
            _, g = fitter.evaluate_geometry(resolution, mesh_cfg, metrics_cfg, 50000)
            row.update({k: g.get(k) for k in ("chamfer_l1_frac", "chamfer_l1", "fscore", "normal_consistency",
                                              "components", "mesh_error")})
        rows.append(row)
        geo = "" if not geometry else (f"  CD-L1 {100 * (row['chamfer_l1_frac'] or float('nan')):.3f}%"
                                       f"  F {row['fscore'] or float('nan'):.4f}")
        print(f"    {mark:5.0f}s  steps {fitter.step_count:5d}  PSNR {row['psnr']:.2f}  SSIM {row['ssim']:.4f}"
              f"  {sharpness(row)}{geo}", file=sys.stderr, flush=True)
    return rows


def plot(results: list[dict], path: Path) -> None:
    """PSNR against training time, one line per (dataset, setting), one panel per dataset."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    datasets = sorted({r["dataset"] for r in results})
    fig, axes = plt.subplots(1, len(datasets), figsize=(5 * len(datasets), 3.6), squeeze=False)
    for ax, ds in zip(axes[0], datasets):
        for r in (r for r in results if r["dataset"] == ds):
            ax.plot([e["seconds"] / 60 for e in r["evals"]], [e["psnr"] for e in r["evals"]], "o-", label=r["setting"])
        if ds == "lego":
            ax.axhline(25.0, color="grey", ls="--", lw=0.8, label="target 25 dB")
        ax.set_title(ds)
        ax.set_xlabel("training time (min)")
        ax.set_ylabel("held-out PSNR (dB)")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    from sdfrecon.runs import atomic_file

    with atomic_file(path) as f:
        fig.savefig(f, format="png", dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/volsdf.json"))
    ap.add_argument("--plot", default=None, help="PNG of PSNR against time (default: next to --out)")
    ap.add_argument("--datasets", default="lego,torus")
    ap.add_argument("--settings", default="assignment,default")
    ap.add_argument("--marks", default=None, help="training seconds at which to evaluate (default per dataset: "
                    + "; ".join(f"{k} {v}" for k, v in MARKS.items()) + ")")
    ap.add_argument("--resolution", type=int, default=192, help="marching cubes for the torus' geometry")
    ap.add_argument("--eval-views", type=int, default=None, help="score only the first n evaluation views")
    ap.add_argument("--extra", default="", help="extra Hydra overrides for every case, ';'-separated")
    args = ap.parse_args()
    extra = [e for e in args.extra.split(";") if e]
    results = []
    for ds in args.datasets.split(","):
        marks = [float(x) for x in (args.marks or MARKS[ds]).split(",")]
        for st in args.settings.split(","):
            ov = SETTINGS[st] + DATASETS[ds] + extra
            print(f"  {ds} / {st}: {' '.join(ov)}", file=sys.stderr, flush=True)
            results.append({"dataset": ds, "setting": st, "overrides": ov,
                            "evals": run_case(ov, marks, ds == "torus", args.resolution, args.eval_views)})
    print("\nVolSDF: error against training time (evaluation excluded)")
    hdr = ("dataset", "setting", "train s", "steps", "PSNR dB", "SSIM", "beta | s", "Chamfer-L1 %", "F@1%")
    print(" | ".join(f"{h:>12}" for h in hdr))
    for r in results:
        for e in r["evals"]:
            cd = e.get("chamfer_l1_frac")
            fs = e.get("fscore")
            print(" | ".join([f"{r['dataset']:>12}", f"{r['setting']:>12}", f"{e['seconds']:12.0f}", f"{e['steps']:12d}",
                              f"{e['psnr']:12.2f}", f"{e['ssim']:12.4f}", f"{sharpness(e):>12}",
                              f"{'—' if cd is None else f'{100 * cd:.3f}':>12}", f"{'—' if fs is None else f'{fs:.4f}':>12}"]))
    print("targets:", "; ".join(f"{k}: {v}" for k, v in TARGETS.items()))
    meta = machine_meta("volsdf", TARGETS)
    out = Path(args.out)
    atomic_write_json(out, {"meta": meta, "results": results})
    png = Path(args.plot) if args.plot else out.with_suffix(".png")
    plot(results, png)
    print(f"\nwrote {out} and {png}")


if __name__ == "__main__":
    main()
