"""Stress run (``make stress``): numerical stability, bad input and faults, with nothing lost.

Cases, each counted as tried / failures found / NaNs seen / runs lost:

* ``properties`` -- every property-based test (densities, compositing, embedding, sphere tracer,
  float64 reference, loader fuzzing) under hypothesis' ``stress`` profile (20× the examples of
  ``make test``); tried = examples run, failures = failing tests.
* ``training`` -- long or extreme fit_images runs on the synthetic torus through the CLI: learnt
  β and learnt s over a long run, β = 1e-4 and s = 1e5 at the start, learning rates ten times too
  high (fit_images and fit_points). Each must complete with finite metrics or stop with a clear
  ``error:`` line and a ``failed`` record; NaNs seen = the NaN-guard's skipped steps, reported.
* ``cli-fuzz`` -- random malformed overrides (wrong types, NaN, negative, empty, unknown keys) of
  a small fit_points run: each completes or exits 2 with an ``error:`` line and a ``failed``
  record; a traceback-only crash, a hang (timeout) or a missing record is a failure.
* ``kill-resume`` -- fit_points runs killed at random moments (SIGTERM and SIGKILL in turn) and
  resumed with ``resume=true``: the final metrics must match an uninterrupted run's.
* ``kill-write`` -- processes killed at random moments of a loop of atomic writes: the file is
  always one whole version.

A run is lost when its record is missing, unreadable, or not ``completed``/``failed``/
``interrupted`` after its process ended (``running`` is allowed only after SIGKILL, and must then
resume). The table is printed and written to ``benchmarks/results/stress.json``; the exit status
is 1 when a failure was found or a run lost.
"""
from __future__ import annotations

import argparse
import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
ENV = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
PY = sys.executable


@dataclass
class Case:
    name: str
    tried: int = 0
    failures: int = 0
    nans: int = 0
    lost: int = 0
    seconds: float = 0.0
    notes: list[str] = field(default_factory=list)


def records(root: Path) -> list[tuple[Path, dict | None]]:
    out = []
    for p in sorted(root.rglob("run.json")):
        try:
            out.append((p.parent, json.loads(p.read_text())))
        except (OSError, ValueError):
            out.append((p.parent, None))
    return out


def cli(args: list[str], timeout: float = 900) -> tuple[int | None, str]:
    try:
        p = subprocess.run([PY, "-m", "sdfrecon", *args], cwd=ROOT, env=ENV, capture_output=True, text=True,
                           timeout=timeout)
        return p.returncode, p.stderr
    except subprocess.TimeoutExpired as e:
        return None, (e.stderr or b"").decode(errors="replace") if isinstance(e.stderr, bytes) else str(e.stderr)


# -- properties ---------------------------------------------------------------------------------

PROPERTY_FILES = ["tests/models/test_density_properties.py", "tests/render/test_volume_properties.py",
                  "tests/models/test_embedding_properties.py", "tests/render/test_sphere_tracing_properties.py",
                  "tests/render/test_float64_reference.py", "tests/render/test_volume.py", "tests/data/test_fuzz.py"]


def case_properties(c: Case, quick: bool) -> None:
    env = dict(ENV, HYPOTHESIS_PROFILE="default" if quick else "stress")
    p = subprocess.run([PY, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--hypothesis-show-statistics",
                        "-W", "ignore", *PROPERTY_FILES], cwd=ROOT, env=env, capture_output=True, text=True)
    # hypothesis' statistics: "- 50 passing, 0 failing, and 2 invalid test cases" (older: "examples")
    for m in re.finditer(r"(\d+) passing(?: examples?)?, (\d+) failing", p.stdout):
        c.tried += int(m.group(1)) + int(m.group(2))
    fixed = re.search(r"(\d+) passed", p.stdout)
    failed = re.search(r"(\d+) failed", p.stdout)
    c.failures = int(failed.group(1)) if failed else (0 if p.returncode == 0 else 1)
    c.notes.append(f"{fixed.group(1) if fixed else 0} tests passed under the "
                   f"{'default' if quick else 'stress'} profile")
    if c.failures:
        c.notes.append(p.stdout[-1500:])


# -- training -----------------------------------------------------------------------------------

TORUS = ["task=fit_images", "dataset=synthetic", "progress=false", "device=cpu", "dataset.camera.n_views=30",
         "dataset.camera.width=32", "dataset.camera.height=32", "dataset.eval_views=3", "task.train.batch_rays=512",
         "task.eval.every_steps=250", "task.eval.resolution=48", "task.mesh.resolution=64", "task.gif.frames=2",
         "task.gif.size=32", "task.metrics.n_samples=5000", "task.eval.n_samples=5000"]
