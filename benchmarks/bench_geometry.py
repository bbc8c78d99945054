"""Benchmark of reconstructed geometry: surface error against training time, on meshes this project
did not render itself.

Views of meshes rendered off-screen by VTK (``dataset=mesh_views``: Phong shading with a specular
term, 60 training views of 128² on a Fibonacci sphere, 10 held out): the shared cow, a hex nut
(flat faces, sharp edges, a hole: ``procedural:hex_nut``) and an aircraft whose wings and tail are
plates about 1% of the diagonal thick (``procedural:plane``); and the analytic torus from 100 views
of the project's own tracer (its exact SDF as ground truth). Each case is a run of the task
(``python -m sdfrecon``; ``benchmarks/common.py``), which evaluates at each mark (training time,
evaluation excluded) by meshing the SDF (marching cubes at ``--resolution``) and scoring it into
its ``metrics.jsonl``: Chamfer-L1, accuracy and completeness (% of the bounding-box diagonal), F-score at 0.5% and 1%,
normal consistency, connected components, and held-out PSNR.

Settings (each a set of overrides of ``task=fit_images``; rows of one run, so they compare as
ratios): ``default`` (the project's recipe), ``baseline`` (the recipe before the geometry work:
autograd eikonal, no curvature term, rays uniform over the pixels, occupancy that may starve a ray),
and one ablation per switch (``no_numerical``, ``no_curvature``, ``no_hit_rays``,
``no_starve_guard``): the default with that switch alone turned off. Every case is also meshed at
the zero level at each mark, from the same fit: the rows ``zero_level`` (of ``default``) and
``<setting>_zero_level``, the ablation of ``task.mesh.level=auto`` (the level whose silhouettes
match the training masks, :mod:`sdfrecon.geometry.silhouette_level`).

    python benchmarks/bench_geometry.py --out benchmarks/results/geometry.json    (make bench-geometry)
    python benchmarks/bench_geometry.py --datasets hex_nut --settings default,no_curvature --marks 60,120

The points part (``points:<mesh>``, issue 15): ``task=fit_points`` on 5,000 points sampled on the
cow, the nut, the plane and the stool of thin rods (``procedural:rods``), with their normals
(``default``) and without (``raw``, a raw scan), scored against the mesh at 10/30/60 s; its settings
(``--points-settings``) switch one part of the recipe off each (``POINT_SETTINGS``).

    python benchmarks/bench_geometry.py --datasets points:plane,points:rods --points-settings default,raw

The scan part (``scan:<mesh>``, issue 37): ``task=fit_points dataset=scan`` on simulated depth scans
of the same four meshes (6 sensors over the sphere, 128² depth images, noise along the ray 0.2% of
the diagonal, each point's sensor origin in the .ply), scored against the whole mesh at 30/60 s
with the plates' thickness against the truth's (:mod:`sdfrecon.evaluation.thickness`) and the
share of the mesh no sensor saw; its settings (``--scan-settings``, ``SCAN_SETTINGS``) vary the
views and the noise, drop the origins from the file (``bare``) or switch one use of them off. The
runs are kept under ``--work``; ``geometry_scans.png`` shows each mesh beside its truth.

    python benchmarks/bench_geometry.py --datasets scan:plane,scan:rods,scan:cow,scan:hex_nut --scan-settings default,bare

The scan fit's defaults are tuned on other shapes: ``scan:<name>`` for the dev half of the robust
benchmark's generated shapes (``SCAN_DEV``: thin rods, plates, knots, many parts, a small body,
a holed slab, a deep container, and two bodies with plates cantilevered from them, ``winged_80/82``, made
for the scan set alone; written once under ``runs/bench-geometry/dev-shapes``); the four meshes above are the test set.

    python benchmarks/bench_geometry.py --datasets scan:thin_rods_10,scan:thin_plates_20 --scan-settings hemisphere

Results: ``results[]`` as in volsdf.json (``dataset``, ``setting``, ``overrides``, ``evals[]`` with
``seconds``, ``steps``, ``psnr``, ``chamfer_l1_frac``, ``accuracy_frac``, ``completeness_frac``,
``fscore``, ``fscore_05``, ``normal_consistency``, ``components``), merged into ``--out`` by
(dataset, setting) so that parts may be run separately; the points part of the benchmark adds rows
with ``dataset = points:<mesh>``.
"""
from __future__ import annotations

