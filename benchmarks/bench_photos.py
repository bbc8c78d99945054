"""From photos without poses to a surface (``dataset=photos``, issue 34): structure-from-motion's
poses against the true cameras, its time per stage, and the fit on its poses against the same fit on
the true poses.

Parts (``--only``):

- ``sfm``: a capture made by code (:mod:`sdfrecon.data.photo_capture`: the shared cow with an image
  texture on a textured ground, ``--views`` hand-held-like cameras at ``--width``×``--height``, plain
  JPEGs, masks beside them) posed by :func:`sdfrecon.data.sfm.run_sfm` from scratch: photos
  registered, seconds per stage, and per camera the rotation error (degrees) and the centre error
  after the similarity that best aligns the SfM centres with the true ones
  (:mod:`sdfrecon.evaluation.pose_error`), as % of the object's bounding-box diagonal.
- ``unrelated``: ``python -m sdfrecon task=fit_images dataset=photos`` on a folder of three unrelated
  photos (scikit-image's astronaut, coffee and rocket): how long it takes to fail, and the error line.
- ``fit``: the default ``task=fit_images dataset=photos`` on the capture for ``--seconds`` of
  training, against the same fit (``dataset=colmap``) on a COLMAP model of the **true** cameras with
  the SfM points mapped into the true world (so both get the same bounds), each ``--masks`` variant
  (``none``: the learned background, the ground reconstructed too; ``masks``: ``dataset.masks_dir=masks``).
  Both meshes are scored in the true world (the SfM one through the alignment) against the true
  cow, the ground cut away from both and from the truth alike: only what lies inside the cow's
  bounding box widened by 5% of its diagonal and above the ground plane by 1% of it. Chamfer-L1 and
  F@1% are fractions of the cow's diagonal.

Usage::

    python benchmarks/bench_photos.py --out benchmarks/results/photos.json --md benchmarks/BENCHMARKS.md
    python benchmarks/bench_photos.py --only sfm,unrelated      # about 4 min
    python benchmarks/bench_photos.py --only fit --seconds 300 --masks masks --reuse-capture

Targets (issue 34): ≥ 95% of the photos registered; median rotation error ≤ 0.5°, centre error ≤ 1% of
the scene size; SfM ≤ 5 min for 60 photos of 800×600 on 2 cores; the fitted mesh within 0.3% diag
(Chamfer-L1) of the same fit on the true poses; three unrelated photos fail in seconds with one line.
"""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from common import cpu_model, machine_meta, run_task, section_frame, write_md_section  # noqa: E402
from common import fmt as _f, table_row, verdict as _verdict  # noqa: E402
from sdfrecon.records.atomic import atomic_write_json  # noqa: E402

PARTS = ("sfm", "unrelated", "fit")
MASKS = ("none", "masks")
DEFAULT_WORK = ROOT / "runs/bench-photos"
DEFAULT_OUT = ROOT / "benchmarks/results/photos.json"
MD_HEADING = "## Photos without poses (`make bench-photos`, issue 34)"
#: what every fit adds to the default recipe, none of it changing the fit
FIT = ["task=fit_images", "task.gif.frames=0", "task.eval.every_steps=0", "task.train.keep_checkpoint=none"]
TARGETS = {"registered": "≥ 95% of the photos registered", "rotation": "median rotation error ≤ 0.5°",
           "centre": "median centre error ≤ 1% of the scene size", "sfm_seconds": "SfM ≤ 5 min (60 photos, 800×600)",
           "fit": "the mesh within 0.3% diag (Chamfer-L1) of the same fit on the true poses",
           "unrelated": "three unrelated photos fail in seconds with one error line"}
TARGET = {"registered": 0.95, "rotation_deg": 0.5, "centre_pct": 1.0, "sfm_s": 300.0, "chamfer_gap_pct": 0.3,
          "unrelated_s": 30.0}


# -- sfm ---------------------------------------------------------------------------------------------