POINTS = ["task=fit_points", "dataset=scene", "scene=torus", "progress=false", "device=cpu",
          "task.eval.every_steps=0", "task.eval.resolution=32", "task.mesh.resolution=48", "task.gif.frames=2",
          "task.gif.size=32", "task.metrics.n_samples=2000", "task.eval.n_samples=1000"]


def training_runs(quick: bool) -> list[tuple[str, list[str]]]:
    long_steps = 300 if quick else 1000
    short = 60 if quick else 300
    return [
        ("learnt β, long", [*TORUS, "model/density=volsdf", "model.density.learn_beta=true", f"task.train.steps={long_steps}"]),
        ("learnt s (NeuS), long", [*TORUS, "model/density=neus", "model.density.learn_s=true", f"task.train.steps={long_steps}"]),
        ("learnt s (naive NeuS), long", [*TORUS, "model/density=neus_naive", f"task.train.steps={long_steps}"]),
        ("β = 1e-4 at the start", [*TORUS, "model/density=volsdf", "model.density.beta=1e-4", f"task.train.steps={short}"]),
        ("s = 1e5 at the start", [*TORUS, "model/density=neus", "model.density.s=1e5", f"task.train.steps={short}"]),
        ("fit_images lr ×10", [*TORUS, "task.train.lr=3e-2", f"task.train.steps={short}"]),
        ("fit_images lr ×1000", [*TORUS, "task.train.lr=3.0", f"task.train.steps={short}"]),
        ("fit_points lr ×10", [*POINTS, "task.train.lr=1e-2", f"task.train.steps={short}"]),
        ("fit_points lr ×1000", [*POINTS, "task.train.lr=1.0", f"task.train.steps={short}"]),
    ]


def check_outcome(c: Case, label: str, rc: int | None, err: str, runs: Path) -> dict | None:
    """Count one CLI run: lost / failure / NaNs; return its record."""
    recs = records(runs)
    if rc is None:
        c.failures += 1
        c.notes.append(f"{label}: hang (timeout)")
        return None
    if len(recs) != 1 or recs[0][1] is None:
        c.lost += 1
        c.notes.append(f"{label}: {len(recs)} records (expected 1), rc={rc}")
        return None
    rec = recs[0][1]
    status = rec.get("status")
    if rc == 0 and status == "completed":
        s = rec.get("summary", {})
        bad = [k for k, v in s.items() if isinstance(v, float) and not np.isfinite(v)]
        if bad:
            c.failures += 1
            c.notes.append(f"{label}: non-finite summary metrics {bad}")
        c.nans += int(s.get("nan_steps", 0) or 0)
        return rec
    if rc in (1, 2) and status == "failed" and "Traceback" not in err \
            and any(line.startswith("error: ") for line in err.splitlines()):
        c.nans += sum(1 for _ in re.finditer(r"NaN or Inf loss or gradient, step skipped", err))
        return rec
    c.failures += 1
    c.notes.append(f"{label}: rc={rc} status={status}: {err.strip().splitlines()[-1] if err.strip() else ''}")
    return rec


def case_training(c: Case, work: Path, quick: bool) -> None:
    for i, (label, args) in enumerate(training_runs(quick)):
        runs = work / f"train-{i}"
        rc, err = cli([*args, f"runs_dir={runs}"], timeout=1800)
        c.tried += 1
        rec = check_outcome(c, label, rc, err, runs)
        if rec is not None:
            s = rec.get("summary", {})
            what = (f"completed, PSNR {s['psnr']:.2f} dB" if "psnr" in s else "completed") \
                if rec["status"] == "completed" else f"stopped: {rec['error']['message'].splitlines()[0][:110]}"
            extra = {k: round(float(s[k]), 5) for k in ("beta", "s", "nan_steps") if k in s}
            c.notes.append(f"{label}: {what} {extra if extra else ''}".rstrip())


# -- CLI fuzz ------------------------------------------------------------------------------------

FUZZ_KEYS = ["task.train.steps", "task.train.lr", "task.train.batch_points", "task.train.schedule",
             "task.train.weights.eikonal", "task.train.max_nan_steps", "task.mesh.resolution", "task.eval.every_steps",
             "task.gif.frames", "task.gif.size", "model.sdf.hidden", "model.sdf.n_layers", "dataset.n_points",
             "scene.objects.0.R", "scene.objects.0.center", "device", "seed", "task.train.bogus", "dataset.nope"]