import argparse
import datetime
import json
import resource
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_points import run_case as run_points_case  # noqa: E402
from bench_volsdf import run_case  # noqa: E402
from common import machine_meta  # noqa: E402
from sdfrecon.records.atomic import atomic_write_json  # noqa: E402

SHARED = ROOT.parent / "shared" / "data"
DATASETS = {
    "cow": ["dataset=mesh_views", f"dataset.path={SHARED / 'cow.obj'}"],
    "hex_nut": ["dataset=mesh_views", "dataset.path=procedural:hex_nut"],
    "plane": ["dataset=mesh_views", "dataset.path=procedural:plane"],
    "rods": ["dataset=mesh_views", "dataset.path=procedural:rods"],
    # 100 training views (+10 held out) of 64², the project's own tracer (as bench-volsdf's torus100)
    "torus100": ["dataset=synthetic", "scene=torus", "dataset.camera.n_views=110", "dataset.eval_views=10"],
    # no true surface: the images must not get worse for the geometry (held-out PSNR only)
    "lego": ["dataset=lego"],
    # the torus over a textured environment, without masks: the learned directional background
    # (model.background.kind=auto) must explain what the masks no longer separate (issue 16)
    "torus_sky": ["dataset=synthetic", "scene=torus", "dataset.camera.n_views=110", "dataset.eval_views=10",
                  "dataset.environment=sky", "dataset.use_masks=false"],
}
# the points part (issue 15): task=fit_points on points sampled on the same meshes (5,000 for
# training with their normals, 5,000 held out), scored against the mesh
POINTS = {
    "points:cow": [f"dataset.path={SHARED / 'cow.obj'}"],
    "points:hex_nut": ["dataset.path=procedural:hex_nut"],
    "points:plane": ["dataset.path=procedural:plane"],
    "points:rods": ["dataset.path=procedural:rods"],
}
for _k, _v in POINTS.items():
    DATASETS[_k] = ["task=fit_points", "dataset=mesh"] + _v
# the scan part (issue 37): task=fit_points on simulated depth scans of the same meshes
# (dataset=scan: VTK depth buffers, noise along the ray, each point's sensor origin in the .ply),
# scored against the whole mesh (what no sensor saw counts against completeness)
SCANS = {
    "scan:cow": [f"dataset.path={SHARED / 'cow.obj'}", "dataset.up=[0,1,0]"],
    "scan:hex_nut": ["dataset.path=procedural:hex_nut"],
    "scan:plane": ["dataset.path=procedural:plane"],
    "scan:rods": ["dataset.path=procedural:rods"],
}
# the dev shapes the scan fit's defaults are tuned on (the robust benchmark's dev half and its EXTRA_DEV, even seeds:
# benchmarks/robust_shapes.py); the four above are the held-out test set, reported, never tuned on
SCAN_DEV = ("thin_rods_10", "thin_rods_12", "thin_plates_20", "tubes_knots_30", "multi_part_40", "small_offcentre_50",
            "genus_60", "deep_concave_70", "winged_80", "winged_82")
DEV_SHAPES = ROOT / "runs" / "bench-geometry" / "dev-shapes"
for _n in SCAN_DEV:
    SCANS[f"scan:{_n}"] = [f"dataset.path={DEV_SHAPES / (_n + '.ply')}"]
for _k, _v in SCANS.items():
    DATASETS[_k] = ["task=fit_points", "dataset=scan"] + _v