def capture(work: Path, args: argparse.Namespace):
    """The capture under ``work/capture`` (rendered unless ``--reuse-capture`` finds one)."""
    from sdfrecon.data.photo_capture import PhotoCapture, make_photo_capture

    root = work / "capture"
    if args.reuse_capture and (root / "truth.json").is_file():
        return PhotoCapture.load(root)
    t0 = time.perf_counter()
    cap = make_photo_capture(root, n_views=args.views, width=args.width, height=args.height, masks=True,
                             seed=args.seed)
    print(f"  capture: {args.views} photos {args.width}×{args.height} in {time.perf_counter() - t0:.0f} s",
          file=sys.stderr, flush=True)
    return cap


def aligned(cap) -> tuple[dict, Any]:
    """Pose errors of the capture's SfM model against its truth: (the row's numbers, PoseErrors)."""
    from sdfrecon.data.colmap import read_model
    from sdfrecon.evaluation.pose_error import pose_errors

    _, images, _, _ = read_model(cap.photos / "sfm" / "sparse" / "0")
    by = {im.name: im for im in images.values()}
    names = [n for n in cap.names if n in by]
    est = np.stack([by[n].c2w("sfm") for n in names])
    true = np.stack([cap.cameras[cap.names.index(n)].c2w.numpy() for n in names])
    e = pose_errors(est, true)
    diag = 2.0 * json.loads((cap.root / "truth.json").read_text())["object_radius"]
    return {"registered": len(names), "photos": len(cap.names), "registered_frac": len(names) / len(cap.names),
            "rotation_deg_median": float(np.median(e.rotation_deg)), "rotation_deg_max": float(e.rotation_deg.max()),
            "centre_pct_median": float(100 * np.median(e.centre) / diag), "centre_pct_max": float(100 * e.centre.max() / diag),
            "scene_size": diag, "scene_size_is": "the object's bounding-box diagonal"}, e


def sfm_row(cap, args: argparse.Namespace) -> dict:
    """Structure-from-motion from scratch on the capture, scored against its true cameras."""
    from sdfrecon.data.sfm import run_sfm

    shutil.rmtree(cap.photos / "sfm", ignore_errors=True)
    t0 = time.perf_counter()
    res = run_sfm(cap.photos, progress=False)
    wall = time.perf_counter() - t0
    row, _ = aligned(cap)
    meta = json.loads((cap.photos / "sfm" / "sfm.json").read_text())
    row.update(seconds=res.seconds, wall_s=wall, n_points3D=meta["n_points3D"],
               mean_reprojection_error_px=meta["mean_reprojection_error_px"],
               views=args.views, width=args.width, height=args.height)
    row["target_met"] = bool(row["registered_frac"] >= TARGET["registered"] and row["rotation_deg_median"] <= TARGET[
        "rotation_deg"] and row["centre_pct_median"] <= TARGET["centre_pct"] and wall <= TARGET["sfm_s"])
    return row


def unrelated_row(work: Path) -> dict:
    """Three unrelated photos through the app: seconds to the error and its line."""
    from PIL import Image
    from skimage import data

    folder = work / "unrelated"
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    for n in ("astronaut", "coffee", "rocket"):
        Image.fromarray(getattr(data, n)()).resize((640, 480)).save(folder / f"{n}.jpg", quality=92)
    cmd = [sys.executable, "-m", "sdfrecon", "task=fit_images", "dataset=photos", f"dataset.root={folder}",
           f"hydra.run.dir={work / 'unrelated_run'}", "progress=false"]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    lines = [ln for ln in (proc.stdout + proc.stderr).splitlines() if ln.startswith("error:")]
    left = list(folder.iterdir())
    return {"returncode": proc.returncode, "wall_s": wall, "error_lines": len(lines),
            "error": lines[0] if lines else (proc.stderr[-500:] or None),
            "left_in_folder": sorted(p.name for p in left),
            "target_met": bool(proc.returncode != 0 and len(lines) == 1 and wall <= TARGET["unrelated_s"]
                               and not any(p.is_dir() for p in left))}


# -- fit ---------------------------------------------------------------------------------------------

