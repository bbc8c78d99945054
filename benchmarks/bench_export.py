"""Benchmark of ``task=export`` (issue 33, deliverable 3): the textured mesh against the volume
renderer on held-out views, floater cleaning on an unmasked scene, and meshing at 1024³.

Three parts, each selectable (``--only``):

- ``textured``: for the cow (``dataset=mesh_views`` of the shared ``cow.obj``, as bench-geometry)
  and lego (``dataset=lego``, 128²), a default ``task=fit_images`` run stopped after ``--seconds``
  of training (``task.train.max_seconds``; ``task.train.keep_checkpoint=weights``, no GIFs, no
  evaluation during training), then ``task=export run=<it>`` with its defaults. The exported
  ``textured.glb`` (read back by trimesh with its texture) is rendered by VTK off-screen, unlit (the
  baked colour holds its shading), from the dataset's held-out cameras exactly, onto the dataset's
  background, supersampled as the views were
  (:func:`~sdfrecon.data.mesh_views.render_textured_views`), and scored by the project's PSNR
  (:func:`~sdfrecon.evaluation.metrics.psnr`) against the same views' images, beside the volume
  renderer's held-out PSNR from the run's summary. Also the rendered coverage's IoU with the
  views' masks (where they have them).
- ``floaters``: the torus over a textured sky without masks (bench-geometry's ``torus_sky``), fit
  as above, exported twice with the texture off: as meshed, and with ``task.clean.visible_only=true
  task.clean.min_component_frac=<--min-component-frac>``. Each ``mesh.ply`` is scored against the
  scene's exact surface by :func:`~sdfrecon.evaluation.metrics.surface_metrics` (components,
  accuracy = mesh → truth, completeness, Chamfer-L1 as % of the diagonal); the truth enters only
  this scoring.
- ``resolution``: the lego run exported with ``task.resolution`` = each of ``--resolutions``
  (256, 512, 1024) and the texture off, each its own process: wall seconds, the export's
  ``mesh_seconds`` and the process's peak resident memory (``ru_maxrss`` of the child, ``os.wait4``).

::

    python benchmarks/bench_export.py --out benchmarks/results/export.json --md benchmarks/BENCHMARKS.md
    python benchmarks/bench_export.py --only floaters --seconds 300

Results (``--out``): ``meta`` (machine, CPU model, the settings), ``fits[]`` (one per dataset fit:
overrides, status, wall and training seconds, held-out PSNR), ``textured[]``, ``floaters[]``,
``resolution[]`` (rows described by :func:`textured_row`, :func:`floaters_row`,
:func:`resolution_row`) and ``targets_met``; a part not run keeps its rows from an earlier file.

Targets (issue 33): the textured cow within 2 dB of the volume renderer on held-out views; visibility
cleaning leaves 1 component of the unmasked torus without raising the accuracy error by more than
10%; the 1024³ export of lego ≤ 10 GiB peak and ≤ 5 min on 2 cores.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_geometry import DATASETS as GEOMETRY_DATASETS  # noqa: E402
from common import cpu_model, machine_meta, run_task, section_frame, write_md_section  # noqa: E402
from sdfrecon.records.atomic import atomic_write_json  # noqa: E402

PARTS = ("textured", "floaters", "resolution")
DATASETS = {k: GEOMETRY_DATASETS[k] for k in ("cow", "lego", "torus_sky")}
#: torus_sky without the background-match term (README, "Backgrounds"): the unmasked fit that keeps
#: floaters and the start sphere's underside, for the cleaning to remove
DATASETS["torus_sky_no_match"] = [*DATASETS["torus_sky"], "task.train.weights.background_match=0"]
#: what every fit adds to the default recipe, none of it changing the fit: no turntables, no
#: evaluation during training (the final one gives the volume renderer's PSNR), the weights kept
FIT = ["task=fit_images", "task.gif.frames=0", "task.eval.every_steps=0", "task.train.keep_checkpoint=weights"]
DEFAULT_WORK = ROOT / "runs/bench-export"
DEFAULT_OUT = ROOT / "benchmarks/results/export.json"
MD_HEADING = "## Export of a finished run (`make bench-export`, issue 33)"
TARGETS = {"textured": "the textured cow within 2 dB of the volume renderer's held-out PSNR",
           "floaters": "torus_sky cleaned by visibility: 1 component, accuracy error up ≤ 10%",
           "resolution": "lego at 1024³: ≤ 10 GiB peak resident memory and ≤ 5 min"}
TARGET = {"psnr_gap_db": 2.0, "accuracy_rise": 0.10, "peak_gib": 10.0, "wall_s": 300.0}


# -- runs ------------------------------------------------------------------------------------------

def scoped(extra: list[str], dataset: str) -> list[str]:
    """The overrides of ``extra`` that apply to ``dataset``: plain ones, and ``<dataset>:<override>``
    ones of that dataset (the prefix stripped)."""
    out = []
    for e in extra:
        key = e.split("=", 1)[0]
        if ":" in key:
            ds, rest = e.split(":", 1)
            if ds == dataset:
                out.append(rest)
        else:
            out.append(e)
    return out


def reusable(run_dir: Path, overrides: list[str]) -> dict | None:
    """``run_task``'s result for the fit already in ``run_dir`` when it is a completed run of
    exactly ``overrides`` (its record's, less ``progress=false``) that kept its checkpoint; else None."""
    rec_path = run_dir / "run.json"
    if not rec_path.is_file() or not (run_dir / "checkpoint.pt").is_file():
        return None
    rec = json.loads(rec_path.read_text())
    if rec.get("status") != "completed" or [o for o in rec.get("overrides", []) if o != "progress=false"] != overrides:
        return None
    return {"returncode": 0, "wall_s": rec.get("wall_time_s"), "run_dir": str(run_dir), "status": "completed",
            "summary": rec.get("summary", {}), "error": None, "reused": True}


def fit(dataset: str, seconds: float, work: Path, extra: list[str], reuse: bool = False) -> dict:
    """Fit ``dataset`` by the default recipe for ``seconds`` of training into ``work/fits/<dataset>``
    (:func:`common.run_task`; with ``reuse``, the completed fit of the same overrides already there,
    :func:`reusable`); the fits[] row: ``dataset``, ``overrides``, ``run_dir``, ``status``,
    ``wall_s``, ``train_seconds``, ``steps``, ``psnr`` (held-out, volume renderer, dB), ``error``,
    ``reused``."""
    ov = [*FIT, *DATASETS[dataset], f"task.train.max_seconds={seconds:g}", *scoped(extra, dataset)]
    res = reusable(work / "fits" / dataset, ov) if reuse else None
    if res is None:
        print(f"  fit {dataset}: python -m sdfrecon {' '.join(ov)}", file=sys.stderr, flush=True)
        res = run_task(ov, work / "fits" / dataset)
    else:
        print(f"  fit {dataset}: reusing {res['run_dir']}", file=sys.stderr, flush=True)
    s = res.get("summary") or {}
    err = res.get("error")
    return {"dataset": dataset, "overrides": ov, "run_dir": res["run_dir"], "status": res.get("status"),
            "wall_s": res["wall_s"], "train_seconds": s.get("train_seconds"), "steps": s.get("steps"),
            "psnr": s.get("psnr"), "psnr_views": s.get("psnr_views"), "reused": bool(res.get("reused")),
            "error": None if err is None else (err if isinstance(err, str) else json.dumps(err)[:2000])}


def export(run_dir: Path, overrides: list[str], log: Path) -> dict:
    """Run ``python -m sdfrecon task=export run=<run_dir> <overrides>`` as its own process (it
    writes into ``<run_dir>/export/<time>/``) and return ``{"returncode", "wall_s",
    "peak_rss_mib" (the child's ``ru_maxrss``, MiB), "dir", "status", "summary", "error",
    "command"}``."""
    ov = ["task=export", f"run={run_dir}", *overrides]
    before = set((run_dir / "export").iterdir()) if (run_dir / "export").is_dir() else set()
    log.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with open(log, "w") as f:
        proc = subprocess.Popen([sys.executable, "-m", "sdfrecon", *ov, "progress=false"], cwd=ROOT, stdout=f,
                                stderr=subprocess.STDOUT)
        # wait4: this child's own resource use (RUSAGE_CHILDREN would be the largest of all children so far)
        _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    new = sorted(set((run_dir / "export").iterdir()) - before) if (run_dir / "export").is_dir() else []
    rec = json.loads((new[-1] / "run.json").read_text()) if new and (new[-1] / "run.json").is_file() else {}
    err = rec.get("error")
    if proc.returncode and err is None:
        err = log.read_text()[-2000:]
    return {"returncode": proc.returncode, "wall_s": wall, "peak_rss_mib": usage.ru_maxrss / 1024,
            "dir": str(new[-1]) if new else None, "status": rec.get("status"), "summary": rec.get("summary") or {},
            "error": None if err is None else (err if isinstance(err, str) else json.dumps(err)[:2000]),
            "command": "python -m sdfrecon " + " ".join(ov)}


def split_of(run_dir: Path):
    """The run's dataset split as its fit loaded it (the resolved config of ``run.json``)."""
    from omegaconf import OmegaConf

    from sdfrecon.config.root import to_plain
    from sdfrecon.data.split import load_multiview

    cfg = OmegaConf.create(json.loads((Path(run_dir) / "run.json").read_text())["config"])
    return load_multiview(to_plain(cfg.dataset), cfg.get("scene"), seed=int(cfg.seed))


def to_scene(points: np.ndarray, world_from_scene: np.ndarray | None) -> np.ndarray:
    """Points (N, 3) of the input's world (as an export writes them) in the views' scene frame."""
    if world_from_scene is None:
        return np.asarray(points, dtype=np.float64)
    a = np.linalg.inv(np.asarray(world_from_scene, dtype=np.float64))
    return np.asarray(points, dtype=np.float64) @ a[:3, :3].T + a[:3, 3]


# -- textured ----------------------------------------------------------------------------------------

def render_held_out(glb: Path, split, supersample: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """The textured mesh ``glb`` (trimesh, with its texture) rendered unlit from ``split``'s
    held-out cameras onto its background: images (N, H, W, 3) and coverage (N, H, W) in [0, 1]."""
    import trimesh

    from sdfrecon.data.mesh_views import render_textured_views

    g = trimesh.load(glb, force="mesh")
    if not isinstance(g.visual, trimesh.visual.TextureVisuals) or g.visual.uv is None:
        raise ValueError(f"{glb}: no texture coordinates read back")
    tex = np.asarray(g.visual.material.baseColorTexture.convert("RGB"))
    v = to_scene(np.asarray(g.vertices), split.full.world_from_scene)
    return render_textured_views(v, np.asarray(g.faces), np.asarray(g.visual.uv), tex, split.eval.cameras,
                                 split.full.background, supersample, field_prefix="dataset.camera")


def textured_row(dataset: str, fit_row: dict, ex: dict, supersample: int, work: Path) -> dict:
    """The textured[] row of one dataset: the export's ``export`` facts (wall, peak memory, faces,
    texture size and coverage), ``views`` (held-out views), ``psnr_textured`` (mean over them, dB,
    each in ``psnr_textured_views``), ``psnr_volume`` (the run's own), ``psnr_gap`` (volume −
    textured), ``mask_iou`` (rendered coverage against the views' masks, None without masks),
    ``coverage`` (mean rendered coverage) and ``target_met`` (cow: gap ≤ 2 dB)."""
    from sdfrecon.evaluation.metrics import psnr
    from sdfrecon.render.viz import save_png, to_uint8

    row: dict[str, Any] = {"dataset": dataset, "run_dir": fit_row["run_dir"], "export": _export_facts(ex)}
    if ex["status"] != "completed":
        return {**row, "error": ex["error"]}
    split = split_of(Path(fit_row["run_dir"]))
    t0 = time.perf_counter()
    imgs, cov = render_held_out(Path(ex["dir"]) / "textured.glb", split, supersample)
    gts = split.eval.images.numpy()
    ps = [psnr(imgs[i], gts[i]) for i in range(len(gts))]
    iou = None
    if split.eval.masks is not None:
        m = split.eval.masks.numpy()
        iou = float(np.minimum(cov, m).sum() / max(np.maximum(cov, m).sum(), 1e-12))
    vol = fit_row.get("psnr")
    pt = float(np.mean(ps))
    gap = None if vol is None else float(vol) - pt
    # the first held-out view: truth | textured mesh, for a look
    save_png(work / f"textured_{dataset}.png", np.concatenate([to_uint8(gts[0]), to_uint8(imgs[0])], 1))
    return {**row, "views": len(ps), "image_size": [int(gts.shape[2]), int(gts.shape[1])],
            "psnr_textured": pt, "psnr_textured_views": ps, "psnr_volume": vol,
            "psnr_volume_views": fit_row.get("psnr_views"), "psnr_gap": gap, "mask_iou": iou,
            "coverage": float(cov.mean()), "render_seconds": time.perf_counter() - t0,
            "target_met": (None if dataset != "cow" or gap is None else bool(gap <= TARGET["psnr_gap_db"]))}


def _export_facts(ex: dict) -> dict:
    s = ex["summary"]
    keys = ("resolution", "faces", "vertices", "components", "mesh_level", "mesh_seconds", "texture_size",
            "texture_coverage", "atlas_seconds", "bake_seconds", "faces_extracted", "faces_visible",
            "components_dropped")
    return {"status": ex["status"], "wall_s": ex["wall_s"], "peak_rss_mib": ex["peak_rss_mib"], "dir": ex["dir"],
            "command": ex["command"], **{k: s.get(k) for k in keys if k in s},
            **({"error": ex["error"]} if ex["error"] else {})}


# -- floaters ----------------------------------------------------------------------------------------

def score_mesh(path: Path, split, n_samples: int) -> dict:
    """An exported ``mesh.ply`` (the input's world) scored against the split's exact surface as
    the fit's evaluation scores it (:meth:`ImageEvaluation.evaluate_geometry`'s diagonal rule)."""
    from sdfrecon.evaluation.metrics import surface_metrics
    from sdfrecon.geometry.mesh import load_mesh

    m = load_mesh(path)
    if split.full.world_from_scene is not None:
        m = m.similarity(np.linalg.inv(split.full.world_from_scene))
    gt = split.gt_mesh
    diag = gt.bbox_diagonal() if gt is not None else float(np.linalg.norm(split.gt_points.max(0) - split.gt_points.min(0)))
    r = surface_metrics(m, gt_points=split.gt_points, gt_normals=split.gt_normals, gt_mesh=gt,
                        gt_sdf=split.full.gt_sdf, diagonal=diag, n_samples=n_samples)
    keys = ("components", "faces", "accuracy_frac", "completeness_frac", "chamfer_l1_frac", "fscore",
            "normal_consistency")
    return {k: r[k] for k in keys if k in r}


def floaters_row(dataset: str, fit_row: dict, plain: dict, cleaned: dict, frac: float, n_samples: int) -> dict:
    """The floaters[] row: ``before`` / ``after`` (the plain and the cleaned export, each its
    export facts and :func:`score_mesh`), ``accuracy_rise`` (after / before − 1), ``target_met``
    (1 component after, the rise ≤ 10%)."""
    row: dict[str, Any] = {"dataset": dataset, "run_dir": fit_row["run_dir"], "min_component_frac": frac,
                           "clean": ["task.clean.visible_only=true", f"task.clean.min_component_frac={frac:g}"]}
    if plain["status"] != "completed" or cleaned["status"] != "completed":
        return {**row, "before": _export_facts(plain), "after": _export_facts(cleaned),
                "error": plain["error"] or cleaned["error"]}
    split = split_of(Path(fit_row["run_dir"]))
    before = {**_export_facts(plain), **score_mesh(Path(plain["dir"]) / "mesh.ply", split, n_samples)}
    after = {**_export_facts(cleaned), **score_mesh(Path(cleaned["dir"]) / "mesh.ply", split, n_samples)}
    rise = after["accuracy_frac"] / before["accuracy_frac"] - 1 if before["accuracy_frac"] > 0 else None
    ok = rise is not None and after["components"] == 1 and rise <= TARGET["accuracy_rise"]
    return {**row, "before": before, "after": after, "accuracy_rise": rise, "target_met": bool(ok)}


# -- resolution ------------------------------------------------------------------------------------

def resolution_row(dataset: str, resolution: int, ex: dict) -> dict:
    """A resolution[] row: the export's facts (``wall_s``, ``peak_rss_mib``, ``mesh_seconds``,
    ``faces``, …); at 1024 ``target_met`` (≤ 10 GiB, ≤ 5 min)."""
    row = {"dataset": dataset, "resolution": resolution, **_export_facts(ex)}
    if resolution == 1024 and ex["status"] == "completed":
        row["target_met"] = bool(ex["peak_rss_mib"] <= TARGET["peak_gib"] * 1024 and ex["wall_s"] <= TARGET["wall_s"])
    return row


# -- tables and BENCHMARKS.md ------------------------------------------------------------------------

def _f(v: Any, fmt: str) -> str:
    return "—" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)


def _verdict(v: bool | None) -> str:
    return "—" if v is None else ("met" if v else "MISSED")


def tables(data: dict) -> list[str]:
    """The results as Markdown tables (also printed)."""
    out: list[str] = []
    if data.get("textured"):
        out += ["| dataset | held-out views | volume PSNR dB | textured mesh PSNR dB | gap dB | mask IoU | faces | "
                "texture | export s | peak MiB | target |", "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in data["textured"]:
            e = r["export"]
            out.append(f"| {r['dataset']} | {r.get('views', '—')} | {_f(r.get('psnr_volume'), '.2f')} | "
                       f"{_f(r.get('psnr_textured'), '.2f')} | {_f(r.get('psnr_gap'), '.2f')} | "
                       f"{_f(r.get('mask_iou'), '.3f')} | {_f(e.get('faces'), 'd')} | {_f(e.get('texture_size'), 'd')}² | "
                       f"{_f(e.get('wall_s'), '.0f')} | {_f(e.get('peak_rss_mib'), '.0f')} | "
                       f"{_verdict(r.get('target_met')) if 'error' not in r else 'error: ' + str(r['error'])[:80]} |")
        out.append("")
    if data.get("floaters"):
        out += ["| dataset | mesh | components | accuracy % | completeness % | Chamfer-L1 % | F@1% | faces | target |",
                "|---|---|---|---|---|---|---|---|---|"]
        for r in data["floaters"]:
            for k, label in (("before", "as meshed"), ("after", "visible_only, min_component_frac "
                                                                f"{r['min_component_frac']:g}")):
                m = r.get(k) or {}
                out.append(f"| {r['dataset']} | {label} | {_f(m.get('components'), '.0f')} | "
                           f"{_f(None if m.get('accuracy_frac') is None else 100 * m['accuracy_frac'], '.3f')} | "
                           f"{_f(None if m.get('completeness_frac') is None else 100 * m['completeness_frac'], '.3f')} | "
                           f"{_f(None if m.get('chamfer_l1_frac') is None else 100 * m['chamfer_l1_frac'], '.3f')} | "
                           f"{_f(m.get('fscore'), '.3f')} | {_f(m.get('faces'), '.0f')} | "
                           + (_verdict(r.get("target_met")) + (f" (accuracy {100 * r['accuracy_rise']:+.1f}%)"
                              if r.get("accuracy_rise") is not None else "") if k == "after" else "") + " |")
        out.append("")
    if data.get("resolution"):
        out += ["| dataset | resolution | export wall s | meshing s | peak MiB | faces | target |",
                "|---|---|---|---|---|---|---|"]
        for r in data["resolution"]:
            out.append(f"| {r['dataset']} | {r['resolution']}³ | {_f(r.get('wall_s'), '.1f')} | "
                       f"{_f(r.get('mesh_seconds'), '.1f')} | {_f(r.get('peak_rss_mib'), '.0f')} | "
                       f"{_f(r.get('faces'), 'd')} | {_verdict(r.get('target_met'))} |")
        out.append("")
    return out


def section(data: dict | None) -> list[str]:
    """The BENCHMARKS.md section: the method, and ``data``'s results ("not yet run" without any)."""
    method = ("A finished run exported without training again (`task=export run=<run>`). **Textured**: the cow "
              "(`dataset=mesh_views`, VTK views of the shared `cow.obj`) and lego (128²), each a default "
              "`task=fit_images` run stopped after the same training time (`task.train.keep_checkpoint=weights`, no "
              "GIFs), exported with the defaults (256³, a 1024² texture baked from the colour net); the exported "
              "`textured.glb`, read back by trimesh with its texture, is rendered by VTK unlit from the dataset's "
              "held-out cameras exactly (intrinsics and OpenCV → VTK pose as the mesh views are rendered, "
              "supersampled 3×, on the dataset's background) and scored by the project's PSNR against those views, "
              "beside the volume renderer's held-out PSNR of the same run. **Floaters**: the torus over a textured "
              "sky without masks (`torus_sky`), exported as meshed and with `task.clean.visible_only=true "
              "task.clean.min_component_frac=…`, each mesh scored against the exact torus (the truth used only for "
              "scoring). **Resolution**: the lego run exported at 256³, 512³ and 1024³ (texture off), each its own "
              "process: wall time and the process's peak resident memory (`ru_maxrss`).")
    out, ran = section_frame(MD_HEADING, method, "bench-export", "bench_export.py", "benchmarks/results/export.json", TARGETS, data, PARTS)
    if not ran:
        return out
    meta = data.get("meta", {})
    out += [f"{meta.get('time', '')}, CPU {meta.get('cpu', '?')}, {meta.get('threads', '?')} threads, "
            f"{_f(meta.get('seconds'), 'g')} s of training per fit.", ""]
    return out + tables(data)


def write_section(md: Path, data: dict | None) -> None:
    """Put :func:`section` into ``md`` in place of an earlier one, else at the end."""
    write_md_section(md, MD_HEADING, section(data))


# -- main ------------------------------------------------------------------------------------------

def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", default=",".join(PARTS), help="parts to run, of " + ",".join(PARTS))
    ap.add_argument("--seconds", type=float, default=600.0, help="training seconds of each fit (task.train.max_seconds)")
    ap.add_argument("--datasets", default="cow,lego", help="the textured part's datasets, of cow,lego")
    ap.add_argument("--floaters-dataset", default="torus_sky",
                    help=f"the floaters part's datasets, comma-separated, of {','.join(sorted(DATASETS))} "
                    "(torus_sky_no_match: torus_sky without the background-match term, which keeps floaters)")
    ap.add_argument("--resolution-dataset", default="lego", choices=sorted(DATASETS))
    ap.add_argument("--resolutions", default="256,512,1024", help="the resolution part's task.resolution values")
    ap.add_argument("--min-component-frac", type=float, default=0.05,
                    help="the cleaned export's task.clean.min_component_frac")
    ap.add_argument("--supersample", type=int, default=3, help="VTK sub-samples per pixel side of the mesh renders")
    ap.add_argument("--n-samples", type=int, default=50000, help="surface samples of the floaters' scoring")
    ap.add_argument("--fit-extra", default="", help="extra overrides of every fit, ';'-separated; "
                    "'<dataset>:<override>' for one dataset only")
    ap.add_argument("--export-extra", default="", help="extra overrides of every export, ';'-separated")
    ap.add_argument("--work", type=Path, default=DEFAULT_WORK, help="the fits and their exports")
    ap.add_argument("--reuse-fits", action="store_true", help="export the completed fits of the same overrides "
                    "already under --work instead of training them again")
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
    if bad or not parts:
        ap.error(f"--only: unknown {bad}; expected some of {','.join(PARTS)}")
    floater_sets = [d for d in args.floaters_dataset.split(",") if d]
    if not floater_sets or any(d not in DATASETS for d in floater_sets):
        ap.error(f"--floaters-dataset: expected some of {','.join(sorted(DATASETS))}, got {args.floaters_dataset!r}")
    datasets = [d for d in args.datasets.split(",") if d]
    if any(d not in ("cow", "lego") for d in datasets):
        ap.error(f"--datasets: expected some of cow,lego, got {args.datasets!r}")
    try:
        resolutions = [int(x) for x in args.resolutions.split(",") if x]
    except ValueError:
        ap.error(f"--resolutions: integers, comma-separated, got {args.resolutions!r}")
    fit_extra = [e for e in args.fit_extra.split(";") if e]
    ex_extra = [e for e in args.export_extra.split(";") if e]
    work = args.work.resolve()
    fits: dict[str, dict] = {}

    def fitted(ds: str) -> dict | None:
        if ds not in fits:
            fits[ds] = fit(ds, args.seconds, work, fit_extra, args.reuse_fits)
            r = fits[ds]
            print(f"    {ds}: {r['status']}, {r['steps']} steps, PSNR {_f(r['psnr'], '.2f')}, {r['wall_s']:.0f} s"
                  + (f"  error: {r['error'][:300]}" if r["error"] else ""), file=sys.stderr, flush=True)
        return fits[ds] if fits[ds]["status"] == "completed" else None

    def unfit(ds: str) -> dict:  # a part's row for a dataset whose fit failed
        return {"dataset": ds, "run_dir": fits[ds]["run_dir"], "error": fits[ds]["error"]}

    def run_export(f: dict, name: str, ov: list[str]) -> dict:
        print(f"  export {name}", file=sys.stderr, flush=True)
        ex = export(Path(f["run_dir"]), [*ex_extra, *ov], work / "logs" / f"export_{name}.log")
        print(f"    {ex['status']}, {ex['wall_s']:.1f} s, peak {ex['peak_rss_mib']:.0f} MiB"
              + (f"  error: {str(ex['error'])[:300]}" if ex["error"] else ""), file=sys.stderr, flush=True)
        return ex

    new: dict[str, list[dict]] = {}
    failed = False
    if "textured" in parts:
        new["textured"] = []
        for ds in datasets:
            f = fitted(ds)
            if f is None:
                new["textured"].append(unfit(ds))
                failed = True
                continue
            row = textured_row(ds, f, run_export(f, f"textured_{ds}", []), args.supersample, work)
            failed |= "error" in row
            new["textured"].append(row)
    if "floaters" in parts:
        new["floaters"] = []
        for ds in floater_sets:
            f = fitted(ds)
            if f is None:
                new["floaters"].append(unfit(ds))
                failed = True
                continue
            off = ["task.texture.enabled=false"]
            plain = run_export(f, f"floaters_{ds}_plain", off)
            cleaned = run_export(f, f"floaters_{ds}_clean", off + ["task.clean.visible_only=true",
                                                                     f"task.clean.min_component_frac={args.min_component_frac:g}"])
            row = floaters_row(ds, f, plain, cleaned, args.min_component_frac, args.n_samples)
            failed |= "error" in row
            new["floaters"].append(row)
    if "resolution" in parts:
        ds = args.resolution_dataset
        f = fitted(ds)
        new["resolution"] = []
        if f is None:
            failed = True
        for r in resolutions if f is not None else []:
            ex = run_export(f, f"resolution_{ds}_{r}", ["task.texture.enabled=false", f"task.resolution={r}"])
            failed |= ex["status"] != "completed"
            new["resolution"].append(resolution_row(ds, r, ex))
    old: dict = {}
    if args.out.is_file():
        try:
            old = json.loads(args.out.read_text())
        except (json.JSONDecodeError, OSError):
            old = {}
    meta = machine_meta("export", TARGETS)
    meta.update(cpu=cpu_model(), seconds=args.seconds, fit=FIT, fit_extra=fit_extra, export_extra=ex_extra,
                min_component_frac=args.min_component_frac, supersample=args.supersample, parts=parts)
    data = {"meta": meta, "fits": [*(r for r in old.get("fits", []) if r["dataset"] not in fits), *fits.values()],
            **{p: new.get(p, old.get(p, [])) for p in PARTS}}
    if "floaters" in new:  # a dataset's row replaces its own; the others' stay
        data["floaters"] = [*(r for r in old.get("floaters", []) if r.get("dataset") not in floater_sets),
                            *new["floaters"]]
    data["targets_met"] = {p: [r.get("target_met") for r in data[p] if r.get("target_met") is not None]
                           for p in PARTS}
    atomic_write_json(args.out, data)
    print("\nExport of a finished run (issue 33)")
    for line in tables(data):
        print(line)
    print("targets:", "; ".join(TARGETS.values()))
    print(f"\nwrote {args.out}")
    if args.md is not None:
        write_section(args.md, data)
        print(f"wrote the section into {args.md}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
