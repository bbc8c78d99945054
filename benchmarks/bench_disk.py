"""Benchmark of the disk a completed job keeps: the bytes of a ``task=fit_images`` run directory by
artifact (checkpoint, mesh, GIFs, evaluation renders, records, Hydra's files), once per
``task.train.keep_checkpoint`` mode (``full``, ``weights`` — the default —, ``none``).

Each mode runs one lego job (``dataset=lego``, 128², the default model, mesh, evaluation and GIF
settings: what a real run writes) for ``--steps`` training steps as its own command line; only the
number of steps is cut (past step 400, where the finest grid level starts, so the optimiser holds
moments for every level as a finished run's does), which changes no file's size but the mesh's (a
surface still forming: the PLY of a converged lego can be larger or smaller, measure one with
``--run``). ``--run DIR`` measures a completed run as it lies (its mode from its config); a
``full`` one also as ``weights`` and ``none`` would have left it (copies, its checkpoint shrunk).
With a full checkpoint at hand, the float16 grids of ``weights`` are checked against the exact
ones: how far they move the SDF.

    python benchmarks/bench_disk.py --out benchmarks/results/disk.json      (make bench-disk, ~8 min)
    python benchmarks/bench_disk.py --run runs/fit_images/lego/<time> --out /tmp/disk.json   (a run only)

Target (issue 19): a completed lego run keeps ≤ 40 MB (10⁶ bytes) with the default mode.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from common import cpu_model, machine_meta  # noqa: E402

MODES = ("full", "weights", "none")
TARGET_MB = 40.0
JOB = ["task=fit_images", "dataset=lego", "progress=false",
       # a short fit may not have found the surface yet: keep it completed (so its checkpoint is
       # shrunk as a completed run's is) rather than failed
       "task.eval.fail_on_collapse=false"]


def artifact_sizes(run_dir: Path) -> dict[str, int]:
    """Bytes under ``run_dir`` by top-level entry: each file by its name, each folder (``eval/``,
    ``.hydra/``) as the sum of the files below it. Symbolic links are not followed."""
    sizes: dict[str, int] = {}
    for entry in sorted(run_dir.iterdir()):
        if entry.is_symlink():
            continue
        if entry.is_dir():
            sizes[entry.name + "/"] = sum(p.stat().st_size for p in entry.rglob("*")
                                          if p.is_file() and not p.is_symlink())
        else:
            sizes[entry.name] = entry.stat().st_size
    return sizes


def measure(run_dir: Path) -> dict:
    """One result row for a completed run directory: its mode, status, steps, PSNR, wall time,
    total bytes and bytes by artifact."""
    rec = json.loads((run_dir / "run.json").read_text())
    sizes = artifact_sizes(run_dir)
    s = rec.get("summary") or {}
    mode = (((rec.get("config") or {}).get("task") or {}).get("train") or {}).get("keep_checkpoint", "weights")
    return {"mode": mode, "run": str(run_dir), "status": rec.get("status"), "dataset": rec.get("scene"),
            "steps": s.get("steps"), "psnr": s.get("psnr"), "wall_time_s": rec.get("wall_time_s"),
            "total_bytes": sum(sizes.values()), "by_artifact": sizes}


def _fitter_of(run_dir: Path):
    """The run's fitter (dataset, model) with its checkpoint loaded, and the run's config."""
    import torch
    from omegaconf import OmegaConf

    from sdfrecon.tasks.image_fitter import build_fitter
    from sdfrecon.training.checkpoint import load_checkpoint

    cfg = OmegaConf.create(json.loads((run_dir / "run.json").read_text())["config"])
    fitter = build_fitter(cfg, torch.device("cpu"))
    fitter.load_state(load_checkpoint(run_dir / "checkpoint.pt"))
    return fitter, cfg


def half_precision_error(fitter, cfg, mesh_path: Path, n_uniform: int = 100_000) -> dict:
    """What storing the weights as ``keep_checkpoint=weights`` does (its large grids in float16,
    sdfrecon/training/checkpoint.py) to a run's SDF, from the exact weights ``fitter`` holds: the largest and
    mean |ΔSDF| (world units) at the mesh's vertices (the surface) and at points uniform in the
    bounding cube, and the largest as a fraction of a marching-cubes cell. ``fitter`` keeps its
    exact weights."""
    import numpy as np
    import torch

    from sdfrecon.geometry.mesh import load_mesh

    model = fitter.module()
    exact = {k: v.clone() for k, v in model.state_dict().items()}
    rng = np.random.default_rng(0)
    c, r = np.asarray(cfg.dataset.bound_center, dtype=np.float32), float(cfg.dataset.bound_radius)
    sets = {"surface": np.asarray(load_mesh(mesh_path).vertices, dtype=np.float32),
            "uniform": (c + rng.uniform(-r, r, (n_uniform, 3))).astype(np.float32)}

    def sdf() -> dict:
        with torch.no_grad():
            return {k: torch.cat([model.sdf_only(torch.from_numpy(x[i:i + 65536])) for i in range(0, len(x), 65536)])
                    for k, x in sets.items()}

    before = sdf()
    model.load_state_dict({k: v.to(exact[k].dtype) for k, v in fitter.weights_state()["model"].items()})
    after = sdf()
    model.load_state_dict(exact)
    cell = 2 * float(cfg.task.mesh.box) * r / int(cfg.task.mesh.resolution)
    out: dict = {"mesh_cell": cell}
    for k in sets:
        d = (after[k] - before[k]).abs()
        out[k] = {"max": float(d.max()), "mean": float(d.mean()), "max_over_cell": float(d.max()) / cell}
    return out


def from_full_run(run_dir: Path) -> list[dict]:
    """A completed ``keep_checkpoint=full`` run as it lies, with the float16 error of its weights,
    then what ``weights`` and ``none`` would have kept of it: copies of its directory whose
    checkpoint is shrunk as a completed run's is (sdfrecon/training/checkpoint.py keep_checkpoint, the run's
    last step: every other file is the same in every mode)."""
    import shutil

    from sdfrecon.records.runs import RunRecord, read_record
    from sdfrecon.training.checkpoint import keep_checkpoint

    fitter, cfg = _fitter_of(run_dir)
    full = measure(run_dir)
    full["half_precision_error"] = half_precision_error(fitter, cfg, run_dir / "mesh.ply")
    rows = [full]
    for mode in ("weights", "none"):
        with tempfile.TemporaryDirectory() as tmp:
            copy = Path(tmp) / run_dir.name
            shutil.copytree(run_dir, copy, symlinks=True)
            data = read_record(copy)
            data["config"]["task"]["train"]["keep_checkpoint"] = mode
            rec = RunRecord(copy, data)
            rec.save()
            keep_checkpoint(fitter, rec, copy / "checkpoint.pt", mode)
            row = measure(copy)
        row.update(run=None, derived_from=str(run_dir))
        rows.append(row)
    return rows


def run_job(mode: str, steps: int, runs: Path, extra: list[str]) -> Path:
    """Train one job with ``keep_checkpoint=mode``; return its run directory."""
    cmd = [sys.executable, "-m", "sdfrecon", *JOB, f"task.train.steps={steps}",
           f"task.train.keep_checkpoint={mode}", f"runs_dir={runs}", *extra]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=3600)
    if proc.returncode:
        raise RuntimeError(f"the {mode} job failed ({proc.returncode}): {proc.stderr[-1500:]}")
    (rec,) = list((runs / "fit_images").rglob("run.json"))
    return rec.parent


def _mb(n: int | None) -> str:
    return "—" if n is None else f"{n / 1e6:.2f}"


def column(row: dict) -> str:
    """A result's column title: its mode and training steps."""
    return f"{row['mode']}, {row['steps']} steps"