def ensure_dev_shape(ds: str) -> None:
    """Write the mesh of a dev scan shape (``scan:<robust shape>``) where its dataset reads it, once."""
    name = ds.split(":", 1)[1]
    path = DEV_SHAPES / f"{name}.ply"
    if name in SCAN_DEV and not path.is_file():
        from robust_shapes import build

        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.ply")
        build(name).mesh.save_ply(tmp)
        tmp.replace(path)
MARKS = {**{k: "10,30,60" for k in POINTS}, **{k: "30,60" for k in SCANS}, "cow": "60,120,300,600", "hex_nut": "60,120,300,600", "plane": "60,120,300,600",
         "rods": "60,120,300,600", "torus100": "60,120,300", "lego": "60,300,600",
         "torus_sky": "60,120,300,600"}
# the recipe before this benchmark's regularisers, and each regulariser switched off alone
SETTINGS = {
    "default": [],
    "baseline": ["task.train.gradient=autograd", "task.train.weights.curvature=0", "task.train.hit_fraction=null",
                 "renderer.occupancy.never_starve=false"],
    "no_numerical": ["task.train.gradient=autograd"],
    "no_curvature": ["task.train.weights.curvature=0"],
    "no_hit_rays": ["task.train.hit_fraction=null"],
    "no_starve_guard": ["renderer.occupancy.never_starve=false"],
    # a floor of half the batch from hit rays (the default is a quarter): extra draws on the
    # torus, the nut and lego too, whose steps then cost about twice as much
    "hit0.5": ["task.train.hit_fraction=0.5"],
    "no_curvature_hit0.5": ["task.train.weights.curvature=0", "task.train.hit_fraction=0.5"],
    # the curvature term held constant (the default decays it from step 200 to 0 at step 2500):
    # it costs lego's fine detail several dB
    "curvature_constant": ["task.train.curvature_decay=null"],
    # the curvature term faded out by step 1200 (the default until 2026-12-15; now by 2500): lego
    # 28.76 dB at 600 s against 27.90, the nut's NC 0.966 against 0.973
    "decay1200": ["task.train.curvature_decay=[200,1200]"],
    # faded out by step 4000: the nut's NC 0.977 at 600 s (ad hoc, one run), but lego 26.34 dB
    "curvature_long": ["task.train.curvature_decay=[200,4000]"],
    # closed bubbles inside the solid left in the mesh (the default meshes them solid)
    "no_fill_cavities": ["task.mesh.fill_cavities=false"],
    # NeuS's density in place of VolSDF's: its opacity along a ray that grazes the surface is ½
    # exactly at the zero level, where VolSDF's Laplace tail puts the rendered silhouette about
    # 2–3 β outside it (the images then pull the surface inward by as much); on the nut's flat sides
    # VolSDF leaves the zero level 0.024 inside, NeuS within 0.0024 (600 s: 0.274%, NC 0.978; 2026-12-24)
    "neus": ["model/density=neus"],
    # no masks (torus_sky): without the background-match term, a surface painted the learned
    # background's colour (the torus's hole filled, the starting sphere's underside) costs nothing
    "no_background_match": ["task.train.weights.background_match=0"],
    # the colour's view dependence from step 0 (the default lets it in over schedule steps 1500-2500):
    # on the hex nut at 600 s, 0.421% and F@1% 0.956 against 0.551% and 0.815 (2026-12-24)
    "no_view_ramp": ["task.train.view_ramp=null"],
    # the ramp over steps 750-1250, half as late
    "view_ramp_750": ["task.train.view_ramp=[750,1250]"],
    # the mask term on every pixel (the default skips those within one pixel of a coverage edge)
    "mask_edge_0": ["task.train.mask_edge_px=0"],
    # the first layer's weights on the embedded direction started at zero (the ramp then lets in no
    # random view signal): the nut at 600 s 0.525%, NC 0.9686, no better than the default (2026-12-24)
    "view_init_zero": ["model.color.view_init=zero"],
    # the recipe of 2026-12-23: no colour triplane, 32 coarse samples, the view direction from step 0
    "recipe_1223": ["task.train.view_ramp=null", "model.color.plane_resolution=0", "renderer.n_coarse=32"],
}
# settings of the points part: the default recipe uses the normals the input has; ``raw`` drops
# them (a raw scan); ablations switch one part of the recipe off
POINT_SETTINGS = {
    "default": [],
    "raw": ["dataset.use_normals=false"],
    # the recipe before 2026-12-25: the SDF MLP alone (no grid of offsets), every component kept
    "mlp": ["model.sdf.residual_resolution=0", "task.mesh.min_points=0"],
    "raw_mlp": ["dataset.use_normals=false", "model.sdf.residual_resolution=0", "task.mesh.min_points=0"],
    # the recipe before issue 15: the normals the input has left unused, no free-space term, the
    # eikonal weight constant, no carving, the mesh at 256³, 1024 + 1024 off-surface samples
    "baseline": ["task.train.weights.normal=0", "task.train.weights.free_space=0", "task.train.eikonal_raw=null",
                 "task.train.carve.clearance=0", "task.mesh.cells_across=0", "task.train.n_uniform=1024",
                 "task.train.n_near=1024"],
    "no_normal_term": ["task.train.weights.normal=0"],
    "no_free_space": ["task.train.weights.free_space=0"],
    "raw_no_free_space": ["dataset.use_normals=false", "task.train.weights.free_space=0"],
    "raw_constant_eikonal": ["dataset.use_normals=false", "task.train.eikonal_raw=null"],
    # encodings that can represent thin detail: the dense multi-resolution grids of fit_images
    # (more uniform samples: every grid cell of free space needs a gradient now and then)
    "grid": ["model/sdf=grid", "task.train.n_uniform=4096"],
    "raw_grid": ["dataset.use_normals=false", "model/sdf=grid", "task.train.n_uniform=4096"],
    # a curvature penalty (mean |Δf| near the surface) for flat faces
    "curvature": ["task.train.weights.curvature=1e-3"],
    # occupancy carving off (free space connected to the box's boundary is outside: the free-space
    # term is signed there)
    "no_carve": ["task.train.carve.clearance=0"],
    "raw_no_carve": ["dataset.use_normals=false", "task.train.carve.clearance=0"],
    # the final mesh at 256³ whatever the thinnest part
    "fixed_resolution": ["task.mesh.cells_across=0"],
    "raw_fixed_resolution": ["dataset.use_normals=false", "task.mesh.cells_across=0"],
    # sign-agnostic distance regression (SAL) on the near samples, for raw scans
    "raw_unsigned": ["dataset.use_normals=false", "task.train.weights.unsigned=1"],
}
# settings of the scan part: `default` is 6 depth images over the whole sphere at noise 0.2% of
# the diagonal (the target rows); the sweeps vary the views and the noise; `bare` writes the
# same scan without origins (x y z only, as many scanners export: the fit cannot use the rays);
# the ablations switch one use of the origins off; `hemisphere` puts the 6 sensors above the
# horizon only (nothing underneath is seen)
SCAN_SETTINGS = {
    "default": [],
    "v6_n0.1": ["dataset.noise=0.001"],
    "v6_n0.3": ["dataset.noise=0.003"],
    "v12_n0.1": ["dataset.camera.n_views=12", "dataset.noise=0.001"],
    "v12_n0.3": ["dataset.camera.n_views=12", "dataset.noise=0.003"],
    "bare": ["dataset.origins=false", "dataset.format=xyz"],
    "hemisphere": ["dataset.camera.min_elevation_deg=0"],
    "hemisphere_bare": ["dataset.camera.min_elevation_deg=0", "dataset.origins=false", "dataset.format=xyz"],
}
# the ablations, on the upper hemisphere (one-sided plates: where the origins matter)
_ALL = ["task.train.scan.block_hidden=true", "task.train.scan.hidden_enclosed=0", "task.train.scan.bound_depth=0"]
for _name, _ov in {"no_orient": ["task.train.scan.orient_normals=false"],
                   "no_rays": ["task.train.scan.ray_samples=0"],
                   "no_behind": ["task.train.scan.behind_samples=0"],
                   "no_carve_rays": ["task.train.scan.carve_rays=false"],
                   "origins_unused": ["task.train.scan=null"],
                   # the bound on the view segments capped at 2 reaches (the sign is all a segment is sure of)
                   "ray_cap2": ["task.train.scan.ray_cap=2.0"],
                   "ray_cap4": ["task.train.scan.ray_cap=4.0"],
                   # the bound behind the points signed by the crossed voxels alone, nothing elsewhere
                   "behind_rays": ["task.train.scan.behind_sign=rays", "task.train.scan.behind_unsigned=false"],
                   # every estimated normal used and the eikonal held (the recipe before 2026-12-24)
                   "all_normals": ["task.train.scan.normals_min_planarity=0", "task.train.scan.normals_min_cos=0",
                                   "task.train.scan.hold_eikonal_share=0"],
                   # the two halves of all_normals: the eikonal held whenever normals are estimated
                   # (not only where half of them are trusted), and every estimated normal trusted
                   "hold_eikonal": ["task.train.scan.hold_eikonal_share=0"],
                   "trust_all_normals": ["task.train.scan.normals_min_planarity=0", "task.train.scan.normals_min_cos=0"],
                   # the SDF MLP given 4 harmonic frequencies of the point (NeRF's positional encoding)
                   "pe4": ["model.sdf.n_frequencies=4"],
                   # the recipe before 2026-12-25: the SDF MLP alone (no grid of offsets) and every component kept
                   "mlp": ["model.sdf.residual_resolution=0", "task.mesh.min_points=0"],
                   # the plain flood: no hidden voxel walls it (task.train.scan.block_hidden=false, the
                   # default before 2026-12-25's enclosed walls)
                   "flood": ["task.train.scan.block_hidden=false"],
                   # the enclosed walls with the free-space bound in all of them (bound_depth=0)
                   "block_hidden_bounded": ["task.train.scan.bound_depth=0"],
                   # the bound kept in the walls within the clearance of the data (lifted only beyond it),
                   # or kept there except next to a wall beyond the clearance (a solid's inside)
                   "near_bounded": ["task.train.scan.near_walls=bounded"],
                   "near_shadow": ["task.train.scan.near_walls=shadow"],
                   # ... or only that layer of walls over an open shadow keeps it (the band lifted)
                   "near_layer": ["task.train.scan.near_walls=layer"],
                   # the enclosed walls kept to 0.6 of the 26 rays (default 0.5), or to the voxels that 2 of
                   # their 13 lines meet both ways (a solid's seen sides face each other; a wedge beside a body not)
                   "enclosed0.6": ["task.train.scan.hidden_enclosed=0.6"],
                   "pairs2": ["task.train.scan.hidden_pairs=2"],
                   # the bound in the hidden voxels left unwalled (a plate's open shadow) at most 4 reaches
                   "cap4": ["task.train.scan.shadow_cap=4.0"],
                   # a plate's thickness read off its rim and the space past it outside (the term rim)
                   "rim": ["task.train.scan.rim_thickness=true"],
                   # the carving (walls, flood, band) on a 128³ grid instead of 64³
                   "carve128": ["task.train.carve.resolution=128"],
                   # ... and in none of them (hidden_bound=false)
                   "block_hidden_enclosed_unbound": ["task.train.scan.hidden_bound=false"],
                   # every hidden voxel walls the flood, the bound in all of them (measured before hidden_enclosed)
                   "block_hidden_all": _ALL,
                   # with every hidden voxel a wall: a sensor's missing returns unknown within 2 or 8 pixels of a
                   # return (default 4); no free-space bound in the hidden voxels; the hidden voxels eroded by 2
                   "block_hidden_unknown2": _ALL + ["task.train.scan.unknown_pixels=2"],
                   "block_hidden_unknown8": _ALL + ["task.train.scan.unknown_pixels=8"],
                   "block_hidden_unbound": _ALL + ["task.train.scan.hidden_bound=false"],
                   "block_hidden_erode2": _ALL + ["task.train.scan.hidden_erode=2"]}.items():
    SCAN_SETTINGS[f"hemisphere_{_name}"] = SCAN_SETTINGS["hemisphere"] + _ov
