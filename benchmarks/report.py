"""Generate ``benchmarks/BENCHMARKS.md`` from ``benchmarks/results/*.json``.

    python benchmarks/report.py
"""
from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
# where the report finds the results' PNGs, relative to the report (set by main)
IMG = {"dir": HERE / "results", "prefix": "results"}


def _save(fig, path: Path) -> None:
    from sdfrecon.records.atomic import atomic_file

    with atomic_file(path) as f:
        fig.savefig(f, format="png", dpi=110)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_trace(data: dict, path: Path) -> None:
    """Depth error against seconds per frame, accelerated and brute force, one point per scene and size."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for kind, marker in (("accelerated", "o"), ("brute_force", "x")):
        for r in data["results"]:
            a = r[kind]
            if a is None:  # the brute force did not run at this size
                continue
            err = a.get("depth_err_mean", a.get("depth_err_mean_sphere"))
            ax.scatter(a["seconds_per_frame"], err, marker=marker, color="C0" if r["scene"] == "torus" else "C1")
            ax.annotate(f"{r['scene']} {r['size']}²", (a["seconds_per_frame"], err), fontsize=7,
                        xytext=(3, 3), textcoords="offset points")
    ax.scatter([], [], marker="o", color="grey", label="accelerated")
    ax.scatter([], [], marker="x", color="grey", label="brute force")
    ax.set_xscale("log")
    ax.set_xlabel("seconds per frame (log)")
    ax.set_ylabel("mean depth error (world units)")
    ax.set_title("sphere tracing: error against time")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def _plot_curves(cases: list[dict], metric: str, label: str, path: Path, *, ylabel: str, title: str,
                 minutes: bool = False, targets: dict[str, float] | None = None) -> None:
    """One panel per dataset: ``100·metric`` (log axis) against training time, one line per
    ``case[label]``, a dashed line at a dataset's target (in %)."""
    plt = _plt()
    datasets = sorted({r["dataset"] for r in cases})
    fig, axes = plt.subplots(1, len(datasets), figsize=(4.8 * len(datasets), 3.6), squeeze=False)
    for ax, ds in zip(axes[0], datasets):
        for r in (r for r in cases if r["dataset"] == ds):
            ev = [e for e in r["evals"] if e.get(metric) is not None]
            ax.plot([e["seconds"] / (60 if minutes else 1) for e in ev], [100 * e[metric] for e in ev], "o-",
                    label=r[label])
        if targets and ds in targets:
            ax.axhline(targets[ds], color="grey", ls="--", lw=0.8, label=f"target {targets[ds]}%")
        ax.set_yscale("log")
        ax.set_title(title.format(ds))
        ax.set_xlabel(f"training time ({'min' if minutes else 's'})")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def plot_points(data: dict, path: Path) -> None:
    """Held-out distance (% of the diagonal) against training time, one line per recipe, a panel per dataset."""
    _plot_curves(data["results"], "held_out_distance_frac", "recipe", path,
                 ylabel="held-out distance (% of diagonal, log)", title="{}")


def plot_volsdf_geometry(data: dict, path: Path) -> None:
    """Chamfer-L1 (% of the diagonal) against training time where a dataset has an exact surface."""
    cases = [r for r in data["results"] if any(e.get("chamfer_l1_frac") is not None for e in r["evals"])]
    if cases:
        _plot_curves(cases, "chamfer_l1_frac", "setting", path, ylabel="Chamfer-L1 (% of diagonal, log)",
                     title="{}: geometry", minutes=True, targets={"torus100": 0.5})


def is_points_row(r: dict) -> bool:
    """A row of bench-geometry's points or scan part (``dataset`` = ``points:<mesh>`` or ``scan:<mesh>``)."""
    return str(r["dataset"]).startswith(("points:", "scan:"))


#: the scan part's test shapes (its other rows are the dev shapes the defaults were tuned on)
SCAN_TEST = ("plane", "rods", "cow", "hex_nut")


def is_scan_row(r: dict) -> bool:
    """A row of bench-geometry's scan part (``dataset`` = ``scan:<mesh>``)."""
    return str(r["dataset"]).startswith("scan:")


def plot_geometry(data: dict, path: Path) -> None:
    """bench-geometry's figures: the image rows into ``path``, the points rows (if any) into
    ``<stem>_points.png`` beside it."""
    rows = data["results"]
    _plot_geometry([r for r in rows if not is_points_row(r)], path)
    points = [r for r in rows if is_points_row(r)]
    if points:
        _plot_geometry(points, path.with_name(path.stem + "_points.png"))