def table(rows: list[dict]) -> str:
    """Artifacts down, one column per run (its mode), MB (10⁶ bytes); the total last."""
    names = sorted({k for r in rows for k in r["by_artifact"]},
                   key=lambda k: -max(r["by_artifact"].get(k, 0) for r in rows))
    head = ["artifact", *(column(r) for r in rows)]
    body = [[k, *(_mb(r["by_artifact"].get(k)) for r in rows)] for k in names]
    body.append(["total", *(_mb(r["total_bytes"]) for r in rows)])
    widths = [max(len(str(x[i])) for x in [head, *body]) for i in range(len(head))]
    return "\n".join("  ".join(str(c).rjust(w) if i else str(c).ljust(w) for i, (c, w) in enumerate(zip(x, widths)))
                     for x in [head, *body])


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/disk.json"))
    ap.add_argument("--modes", default=None,
                    help=f"keep_checkpoint modes to run, comma-separated (default: {','.join(MODES)}; none with --run)")
    ap.add_argument("--steps", type=int, default=450,
                    help="training steps per job: past 400, where the 128³ grid level starts (Adam's moments "
                         "for it exist from then on: the full checkpoint's size); the mesh depends on it too")
    ap.add_argument("--extra", default="", help="more overrides for every job, ';'-separated (tests: small settings)")
    ap.add_argument("--run", action="append", default=[], metavar="DIR",
                    help="also measure this completed run directory, as it lies (repeatable)")
    args = ap.parse_args(argv)
    extra = [o for o in args.extra.split(";") if o]
    modes = [m for m in (args.modes if args.modes is not None else "" if args.run else ",".join(MODES)).split(",") if m]
    bad = [m for m in modes if m not in MODES]
    if bad:
        ap.error(f"--modes: unknown mode {bad[0]!r}; expected some of {', '.join(MODES)}")
    rows = []
    for mode in modes:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            run = run_job(mode, args.steps, Path(tmp), extra)
            row = measure(run)
            if mode == "full":  # the exact weights are there to compare the float16 ones with
                row["half_precision_error"] = half_precision_error(*_fitter_of(run), run / "mesh.ply")
            row["run"] = None  # a temporary directory, gone
            rows.append(row)
        print(f"  {mode:8s} {_mb(row['total_bytes'])} MB  ({row['status']}, {row['steps']} steps, "
              f"{time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    for d in map(Path, args.run):
        row = measure(d)
        # a full run's checkpoint also says what the other modes would have kept of it
        rows += from_full_run(d) if row["mode"] == "full" and (d / "checkpoint.pt").is_file() else [row]
    print("\nMB (10^6 bytes) a completed run keeps, by artifact:")
    print(table(rows))
    for r in rows:
        if r.get("half_precision_error"):
            e = r["half_precision_error"]
            print(f"{column(r)}: its weights in float16 (keep_checkpoint=weights) move the SDF by at most "
                  f"{e['surface']['max']:.2e} on the surface (mean {e['surface']['mean']:.1e}), "
                  f"{e['uniform']['max']:.2e} anywhere: {e['surface']['max_over_cell']:.1e} of a mesh cell")
    defaults = [r for r in rows if r["mode"] == "weights"]
    verdict = None
    if defaults:
        verdict = all(r["total_bytes"] / 1e6 <= TARGET_MB for r in defaults)
        print(f"default (weights): {', '.join(_mb(r['total_bytes']) + ' MB' for r in defaults)} — target "
              f"≤ {TARGET_MB:.0f} MB {'met' if verdict else 'missed'}")
    out = {"meta": machine_meta("bench_disk", {"lego": f"a completed lego run keeps ≤ {TARGET_MB:.0f} MB "
                                                        "(keep_checkpoint=weights, the default)"}),
           "settings": {"job": JOB, "steps": args.steps if modes else None, "extra": extra},
           "results": rows, "target_met": verdict, "cpu": cpu_model()}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
