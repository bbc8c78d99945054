"""What each skip of the volume renderer buys, and what it costs in fidelity, in one run.

A model is trained with the default setting (every skip on) for ``--train-seconds``; then, on the
same model, each variant renders the evaluation views (seconds per 128² view, SDF evaluations per
ray, PSNR against the ground truth and against the variant with no skip at all: the skip's own
error) and times training steps (the model is restored after each variant's steps). Variants:

* ``all skips``: the default renderer (occupancy grid, early termination, empty rays left to the
  background, colour only where weights matter);
* ``no occupancy grid`` / ``no early termination`` (stop_transmittance 0) / ``no empty-ray skip``
  (skip_opacity 0) / ``colour everywhere`` (weight_threshold 0): one skip off each;
* ``surface-guided sampler``: every skip on, but samples placed by sphere tracing to the first
  crossing instead of a coarse pass (``renderer.sampler=surface``);
* ``no skip``: all of them off (the reference).

    python benchmarks/bench_skips.py --out benchmarks/results/skips.json   (part of make bench)
"""
from __future__ import annotations

import argparse
import copy
import dataclasses
import resource
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common import compose_cfg, machine_meta  # noqa: E402
from sdfrecon.evaluation.metrics import psnr  # noqa: E402
from sdfrecon.records.atomic import atomic_write_json  # noqa: E402
from sdfrecon.render.settings import RendererSettings  # noqa: E402
from sdfrecon.render.volume import ray_sphere_near_far  # noqa: E402
from sdfrecon.tasks.image_fitter import build_fitter  # noqa: E402
from sdfrecon.training.loop import seed_everything, start_training, train_until  # noqa: E402

DATASETS = {"lego": ["dataset=lego"], "torus": ["dataset=synthetic", "scene=torus"]}
OFF = {"occupancy": None, "stop_transmittance": 0.0, "skip_opacity": 0.0, "weight_threshold": 0.0}
VARIANTS = {
    "all skips": {},
    "no occupancy grid": {"occupancy": None},
    "no early termination": {"stop_transmittance": 0.0},
    "no empty-ray skip": {"skip_opacity": 0.0},
    "colour everywhere": {"weight_threshold": 0.0},
    "surface-guided sampler": {"sampler": "surface"},
    "no skip": OFF,
}


def fmt_db(v: float | None) -> str:
    return "∞" if v is None else f"{v:.1f}"


def apply(fitter, base: RendererSettings, grid, change: dict) -> None:
    """Render with ``base`` changed by ``change`` (flat volume settings; ``occupancy``: no grid)."""
    volume = base.volume.replace(**{k: v for k, v in change.items() if k != "occupancy"})
    fitter.renderer = dataclasses.replace(base, volume=volume)
    fitter.occupancy = None if "occupancy" in change else grid


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/skips.json"))
    ap.add_argument("--dataset", default="lego", choices=sorted(DATASETS))
    ap.add_argument("--train-seconds", type=float, default=60.0)
    ap.add_argument("--train-steps", type=int, default=None,
                    help="train this many steps instead (or the first of the two): a model that does not depend on the CPU's speed")
    ap.add_argument("--views", type=int, default=3, help="evaluation views rendered per variant")
    ap.add_argument("--steps", type=int, default=15, help="training steps timed per variant")
    ap.add_argument("--extra", default="", help="extra Hydra overrides, ';'-separated")
    args = ap.parse_args()
    ov = ["task=fit_images", *DATASETS[args.dataset], *[e for e in args.extra.split(";") if e]]
    cfg = compose_cfg(ov)
    seed_everything(int(cfg.seed))
    fitter = build_fitter(cfg, torch.device("cpu"))
    start_training(fitter)
    print(f"  training {args.dataset} for {args.train_seconds:.0f} s ...", file=sys.stderr, flush=True)
    train_until(fitter, float("inf") if args.train_steps else args.train_seconds, args.train_steps)
    fitter.refresh_occupancy(force=True)
    base, grid = fitter.renderer, fitter.occupancy
    ev = fitter.split.eval
    k = min(args.views, len(ev))
    renders: dict[str, list] = {}
    rows = []
    for name in ["no skip", *[v for v in VARIANTS if v != "no skip"]]:
        apply(fitter, base, grid, VARIANTS[name])
        t0 = time.perf_counter()
        outs = [fitter.render_camera(ev.cameras[i]) for i in range(k)]
        render_s = (time.perf_counter() - t0) / k
        renders[name] = outs
        # the renderer's own count of SDF evaluations, from one view's rays
        o, d = ev.cameras[0].rays()
        near, far, _ = ray_sphere_near_far(o, d, fitter.split.full.bound_center, fitter.split.full.bound_radius)
        with torch.no_grad():
            fitter.field.eval()
            evals = fitter.render(o, d, near, far, training=False).sdf_evals / o.shape[0]
            fitter.field.train()
        state = copy.deepcopy(fitter.state())  # state_dict() shares storage with the live model
        t0 = time.perf_counter()
        for _ in range(args.steps):
            fitter.step()
        step_s = (time.perf_counter() - t0) / args.steps
        fitter.load_state(state)
        p_gt = sum(psnr(out.rgb, ev.images[i]) for i, out in enumerate(outs)) / k
        p_ref = min(psnr(out.rgb, ref.rgb) for out, ref in zip(outs, renders["no skip"]))
        p_ref = None if p_ref == float("inf") else p_ref  # identical renders (JSON has no ∞)
        rows.append({"variant": name, "render_seconds_per_view": render_s, "sdf_evals_per_ray": evals,
                     "train_step_seconds": step_s, "psnr_gt": p_gt, "psnr_vs_no_skip": p_ref})
        print(f"    {name:22s} render {render_s:6.3f} s/view  evals/ray {evals:6.1f}  step {step_s:6.3f} s  "
              f"PSNR {p_gt:6.2f}  vs no-skip {fmt_db(p_ref)} dB", file=sys.stderr, flush=True)
    ref = next(r for r in rows if r["variant"] == "no skip")
    for r in rows:
        r["render_speedup"] = ref["render_seconds_per_view"] / r["render_seconds_per_view"]
        r["step_speedup"] = ref["train_step_seconds"] / r["train_step_seconds"]
    size = f"{ev.cameras[0].width}×{ev.cameras[0].height}"
    print(f"\nSkips on {args.dataset} ({size}, model trained {args.train_seconds:.0f} s, {fitter.step_count} steps)")
    print("| variant | render s/view | speed-up | SDF evals/ray | train step s | speed-up | PSNR dB | vs no skip dB |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['variant']} | {r['render_seconds_per_view']:.3f} | {r['render_speedup']:.2f}× | "
              f"{r['sdf_evals_per_ray']:.1f} | {r['train_step_seconds']:.3f} | {r['step_speedup']:.2f}× | "
              f"{r['psnr_gt']:.2f} | {fmt_db(r['psnr_vs_no_skip'])} |")
    meta = machine_meta("skips", {"render": "a trained model's 128×128 image in ≤ 1 s"})
    meta["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    atomic_write_json(Path(args.out), {"meta": meta, "dataset": args.dataset, "size": size,
                                       "train_seconds": args.train_seconds, "steps": fitter.step_count,
                                       "occupied": grid.fraction() if grid is not None else None, "results": rows})
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
