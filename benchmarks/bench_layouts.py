"""Capture layouts against the Blender layout (issue 16): the same views, written in each layout
the project reads, reconstructed by the real task to the same surface.

The views are VTK renders of the shared cow (``dataset=mesh_views``, as bench-geometry's cow: 70
views of 128² on a Fibonacci sphere, 10 held out). They are written four times, each under its
own input world, as a user's capture would arrive:

* ``blender``: a NeRF-synthetic scene (``transforms_train.json`` with the 60 training views,
  ``transforms_test.json`` with the 10 held out, RGBA PNGs) in the frame where the bounding sphere
  is the layout's default radius 1.5 at the origin: the reference;
* ``dtu``: the IDR/NeuS layout (``cameras_sphere.npz``: ``world_mat`` = K·[R|t], ``scale_mat``
  from the unit sphere) in a world moved, rotated and scaled by 2.5, soft masks in ``mask/``;
* ``nerfstudio``: ``transforms.json`` (OpenGL poses in a frame that ``applied_transform`` took
  from a world scaled by 4, masks by ``mask_path``, sparse points by ``ply_file_path``);
* ``colmap``: a binary sparse model (world-to-camera quaternions, OPENCV cameras) in a world
  scaled by 7, RGBA images, points3D on the surface with 0.5% noise and 2% outliers (the
  scene's bounds come from them, robustly).

Each is trained by ``python -m sdfrecon task=fit_images dataset=<layout> dataset.root=…`` with the
layout's defaults (the bounds, axes and normalisation each layout works out), the cow in that
layout's world as ``dataset.gt_mesh``, and the same benchmark settings for all (``--steps`` steps,
no GIFs, the final evaluation only). The capture layouts hold out views by their own rule, so
they are given the Blender test views' indices (``dataset.eval_views``): every layout trains on
the same 60 views and is scored on the same 10. The run's own record gives PSNR and the mesh's
Chamfer-L1 (% of the ground truth's diagonal, scale-free); ``mesh.ply`` is then scored again
against the cow in the layout's world, which checks that the mesh came back in the user's
coordinates. Target: each capture layout's Chamfer-L1 within 0.3% of the diagonal of Blender's.

    python benchmarks/bench_layouts.py [--layouts blender,dtu,nerfstudio,colmap] [--steps 2000]

Results: ``benchmarks/results/layouts.json`` (``results[]``: layout, overrides, the summary's
figures, the world check, the difference from Blender's row), and a table on stdout.
"""
from __future__ import annotations

import argparse
import datetime
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from common import compose_cfg, cpu_model, machine_meta, run_task  # noqa: E402
from sdfrecon.records.atomic import atomic_write_json  # noqa: E402

SHARED = ROOT.parent / "shared" / "data"
LAYOUTS = ("blender", "dtu", "nerfstudio", "colmap")
TARGET_FRAC = 0.003
TARGETS = {"layouts": "dtu, nerfstudio, colmap: mesh Chamfer-L1 within 0.3% of the diagonal of the Blender "
                      "layout's result on the same views; trains with the layout's defaults"}
VIEWS = ["dataset=mesh_views", f"dataset.path={SHARED / 'cow.obj'}"]
# the same for every layout: a bounded run, the final evaluation only
SETTINGS = ["task.eval.every_steps=0", "task.gif.frames=0"]


