"""Benchmark of VolSDF volume rendering: error against wall time, two settings, one run.

On lego at 128×128 (all 90 training views; the 10 held-out frames scored by PSNR and SSIM) and
on the synthetic torus (PSNR, SSIM on its evaluation views; Chamfer-L1 and F-score at 1% of the
diagonal against the exact surface), for the assignment's setting (``+experiment=images_assignment``:
128 stratified samples a ray, 1024 rays a step, α = 10, β = 0.05, the reference networks), the same
with the default's supervision (``assignment_supervised``: its mask term and hit-ray batches; on
``--supervised-datasets``, lego) and the project's default (``task=fit_images``), each a run of the task (``python -m sdfrecon``;
``benchmarks/common.py``), evaluated at equal training times (evaluation excluded; lego at 15 s
... 10 min, the torus from 100 views at 1, 2, 5 min) into its ``metrics.jsonl``. The
``hashgrid`` setting (the default with the hash-grid encoding, ``model/sdf=hashgrid``, in place of
its dense grids; lego, its first minute) runs beside the default when asked for (make
bench-hashgrid). Prints a table, writes JSON and plots PSNR against time into a PNG.

    python benchmarks/bench_volsdf.py --out benchmarks/results/volsdf.json    (make bench-volsdf)
    python benchmarks/bench_volsdf.py --datasets lego --settings default,hashgrid --marks 15,20,30,45,60 \
        --out benchmarks/results/hashgrid.json                                (make bench-hashgrid)
"""
from __future__ import annotations

import argparse
import resource
import sys
from pathlib import Path


ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common import machine_meta, run_marks  # noqa: E402
from sdfrecon.records.atomic import atomic_write_json  # noqa: E402

SETTINGS = {"assignment": ["task=fit_images", "+experiment=images_assignment"], "default": ["task=fit_images"],
            # the assignment's recipe with the default's supervision: its mask term (opacity against
            # the masks) and hit-ray batches (a quarter of each batch on the object), so a speed-up
            # against it is the recipe's, not the masks' (issue 32)
            "assignment_supervised": ["task=fit_images", "+experiment=images_assignment",
                                      "task.train.weights.mask=0.01", "task.train.hit_fraction=0.25"],
            # the optional hash-grid encoding in place of the dense grids, all else the default's
            "hashgrid": ["task=fit_images", "model/sdf=hashgrid"]}
DATASETS = {"lego": ["dataset=lego"], "torus": ["dataset=synthetic", "scene=torus"],
            # 100 training views (+10 held out) of 64×64
            "torus100": ["dataset=synthetic", "scene=torus", "dataset.camera.n_views=110", "dataset.eval_views=10"]}
MARKS = {"lego": "15,20,30,45,60,120,300,600", "torus": "60,120,300", "torus100": "60,120,300"}
# the assignment's marks where not given (its early marks are far below anything it reaches later;
# on the torus two marks show the gap, and the suite stays within its time)
ASSIGNMENT_MARKS = {"lego": "60,120,300,600", "torus100": "60,120"}
TARGETS = {  # the issues' targets on this machine
    "lego": "held-out PSNR ≥ 27 dB within 600 s (128×128, all training views), and ≥ 20× faster than the "
            "assignment's setting to reach the PSNR that setting reaches in 600 s",
    "torus100": "Chamfer-L1 ≤ 0.5% of the bounding-box diagonal within 300 s (100 views)",
    "render": "a trained model's 128×128 image in ≤ 1 s",
    "memory": "peak memory of any benchmark job ≤ 4 GiB",
}


def time_to_reach(evals: list[dict], value: float) -> float | None:
    """The training time (s) at which the PSNR curve ``evals`` first reaches ``value``, linear
    between evaluations (None if it never does; the first mark if it already has)."""
    prev = None
    for e in evals:
        if e["psnr"] >= value:
            if prev is None:
                return float(e["seconds"])
            f = (value - prev["psnr"]) / max(e["psnr"] - prev["psnr"], 1e-12)
            return float(prev["seconds"] + f * (e["seconds"] - prev["seconds"]))
        prev = e
    return None


def sharpness(row: dict) -> str:
    """The density's sharpness at an evaluation: VolSDF's β or NeuS's s."""
    return " ".join(f"{'β' if k == 'beta' else k} {row[k]:.4g}" for k in ("beta", "s") if k in row)


GEOMETRY_KEYS = ("chamfer_l1_frac", "chamfer_l1", "accuracy_frac", "completeness_frac", "fscore", "fscore_05",
                 "normal_consistency", "components", "surface_bias_frac", "mesh_error", "mesh_level",
                 "silhouette_error", "silhouette_error_zero", "mesh_level_seconds")


