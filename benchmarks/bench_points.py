"""Benchmark of fitting a neural SDF to points: error against wall time, two recipes, one run.

On the bunny (train on [::2], score on the held-out half) and the cow (points sampled on the
mesh, scored against the mesh), for the assignment's recipe (``+experiment=points_assignment``)
and the project's default recipe (``task=fit_points``), each run of the task (``python -m
sdfrecon``) evaluates at 10, 30, 60 and 120 s of training time (evaluation excluded): a mesh at
the task's final resolution (256³, raised to resolve the thinnest part), scored by held-out point-to-mesh distance,
Chamfer-L1, F-score at 1% of the diagonal, connected components.

    python benchmarks/bench_points.py --out benchmarks/results/points.json    (make bench-points)
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common import machine_meta, run_marks  # noqa: E402
from sdfrecon.records.atomic import atomic_write_json  # noqa: E402

RECIPES = {"assignment": ["+experiment=points_assignment"], "default": ["task=fit_points"]}
DATASETS = {"bunny": ["dataset=bunny"], "cow": ["dataset=mesh"]}
TARGETS = {  # the targets on this machine
    "bunny": "held-out distance ≤ 0.15% of the diagonal and 1 component within 30 s",
    "cow": "F-score at 1% ≥ 0.95 within 60 s",
}


def run_case(overrides: list[str], marks: list[float], resolution: int | None, work: Path | None = None) -> list[dict]:
    """Run one recipe through the task (``python -m sdfrecon``, :func:`common.run_marks`) and score
    its mesh at each mark (training seconds; a recipe that finishes sooner is scored as it ended);
    ``resolution`` None: the task's own final resolution (``task.mesh``: raised to resolve the
    thinnest part). Rows: ``metrics.jsonl``'s evaluations."""
    import shutil
    import tempfile

    tmp = Path(tempfile.mkdtemp(prefix="sdfrecon-bench-")) if work is None else Path(work)
    ev = [f"task.eval.resolution={'null' if resolution is None else resolution}",
          "task.eval.n_samples=${task.metrics.n_samples}", "task.gif.frames=0"]
    try:
        res, evals = run_marks(overrides, marks, tmp, "case", ev, clock_only=False)
        if res["status"] != "completed":
            print(f"    run {res['status']}: {res['error']}", file=sys.stderr, flush=True)
        rows = []
        for e in evals:
            row = {"seconds": e["seconds"], "train_seconds": e.get("train_seconds"), "steps": e["steps"],
                   "resolution": e.get("mesh_resolution"), **{k: e.get(k) for k in (
                       "held_out_distance_frac", "chamfer_l1_frac", "accuracy_frac", "completeness_frac", "fscore",
                       "fscore_05", "components", "mesh_error", "normal_consistency", "mesh_seconds",
                       "plate_thickness_ratio", "plate_thickness_p90", "plates_lost", "unseen_area_frac")},
                   "status": res["status"]}
            rows.append(row)
            print(f"    {row['seconds']:5.0f}s  steps {row['steps']:5d}  {row['resolution']}³  held-out "
                  f"{100 * (row['held_out_distance_frac'] or float('nan')):.3f}%"
                  f"  CD-L1 {100 * (row['chamfer_l1_frac'] or float('nan')):.3f}%  F {row['fscore'] or float('nan'):.4f}"
                  f"  comps {row['components']}", file=sys.stderr, flush=True)
        return rows
    finally:
        if work is None:
            shutil.rmtree(tmp, ignore_errors=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/points.json"))
    ap.add_argument("--marks", default="10,30,60,120", help="training seconds at which to evaluate")
    ap.add_argument("--datasets", default="bunny,cow")
    ap.add_argument("--recipes", default="assignment,default")
    ap.add_argument("--resolution", type=int, default=None,
                    help="marching-cubes resolution (default: the task's, raised for thin parts)")
    ap.add_argument("--extra", default="", help="extra Hydra overrides for the default recipe, comma-free, ';'-separated")
    args = ap.parse_args()
    marks = [float(x) for x in args.marks.split(",")]
    results = []
    for ds in args.datasets.split(","):
        for rc in args.recipes.split(","):
            ov = DATASETS[ds] + RECIPES[rc] + ([e for e in args.extra.split(";") if e] if rc == "default" else [])
            print(f"  {ds} / {rc}: {' '.join(ov)}", file=sys.stderr, flush=True)
            results.append({"dataset": ds, "recipe": rc, "overrides": ov, "evals": run_case(ov, marks, args.resolution)})
    print("\nNeural SDF from points: error against training time (marching cubes at the task's resolution; distances as % of the bbox diagonal)")
    hdr = ("dataset", "recipe", "train s", "steps", "held-out %", "Chamfer-L1 %", "F@1%", "components")
    print(" | ".join(f"{h:>12}" for h in hdr))
    for r in results:
        for e in r["evals"]:
            print(" | ".join([f"{r['dataset']:>12}", f"{r['recipe']:>12}", f"{e['seconds']:12.0f}", f"{e['steps']:12d}",
                              f"{100 * (e['held_out_distance_frac'] or float('nan')):12.3f}",
                              f"{100 * (e['chamfer_l1_frac'] or float('nan')):12.3f}",
                              f"{(e['fscore'] or float('nan')):12.4f}", f"{e['components'] or float('nan'):12.0f}"]))
    print("targets:", "; ".join(f"{k}: {v}" for k, v in TARGETS.items()))
    meta = machine_meta("points", TARGETS)
    atomic_write_json(args.out, {"meta": meta, "results": results})
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