FUZZ_VALUES = ["-1", "0", "nan", "inf", "-inf", "abc", "[]", "{}", "null", "''", "1e400", "[1,2]", "true"]


def case_cli_fuzz(c: Case, work: Path, quick: bool) -> None:
    rng = random.Random(0)
    n = 12 if quick else 40
    for i in range(n):
        key, val = rng.choice(FUZZ_KEYS), rng.choice(FUZZ_VALUES)
        prefix = "+" if key.endswith(("bogus", "nope")) and rng.random() < 0.5 else ""
        runs = work / f"fuzz-{i}"
        rc, err = cli([*POINTS, "task.train.steps=20", f"{prefix}{key}={val}", f"runs_dir={runs}"], timeout=300)
        c.tried += 1
        check_outcome(c, f"{prefix}{key}={val}", rc, err, runs)


# -- kill and resume -----------------------------------------------------------------------------

def kill_args(pts: Path, runs: Path, steps: int) -> list[str]:
    return ["task=fit_points", "dataset=points", f"dataset.path={pts}", "progress=false", f"runs_dir={runs}",
            "device=cpu", "task.train.batch_points=256", "task.train.n_uniform=128", "task.train.n_near=128",
            f"task.train.steps={steps}", "task.train.checkpoint_every=25", "task.train.schedule=constant",
            "task.eval.every_steps=0", "task.eval.resolution=32", "task.mesh.resolution=40", "task.gif.frames=2",
            "task.gif.size=48", "task.metrics.n_samples=2000", "task.eval.n_samples=1000"]


