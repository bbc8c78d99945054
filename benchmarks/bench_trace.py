"""Benchmark of the sphere tracer: run time against depth error, accelerated against brute force.

For the torus and the complex scene (158 primitives) at 256² and 512²: seconds per frame after
warm-up, rays per second, mean iterations per traced ray, hit rate and depth error against exact
intersections (the torus's quartic; the spheres and tori of the complex scene), for the
accelerated tracer (ray compaction + primitive culling) and, at 256² (``--brute-sizes``), for a
brute-force tracer (every ray for every iteration, every primitive), with their ratio measured in
the same run.

    python benchmarks/bench_trace.py --out benchmarks/results/trace.json   (make bench-trace)
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sdfrecon.geometry.camera import Camera  # noqa: E402
from sdfrecon.geometry.poses import orbit_poses  # noqa: E402
from sdfrecon.records.atomic import atomic_write_json  # noqa: E402
from sdfrecon.render.surface import SurfaceRenderOptions, render_surface  # noqa: E402
from sdfrecon.scenes.build import build_scene  # noqa: E402
from sdfrecon.scenes.exact import exact_first_hit, primitive_hit  # noqa: E402

TARGETS = {  # from the issue: seconds per frame on this 2-core machine
    ("torus", 256): 0.15,
    ("complex", 256): 1.0,
}


def cameras(scene_cfg: dict, size: int, n: int) -> list[Camera]:
    v = scene_cfg["view"]
    poses = orbit_poses(n, v["radius"], v["elevation_deg"], v["up"], v["target"], 10.0)
    return [Camera.from_fov(size, size, v["fov_deg"], p) for p in poses]


def depth_errors(scene, cam: Camera, out) -> dict[str, float]:
    """Depth error of the traced hits against exact intersections, by primitive type."""
    o, d = cam.rays(dtype=torch.float64)
    o, d = o.numpy(), d.numpy()
    hit = out.trace.hit.cpu().numpy()
    depth = out.trace.depth.cpu().numpy().astype(np.float64)
    res: dict[str, float] = {}
    if {p.type for p in scene.primitives} <= {"sphere", "torus"} and len(scene) <= 16:
        t, _ = exact_first_hit(scene, o, d)
        exact_hit = np.isfinite(t)
        both = hit & exact_hit
        err = np.abs(depth[both] - t[both])
        res.update(mask_agreement=float((hit == exact_hit).mean()), depth_err_mean=float(err.mean()),
                   depth_err_max=float(err.max()), depth_err_hits=int(both.sum()))
        return res
    # many primitives: compare each hit with the exact intersection of the primitive it hit
    idx = np.nonzero(hit)[0]
    _, prim = scene.query(out.trace.points[out.trace.hit], cull=False)
    prim = prim.cpu().numpy()
    for kind in ("sphere", "torus"):
        errs = []
        for pid in np.unique(prim):
            if scene.primitives[pid].type != kind:
                continue
            rays = idx[prim == pid]
            t = primitive_hit(scene, int(pid), o[rays], d[rays])
            ok = np.isfinite(t)
            errs.append(np.abs(depth[rays][ok] - t[ok]))
        e = np.concatenate(errs) if errs else np.zeros(0)
        if e.size:
            res[f"depth_err_mean_{kind}"] = float(e.mean())
            res[f"depth_err_max_{kind}"] = float(e.max())
            res[f"depth_err_hits_{kind}"] = int(e.size)
    return res


def measure(scene, cams: list[Camera], opts: SurfaceRenderOptions, n_frames: int) -> dict:
    render_surface(scene, Camera.from_fov(64, 64, 50.0, cams[0].c2w), opts)  # warm-up
    secs, iters, hits, traced = [], [], [], []
    outs = []
    for cam in cams[:n_frames]:
        out = render_surface(scene, cam, opts)
        act = out.trace.iterations > 0
        secs.append(out.seconds)
        iters.append(float(out.trace.iterations[act].float().mean()))
        hits.append(out.trace.hit_rate)
        traced.append(int(act.sum()))
        outs.append(out)
    n_rays = cams[0].width * cams[0].height
    spf = float(np.mean(secs))
    res = {"seconds_per_frame": spf, "frames": len(secs), "rays_per_second": n_rays / spf,
           "mean_iterations": float(np.mean(iters)), "hit_rate": float(np.mean(hits)),
           "sdf_point_evals_per_frame": float(np.mean(
               [o.trace.iterations.sum().item() if opts.compaction else n_rays * opts.max_iters
                for o in outs]))}
    res.update(depth_errors(scene, cams[0], outs[0]))
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/trace.json"))
    ap.add_argument("--sizes", default="256,512")
    ap.add_argument("--scenes", default="torus,complex")
    ap.add_argument("--frames", type=int, default=3, help="timed frames per accelerated case")
    ap.add_argument("--brute-frames", type=int, default=1, help="timed frames per brute-force case")
    ap.add_argument("--brute-sizes", default="256", help="sizes at which the brute force runs too ('all': "
                    "every size); its cost grows with pixels × primitives: 2 min a 512² frame of the complex scene")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    args = ap.parse_args()
    try:
        brute_sizes = None if args.brute_sizes == "all" else {int(s) for s in args.brute_sizes.split(",")}
    except ValueError:
        ap.error(f"--brute-sizes: expected comma-separated sizes or 'all', got {args.brute_sizes!r}")
    if args.threads:
        torch.set_num_threads(args.threads)

    rows, results = [], []
    for name in args.scenes.split(","):
        scfg = yaml.safe_load((ROOT / "conf/scene" / f"{name}.yaml").read_text())
        scfg.pop("defaults", None)  # the schema (Hydra's defaults list), not a scene key
        for size in map(int, args.sizes.split(",")):
            cams = cameras(scfg, size, max(args.frames, args.brute_frames))
            case = {"scene": name, "size": size}
            scene = build_scene(scfg)
            t0 = time.perf_counter()
            if len(scene) > 1:
                grid = scene.build_grid(SurfaceRenderOptions().cull_grid)
                case["cull_grid_build_s"] = time.perf_counter() - t0
                case["mean_candidates"] = grid.mean_candidates
            case["n_primitives"] = len(scene)
            case["accelerated"] = measure(scene, cams, SurfaceRenderOptions(), args.frames)
            brute = brute_sizes is None or size in brute_sizes
            case["brute_force"] = measure(build_scene(scfg), cams,
                                          SurfaceRenderOptions(compaction=False, culling=False),
                                          args.brute_frames) if brute else None
            a, b = case["accelerated"], case["brute_force"]
            case["speedup"] = None if b is None else b["seconds_per_frame"] / a["seconds_per_frame"]
            target = TARGETS.get((name, size))
            case["target_seconds_per_frame"] = target
            case["meets_target"] = None if target is None else a["seconds_per_frame"] <= target
            results.append(case)
            err = a.get("depth_err_mean", a.get("depth_err_mean_sphere", float("nan")))
            rows.append((name, f"{size}²", a["seconds_per_frame"], b and b["seconds_per_frame"], case["speedup"],
                         a["rays_per_second"] / 1e6, a["mean_iterations"], a["hit_rate"], err,
                         "-" if target is None else ("yes" if case["meets_target"] else "NO")))
            print(f"  done {name} {size}²: {a['seconds_per_frame']:.3f} s/frame", file=sys.stderr)

    hdr = ("scene", "size", "s/frame", "brute s/frame", "speed-up", "Mrays/s", "mean iters",
           "hit rate", "depth err", "target met")
    print("\nSphere tracing (accelerated = compaction + culling; brute = all rays × all iterations × all primitives)")
    print(" | ".join(f"{h:>13}" for h in hdr))
    for r in rows:
        print(" | ".join([f"{r[0]:>13}", f"{r[1]:>13}", f"{r[2]:13.4f}",
                          f"{'—':>13}" if r[3] is None else f"{r[3]:13.3f}",
                          f"{'—':>13}" if r[4] is None else f"{r[4]:12.1f}×",
                          f"{r[5]:13.3f}", f"{r[6]:13.2f}", f"{r[7]:13.3f}", f"{r[8]:13.2e}", f"{r[9]:>13}"]))
    meta = {"benchmark": "trace", "time": time.strftime("%Y-%m-%dT%H:%M:%S"), "python": platform.python_version(),
            "torch": torch.__version__, "threads": torch.get_num_threads(), "cpu_count": os.cpu_count(),
            "machine": platform.machine(), "processor": platform.processor()}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(args.out, {"meta": meta, "results": results})
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