def rotation(axis: tuple[float, float, float], angle_deg: float) -> np.ndarray:
    """The 3×3 rotation by ``angle_deg`` about ``axis`` (Rodrigues)."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    t = math.radians(angle_deg)
    return np.eye(3) + math.sin(t) * k + (1 - math.cos(t)) * k @ k


def similarity(s: float, axis: tuple[float, float, float], angle_deg: float, shift: tuple[float, float, float]
               ) -> np.ndarray:
    """The 4×4 similarity ``x ↦ s·R·x + shift``."""
    t = np.eye(4)
    t[:3, :3] = s * rotation(axis, angle_deg)
    t[:3, 3] = shift
    return t


#: each capture layout's input world, from the unit frame of the cow's bounding sphere
WORLDS = {
    "blender": np.diag([1.5, 1.5, 1.5, 1.0]),  # the layout's own frame: radius 1.5 at the origin
    "dtu": similarity(2.5, (1.0, 2.0, 0.5), 37.0, (10.0, -4.0, 250.0)),
    "nerfstudio": similarity(4.0, (0.3, -1.0, 0.2), 71.0, (-2.0, 5.0, 1.0)),
    "colmap": similarity(7.0, (1.0, 0.0, 1.0), 130.0, (3.0, 0.5, -12.0)),
}
#: nerfstudio's poses live in the frame ns-process-data's applied_transform made (centred, oriented
#: and scaled about the cameras): here the unit frame turned and shrunk
NS_FRAME = similarity(0.8, (0.0, 0.0, 1.0), 90.0, (0.1, -0.2, 0.05))


def sparse_points(mesh, n: int = 5000, noise: float = 0.005, outliers: float = 0.02, seed: int = 0) -> np.ndarray:
    """Points like a structure-from-motion model's (N, 3), unit frame: on the surface with Gaussian
    noise (``noise`` of the radius) and ``outliers`` of them scattered in a cube of 4 radii."""
    rng = np.random.default_rng(seed)
    p, _ = mesh.sample(n, rng)
    p = p + rng.normal(scale=noise, size=p.shape)
    k = int(round(outliers * n))
    p[:k] = rng.uniform(-2.0, 2.0, size=(k, 3))
    return p


def write_layouts(root: Path, layouts: list[str], views_extra: list[str] = ()) -> tuple[dict[str, list[str]], int]:
    """Render the views once (``views_extra``: overrides of the ``mesh_views`` dataset) and write
    each of ``layouts`` under ``root``; return each layout's overrides (the dataset, its root and
    ground truth, the evaluation views) and the number of training views."""
    from sdfrecon.data.colmap import write_colmap
    from sdfrecon.data.dtu import write_dtu
    from sdfrecon.data.nerf_synthetic import write_nerf_synthetic
    from sdfrecon.data.nerfstudio import write_nerfstudio
    from sdfrecon.data.split import load_multiview

    cfg = compose_cfg(["task=fit_images", *VIEWS, *views_extra])
    split = load_multiview(cfg.dataset, seed=int(cfg.seed))
    order = split.train_idx + split.eval_idx  # the training views first, then the held-out ones
    native = split.full.subset(order)
    n_train = len(split.train_idx)
    test = list(range(n_train, len(order)))
    c, r = native.bound_center.numpy(), native.bound_radius
    unit_from_native = np.diag([1 / r, 1 / r, 1 / r, 1.0])
    unit_from_native[:3, 3] = -c / r
    unit = native.transformed(unit_from_native)
    gt_unit = split.gt_mesh.similarity(unit_from_native)
    out: dict[str, list[str]] = {}
    for name in layouts:
        d = root / name
        world = WORLDS[name]
        gt_path = root / f"{name}_gt.ply"
        gt_unit.similarity(world).save_ply(gt_path)
        ov = [f"dataset={'nerf_synthetic' if name == 'blender' else name}", f"dataset.root={d}",
              f"dataset.gt_mesh={gt_path}", f"dataset.cache_dir={root / 'cache'}"]
        if name == "blender":
            write_nerf_synthetic(d, unit.transformed(world), test)  # evaluates on transforms_test.json
        else:
            ov.append("dataset.eval_views=[" + ",".join(map(str, test)) + "]")
        if name == "dtu":
            write_dtu(d, unit, world)
        elif name == "nerfstudio":
            write_nerfstudio(d, unit.transformed(NS_FRAME), applied_transform=NS_FRAME @ np.linalg.inv(world),
                             points=sparse_points(gt_unit) @ NS_FRAME[:3, :3].T + NS_FRAME[:3, 3])
        elif name == "colmap":
            write_colmap(d, unit, world, points=sparse_points(gt_unit))
        out[name] = ov
    return out, n_train


def world_chamfer(run_dir: Path, gt_path: Path, n: int = 50000) -> float | None:
    """Chamfer-L1 of ``run_dir/mesh.ply`` against the mesh at ``gt_path``, both as written (the
    layout's world), as a fraction of the ground truth's bounding-box diagonal."""
    from sdfrecon.evaluation.metrics import surface_metrics
    from sdfrecon.geometry.mesh import load_mesh

    mp = run_dir / "mesh.ply"
    if not mp.is_file():
        return None
    gt = load_mesh(gt_path)
    pts, _ = gt.sample(n, np.random.default_rng(1))
    diag = float(np.linalg.norm(gt.vertices.max(0) - gt.vertices.min(0)))
    m = surface_metrics(load_mesh(mp), gt_points=pts, diagonal=diag, gt_mesh=gt, n_samples=n)
    return float(m["chamfer_l1_frac"])


def bound_radius_world(summary: dict) -> float | None:
    """The bounding sphere's radius the run trained in, in the layout's world units (its views'
    frame scaled by ``world_from_scene``), or None."""
    r = (summary.get("views") or {}).get("bound_radius")
    if r is None:
        return None
    w = summary.get("world_from_scene")
    return float(r) * (1.0 if w is None else abs(float(np.linalg.det(np.asarray(w)[:3, :3]))) ** (1 / 3))


KEYS = ("psnr", "ssim", "chamfer_l1_frac", "accuracy_frac", "completeness_frac", "fscore", "fscore_05",
        "normal_consistency", "components", "mesh_level", "train_seconds", "steps")


def table(rows: list[dict]) -> list[str]:
    hdr = ("layout", "status", "steps", "train s", "PSNR", "CD-L1 %", "Δ vs blender", "world CD %", "F@1%", "NC",
           "comp.")
    out = [" | ".join(f"{h:>12}" for h in hdr)]
    for r in rows:
        f = r.get("figures", {})

        def g(k: str, fmt: str, scale: float = 1.0) -> str:
            v = f.get(k) if k in f else r.get(k)
            return "—" if v is None else format(scale * v, fmt)
        out.append(" | ".join(f"{c:>12}" for c in (
            r["layout"], r["status"], g("steps", ".0f"), g("train_seconds", ".0f"), g("psnr", ".2f"),
            g("chamfer_l1_frac", ".3f", 100), g("delta_chamfer_frac", "+.3f", 100), g("world_chamfer_frac", ".3f", 100),
            g("fscore", ".3f"), g("normal_consistency", ".4f"), g("components", ".0f"))))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/layouts.json")
    ap.add_argument("--layouts", default=",".join(LAYOUTS), help="of " + ",".join(LAYOUTS))
    ap.add_argument("--steps", type=int, default=2000, help="training steps of every run (the cosine schedule's length)")
    ap.add_argument("--work", type=Path, default=None, help="where the layouts and runs go (default: a temporary directory)")
    ap.add_argument("--extra", default="", help="extra Hydra overrides for every run, ';'-separated")
    ap.add_argument("--views-extra", default="", help="overrides of the rendered views' dataset=mesh_views "
                    "(e.g. dataset.camera.width=24), ';'-separated")
    args = ap.parse_args(argv)
    layouts = [x for x in args.layouts.split(",") if x]
    bad = [x for x in layouts if x not in LAYOUTS]
    if bad:
        ap.error(f"--layouts: unknown {bad}; expected some of {list(LAYOUTS)}")
    work = args.work or Path(tempfile.mkdtemp(prefix="sdfrecon-layouts-"))
    work.mkdir(parents=True, exist_ok=True)
    print(f"writing the views in {', '.join(layouts)} under {work}", file=sys.stderr, flush=True)
    views_extra = [e for e in args.views_extra.split(";") if e]
    overrides, n_train = write_layouts(work, layouts, views_extra)
    extra = [e for e in args.extra.split(";") if e]
    rows = []
    for name in layouts:
        ov = ["task=fit_images", *overrides[name], f"task.train.steps={args.steps}", *SETTINGS, *extra]
        print(f"  {name}: python -m sdfrecon {' '.join(ov)}", file=sys.stderr, flush=True)
        res = run_task(ov, work / "runs" / name)
        s = res["summary"]
        figures = {k: s.get(k) for k in KEYS}
        figures["steps"] = s.get("steps", figures.get("steps"))
        figures["n_train"] = (s.get("views") or {}).get("n_train")
        figures["eval_names"] = (s.get("views") or {}).get("eval_names")
        figures["bound_radius_world"] = bound_radius_world(s)
        figures["world_chamfer_frac"] = world_chamfer(work / "runs" / name, work / f"{name}_gt.ply")
        row = {"layout": name, "status": res["status"] or f"exit {res['returncode']}", "overrides": ov,
               "wall_s": res["wall_s"], "error": res["error"], "figures": figures,
               "world_from_scene": s.get("world_from_scene"), "measured": datetime.date.today().isoformat()}
        rows.append(row)
        print("    " + table([row])[1], file=sys.stderr, flush=True)
    ref = next((r for r in rows if r["layout"] == "blender"), None)
    met = None
    if ref is not None and ref["figures"].get("chamfer_l1_frac") is not None:
        met = True
        for r in rows:
            cd = r["figures"].get("chamfer_l1_frac")
            r["figures"]["delta_chamfer_frac"] = None if cd is None else cd - ref["figures"]["chamfer_l1_frac"]
            if r["layout"] != "blender":
                d = r["figures"]["delta_chamfer_frac"]
                r["within_target"] = d is not None and abs(d) <= TARGET_FRAC and r["status"] == "completed"
                met = met and r["within_target"]
    print(f"\nCapture layouts against the Blender layout: the cow's {n_train} training views, {args.steps} steps each")
    for line in table(rows):
        print(line)
    meta = machine_meta("layouts", TARGETS)
    meta.update(cpu=cpu_model(), steps=args.steps, views=VIEWS + views_extra, n_train=n_train, settings=SETTINGS + extra,
                worlds={k: WORLDS[k].tolist() for k in layouts})
    atomic_write_json(args.out, {"meta": meta, "results": rows, "target_met": met})
    print(f"target (|Δ| ≤ {100 * TARGET_FRAC:.1f}% of the diagonal for every capture layout): "
          f"{'met' if met else 'missed' if met is False else 'no Blender reference'}; wrote {args.out}")
    return 0 if all(r["status"] == "completed" for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