def case_kill_resume(c: Case, work: Path, quick: bool) -> None:
    rng = np.random.default_rng(0)
    v = rng.normal(size=(2000, 3))
    pts = work / "sphere.npy"
    np.save(pts, 1.5 * v / np.linalg.norm(v, axis=1, keepdims=True))
    steps = 400
    rc, err = cli(kill_args(pts, work / "kill-ref", steps))
    ref = records(work / "kill-ref")
    if rc != 0 or len(ref) != 1 or ref[0][1] is None:
        c.failures += 1
        c.notes.append(f"uninterrupted reference run failed: {err[-300:]}")
        return
    ref_s = ref[0][1]["summary"]
    r = random.Random(1)
    for i in range(3 if quick else 10):
        sig = (signal.SIGTERM, signal.SIGKILL)[i % 2]
        runs = work / f"kill-{i}"
        proc = subprocess.Popen([PY, "-m", "sdfrecon", *kill_args(pts, runs, steps)], cwd=ROOT, env=ENV,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        base = runs / "fit_points" / "sphere"
        t0 = time.monotonic()
        while time.monotonic() - t0 < 300 and proc.poll() is None:  # wait for a first checkpoint
            if base.is_dir() and any(base.glob("*/checkpoint.pt")):
                break
            time.sleep(0.02)
        time.sleep(r.random() * 1.5)  # then a random moment: in a step, a log write, a checkpoint write
        c.tried += 1
        if proc.poll() is not None:
            c.notes.append(f"kill {i}: the run finished before the signal (not counted as a kill)")
            continue
        proc.send_signal(sig)
        proc.communicate(timeout=120)
        recs = records(runs)
        if len(recs) != 1 or recs[0][1] is None:
            c.lost += 1
            c.notes.append(f"kill {i} ({sig.name}): record missing or unreadable")
            continue
        status = recs[0][1]["status"]
        expect = "interrupted" if sig == signal.SIGTERM else "running"
        if status != expect:
            c.failures += 1
            c.notes.append(f"kill {i} ({sig.name}): status {status}, expected {expect}")
        if not (recs[0][0] / "checkpoint.pt").is_file():
            c.notes.append(f"kill {i}: killed before the first checkpoint; resume starts afresh")
        rc, err = cli([*kill_args(pts, runs, steps), "resume=true"])
        recs = records(runs)
        if rc != 0 or len(recs) != 1 or recs[0][1] is None or recs[0][1]["status"] != "completed":
            c.lost += 1
            c.notes.append(f"kill {i} ({sig.name}): resume did not complete: {err.strip()[-300:]}")
            continue
        s = recs[0][1]["summary"]
        for k in ("chamfer_l1", "fscore", "held_out_distance"):
            if k in ref_s and not np.isclose(s.get(k, np.nan), ref_s[k], rtol=1e-4, atol=1e-7):
                c.failures += 1
                c.notes.append(f"kill {i} ({sig.name}): {k} {s.get(k)} != uninterrupted {ref_s[k]}")
                break


WRITER = """
import sys, torch
from sdfrecon.records.atomic import atomic_write_json
from sdfrecon.training.checkpoint import save_checkpoint
kind, path = sys.argv[1], sys.argv[2]
i = 0
print("ready", flush=True)
while True:
    i += 1
    if kind == "json":
        atomic_write_json(path, {"i": i, "payload": [i] * 200_000})
    else:
        save_checkpoint(path, i=i, w=torch.full((2_000_000,), float(i)))
"""


def case_kill_write(c: Case, work: Path, quick: bool) -> None:
    import torch

    r = random.Random(2)
    for kind in ("json", "checkpoint"):
        path = work / ("w.json" if kind == "json" else "w.pt")
        for _ in range(4 if quick else 15):
            proc = subprocess.Popen([PY, "-c", WRITER, kind, str(path)], cwd=ROOT, env=ENV, stdout=subprocess.PIPE,
                                    text=True)
            proc.stdout.readline()
            time.sleep(0.2 + r.random())
            proc.kill()
            proc.wait(30)
            c.tried += 1
            if not path.exists():
                continue
            try:
                if kind == "json":
                    d = json.loads(path.read_text())
                    ok = d["payload"] == [d["i"]] * 200_000
                else:
                    d = torch.load(path, weights_only=False)
                    ok = bool((d["w"] == float(d["i"])).all())
            except Exception as e:  # a partial file
                ok = False
                c.notes.append(f"{kind}: unreadable after a kill: {type(e).__name__}: {e}")
            if not ok:
                c.lost += 1


CASES = {"properties": case_properties, "training": case_training, "cli-fuzz": case_cli_fuzz,
         "kill-resume": case_kill_resume, "kill-write": case_kill_write}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "stress.json")
    ap.add_argument("--quick", action="store_true", help="fewer, shorter cases (a few minutes)")
    ap.add_argument("--only", nargs="*", choices=sorted(CASES), help="run only these cases")
    ap.add_argument("--keep", action="store_true", help="keep the runs directories (printed)")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="sdfrecon-stress-"))
    results = []
    try:
        for name, fn in CASES.items():
            if args.only and name not in args.only:
                continue
            c = Case(name)
            t0 = time.perf_counter()
            print(f"stress: {name} ...", flush=True)
            fn(c, work, args.quick) if name != "properties" else fn(c, args.quick)
            c.seconds = time.perf_counter() - t0
            results.append(c)
            print(f"  tried {c.tried}, failures {c.failures}, NaNs seen {c.nans}, runs lost {c.lost} "
                  f"({c.seconds:.0f} s)", flush=True)
    finally:
        if args.keep:
            print(f"runs kept in {work}")
        else:
            shutil.rmtree(work, ignore_errors=True)
    if args.only and args.out.is_file():  # a partial rerun keeps the other cases' last results
        try:
            prev = json.loads(args.out.read_text())
            kept = [Case(**{**c, "notes": c.get("notes", [])}) for c in prev.get("cases", [])
                    if c["name"] not in args.only]
            results = sorted(kept + results, key=lambda c: list(CASES).index(c.name))
        except (OSError, ValueError, KeyError, TypeError):
            pass
    print("\n| case | tried | failures found | NaNs seen | runs lost | seconds |")
    print("|---|---|---|---|---|---|")
    for c in results:
        print(f"| {c.name} | {c.tried} | {c.failures} | {c.nans} | {c.lost} | {c.seconds:.0f} |")
    tot = Case("total", sum(c.tried for c in results), sum(c.failures for c in results),
               sum(c.nans for c in results), sum(c.lost for c in results), sum(c.seconds for c in results))
    print(f"| **total** | {tot.tried} | {tot.failures} | {tot.nans} | {tot.lost} | {tot.seconds:.0f} |")
    for c in results:
        for n in c.notes:
            print(f"  {c.name}: {n}")
    from benchmarks.common import machine_meta
    from sdfrecon.records.atomic import atomic_write_json

    atomic_write_json(args.out, {"meta": machine_meta("stress", {"runs lost": "0"}), "quick": args.quick,
                                 "cases": [asdict(c) for c in results], "total": asdict(tot)})
    print(f"written: {args.out}")
    return 1 if tot.failures or tot.lost else 0


if __name__ == "__main__":
    sys.exit(main())