def true_model(cap, e) -> Path:
    """A COLMAP model of the registered photos' true cameras, with the SfM points mapped into the
    true world (the bounds the SfM fit gets, through the alignment), under ``capture/true_poses``."""
    from sdfrecon.data.colmap import read_model, write_model_text

    _, images, pts, _ = read_model(cap.photos / "sfm" / "sparse" / "0")
    names = sorted(im.name for im in images.values())
    t = e.true_from_est
    pts_true = None if pts is None else pts @ t[:3, :3].T + t[:3, 3]
    root = cap.root / "true_poses"
    shutil.rmtree(root, ignore_errors=True)
    write_model_text(root / "sparse" / "0", [cap.cameras[cap.names.index(n)] for n in names], names, pts_true,
                     model="PINHOLE")
    return root


def crop_box(cap) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(lo, hi, up, ground height): the scoring region of the module docstring, true world."""
    from sdfrecon.geometry.mesh import load_mesh

    gt = load_mesh(cap.mesh_path)
    up = np.asarray(cap.up, np.float64)
    diag = gt.bbox_diagonal()
    lo, hi = gt.vertices.min(0) - 0.05 * diag, gt.vertices.max(0) + 0.05 * diag
    return lo, hi, up, float((gt.vertices @ up).min() + 0.01 * diag)


def inside(p: np.ndarray, box) -> np.ndarray:
    lo, hi, up, ground = box
    return (p >= lo).all(1) & (p <= hi).all(1) & (p @ up > ground)


def score(mesh_path: Path, true_from_world: np.ndarray, cap, n_samples: int = 50000) -> dict:
    """The fit's mesh (its world) scored in the true world against the true cow, both cropped alike."""
    from sdfrecon.evaluation.metrics import surface_metrics
    from sdfrecon.geometry.mesh import load_mesh

    m = load_mesh(mesh_path).similarity(true_from_world)
    gt = load_mesh(cap.mesh_path)
    box = crop_box(cap)
    keep = inside(m.vertices[m.faces].mean(1), box)  # by the triangles' centroids, as the truth's samples are cut
    if not keep.any():
        return {"faces_in_box": 0}
    mc = m.subset_faces(keep)
    gp, gn = gt.sample(n_samples, np.random.default_rng(0))
    sel = inside(gp, box)
    # accuracy against the whole true mesh (the cut mesh lies above the cut), completeness from the
    # truth's samples above the cut: both exact distances, no sampling floor
    r = surface_metrics(mc, gt_points=gp[sel], gt_normals=gn[sel], gt_mesh=gt, diagonal=gt.bbox_diagonal(),
                        n_samples=n_samples)
    return {"faces_in_box": int(keep.sum()), "components": int(r["components"]),
            "chamfer_l1_pct": 100 * r["chamfer_l1"] / r["diagonal"], "accuracy_pct": 100 * r["accuracy"] / r["diagonal"],
            "completeness_pct": 100 * r["completeness"] / r["diagonal"], "fscore": r["fscore"],
            "normal_consistency": r.get("normal_consistency")}


def fit_rows(cap, e, work: Path, args: argparse.Namespace) -> list[dict]:
    """The SfM-pose and true-pose fits of each ``--masks`` variant, scored (see the module docstring)."""
    true_root = true_model(cap, e)
    rows = []
    for variant in args.masks.split(","):
        mask_ov = [] if variant == "none" else ["dataset.masks_dir=masks"]
        true_mask_ov = [] if variant == "none" else [f"dataset.masks_dir={cap.photos / 'masks'}"]
        runs = {"sfm": ([*FIT, "dataset=photos", f"dataset.root={cap.photos}", *mask_ov], np.asarray(e.true_from_est)),
                "true": ([*FIT, "dataset=colmap", f"dataset.root={true_root}", f"dataset.images_dir={cap.photos}",
                          *true_mask_ov], np.eye(4))}
        for poses, (ov, t) in runs.items():
            ov = [*ov, f"task.train.max_seconds={args.seconds:g}", "seed=0"]
            print(f"  fit {variant}/{poses}: python -m sdfrecon {' '.join(ov)}", file=sys.stderr, flush=True)
            run_dir = work / "fits" / f"{variant}_{poses}"
            if args.rescore:  # the finished fit scored again, no training
                rec = json.loads((run_dir / "run.json").read_text())
                res = {"wall_s": rec.get("wall_time_s"), "run_dir": str(run_dir), "status": rec.get("status"),
                       "summary": rec.get("summary") or {}, "error": rec.get("error")}
            else:
                res = run_task(ov, run_dir)
            s = res.get("summary") or {}
            row = {"masks": variant, "poses": poses, "overrides": ov, "status": res.get("status"),
                   "wall_s": res["wall_s"], "steps": s.get("steps"), "train_seconds": s.get("train_seconds"),
                   "psnr": s.get("psnr"), "error": res.get("error") if isinstance(res.get("error"), (str, type(None)))
                   else json.dumps(res.get("error"))[:2000]}
            mesh = Path(res["run_dir"]) / "mesh.ply"
            if res.get("status") == "completed" and mesh.is_file():
                row.update(score(mesh, t, cap))
            rows.append(row)
        by = {r["poses"]: r for r in rows if r["masks"] == variant}
        a, b = by["sfm"].get("chamfer_l1_pct"), by["true"].get("chamfer_l1_pct")
        gap = None if a is None or b is None else a - b
        for r in by.values():
            r["chamfer_gap_pct"] = gap
            r["target_met"] = None if gap is None else bool(gap <= TARGET["chamfer_gap_pct"])
    return rows