for _name in ("all_normals", "ray_cap2", "ray_cap4", "hold_eikonal", "trust_all_normals", "pe4", "mlp",
              "flood", "block_hidden_bounded", "block_hidden_all", "block_hidden_enclosed_unbound", "near_bounded", "near_shadow", "near_layer",
              "enclosed0.6", "pairs2", "cap4", "carve128", "rim"):  # over the sphere too
    SCAN_SETTINGS[_name] = SCAN_SETTINGS[f"hemisphere_{_name}"][1:]
TARGETS = {
    "cow": "at 600 s: Chamfer-L1 ≤ 0.4% of the diagonal, F@1% ≥ 0.90, NC ≥ 0.97, 1 component",
    "hex_nut": "flat faces: NC ≥ 0.97",
    "plane": "thin parts reconstructed: F@1% ≥ 0.8, never empty",
    "torus100": "Chamfer-L1 ≤ 0.25% at 300 s",
    "lego": "held-out PSNR ≥ 27.5 dB at 600 s (128², 90 views)",
    "torus_sky": "unmasked, over a textured background: Chamfer-L1 ≤ 1% at 600 s",
    "points:plane": "thin plates, at 60 s: accuracy ≤ 0.5%, F@1% ≥ 0.9",
    "points:rods": "thin rods, at 60 s: F@1% ≥ 0.85",
    "points:hex_nut": "flat faces, at 60 s: NC ≥ 0.97",
    "points:cow": "F@1% ≥ 0.95, 1 component",
    "scan:plane": "6 views, noise 0.2%, at 60 s: accuracy ≤ 0.3%, F@1% ≥ 0.9, plates ≤ 1.5× thick",
    "scan:rods": "6 views, noise 0.2%, at 60 s: F@1% ≥ 0.9",
    "scan:cow": "6 views, noise 0.2%, at 60 s: Chamfer-L1 ≤ 0.4%, NC ≥ 0.95, 1 component",
    "scan:hex_nut": "6 views, noise 0.2%, at 60 s: Chamfer-L1 ≤ 0.4%, NC ≥ 0.95, 1 component",
}
KEYS = ("psnr", "chamfer_l1_frac", "accuracy_frac", "completeness_frac", "fscore", "fscore_05",
        "normal_consistency", "components", "plate_thickness_ratio", "unseen_area_frac")