def _plot_geometry(results: list[dict], path: Path) -> None:
    """Chamfer-L1 and normal consistency against training time, one line per setting, a panel
    pair per dataset."""
    plt = _plt()
    cases = [r for r in results if any(e.get("chamfer_l1_frac") is not None for e in r["evals"])]
    datasets = sorted({r["dataset"] for r in cases})
    if not datasets:
        return
    fig, axes = plt.subplots(2, len(datasets), figsize=(4.2 * len(datasets), 6.4), squeeze=False)
    for j, ds in enumerate(datasets):
        for r in (r for r in cases if r["dataset"] == ds):
            ev = [e for e in r["evals"] if e.get("chamfer_l1_frac") is not None]
            x = [e["seconds"] / 60 for e in ev]
            axes[0][j].plot(x, [100 * e["chamfer_l1_frac"] for e in ev], "o-", label=r["setting"])
            nc = [e.get("normal_consistency") for e in ev]
            if all(v is not None for v in nc):
                axes[1][j].plot(x, nc, "o-", label=r["setting"])
        axes[0][j].set_yscale("log")
        axes[0][j].set_title(ds)
        axes[0][j].set_ylabel("Chamfer-L1 (% of diagonal, log)")
        axes[1][j].set_ylabel("normal consistency")
        for ax in axes[:, j]:
            ax.set_xlabel("training time (min)")
            ax.grid(alpha=0.3)
        axes[0][j].legend(fontsize=7)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def plot_skips(data: dict, path: Path) -> None:
    """Per variant: render time per view against its error (PSNR of its render against the no-skip one)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    cap = max([r["psnr_vs_no_skip"] for r in data["results"] if r["psnr_vs_no_skip"] is not None] or [60.0]) + 10
    for i, r in enumerate(data["results"]):
        y = cap if r["psnr_vs_no_skip"] is None else r["psnr_vs_no_skip"]
        ax.scatter(r["render_seconds_per_view"], y)
        # variants of equal fidelity sit side by side: stagger their labels
        ax.annotate(r["variant"], (r["render_seconds_per_view"], y), fontsize=7, xytext=(3, 3 - 9 * (i % 3)),
                    textcoords="offset points")
    ax.axhline(cap, color="grey", ls=":", lw=0.8)
    ax.set_xlabel("render seconds per view")
    ax.set_ylabel("PSNR vs the no-skip render (dB; top line: identical)")
    ax.set_title("volume-rendering skips: time against fidelity")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def _meta(m: dict) -> str:
    keys = ("time", "date", "torch", "threads", "cpu_count", "processor", "python")
    return ", ".join(f"{k} {m[k]}" for k in keys if m.get(k) not in (None, ""))


def trace(data: dict) -> list[str]:
    out = ["## Sphere tracing (`make bench-trace`)", "", _meta(data["meta"]), "",
           "Accelerated = ray compaction + primitive culling; brute force = every ray for every "
           "iteration, every primitive (— where it was not run: `--brute-sizes`). Depth error against exact intersections (torus: quartic; "
           "complex scene: its spheres).", "",
           "| scene | size | s/frame | brute s/frame | speed-up | Mrays/s | mean iterations | hit rate | depth error (mean) | target |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for r in data["results"]:
        a, b = r["accelerated"], r["brute_force"]
        err = a.get("depth_err_mean", a.get("depth_err_mean_sphere"))
        tgt = "—" if r.get("target_seconds_per_frame") is None else \
            f"≤ {r['target_seconds_per_frame']} s: {'met' if r['meets_target'] else 'MISSED'}"
        bs = "—" if b is None else f"{b['seconds_per_frame']:.3f}"
        sp = "—" if r.get("speedup") is None else f"{r['speedup']:.1f}×"
        out.append(f"| {r['scene']} | {r['size']}² | {a['seconds_per_frame']:.4f} | {bs} | "
                   f"{sp} | {a['rays_per_second'] / 1e6:.3f} | {a['mean_iterations']:.2f} | "
                   f"{a['hit_rate']:.3f} | {err:.2e} | {tgt} |")
    return out + ["", f"![Depth error against seconds per frame]({IMG['prefix']}/trace.png)", ""]


def points(data: dict) -> list[str]:
    out = ["## Neural SDF from points (`make bench-points`)", "", _meta(data["meta"]), "",
           "Distances as % of the ground truth's bounding-box diagonal; 256³ marching cubes; training "
           "time excludes evaluation.", "",
           "| dataset | recipe | train s | steps | held-out distance % | Chamfer-L1 % | F-score @1% | components |",
           "|---|---|---|---|---|---|---|---|"]
    for r in data["results"]:
        for e in r["evals"]:
            def pct(k: str) -> str:
                return "—" if e.get(k) is None else f"{100 * e[k]:.3f}"
            fs = "—" if e.get("fscore") is None else f"{e['fscore']:.4f}"
            comps = "—" if e.get("components") is None else str(int(e["components"]))
            out.append(f"| {r['dataset']} | {r['recipe']} | {e['seconds']:.0f} | {e['steps']} | "
                       f"{pct('held_out_distance_frac')} | {pct('chamfer_l1_frac')} | {fs} | {comps} |")
    t = data["meta"].get("targets", {})
    if t:
        out += ["", "Targets: " + "; ".join(f"{k}: {v}" for k, v in t.items())]
    return out + ["", f"![Held-out distance against training time]({IMG['prefix']}/points.png)", ""]


def volsdf(data: dict, stem: str = "volsdf",
           title: str = "Volume rendering, VolSDF (`make bench-volsdf`)", intro: str = "") -> list[str]:
    geometry = any(e.get("chamfer_l1_frac") is not None for r in data["results"] for e in r["evals"])
    out = [f"## {title}", "", _meta(data["meta"]), "", intro +
           "Held-out PSNR/SSIM on full evaluation views (lego: the 10 held-out frames at 128×128, trained on "
           "the other 90)" + ("; torus geometry against its exact SDF (Chamfer-L1 as % of the bbox diagonal, "
                              "F-score at 1%)" if geometry else "") +
           f". Training time excludes evaluation. Plot: `benchmarks/results/{stem}.png`.", "",
           "| dataset | setting | train s | steps | PSNR dB | SSIM | β (or NeuS s) | Chamfer-L1 % | F-score @1% |",
           "|---|---|---|---|---|---|---|---|---|"]
    for r in data["results"]:
        for e in r["evals"]:
            cd = "—" if e.get("chamfer_l1_frac") is None else f"{100 * e['chamfer_l1_frac']:.3f}"
            fs = "—" if e.get("fscore") is None else f"{e['fscore']:.4f}"
            out.append(f"| {r['dataset']} | {r['setting']} | {e['seconds']:.0f} | {e['steps']} | {e['psnr']:.2f} | "
                       f"{e['ssim']:.4f} | {' '.join(f'{e[k]:.4g}' for k in ('beta', 's') if k in e)} | {cd} | {fs} |")
    summ = data.get("summary", {})
    if summ.get("lines"):
        out += ["", *[f"- {line}" for line in summ["lines"]]]
    if data["meta"].get("peak_rss_mib"):
        out += [f"- peak memory of the benchmark process (all its cases): {data['meta']['peak_rss_mib']:.0f} MiB"]
    t = data["meta"].get("targets", {})
    if t:
        out += ["", "Targets: " + "; ".join(f"{k}: {v}" for k, v in t.items())]
    if (IMG["dir"] / f"{stem}.png").is_file():
        out += ["", f"![PSNR against training time]({IMG['prefix']}/{stem}.png)"]
    if geometry:
        out += ["", f"![Chamfer-L1 against training time]({IMG['prefix']}/volsdf_geometry.png)"]
    return out + [""]


def geometry(data: dict) -> list[str]:
    def pct(e: dict, k: str) -> str:
        return "—" if e.get(k) is None else f"{100 * e[k]:.3f}"

    def num(e: dict, k: str, fmt: str) -> str:
        return "—" if e.get(k) is None else format(e[k], fmt)

    def table(results: list[dict], level: bool = False, scan: bool = False) -> list[str]:
        # ``level``: the isosurface meshed (world units; rows from before task.mesh.level: 0);
        # ``scan``: the plates' thickness against the truth's and the share of the mesh no sensor saw
        cols = ["dataset", "setting", "measured", "train s", "steps", "PSNR dB"] + (["mesh level"] if level else []) + \
            ["Chamfer-L1 %", "accuracy %", "completeness %", "F@0.5%", "F@1%", "NC", "components"] + \
            (["plate thickness ×", "unseen %"] if scan else [])
        rows = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
        for r in results:
            for e in r["evals"]:
                lv = [f"{e.get('mesh_level') or 0.0:+.4f}"] if level else []
                rows.append("| " + " | ".join([
                    r["dataset"], r["setting"], str(r.get("measured", "—")), f"{e['seconds']:.0f}",
                    str(e.get("steps", "—")), num(e, "psnr", ".2f"), *lv, pct(e, "chamfer_l1_frac"),
                    pct(e, "accuracy_frac"), pct(e, "completeness_frac"), num(e, "fscore_05", ".3f"),
                    num(e, "fscore", ".3f"), num(e, "normal_consistency", ".4f"), num(e, "components", ".0f"),
                    *([num(e, "plate_thickness_ratio", ".2f"), pct(e, "unseen_area_frac")] if scan else [])]) + " |")
        return rows

    out = ["## Geometry from images (`make bench-geometry`)", "", _meta(data["meta"]), "",
           "Views of meshes rendered by VTK (`dataset=mesh_views`: 60 training views of 128² on a Fibonacci "
           "sphere, 10 held out; the shared cow, a hex nut with flat faces and sharp edges, an aircraft with "
           "plates about 1% of the diagonal thick) and the analytic torus from 100 views; each mark meshes the "
           "SDF and scores it against the true surface. Distances in % of the bounding-box diagonal; F-score "
           "at 0.5% and 1%; NC: normal consistency. Training time excludes evaluation; settings are rows of "
           "one run, and only rows measured the same day compare (`default`: the project's recipe; `baseline`: before the geometry work; `no_*`: the "
           "default with one switch off; `no_view_ramp`: the colour's view dependence from step 0, `view_ramp_750`: "
           "let in over schedule steps 750–1250 instead of 1500–2500, `recipe_1223`: the recipe of 2026-12-23, no "
           "colour triplane, 32 coarse samples, no ramp; `view_init_zero`: the colour net's weights on the view "
           "direction started at zero; `mask_edge_0`: the mask term on every pixel, none skipped at a "
           "coverage edge). Mesh level: the isosurface meshed (world units), by default the level whose "
           "silhouettes match the training masks (`task.mesh.level=auto`); `zero_level` and `*_zero_level`: the same "
           "fit meshed at the zero level at the same marks; rows with level +0.0000 and no such twin were meshed "
           "before the level existed.", ""]
    images = [r for r in data["results"] if not is_points_row(r)]
    points = [r for r in data["results"] if is_points_row(r) and not is_scan_row(r)]
    scans = [r for r in data["results"] if is_scan_row(r)]
    out += table(images, level=True)
    t = {k: v for k, v in data["meta"].get("targets", {}).items() if not k.startswith(("points:", "scan:"))}
    if t:
        out += ["", "Targets: " + "; ".join(f"{k}: {v}" for k, v in t.items())]
    if (IMG["dir"] / "geometry.png").is_file():
        out += ["", f"![Chamfer-L1 and normal consistency against training time]({IMG['prefix']}/geometry.png)"]
    if points:
        out += ["", "## Geometry from points (`make bench-geometry`, points part)", "",
                "`task=fit_points` on 5,000 points sampled on the same meshes and on a stool of thin rods "
                "(`procedural:rods`, rods 1.5% of the diagonal across), with the mesh's normals (`default`) "
                "and without them (`raw`, a raw scan); scored against the mesh (marching cubes at 256³, "
                "raised to put 3 cells across the thinnest part) at 10, 30 and 60 s of training. "
                "`baseline`: the recipe before issue 15 (normals unused, no free-space term, no carving, "
                "256³); `no_*`: the default with one part off (`no_carve`: no occupancy carving); "
                "`*_fixed_resolution`: the mesh at 256³; `grid`: the dense grids of fit_images for the MLP; "
                "`raw_unsigned`: sign-agnostic distance regression (SAL) added; `mlp`, `raw_mlp`: the recipe before "
                "2026-12-25, the SDF MLP alone (`model.sdf.residual_resolution=0`, no grid of offsets) and every "
                "component kept (`task.mesh.min_points=0`).", ""]
        out += table(points)
        t = {k: v for k, v in data["meta"].get("targets", {}).items() if k.startswith("points:")}
        if t:
            out += ["", "Targets: " + "; ".join(f"{k}: {v}" for k, v in t.items())]
        if (IMG["dir"] / "geometry_points.png").is_file():
            out += ["", f"![Points: Chamfer-L1 and normal consistency against training time]"
                        f"({IMG['prefix']}/geometry_points.png)"]
    if scans:
        out += ["", "## Geometry from scans (`make bench-geometry`, scan part)", "",
                "`task=fit_points dataset=scan` on simulated depth scans of the same meshes "
                "(`sdfrecon/data/scan_capture.py`): VTK depth buffers of 128² from 6 sensors over the sphere (`v12`: "
                "12), Gaussian noise along each view ray of 0.2% of the diagonal (`n0.1`, `n0.3`: 0.1%, 0.3%), "
                "returns beyond 80° of incidence lost, nothing the sensors do not see; written as a .ply with each "
                "point's sensor origin and read back, no normals. Scored over the whole mesh (unseen parts count "
                "against completeness) at 60 s of training. `bare`: the same scan as x y z only (no origins: the "
                "fit cannot use the rays); `no_orient`, `no_rays`, `no_carve_rays`: one use of the origins off; "
                "`origins_unused`: all of them off (`task.train.scan=null`); `all_normals`: every estimated normal "
                "used, not only the trusted ones (planar, facing their sensor), and the eikonal weight held (the "
                "recipe before 2026-12-24), and its two halves, `hold_eikonal` (the eikonal weight held however few "
                "normals are trusted) and `trust_all_normals` (every estimated normal trusted); `ray_cap2`, `ray_cap4`: the bound on the view segments at most 2 or 4 "
                "× max(noise, spacing) (`task.train.scan.ray_cap`); `behind_rays`: the bound behind the points "
                "signed by the voxels a segment crossed alone and off elsewhere (`behind_sign=rays`, "
                "`behind_unsigned=false`); `pe4`: the SDF MLP given 4 harmonic frequencies of the point "
                "(`model.sdf.n_frequencies=4`; the default gives it the point alone); `mlp`: the recipe before "
                "2026-12-25, the SDF MLP alone (no 64³ grid of offsets, `model.sdf.residual_resolution=0`) and every "
                "component kept (`task.mesh.min_points=0`); `flood`: the plain flood, no hidden voxel walls the carving's "
                "flood (`task.train.scan.block_hidden=false`, the default until the enclosed walls; every scan row "
                "measured before them carries `block_hidden=false` in its overrides); `block_hidden_bounded`: the "
                "enclosed walls with the free-space bound in all of them (`bound_depth=0`; default: only beyond 12 "
                "spacings from the data); `block_hidden_enclosed_unbound`: in none of them (`hidden_bound=false`); "
                "`block_hidden_all`: every hidden voxel a wall (`hidden_enclosed=0`), the bound in all; "
                "`block_hidden_unknown2`, `block_hidden_unknown8`: with every hidden voxel a wall, a sensor's missing "
                "return unknown within 2 or 8 pixels of a return (default 4); `block_hidden_unbound`: with every "
                "hidden voxel a wall, no free-space bound in them (`hidden_bound=false`); `block_hidden_erode2`: "
                "with every hidden voxel a wall, the walls eroded by 2 voxels "
                "first; `near_bounded`: the bound kept in the walls within the carving's clearance of the data "
                "(`task.train.scan.near_walls=bounded`), "
                "`near_shadow`: kept there, and in the layer of walls next to the outside within a voxel of it, except next "
                "to the other walls (`near_walls=shadow`), `near_layer`: kept in that layer alone (`near_walls=layer`; "
                "default `lifted`: lifted in every wall within 12 spacings); `enclosed0.6`: a hidden voxel walls the flood only "
                "where 0.6 of its 26 rays meet the data (default 0.5); `pairs2`: and only where 2 of its 13 lines "
                "(a direction and its opposite) meet it both ways (`hidden_pairs=2`); `cap4`: in the hidden voxels "
                "left unwalled (a plate's open shadow) the free-space bound at most 4 × max(noise, spacing) "
                "(`shadow_cap=4`); `carve128`: the carving on a 128³ grid (default 64³); `rim`: a plate's thickness read off its rim and the space past it along −normal outside (`rim_thickness=true`, `sdfrecon/geometry/rim_thickness.py`); `winged_80`, `winged_82`: dev shapes of "
                "this benchmark alone, plates 0.3–1 px thick cantilevered from a body "
                "(`robust_shapes.EXTRA_DEV`); `*_seed1`: the same setting with `seed=1` (the rest are seed 0) (the other ablations switch their part off the recipe of their day: off the `mlp` recipe "
                "if measured before 2026-12-25, see each row's date, and off the plain flood if their overrides "
                "carry `block_hidden=false`); rows at 150 s are dev measurements run to the 1,200-step cap, the fit "
                "the 60-s rows got on a faster hour of the machine; `hemisphere*`: the 6 sensors above "
                "the horizon only. Plate thickness: the median over probe lines through the truth's plates "
                "(`sdfrecon/evaluation/thickness.py`) of the mesh's thickness over the truth's (1: faithful; "
                "at most 7 is measured); unseen: the share of the mesh's area farther than 3 × max(noise, "
                "spacing) from every point (surface the fit closed where no sensor looked).", ""]
        # the dev shapes the scan fit's defaults were tuned on (bench_geometry.SCAN_DEV) apart
        # from the four it is reported on
        dev = [r for r in scans if str(r["dataset"]).split(":", 1)[1] not in SCAN_TEST]
        out += table([r for r in scans if r not in dev], scan=True)
        if dev:
            out += ["", "Dev shapes, which the scan fit's defaults were tuned on (the robust benchmark's dev "
                        "half, `benchmarks/robust_shapes.py`: rods, plates, knots, many parts, a small body, a holed slab, "
                        "a deep container; the rows above "
                        "were not tuned on):", ""]
            out += table(dev, scan=True)
        t = {k: v for k, v in data["meta"].get("targets", {}).items() if k.startswith("scan:")}
        if t:
            out += ["", "Targets: " + "; ".join(f"{k}: {v}" for k, v in t.items())]
        if (IMG["dir"] / "geometry_scans.png").is_file():
            out += ["", f"![Scans: each mesh beside its truth]({IMG['prefix']}/geometry_scans.png)"]
    return out + [""]


def threads(data: dict) -> list[str]:
    out = ["## Fits sharing the cores (`make bench-threads`)", "", _meta(data["meta"]), "",
           "A points fit (`task=fit_points dataset=bunny`) alone and beside an image fit started at the same "
           "moment, each its own command line, with OpenMP's waiting threads spinning (`ACTIVE`, libgomp's "
           "default) or sleeping (`PASSIVE`, what `python -m sdfrecon` sets unless the environment says "
           "otherwise). Step rates from the records' training time.", "",
           "| OMP_WAIT_POLICY | case | points steps/s | share of its solo rate | image fit steps/s |",
           "|---|---|---|---|---|"]
    for r in data["results"]:
        img = r.get("images_steps_per_s")
        out.append(f"| {r['policy']} | {'beside an image fit' if r['paired'] else 'alone'} | "
                   f"{r['points_steps_per_s']:.1f} | {r['points_share_of_solo']:.2f} | "
                   f"{'—' if img is None else format(img, '.2f')} |")
    out += ["", f"Alone, PASSIVE runs at {data['solo_passive_over_active']:.2f}× ACTIVE's rate. Target: two fits "
            "on 2 cores each at ≥ 40% of their solo rate.", ""]
    return out


def disk(data: dict) -> list[str]:
    rows = data["results"]
    jobs = [r for r in rows if r.get("run") is None and not r.get("derived_from")]
    runs = [r for r in rows if r not in jobs]
    how = []
    if jobs:
        how.append(f"the {jobs[0]['steps']}-step columns are jobs of their own, one per mode (only the mesh "
                   "and the metrics log depend on the steps)")
    for r in runs:
        if not r.get("derived_from"):
            psnr = "" if r.get("psnr") is None else f", {r['psnr']:.2f} dB"
            how.append(f"the {r['steps']}-step ones a completed run ({r['mode']}{psnr}) as it lies"
                       + (" and what `weights` and `none` leave of it (its checkpoint shrunk as a completed "
                          "run's is)" if any(x.get("derived_from") == r["run"] for x in runs) else ""))
    out = ["## Disk per job (`make bench-disk`)", "",
           _meta(data["meta"]) + (f", CPU {data['cpu']}" if data.get("cpu") else ""), "",
           "What a completed `task=fit_images dataset=lego` run keeps (128², the default model, mesh, evaluation "
           "and GIF settings) per `task.train.keep_checkpoint` mode: " + "; ".join(how) +
           ". MB = 10⁶ bytes; a folder is the sum of its files.", "",
           "| artifact | " + " | ".join(f"`{r['mode']}`, {r['steps']} steps" for r in rows) + " |",
           "|---|" + "---|" * len(rows)]
    names = sorted({k for r in rows for k in r["by_artifact"]},
                   key=lambda k: -max(r["by_artifact"].get(k, 0) for r in rows))
    for k in names:
        out.append(f"| {k} | " + " | ".join("—" if r["by_artifact"].get(k) is None else
                                           f"{r['by_artifact'][k] / 1e6:.2f}" for r in rows) + " |")
    out.append("| **total** | " + " | ".join(f"**{r['total_bytes'] / 1e6:.2f}**" for r in rows) + " |")
    errs = [(r["steps"], r["half_precision_error"]) for r in rows if r.get("half_precision_error")]
    if errs:
        out += ["", "`weights` keeps the dense grids in float16. Against the exact weights of the `full` runs, that "
                "moves the SDF (world units) by at most " + "; ".join(
                    f"{e['surface']['max']:.1e} at the mesh's vertices (mean {e['surface']['mean']:.0e}) and "
                    f"{e['uniform']['max']:.1e} anywhere in the bounding cube after {n} steps" for n, e in errs)
                + f" — about {max(e['surface']['max_over_cell'] for _, e in errs):.0e} of a marching-cubes cell."]
    verdict = data.get("target_met")
    out += ["", "Target: a completed lego run keeps ≤ 40 MB with the default mode (`weights`)"
            + ("" if verdict is None else f": {'met' if verdict else 'MISSED'}") + ".", ""]
    return out


def _section(module: str, data: dict | None, *args: Any) -> list[str]:
    """The section that benchmark ``module`` writes itself (its ``section(data)``, which also draws
    its pictures; ``data`` None: its "not yet run" text)."""
    import importlib

    if str(HERE) not in sys.path:  # (the benchmarks import their neighbours by their names)
        sys.path.insert(0, str(HERE))
    return importlib.import_module(module).section(data, *args)


def robust(data: dict) -> list[str]:
    """The robustness section (issue 31): written by ``bench_robust.section``, which also draws it."""
    return _section("bench_robust", data, f"{IMG['prefix']}/robust.png")


def export(data: dict | None) -> list[str]:
    """The export section (issue 33): ``bench_export.section``; "not yet run" without ``export.json``."""
    return _section("bench_export", data)


def photos(data: dict | None) -> list[str]:
    """The photos section (issue 34): ``bench_photos.section``; "not yet run" without ``photos.json``."""
    return _section("bench_photos", data)


def peer(data: dict | None) -> list[str]:
    """The same-CPU peer section (issue 32): ``bench_peer.section``; "not yet run" without ``peer.json``."""
    return _section("bench_peer", data, IMG["prefix"])


def profile(data: dict | None) -> list[str]:
    """The step profile (issue 32): ``bench_profile.section``; "not yet run" without ``profile.json``."""
    return _section("bench_profile", data)


def layouts(data: dict) -> list[str]:
    meta = data["meta"]

    def f(r: dict, k: str, fmt: str, scale: float = 1.0) -> str:
        v = r["figures"].get(k)
        return "—" if v is None else format(scale * v, fmt)
    out = ["## Capture layouts against the Blender layout (`make bench-layouts`)", "",
           _meta(meta) + (f", CPU {meta['cpu']}" if meta.get("cpu") else ""), "",
           f"The same {meta['n_train']} training views of the shared cow (VTK renders, 128², 10 more held out) written "
           "in each layout under its own moved, rotated and scaled world, trained by `python -m sdfrecon "
           f"task=fit_images dataset=<layout> dataset.root=…` with the layout's defaults for {meta['steps']} steps "
           "each, and scored against the cow in that layout's world. *world CD* scores `mesh.ply` itself, as "
           "written, against the cow in the user's world.", "",
           "| layout | status | PSNR dB | Chamfer-L1 % | Δ vs Blender (% of diag.) | world CD % | F@1% | NC | "
           "components | bounding radius (world units) |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in data["results"]:
        radius = r["figures"].get("bound_radius_world")
        out.append(f"| {r['layout']} | {r['status']} | {f(r, 'psnr', '.2f')} | {f(r, 'chamfer_l1_frac', '.3f', 100)} | "
                   f"{f(r, 'delta_chamfer_frac', '+.3f', 100)} | {f(r, 'world_chamfer_frac', '.3f', 100)} | "
                   f"{f(r, 'fscore', '.3f')} | {f(r, 'normal_consistency', '.4f')} | {f(r, 'components', '.0f')} | "
                   + ("—" if radius is None else f"{radius:.3g}") + " |")
    verdict = data.get("target_met")
    out += ["", "Target: each capture layout's Chamfer-L1 within 0.3% of the diagonal of the Blender layout's"
            + ("" if verdict is None else f": {'met' if verdict else 'MISSED'}") + ".", ""]
    return out


def sweep(data: dict) -> list[str]:
    meta = data["meta"]
    out = ["## Sweeps that answer (`make bench-sweep`)", "",
           _meta(meta) + (f", CPU {meta['cpu']}" if meta.get("cpu") else ""), "",
           "`+sweep=views` (20 training views against all, VolSDF and NeuS, on the synthetic torus and lego — 90 "
           "training views of 128²) run as one command line with the default launcher "
           "(two jobs at once, one thread each), timed from start to the written report. Held-out PSNR per "
           "configuration as mean ± std over its seeds (initialisation and ray batches; the same views); a change is *beyond "
           "seed noise* when Welch's t-test puts it outside the seed-to-seed spread (two-sided p < 0.05, "
           "`sdfrecon/records/replicates.py`). The torus: `dataset=torus_views` since *torus_views* (anti-aliased "
           "renders, 3×3 rays a pixel; 50 training views of 64², 10 held out); in the earlier *ranking, seeds=3* "
           "`dataset=synthetic` (one ray a pixel, 45 training views, 5 held out), where 90–97% of an all-view "
           "fit's squared error lay on the stair-stepped silhouette pixels.", ""]
    for r in data["results"]:
        out += [f"**{r['label']}** — `{r['command']}`: {r['wall_s'] / 60:.1f} min for "
                f"{sum(r['counts'].values())} jobs ({', '.join(f'{n} {k}' for k, n in sorted(r['counts'].items()))})", "",
                "| dataset | density | PSNR @20 views | PSNR @all | Δ | Welch t | p | verdict |", "|---|---|---|---|---|---|---|---|"]
        for p in r["pairs"]:
            def ms(x: dict) -> str:
                return f"{x['mean']:.2f}" + (f" ± {x['std']:.2f}" if x["n"] > 1 else "") + f" dB ({x['n']})"
            verdict = {True: "beyond seed noise", False: "within seed noise", None: "one seed: no spread"}[p["beyond_noise"]]
            out.append(f"| {p['dataset']} | {p['density']} | {ms(p['a'])} | {ms(p['b'])} | {p['delta']:+.2f} dB | "
                       f"{'—' if p['t'] is None else format(p['t'], '+.1f')} | "
                       f"{'—' if p.get('p') is None else format(p['p'], '.2g')} | {verdict} |")
        for a in r.get("agreement", []):
            out.append(f"\n{a['config']}: Δ {a['delta']:+.2f} dB against {a['reference_delta']:+.2f} dB in "
                       f"*{r['reference']}*: {'the same ranking' if a['same_ranking'] else 'the ranking differs'}.")
        out.append("")
    out += ["Target: `+sweep=views` answers 20 views against all beyond seed noise in ≤ 30 min (both datasets, 2 "
            "cores).", ""]
    return out


def hashgrid(data: dict) -> list[str]:
    return volsdf(data, "hashgrid", "Hash-grid encoding against the dense grids (`make bench-hashgrid`)",
                  "The default model with its dense multi-resolution grids against `model/sdf=hashgrid` (the "
                  "Instant-NGP hash encoding in pure PyTorch, a small MLP; all else the default's), lego, equal "
                  "training time, one run. Not part of `make bench`: the hash grid is optional. ")


def supervised(data: dict) -> list[str]:
    return volsdf(data, "supervised", "Equal supervision: the assignment's recipe with the default's masks "
                  "(`make bench-supervised`, issue 32)",
                  "Lego 128², one run: the assignment's recipe (`+experiment=images_assignment`, whose plain form "
                  "has no mask term and rays uniform over the pixels) with the default's supervision "
                  "(`assignment_supervised`: `task.train.weights.mask=0.01 task.train.hit_fraction=0.25`, the "
                  "default's mask term and hit-ray batches), against the default. The speed-up below is the time "
                  "the default takes to reach that recipe's 600-s PSNR (its first mark where it is already above "
                  "it: a lower bound). The plain recipe is in the VolSDF section (`make bench-volsdf` runs all three). ")


def skips(data: dict) -> list[str]:
    out = ["## What each skip buys (`make bench-skips`)", "", _meta(data["meta"]), "",
           f"{data['dataset']} at {data['size']}, one model trained {data['train_seconds']:.0f} s "
           f"({data['steps']} steps) with every skip on; each variant renders the same evaluation views and "
           "times training steps on it. 'vs no skip' is the PSNR of the variant's render against the render "
           "with no skip at all: the skip's own error (higher is closer; ∞ = identical)."
           + (f" Occupied cells: {100 * data['occupied']:.1f}%." if data.get("occupied") is not None else ""), "",
           "| variant | render s/view | speed-up | SDF evals/ray | train step s | speed-up | PSNR dB | vs no skip dB |",
           "|---|---|---|---|---|---|---|---|"]
    for r in data["results"]:
        fid = "∞" if r["psnr_vs_no_skip"] is None else f"{r['psnr_vs_no_skip']:.1f}"
        out.append(f"| {r['variant']} | {r['render_seconds_per_view']:.3f} | {r['render_speedup']:.2f}× | "
                   f"{r['sdf_evals_per_ray']:.1f} | {r['train_step_seconds']:.3f} | {r['step_speedup']:.2f}× | "
                   f"{r['psnr_gt']:.2f} | {fid} |")
    if data["meta"].get("peak_rss_mib"):
        out += ["", f"Peak memory of the benchmark process: {data['meta']['peak_rss_mib']:.0f} MiB."]
    return out + ["", f"![Render time against fidelity per skip]({IMG['prefix']}/skips.png)", ""]


def stress(data: dict) -> list[str]:
    out = ["## Stress (`make stress`)", "", _meta(data["meta"]) + (" (quick)" if data.get("quick") else ""), "",
           "| case | tried | failures found | NaNs seen | runs lost | seconds |", "|---|---|---|---|---|---|"]
    for c in [*data["cases"], data["total"]]:
        out.append(f"| {c['name']} | {c['tried']} | {c['failures']} | {c['nans']} | {c['lost']} | {c['seconds']:.0f} |")
    notes = [f"- {c['name']}: {n}" for c in data["cases"] for n in c.get("notes", []) if len(n) < 300]
    return out + (["", *notes] if notes else []) + [""]


def service(data: dict) -> list[str]:
    m = data.get("machine", {})
    lst = data.get("list_all", {})
    out = ["## Results service (`make bench-service`)", "",
           f"{data.get('date', '')}, {m.get('cpus', '?')} CPUs, python {m.get('python', '?')}; "
           f"{data.get('n_runs')} synthetic runs, {data.get('requests')} requests from "
           f"{data.get('concurrency')} concurrent clients, {data.get('errors')} errors. Listing all runs: "
           f"{lst.get('cold_ms', float('nan')):.0f} ms cold, {lst.get('warm_median_ms', float('nan')):.1f} ms warm.", ""]
    rows = data.get("endpoints") or data.get("results") or []
    if isinstance(rows, dict):
        rows = [{"endpoint": k, **v} for k, v in rows.items()]
    if rows:
        keys = [k for k in ("endpoint", "requests", "errors", "rps", "req_per_s", "p50_ms", "p99_ms") if k in rows[0]]
        out += ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
        for r in rows:
            out.append("| " + " | ".join(f"{r[k]:.1f}" if isinstance(r[k], float) else str(r[k]) for k in keys) + " |")
    elif "scale" not in data:
        out.append("```json\n" + json.dumps(data, indent=1)[:3000] + "\n```")
    return out + [""] + service_scale(data.get("scale"))


def service_scale(scale: dict | None) -> list[str]:
    """The scale part of bench-service: the service over 1k-100k records copied from real ones."""
    if not scale or not scale.get("rows"):
        return []
    out = ["### At scale: 1k, 10k and 100k run records", "",
           f"{scale.get('date', '')}, {scale.get('cpu', '?')}; records copied from a real fit_images and a "
           "render record (benchmarks/templates/), 70% of them jobs of 25-job sweeps, each with its own "
           "config. The first build reads every record (the service's first answer waits for it); a "
           "restart answers from the existing index. p50/p95 over the requests of "
           "`SCALE_REQUESTS` in bench_service.py, 10 rounds each, one client; RSS is the service's peak. "
           "Targets at 100k: restart ≤ 3 s, first build ≤ 60 s, list/filter/sort p95 ≤ 100 ms, list page "
           "≤ 300 ms, RSS ≤ 1 GiB, 0 errors.", "",
           "| runs | first build s | restart s | list p95 ms | filter p95 ms | sort p95 ms | all API p50/p95 ms "
           "| list page p50/p95 ms | peak RSS MB | new record listed s | index MB | load-test errors |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in scale["rows"]:
        la = r["latency"]
        out.append(f"| {r['n_runs']:,} | {r['first_build_s']:.1f} | {r['restart_first_answer_s']:.2f} | "
                   f"{la['list']['p95_ms']:.1f} | {la['filter']['p95_ms']:.1f} | {la['sort']['p95_ms']:.1f} | "
                   f"{la['api']['p50_ms']:.1f} / {la['api']['p95_ms']:.1f} | "
                   f"{la['page']['p50_ms']:.0f} / {la['page']['p95_ms']:.0f} | {r['peak_rss_mb']:.0f} | "
                   f"{r['new_record_listed_s']:.2f} (interval {r['refresh_interval_s']:g}) | {r['index_mb']:.0f} | "
                   f"{r['load_errors']} of {r['load_requests']} |")
    last = scale["rows"][-1]
    slow = sorted(last.get("per_request_p50_ms", {}).items(), key=lambda kv: -kv[1])[:4]
    if slow:
        out += ["", f"Slowest requests at {last['n_runs']:,} runs (median ms): " +
                ", ".join(f"`{p}` {v:.0f}" for p, v in slow) + ". A summary key that is no task's headline "
                "metric (`sort_other`) sorts by a scan of the listings and is not among the targets."]
    return out + [""]


def main(argv: list[str] | None = None) -> None:
    import argparse

    ap = argparse.ArgumentParser(description="Write BENCHMARKS.md from the benchmarks' JSON results.")
    ap.add_argument("--results", type=Path, default=HERE / "results")
    ap.add_argument("--out", type=Path, default=HERE / "BENCHMARKS.md")
    args = ap.parse_args(argv)
    import os

    IMG["dir"] = args.results
    IMG["prefix"] = Path(os.path.relpath(args.results.resolve(), args.out.resolve().parent)).as_posix()
    sections = {"trace.json": trace, "points.json": points, "volsdf.json": volsdf, "geometry.json": geometry,
                "layouts.json": layouts, "robust.json": robust, "hashgrid.json": hashgrid, "supervised.json": supervised,
                "peer.json": peer, "profile.json": profile,
                "skips.json": skips, "threads.json": threads, "disk.json": disk, "sweep.json": sweep,
                "service.json": service, "stress.json": stress, "export.json": export,
                "photos.json": photos}
    # sections that say "not yet run" rather than disappear when their JSON is missing
    always = {"export.json", "photos.json", "peer.json", "profile.json"}
    lines = ["# Benchmarks", "", f"Generated by `python benchmarks/report.py` from `{args.results.relative_to(HERE.parent) if args.results.is_relative_to(HERE.parent) else args.results}/*.json`; "
             "rerun `make bench` (about 3 h; the hash grid: `make bench-hashgrid`, about 6 min) or `make bench-quick` (about 3 min, into results/quick) to refresh. "
             "All figures on the 2-core CPU machine described in each section.", ""]
    plots = {"trace.json": plot_trace, "points.json": plot_points, "skips.json": plot_skips,
             "volsdf.json": plot_volsdf_geometry, "geometry.json": plot_geometry}
    for name, fn in sections.items():
        path = args.results / name
        if path.is_file():
            data = json.loads(path.read_text())
            lines += fn(data)
            if name in plots:  # error against time, next to the JSON it comes from
                png = path.with_suffix(".png") if name != "volsdf.json" else path.with_name("volsdf_geometry.png")
                plots[name](data, png)
        elif name in always:
            lines += fn(None)
    from sdfrecon.records.atomic import atomic_write_text

    atomic_write_text(args.out, "\n".join(lines) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