# -- tables and BENCHMARKS.md ------------------------------------------------------------------------

def tables(data: dict) -> list[str]:
    out: list[str] = []
    s = data.get("sfm")
    if s:
        sec = s.get("seconds", {})
        out += ["| photos | registered | rotation median / max (°) | centre median / max (% of scene) | "
                "features s | matching s | mapping s | SfM wall s | points | reproj. px | target |",
                "|---|---|---|---|---|---|---|---|---|---|---|",
                f"| {s['photos']} ({s['width']}×{s['height']}) | {s['registered']} ({100 * s['registered_frac']:.0f}%) | "
                f"{s['rotation_deg_median']:.3f} / {s['rotation_deg_max']:.3f} | {s['centre_pct_median']:.3f} / "
                f"{s['centre_pct_max']:.3f} | {_f(sec.get('features'), '.0f')} | {_f(sec.get('matching'), '.0f')} | "
                f"{_f(sec.get('mapping'), '.0f')} | {s['wall_s']:.0f} | {s['n_points3D']} | "
                f"{s['mean_reprojection_error_px']:.2f} | {_verdict(s.get('target_met'))} |", "",
                f"Scene size: {s['scene_size_is']} ({s['scene_size']:.3f} world units).", ""]
    u = data.get("unrelated")
    if u:
        out += [f"Three unrelated photos: exit code {u['returncode']} after {u['wall_s']:.1f} s, "
                f"{u['error_lines']} error line, nothing left in the folder but the photos "
                f"({', '.join(u['left_in_folder'])}); target met: {_verdict(u.get('target_met'))}.", "",
                f"    {u['error']}", ""]
    fits = data.get("fit") or []
    if fits:
        out += ["| masks | poses | status | steps | held-out PSNR | Chamfer-L1 % | accuracy % | completeness % | "
                "F@1% | NC | components | gap to true poses | target |",
                "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        cells = [("masks", None), ("poses", None), ("status", None), ("steps", "d"), ("psnr", ".2f"),
                 ("chamfer_l1_pct", ".3f"), ("accuracy_pct", ".3f"), ("completeness_pct", ".3f"), ("fscore", ".3f"),
                 ("normal_consistency", ".3f"), ("components", "d"), ("chamfer_gap_pct", "+.3f"), ("target_met", None)]
        out += [table_row(r, cells) for r in fits]
        out.append("")
    return out


