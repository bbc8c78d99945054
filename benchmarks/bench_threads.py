"""Benchmark of runs sharing a machine: the step rate of a fit alone and beside another fit, with
OpenMP's waiting threads spinning (libgomp's default, ``OMP_WAIT_POLICY=ACTIVE``) and sleeping
(``PASSIVE``, what ``python -m sdfrecon`` sets unless the environment says otherwise).

Each case runs ``task=fit_points dataset=bunny`` for ``--steps`` steps (and, for the pairs, a
``task=fit_images`` run on the torus started at the same moment) as separate command lines, and
reads the training seconds from the fit's record, so start-up and evaluation are excluded.

    python benchmarks/bench_threads.py --out benchmarks/results/threads.json      (make bench-threads, ~10 min)

Target (issue 19): two concurrent fits on 2 cores each run at ≥ 40% of their solo step rate.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from common import machine_meta  # noqa: E402

POINTS = ["task=fit_points", "dataset=bunny", "task.eval.every_steps=0", "task.gif.frames=0",
          "task.mesh.resolution=64", "progress=false"]
IMAGES = ["task=fit_images", "task.eval.every_steps=0", "task.gif.frames=0", "task.mesh.resolution=64",
          "progress=false"]


def _start(args: list[str], runs: Path, policy: str | None) -> subprocess.Popen:
    env = dict(os.environ)
    env.pop("OMP_NUM_THREADS", None)
    env.pop("OMP_WAIT_POLICY", None)
    if policy:
        env["OMP_WAIT_POLICY"] = policy
    return subprocess.Popen([sys.executable, "-m", "sdfrecon", *args, f"runs_dir={runs}"], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _rate(runs: Path, task: str) -> float:
    (rec,) = list((runs / task).rglob("run.json"))
    s = json.loads(rec.read_text())["summary"]
    return float(s["steps"]) / float(s["train_seconds"])


def case(policy: str, paired: bool, steps: int, image_steps: int) -> dict:
    """One case: the points fit's (and, paired, the image fit's) training step rate."""
    with tempfile.TemporaryDirectory() as tmp:
        runs = Path(tmp)
        procs = [_start(POINTS + [f"task.train.steps={steps}"], runs, policy)]
        if paired:
            procs.append(_start(IMAGES + [f"task.train.steps={image_steps}"], runs, policy))
        t0 = time.perf_counter()
        for p in procs:
            _, err = p.communicate(timeout=1800)
            if p.returncode:
                raise RuntimeError(f"a fit failed ({p.returncode}): {err[-1500:]}")
        row = {"policy": policy, "paired": paired, "wall_s": time.perf_counter() - t0,
               "points_steps_per_s": _rate(runs, "fit_points")}
        if paired:
            row["images_steps_per_s"] = _rate(runs, "fit_images")
        return row


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/threads.json"))
    ap.add_argument("--steps", type=int, default=1500, help="points-fit steps per case (short runs are noisy)")
    ap.add_argument("--image-steps", type=int, default=700, help="image-fit steps beside it (it must outlast the points fit)")
    args = ap.parse_args(argv)
    rows = []
    for policy in ("ACTIVE", "PASSIVE"):
        case(policy, False, 1, 1)  # warm the caches (dataset renders, imports)
        for paired in (False, True):
            rows.append(case(policy, paired, args.steps, args.image_steps))
            r = rows[-1]
            print(f"  {policy:7s} {'paired' if paired else 'alone':6s}  points {r['points_steps_per_s']:6.1f} steps/s"
                  + (f"  images {r['images_steps_per_s']:5.2f} steps/s" if paired else "")
                  + f"  wall {r['wall_s']:5.1f} s", file=sys.stderr, flush=True)
    solo = {r["policy"]: r["points_steps_per_s"] for r in rows if not r["paired"]}
    for r in rows:
        r["points_share_of_solo"] = r["points_steps_per_s"] / solo[r["policy"]]
    passive_vs_active_solo = solo["PASSIVE"] / solo["ACTIVE"]
    print("\npolicy  | case   | points steps/s | share of solo | images steps/s")
    for r in rows:
        print(f"{r['policy']:7s} | {'paired' if r['paired'] else 'alone':6s} | {r['points_steps_per_s']:14.1f} | "
              f"{r['points_share_of_solo']:13.2f} | {r.get('images_steps_per_s', float('nan')):.2f}")
    print(f"solo rate PASSIVE / ACTIVE: {passive_vs_active_solo:.2f}")
    out = {"meta": machine_meta("bench_threads", {"paired": "two concurrent fits on 2 cores each at ≥ 40% of "
                                                              "their solo step rate"}),
           "results": rows, "solo_passive_over_active": passive_vs_active_solo}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