def zero_level_name(setting: str) -> str:
    """The row of ``setting``'s fit meshed at the zero level (``task.mesh.level=0``)."""
    return "zero_level" if setting == "default" else f"{setting}_zero_level"


def _pct(v: float | None, digits: int = 3) -> str:
    return "—" if v is None else f"{100 * v:.{digits}f}"


def _num(v: float | None, fmt: str) -> str:
    return "—" if v is None else format(v, fmt)


def table(results: list[dict]) -> list[str]:
    """The results as text rows (one per evaluation)."""
    hdr = ("dataset", "setting", "train s", "steps", "PSNR", "CD-L1 %", "acc %", "comp %", "F@0.5%", "F@1%",
           "NC", "comp.", "plate ×", "unseen %")
    rows = [" | ".join(f"{h:>10}" for h in hdr)]
    for r in results:
        for e in r["evals"]:
            rows.append(" | ".join(f"{c:>10}" for c in (
                r["dataset"], r["setting"], f"{e['seconds']:.0f}", str(e["steps"]), _num(e.get("psnr"), ".2f"),
                _pct(e.get("chamfer_l1_frac")), _pct(e.get("accuracy_frac")), _pct(e.get("completeness_frac")),
                _num(e.get("fscore_05"), ".3f"), _num(e.get("fscore"), ".3f"),
                _num(e.get("normal_consistency"), ".4f"), _num(e.get("components"), ".0f"),
                _num(e.get("plate_thickness_ratio"), ".2f"), _pct(e.get("unseen_area_frac"), 1))))
    return rows


