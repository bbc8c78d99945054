"""Benchmark of a sweep that answers its question: ``+sweep=views`` (20 training views against all,
VolSDF and NeuS, the torus and lego) under a profile and a number of seeds, run as a user runs it —
one command line, the default launcher (two jobs at once on this 2-core machine, one thread each) —
timed from start to report, and the report's verdicts read back: per configuration, held-out PSNR
at 20 views and at all (mean ± std over the seeds), the change and whether Welch's t-test puts it
beyond the seed-to-seed spread (sdfrecon/records/replicates.py).

``--reference DIR`` compares the ranking with another sweep of the same configurations (e.g. the
same sweep with 3× the steps, ``--profile-extra task.train.steps=1800 --seeds 1``): does each
configuration rank 20 views against all the same way.

    python benchmarks/bench_sweep.py --out benchmarks/results/sweep.json        (make bench-sweep, ~30 min)
    python benchmarks/bench_sweep.py --seeds 1 --extra task.train.steps=1800 --label reference \\
        --out benchmarks/results/sweep.json                                     (the longer reference)

Target (issue 19): ``+sweep=views`` answers 20 against all beyond seed noise in ≤ 30 min.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from common import cpu_model, machine_meta  # noqa: E402

TARGET_S = 30 * 60


def newest_sweep(runs_dir: Path, name: str) -> Path:
    """The newest sweep directory ``runs_dir/sweeps/<name>/<time>``."""
    dirs = sorted((runs_dir / "sweeps" / name).glob("*/"))
    if not dirs:
        raise FileNotFoundError(f"{runs_dir}/sweeps/{name}: no sweep written")
    return dirs[-1]


def read_sweep(sweep_dir: Path) -> dict:
    """The report's jobs and verdicts of one sweep directory (report.json, written at its end)."""
    rep = json.loads((sweep_dir / "report.json").read_text(encoding="utf-8"))
    pairs = []
    for p in rep.get("pairs", []):
        g = p["group"]
        pairs.append({"dataset": p.get("dataset", g.get("dataset.name")),
                      "density": p.get("density", g.get("model.density.name")),
                      "group": g, "metric": p["metric"], "values": p["values"], "a": p["a"], "b": p["b"],
                      "delta": p["delta"], "t": p["t"], "df": p["df"], "p": p.get("p"),
                      "beyond_noise": p["beyond_noise"]})
    return {"sweep_dir": str(sweep_dir), "counts": rep.get("counts", {}), "pairs": pairs,
            "jobs": [{"job": j["job"], "status": j["status"], "params": j["params"],
                      "psnr": (j.get("metrics") or {}).get("psnr"), "steps": (j.get("metrics") or {}).get("steps"),
                      "train_seconds": (j.get("metrics") or {}).get("train_seconds"),
                      "wall_time_s": (j.get("metrics") or {}).get("wall_time_s")} for j in rep.get("jobs", [])]}


def key(p: dict) -> str:
    return f"{p['dataset']}/{p['density']}"


def agreement(result: dict, reference: dict) -> list[dict]:
    """Per configuration in both: the sign of the change (all − 20 views) here and there."""
    ref = {key(p): p for p in reference["pairs"]}
    out = []
    for p in result["pairs"]:
        r = ref.get(key(p))
        if r is None or p["delta"] is None or r["delta"] is None:
            continue
        out.append({"config": key(p), "delta": p["delta"], "reference_delta": r["delta"],
                    "same_ranking": (p["delta"] > 0) == (r["delta"] > 0)})
    return out


def table(result: dict) -> str:
    lines = [f"{result['label']}: {result['command']}",
             f"wall {result['wall_s'] / 60:.1f} min, jobs {result['counts']}",
             f"{'config':<18} {'PSNR @20':>17} {'PSNR @all':>17} {'Δ dB':>7} {'t':>6} {'p':>6}  verdict"]
    for p in result["pairs"]:
        a, b = p["a"], p["b"]

        def ms(s: dict) -> str:
            return f"{s['mean']:.2f}" + (f" ± {s['std']:.2f}" if s["n"] > 1 else "") + f" ({s['n']})"
        verdict = {True: "beyond seed noise", False: "within seed noise", None: "one seed"}[p["beyond_noise"]]
        t = "—" if p["t"] is None else f"{p['t']:+.1f}"
        pv = "—" if p.get("p") is None else f"{p['p']:.2g}"
        lines.append(f"{key(p):<18} {ms(a):>17} {ms(b):>17} {p['delta']:>+7.2f} {t:>6} {pv:>6}  {verdict}")
    for a in result.get("agreement", []):
        lines.append(f"  {a['config']}: Δ {a['delta']:+.2f} dB here, {a['reference_delta']:+.2f} dB in the reference: "
                     f"{'same ranking' if a['same_ranking'] else 'RANKING DIFFERS'}")
    return "\n".join(lines)