def section(data: dict | None) -> list[str]:
    """The BENCHMARKS.md section: the method, and ``data``'s results ("not yet run" without any)."""
    method = ("A capture made by code (`sdfrecon/data/photo_capture.py`): the shared cow with scikit-image's "
              "astronaut as its texture, standing on a gravel-textured ground, rendered by VTK (unlit texture) from "
              "60 hand-held-like cameras (azimuths with jitter, elevations 12–45°, distances 2.2–3.2 bounding radii, "
              "roll ±8°, exposure ×exp(N(0, 0.08))), written as plain JPEGs without poses. **SfM**: "
              "`sdfrecon.data.sfm.run_sfm` from scratch (pycolmap: SIFT, exhaustive matching, incremental mapping; "
              "one SIMPLE_RADIAL camera); poses scored after the similarity that aligns the SfM camera centres with the "
              "true ones. **Fit**: the default `task=fit_images dataset=photos` against the same fit on the true "
              "cameras (the SfM points mapped into the true world, so both get the same bounds), both meshes scored "
              "against the true cow in the true world with the ground cut away alike (the cow's box widened by 5% of "
              "its diagonal, above the ground by 1%).")
    out, ran = section_frame(MD_HEADING, method, "bench-photos", "bench_photos.py", "benchmarks/results/photos.json", TARGETS, data, PARTS)
    if not ran:
        return out
    meta = data.get("meta", {})
    out += [f"{meta.get('time', '')}, CPU {meta.get('cpu', '?')}, {meta.get('threads', '?')} threads"
            + (f", {_f(meta.get('seconds'), 'g')} s of training per fit" if data.get("fit") else "") + ".", ""]
    return out + tables(data)


def write_section(md: Path, data: dict | None) -> None:
    """Put :func:`section` into ``md`` in place of an earlier one, else at the end."""
    write_md_section(md, MD_HEADING, section(data))


# -- main ------------------------------------------------------------------------------------------

def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", default=",".join(PARTS), help="parts to run, of " + ",".join(PARTS))
    ap.add_argument("--views", type=int, default=60, help="photos in the capture")
    ap.add_argument("--width", type=int, default=800)
    ap.add_argument("--height", type=int, default=600)
    ap.add_argument("--seed", type=int, default=0, help="the capture's seed (cameras, exposure)")
    ap.add_argument("--seconds", type=float, default=600.0, help="training seconds of each fit")
    ap.add_argument("--masks", default="none,masks", help="the fit part's variants, of none,masks")
    ap.add_argument("--reuse-capture", action="store_true", help="use the capture (and, for --only fit, its SfM "
                    "model) already under --work")
    ap.add_argument("--rescore", action="store_true", help="the fit part: score the finished fits under --work "
                    "again instead of training them")
    ap.add_argument("--work", type=Path, default=DEFAULT_WORK)
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    ap.add_argument("--md", type=Path, default=None, help="also write the section into this BENCHMARKS.md")
    ap.add_argument("--md-only", action="store_true", help="only write --md's section from --out")
    args = ap.parse_args(argv)
    if args.md_only:
        if args.md is None:
            ap.error("--md-only needs --md")
        write_section(args.md, json.loads(args.out.read_text()) if args.out.is_file() else None)
        return 0
    parts = [p for p in args.only.split(",") if p]
    bad = [p for p in parts if p not in PARTS]
    if bad:
        ap.error(f"--only: unknown {bad}; expected some of {','.join(PARTS)}")
    if any(v not in MASKS for v in args.masks.split(",")):
        ap.error(f"--masks: expected some of {','.join(MASKS)}, got {args.masks!r}")
    data: dict = json.loads(args.out.read_text()) if args.out.is_file() else {}
    import torch

    data["meta"] = {**machine_meta("bench_photos", TARGETS), "cpu": cpu_model(), "threads": torch.get_num_threads(),
                    "seconds": args.seconds, "views": args.views, "size": [args.width, args.height]}
    args.work.mkdir(parents=True, exist_ok=True)

    def save() -> None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_json(args.out, data)
        if args.md is not None:
            write_section(args.md, data)

    cap = capture(args.work, args) if "sfm" in parts or "fit" in parts else None
    if "sfm" in parts or ("fit" in parts and not (cap.photos / "sfm" / "sfm.json").is_file()):
        data["sfm"] = sfm_row(cap, args)
        save()
        s = data["sfm"]
        print(f"  sfm: {s['registered']}/{s['photos']} registered, rotation {s['rotation_deg_median']:.3f}°, centre "
              f"{s['centre_pct_median']:.3f}%, {s['wall_s']:.0f} s", file=sys.stderr, flush=True)
    if "unrelated" in parts:
        data["unrelated"] = unrelated_row(args.work)
        save()
    if "fit" in parts:
        _, e = aligned(cap)
        data["fit"] = fit_rows(cap, e, args.work, args)
        save()
    print("\n".join(tables(data)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