def merge(path: Path, new: list[dict]) -> list[dict]:
    """The rows of ``path`` (if any) with ``new`` replacing those of the same (dataset, setting)."""
    old: list[dict] = []
    if path.is_file():
        try:
            old = json.loads(path.read_text()).get("results", [])
        except (json.JSONDecodeError, OSError):
            old = []
    keys = {(r["dataset"], r["setting"]) for r in new}
    return [r for r in old if (r["dataset"], r["setting"]) not in keys] + new


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/geometry.json"))
    ap.add_argument("--datasets", default="cow,hex_nut,plane,torus100", help="of " + ",".join(DATASETS))
    ap.add_argument("--settings", default="default", help="of " + ",".join(SETTINGS))
    ap.add_argument("--points-settings", default="default,raw", help="for the points:* datasets, of "
                    + ",".join(POINT_SETTINGS))
    ap.add_argument("--scan-settings", default="default,bare", help="for the scan:* datasets, of "
                    + ",".join(SCAN_SETTINGS))
    ap.add_argument("--work", default=str(ROOT / "runs/bench-geometry"),
                    help="where the scan rows' runs are kept (their meshes make the contact sheet)")
    ap.add_argument("--marks", default=None, help="training seconds at which to evaluate (default per dataset: "
                    + "; ".join(f"{k} {v}" for k, v in MARKS.items()) + ")")
    ap.add_argument("--resolution", type=int, default=None,
                    help="marching-cubes resolution of each evaluation (default: 256 for images; for points "
                    "the task's, raised to resolve the thinnest part)")
    ap.add_argument("--extra", default="", help="extra Hydra overrides for every case, ';'-separated")
    ap.add_argument("--no-merge", action="store_true", help="replace --out instead of merging into it")
    ap.add_argument("--save-meshes", default=None, metavar="DIR",
                    help="write each evaluation's mesh to DIR/<dataset>_<setting>_<mark>s.ply")
    args = ap.parse_args(argv)
    extra = [e for e in args.extra.split(";") if e]
    bad = [x for x in args.datasets.split(",") if x not in DATASETS]
    if bad:
        ap.error(f"--datasets: unknown {bad}; expected some of {sorted(DATASETS)}")
    results = []
    for ds in args.datasets.split(","):
        marks = [float(x) for x in (args.marks or MARKS[ds]).split(",")]
        scan = ds in SCANS
        if scan:
            ensure_dev_shape(ds)
        points = ds in POINTS or scan
        settings = SCAN_SETTINGS if scan else POINT_SETTINGS if points else SETTINGS
        names = args.scan_settings if scan else args.points_settings if points else args.settings
        for st in names.split(","):
            if st not in settings:
                ap.error(f"{ds}: unknown setting {st!r}; expected one of {sorted(settings)}")
            mesh = None
            if points:
                ov = DATASETS[ds] + settings[st] + extra
                print(f"  {ds} / {st}: {' '.join(ov)}", file=sys.stderr, flush=True)
                work = Path(args.work) / f"{ds.replace(':', '_')}_{st}" if scan else None
                if work is not None:
                    shutil.rmtree(work, ignore_errors=True)
                evals = [{"psnr": None, **e} for e in run_points_case(ov, marks, args.resolution, work)]  # no images
                if work is not None and (work / "case" / "mesh.ply").is_file():
                    mesh = str(work / "case" / "mesh.ply")
            else:
                ov = ["task=fit_images"] + DATASETS[ds] + settings[st] + extra
                print(f"  {ds} / {st}: {' '.join(ov)}", file=sys.stderr, flush=True)
                prefix = None if args.save_meshes is None else Path(args.save_meshes) / f"{ds}_{st}"
                # the same fit meshed at the zero level too: task.mesh.level's ablation, free of
                # the spread between runs of one case
                zero = not any(o.startswith("task.mesh.level=") for o in ov)
                evals = run_case(ov, marks, True, args.resolution or 256, None, prefix, zero_level=zero)
                if zero and any(e["at_zero_level"].get("chamfer_l1_frac") is not None for e in evals):
                    results.append({"dataset": ds, "setting": zero_level_name(st), "overrides": ov + ["task.mesh.level=0"],
                                    "measured": datetime.date.today().isoformat(), "same_fit_as": st,
                                    "evals": [{**{k: v for k, v in e.items() if k != "at_zero_level"},
                                               **e["at_zero_level"]} for e in evals]})
                for e in evals:
                    e.pop("at_zero_level", None)
            results.append({"dataset": ds, "setting": st, "overrides": ov,
                            "measured": datetime.date.today().isoformat(),  # rows merge across runs
                            "evals": [{k: v for k, v in e.items()} for e in evals], **({"mesh": mesh} if mesh else {})})
    print("\nGeometry from images: surface error against training time (evaluation excluded)")
    for line in table(results):
        print(line)
    print("targets:", "; ".join(f"{k}: {v}" for k, v in TARGETS.items()))
    out = Path(args.out)
    merged = results if args.no_merge else merge(out, results)
    meta = machine_meta("geometry", TARGETS)
    meta["peak_rss_mib"] = max(resource.getrusage(w).ru_maxrss for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)) / 1024  # the runs are children
    atomic_write_json(out, {"meta": meta, "results": merged})
    png = out.with_suffix(".png")
    from report import plot_geometry

    plot_geometry({"results": merged}, png)
    sheet = scan_sheet(merged, out.with_name(out.stem + "_scans.png"))
    print(f"\nwrote {out} and {png}" + (f" and {sheet}" if sheet else ""))