def run_case(overrides: list[str], marks: list[float], geometry: bool, resolution: int,
             n_eval_views: int | None, mesh_prefix: Path | None = None, zero_level: bool = False,
             work: Path | None = None) -> list[dict]:
    """Run one case through the task (``python -m sdfrecon``, :func:`common.run_marks`), training
    until the last of ``marks`` (training seconds) and evaluating at each: its views
    (``n_eval_views``; None: all) and, with ``geometry``, its mesh at ``resolution``³ on 50,000
    samples (each evaluation's mesh kept as ``<mesh_prefix>_<mark>s.ply`` when given).
    ``zero_level``: the same fit meshed at the zero level too, into each row's ``at_zero_level``
    (the ablation of ``task.mesh.level=auto``). Rows: ``metrics.jsonl``'s evaluations, with the
    run's status and the peak memory of the runs so far."""
    import shutil
    import tempfile

    tmp = Path(tempfile.mkdtemp(prefix="sdfrecon-bench-")) if work is None else Path(work)
    name = "case"
    ev = [f"task.eval.n_views={'null' if n_eval_views is None else n_eval_views}",
          f"task.eval.geometry={str(geometry).lower()}", f"task.eval.resolution={resolution}",
          "task.eval.n_samples=50000", f"task.eval.zero_level={str(zero_level).lower()}",
          f"task.eval.save_meshes={str(mesh_prefix is not None).lower()}", "task.gif.frames=0"]
    try:
        res, evals = run_marks(overrides, marks, tmp, name, ev)
        if res["status"] != "completed":
            print(f"    run {res['status']}: {res['error']}", file=sys.stderr, flush=True)
        rows = []
        for e in evals:
            row = {k: e.get(k) for k in ("seconds", "train_seconds", "steps", "psnr", "ssim", "beta", "s", "alpha",
                                           "sdf_evals_per_ray", "eval_render_seconds") if k in e}
            row["render_seconds_per_view"] = e["eval_render_seconds"] / max(int(e.get("eval_view_count") or 1), 1)
            row["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
            row["status"] = res["status"]
            if geometry:
                row.update({k: e.get(k) for k in GEOMETRY_KEYS})
                if zero_level:
                    row["at_zero_level"] = {k: e.get(f"{k}_zero_level") for k in GEOMETRY_KEYS
                                            if not k.startswith(("mesh_level", "silhouette"))}
                    row["at_zero_level"].update(mesh_level=0.0, silhouette_error=e.get("silhouette_error_zero"))
            rows.append(row)
            geo = "" if not geometry else (f"  CD-L1 {100 * (row['chamfer_l1_frac'] or float('nan')):.3f}%"
                                           f"  F {row['fscore'] or float('nan'):.4f}"
                                           f"  level {row.get('mesh_level') or 0.0:.4g}")
            if "at_zero_level" in row:
                geo += f"  (zero level: CD-L1 {100 * (row['at_zero_level']['chamfer_l1_frac'] or float('nan')):.3f}%)"
            print(f"    {row['seconds']:5.0f}s  steps {row['steps']:5d}  PSNR {row['psnr']:.2f}  SSIM {row['ssim']:.4f}"
                  f"  {sharpness(row)}{geo}", file=sys.stderr, flush=True)
        if mesh_prefix is not None:  # to look at: <prefix>_<mark>s.ply
            mesh_prefix.parent.mkdir(parents=True, exist_ok=True)
            for m in marks:
                src = tmp / name / "eval" / f"mesh_{m:g}s.ply"
                if src.is_file():
                    shutil.copy(src, mesh_prefix.with_name(f"{mesh_prefix.name}_{m:.0f}s.ply"))
        return rows
    finally:
        if work is None:
            shutil.rmtree(tmp, ignore_errors=True)


def summarize(results: list[dict]) -> dict:
    """Per dataset: the default setting's time to reach the assignment's final PSNR (and the
    speed-up), and the render time of a view and the peak memory of the run."""
    out: dict = {"lines": []}
    for ds in sorted({r["dataset"] for r in results}):
        by = {r["setting"]: r for r in results if r["dataset"] == ds}
        d = by.get("default")
        entry: dict = {}
        h = by.get("hashgrid")
        if h and d and h["evals"]:
            # equal training time: the hash grid against the dense grids at each of its marks
            dm = {e["seconds"]: e for e in d["evals"]}
            pairs = [(e["seconds"], e["psnr"], dm[e["seconds"]]["psnr"]) for e in h["evals"] if e["seconds"] in dm]
            entry["hashgrid_vs_default"] = [{"seconds": t, "hashgrid_psnr": ph, "default_psnr": pd}
                                            for t, ph, pd in pairs]
            if pairs:
                out["lines"].append(f"{ds}: hash grid against the dense grids at equal time: " + ", ".join(
                    f"{t:.0f} s {ph:.2f} vs {pd:.2f} dB" for t, ph, pd in pairs)
                    + ("; the dense grids win" if all(pd > ph for _, ph, pd in pairs) else ""))
        for name, prefix, label in (("assignment", "", "the assignment"),
                                    ("assignment_supervised", "supervised_", "the assignment with the default's "
                                     "supervision (mask term, hit rays)")):
            a = by.get(name)
            if not (a and d and a["evals"] and d["evals"]):
                continue
            goal, t_a = a["evals"][-1]["psnr"], a["evals"][-1]["seconds"]
            t_d = time_to_reach(d["evals"], goal)
            entry.update({f"{prefix}assignment_final_psnr": goal, f"{prefix}assignment_seconds": t_a,
                          f"{prefix}default_seconds_to_reach": t_d,
                          f"{prefix}speedup": None if t_d is None else t_a / t_d})
            out["lines"].append(f"{ds}: {label} reaches {goal:.2f} dB in {t_a:.0f} s; the default "
                                + ("never does" if t_d is None else f"in {t_d:.1f} s: {t_a / t_d:.1f}× faster"))
        if d and d["evals"]:
            last = d["evals"][-1]
            entry.update(default_final_psnr=last["psnr"], render_seconds_per_view=last["render_seconds_per_view"])
            if last.get("chamfer_l1_frac") is not None:
                entry["default_final_chamfer_pct"] = 100 * last["chamfer_l1_frac"]
            out["lines"].append(f"{ds}: default at {last['seconds']:.0f} s: PSNR {last['psnr']:.2f} dB"
                                + (f", Chamfer-L1 {100 * last['chamfer_l1_frac']:.3f}%" if last.get("chamfer_l1_frac")
                                   is not None else "") + f"; a view renders in {last['render_seconds_per_view']:.3f} s")
        out[ds] = entry
    return out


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
            ax.axhline(27.0, color="grey", ls="--", lw=0.8, label="target 27 dB")
        ax.set_title(ds)
        ax.set_xlabel("training time (min)")
        ax.set_ylabel("held-out PSNR (dB)")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    from sdfrecon.records.atomic import atomic_file

    with atomic_file(path) as f:
        fig.savefig(f, format="png", dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/volsdf.json"))
    ap.add_argument("--plot", default=None, help="PNG of PSNR against time (default: next to --out)")
    ap.add_argument("--datasets", default="lego,torus100")
    ap.add_argument("--settings", default="assignment,assignment_supervised,default", help="of " + ",".join(SETTINGS))
    ap.add_argument("--supervised-datasets", default="lego", help="datasets the assignment_supervised setting runs on")
    ap.add_argument("--hashgrid-datasets", default="lego", help="datasets the hashgrid setting runs on")
    ap.add_argument("--hashgrid-max", type=float, default=60.0, help="the hashgrid setting's last mark (s)")
    ap.add_argument("--assignment-marks", default=None, help="marks of the assignment setting (default: --marks "
                    "without those under 60 s)")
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
            if st == "hashgrid" and ds not in args.hashgrid_datasets.split(","):
                continue
            if st == "assignment_supervised" and ds not in args.supervised_datasets.split(","):
                continue
            ov = SETTINGS[st] + DATASETS[ds] + extra
            if st.startswith("assignment"):  # its early marks are far below anything it reaches later
                if args.assignment_marks:
                    am = [float(x) for x in args.assignment_marks.split(",")]
                elif not args.marks and ds in ASSIGNMENT_MARKS:
                    am = [float(x) for x in ASSIGNMENT_MARKS[ds].split(",")]
                else:
                    am = [m for m in marks if m >= 60] or marks[-1:]
            run_marks = am if st.startswith("assignment") else marks
            if st == "hashgrid":
                run_marks = [m for m in marks if m <= args.hashgrid_max] or marks[:1]
            print(f"  {ds} / {st}: {' '.join(ov)}", file=sys.stderr, flush=True)
            results.append({"dataset": ds, "setting": st, "overrides": ov,
                            "evals": run_case(ov, run_marks, ds.startswith("torus"), args.resolution,
                                              args.eval_views)})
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
    summary = summarize(results)
    for line in summary["lines"]:
        print(line)
    meta = machine_meta("volsdf", TARGETS)
    meta["peak_rss_mib"] = max(resource.getrusage(w).ru_maxrss for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)) / 1024  # the runs are children
    out = Path(args.out)
    atomic_write_json(out, {"meta": meta, "results": results, "summary": summary})
    png = Path(args.plot) if args.plot else out.with_suffix(".png")
    plot(results, png)
    print(f"\nwrote {out} and {png}")


if __name__ == "__main__":
    main()