def reread(out: Path, label: str) -> int:
    """``--reread``: the verdicts of an earlier result read again from its sweep's rewritten report."""
    from sdfrecon.records.atomic import atomic_write_json
    from sdfrecon.records.report.write import write_report

    data = json.loads(out.read_text())
    for i, r in enumerate(data["results"]):
        if r["label"] == label:
            write_report(r["sweep_dir"])
            fresh = read_sweep(Path(r["sweep_dir"]))
            r.update(fresh, answered_beyond_noise=bool(fresh["pairs"]) and all(p["beyond_noise"] for p in fresh["pairs"]))
            data["results"][i] = r
            atomic_write_json(out, data)
            print(table(r))
            return 0
    print(f"error: --reread {label!r}: no such result in {out}", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sweep", default="views")
    ap.add_argument("--profile", default="ranking", help="conf/profile/<name>.yaml ('' for none)")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--extra", default="", help="more overrides, ';'-separated")
    ap.add_argument("--label", default=None, help="the result's name (default: <profile>, seeds=<n>)")
    ap.add_argument("--runs-dir", type=Path, default=ROOT / "runs" / "bench_sweep")
    ap.add_argument("--reference", default=None, help="label of an earlier result in --out to compare rankings with")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "sweep.json")
    ap.add_argument("--reread", default=None, metavar="LABEL",
                    help="run nothing: rewrite the report of result LABEL's sweep directory (after a change to the "
                         "report) and read its verdicts again, keeping the measured wall time")
    args = ap.parse_args(argv)
    if args.reread:
        return reread(args.out, args.reread)

    label = args.label or f"{args.profile or 'default'}, seeds={args.seeds}"
    name = "bench_" + "".join(c if c.isalnum() else "_" for c in label)
    overrides = [f"+sweep={args.sweep}", f"seeds={args.seeds}", f"sweep_name={name}",
                 f"runs_dir={args.runs_dir}", "progress=false"]
    if args.profile:
        overrides.insert(1, f"+profile={args.profile}")
    overrides += [o for o in args.extra.split(";") if o.strip()]
    cmd = [sys.executable, "-m", "sdfrecon", *overrides]
    print("running:", " ".join(cmd), flush=True)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, env={**os.environ}, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                          text=True)
    wall = time.perf_counter() - t0
    sweep_dir = newest_sweep(args.runs_dir, name)
    result = {"label": label, "command": "python -m sdfrecon " + " ".join(overrides), "returncode": proc.returncode,
              "wall_s": wall, **read_sweep(sweep_dir)}
    if proc.returncode != 0:
        result["log_tail"] = proc.stdout[-3000:]
    data = json.loads(args.out.read_text()) if args.out.is_file() else {}
    results = [r for r in data.get("results", []) if r.get("label") != label] + [result]
    if args.reference:
        ref = next((r for r in results if r["label"] == args.reference), None)
        if ref is None:
            print(f"error: --reference {args.reference!r}: no such result in {args.out}", file=sys.stderr)
        else:
            result["reference"] = args.reference
            result["agreement"] = agreement(result, ref)
    answered = bool(result["pairs"]) and all(p["beyond_noise"] for p in result["pairs"])
    result["answered_beyond_noise"] = answered
    result["within_target_time"] = wall <= TARGET_S
    meta = machine_meta("bench_sweep", {"sweep": "+sweep=views answers 20 views against all beyond seed noise "
                                                 "in <= 30 min (both datasets, 2 cores)"})
    meta["cpu"] = cpu_model()
    out = {"meta": meta, "results": results}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    from sdfrecon.records.atomic import atomic_write_json

    atomic_write_json(args.out, out)
    print(table(result))
    print(f"answered beyond seed noise: {answered}; wall {wall / 60:.1f} min (target ≤ {TARGET_S // 60} min); "
          f"wrote {args.out}")
    return 0 if proc.returncode == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