def scan_sheet(rows: list[dict], path: Path, tile: int = 150) -> Path | None:
    """Draw ``path``: for each scan shape the truth (grey) beside the mesh of every scan setting
    whose run kept one (orange), titled by the setting, Chamfer-L1 and F@1% at its last mark.
    Returns the path, or None when no scan row has a mesh."""
    from bench_robust import _render_one
    from sdfrecon.data.points import load_mesh_spec
    from sdfrecon.geometry.mesh import load_mesh

    scans = [r for r in rows if r["dataset"] in SCANS and r.get("mesh") and Path(r["mesh"]).is_file()]
    if not scans:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shapes = [d for d in SCANS if any(r["dataset"] == d for r in scans)]
    order = [s for s in SCAN_SETTINGS if any(r["setting"] == s for r in scans)]
    fig, axes = plt.subplots(len(shapes), 1 + len(order), figsize=((1 + len(order)) * tile * 1.25 / 100,
                             len(shapes) * (tile + 40) / 100), dpi=100, squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for i, ds in enumerate(shapes):
        spec = next(o.split("=", 1)[1] for o in SCANS[ds] if o.startswith("dataset.path="))
        truth = load_mesh_spec(spec)[0]
        axes[i][0].imshow(_render_one(truth, truth, (0.62, 0.66, 0.72), tile))
        axes[i][0].set_title(f"{ds} truth", fontsize=7, loc="left")
        for j, st in enumerate(order, start=1):
            r = next((r for r in scans if r["dataset"] == ds and r["setting"] == st), None)
            if r is None:
                continue
            axes[i][j].imshow(_render_one(load_mesh(r["mesh"]), truth, (0.85, 0.55, 0.3), tile))
            e = r["evals"][-1] if r["evals"] else {}
            axes[i][j].set_title(f"{st}\n{_pct(e.get('chamfer_l1_frac'), 2)}% F {_num(e.get('fscore'), '.2f')}",
                                 fontsize=6, loc="left")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


if __name__ == "__main__":
    main()
