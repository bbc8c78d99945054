"""Generate ``benchmarks/BENCHMARKS.md`` from ``benchmarks/results/*.json``.

    python benchmarks/report.py
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))


def _meta(m: dict) -> str:
    keys = ("time", "date", "torch", "threads", "cpu_count", "processor", "python")
    return ", ".join(f"{k} {m[k]}" for k in keys if m.get(k) not in (None, ""))


def trace(data: dict) -> list[str]:
    out = ["## Sphere tracing (`make bench-trace`)", "", _meta(data["meta"]), "",
           "Accelerated = ray compaction + primitive culling; brute force = every ray for every "
           "iteration, every primitive. Depth error against exact intersections (torus: quartic; "
           "complex scene: its spheres).", "",
           "| scene | size | s/frame | brute s/frame | speed-up | Mrays/s | mean iterations | hit rate | depth error (mean) | target |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for r in data["results"]:
        a, b = r["accelerated"], r["brute_force"]
        err = a.get("depth_err_mean", a.get("depth_err_mean_sphere"))
        tgt = "—" if r.get("target_seconds_per_frame") is None else \
            f"≤ {r['target_seconds_per_frame']} s: {'met' if r['meets_target'] else 'MISSED'}"
        out.append(f"| {r['scene']} | {r['size']}² | {a['seconds_per_frame']:.4f} | {b['seconds_per_frame']:.3f} | "
                   f"{r['speedup']:.1f}× | {a['rays_per_second'] / 1e6:.3f} | {a['mean_iterations']:.2f} | "
                   f"{a['hit_rate']:.3f} | {err:.2e} | {tgt} |")
    return out + [""]


def points(data: dict) -> list[str]:
    out = ["## Neural SDF from points (`make bench-points`)", "", _meta(data["meta"]), "",
           "Distances as % of the ground truth's bounding-box diagonal; 256³ marching cubes; training "
           "time excludes evaluation.", "",
           "| dataset | recipe | train s | steps | held-out distance % | Chamfer-L1 % | F-score @1% | components |",
           "|---|---|---|---|---|---|---|---|"]
    for r in data["results"]:
        for e in r["evals"]:
            def pct(k: str) -> str:
                return "—" if e.get(k) is None else f"{100 * e[k]:.3f}"
            fs = "—" if e.get("fscore") is None else f"{e['fscore']:.4f}"
            comps = "—" if e.get("components") is None else str(int(e["components"]))
            out.append(f"| {r['dataset']} | {r['recipe']} | {e['seconds']:.0f} | {e['steps']} | "
                       f"{pct('held_out_distance_frac')} | {pct('chamfer_l1_frac')} | {fs} | {comps} |")
    t = data["meta"].get("targets", {})
    if t:
        out += ["", "Targets: " + "; ".join(f"{k}: {v}" for k, v in t.items())]
    return out + [""]


def volsdf(data: dict) -> list[str]:
    out = ["## Volume rendering, VolSDF (`make bench-volsdf`)", "", _meta(data["meta"]), "",
           "Held-out PSNR/SSIM on full evaluation views (lego: the 10 held-out frames at 128×128, trained on "
           "the other 90); torus geometry against its exact SDF (Chamfer-L1 as % of the bbox diagonal, F-score "
           "at 1%). Training time excludes evaluation. Plot: `benchmarks/results/volsdf.png`.", "",
           "| dataset | setting | train s | steps | PSNR dB | SSIM | β (or NeuS s) | Chamfer-L1 % | F-score @1% |",
           "|---|---|---|---|---|---|---|---|---|"]
    for r in data["results"]:
        for e in r["evals"]:
            cd = "—" if e.get("chamfer_l1_frac") is None else f"{100 * e['chamfer_l1_frac']:.3f}"
            fs = "—" if e.get("fscore") is None else f"{e['fscore']:.4f}"
            out.append(f"| {r['dataset']} | {r['setting']} | {e['seconds']:.0f} | {e['steps']} | {e['psnr']:.2f} | "
                       f"{e['ssim']:.4f} | {' '.join(f'{e[k]:.4g}' for k in ('beta', 's') if k in e)} | {cd} | {fs} |")
    summ = data.get("summary", {})
    if summ.get("lines"):
        out += ["", *[f"- {line}" for line in summ["lines"]]]
    if data["meta"].get("peak_rss_mib"):
        out += [f"- peak memory of the benchmark process (all its cases): {data['meta']['peak_rss_mib']:.0f} MiB"]
    t = data["meta"].get("targets", {})
    if t:
        out += ["", "Targets: " + "; ".join(f"{k}: {v}" for k, v in t.items())]
    if (HERE / "results" / "volsdf.png").is_file():
        out += ["", "![PSNR against training time](results/volsdf.png)"]
    return out + [""]


def skips(data: dict) -> list[str]:
    out = ["## What each skip buys (`make bench-skips`)", "", _meta(data["meta"]), "",
           f"{data['dataset']} at {data['size']}, one model trained {data['train_seconds']:.0f} s "
           f"({data['steps']} steps) with every skip on; each variant renders the same evaluation views and "
           "times training steps on it. 'vs no skip' is the PSNR of the variant's render against the render "
           "with no skip at all: the skip's own error (higher is closer; ∞ = identical)."
           + (f" Occupied cells: {100 * data['occupied']:.1f}%." if data.get("occupied") is not None else ""), "",
           "| variant | render s/view | speed-up | SDF evals/ray | train step s | speed-up | PSNR dB | vs no skip dB |",
           "|---|---|---|---|---|---|---|---|"]
    for r in data["results"]:
        fid = "∞" if r["psnr_vs_no_skip"] is None else f"{r['psnr_vs_no_skip']:.1f}"
        out.append(f"| {r['variant']} | {r['render_seconds_per_view']:.3f} | {r['render_speedup']:.2f}× | "
                   f"{r['sdf_evals_per_ray']:.1f} | {r['train_step_seconds']:.3f} | {r['step_speedup']:.2f}× | "
                   f"{r['psnr_gt']:.2f} | {fid} |")
    if data["meta"].get("peak_rss_mib"):
        out += ["", f"Peak memory of the benchmark process: {data['meta']['peak_rss_mib']:.0f} MiB."]
    return out + [""]


def stress(data: dict) -> list[str]:
    out = ["## Stress (`make stress`)", "", _meta(data["meta"]) + (" (quick)" if data.get("quick") else ""), "",
           "| case | tried | failures found | NaNs seen | runs lost | seconds |", "|---|---|---|---|---|---|"]
    for c in [*data["cases"], data["total"]]:
        out.append(f"| {c['name']} | {c['tried']} | {c['failures']} | {c['nans']} | {c['lost']} | {c['seconds']:.0f} |")
    notes = [f"- {c['name']}: {n}" for c in data["cases"] for n in c.get("notes", []) if len(n) < 300]
    return out + (["", *notes] if notes else []) + [""]


def service(data: dict) -> list[str]:
    m = data.get("machine", {})
    lst = data.get("list_all", {})
    out = ["## Results service (`make bench-service`)", "",
           f"{data.get('date', '')}, {m.get('cpus', '?')} CPUs, python {m.get('python', '?')}; "
           f"{data.get('n_runs')} synthetic runs, {data.get('requests')} requests from "
           f"{data.get('concurrency')} concurrent clients, {data.get('errors')} errors. Listing all runs: "
           f"{lst.get('cold_ms', float('nan')):.0f} ms cold, {lst.get('warm_median_ms', float('nan')):.1f} ms warm.", ""]
    rows = data.get("endpoints") or data.get("results") or []
    if isinstance(rows, dict):
        rows = [{"endpoint": k, **v} for k, v in rows.items()]
    if rows:
        keys = [k for k in ("endpoint", "requests", "errors", "rps", "req_per_s", "p50_ms", "p99_ms") if k in rows[0]]
        out += ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
        for r in rows:
            out.append("| " + " | ".join(f"{r[k]:.1f}" if isinstance(r[k], float) else str(r[k]) for k in keys) + " |")
    else:
        out.append("```json\n" + json.dumps(data, indent=1)[:3000] + "\n```")
    return out + [""]


def main(argv: list[str] | None = None) -> None:
    import argparse

    ap = argparse.ArgumentParser(description="Write BENCHMARKS.md from the benchmarks' JSON results.")
    ap.add_argument("--results", type=Path, default=HERE / "results")
    ap.add_argument("--out", type=Path, default=HERE / "BENCHMARKS.md")
    args = ap.parse_args(argv)
    sections = {"trace.json": trace, "points.json": points, "volsdf.json": volsdf, "skips.json": skips,
                "service.json": service, "stress.json": stress}
    lines = ["# Benchmarks", "", f"Generated by `python benchmarks/report.py` from `{args.results.relative_to(HERE.parent) if args.results.is_relative_to(HERE.parent) else args.results}/*.json`; "
             "rerun `make bench` (about 50 min) or `make bench-quick` (about 3 min, into results/quick) to refresh. "
             "All figures on the 2-core CPU machine described in each section.", ""]
    for name, fn in sections.items():
        path = args.results / name
        if path.is_file():
            lines += fn(json.loads(path.read_text()))
    from sdfrecon.runs import atomic_write_text

    atomic_write_text(args.out, "\n".join(lines) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
