"""The sweep report (sdfrecon/records/report/) on hand-written sweep directories: which parameters count
as swept, the table and its failed rows, the figures, the CLI."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from sdfrecon.records.report.cli import main
from sdfrecon.records.report.load import load_jobs, swept_params
from sdfrecon.records.report.write import write_report


def config(ds: str, density: str, **dens) -> dict:
    root = {"torus": "scene:torus", "lego": "../shared/data/lego"}[ds]
    return {"dataset": {"name": ds, "root": root, "n_views": dens.pop("n_views", "all")},
            "model": {"density": {"name": density, **dens}, "sdf": {"name": "grid"}},
            "task": {"name": "fit_images", "subject": ds}, "seed": 0, "sweep_point": "x", "runs_dir": "runs"}


def write_job(sweep: Path, num: int, cfg: dict, status: str = "completed", psnr: float = 20.0,
              chamfer: float | None = 0.01, error: str | None = None, images: bool = True, **summary) -> Path:
    d = sweep / str(num)
    d.mkdir(parents=True)
    s = {"psnr": psnr, "ssim": 0.8, "train_seconds": 60.0 + num, "steps": 200,
         "views": {"n_train": 45 if cfg["dataset"]["n_views"] == "all" else cfg["dataset"]["n_views"]}, **summary}
    if chamfer is not None:
        s.update(chamfer_l1_frac=chamfer, fscore=0.7, surface_bias_frac=chamfer / 2)
    rec = {"status": status, "config": cfg, "summary": s if status == "completed" else {},
           "sweep": {"name": "t", "dir": str(sweep), "job": num}, "wall_time_s": 70.0 + num,
           "error": {"type": "ConfigError", "message": error, "traceback": "..."} if error else None}
    (d / "run.json").write_text(json.dumps(rec))
    rows = [{"kind": "train", "step": 10, "loss": 1.0},
            {"kind": "eval", "train_seconds": 30.0, "psnr": psnr - 3},
            {"kind": "eval", "train_seconds": 60.0, "psnr": psnr}]
    (d / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + '\n{"kind": "ev')  # cut line
    if images and status == "completed":
        (d / "eval").mkdir()
        Image.fromarray(np.full((32, 128, 3), 40 * num % 255, np.uint8)).save(d / "eval" / "view_000.png")
        frames = [Image.fromarray(np.full((48, 48, 3), v, np.uint8)) for v in (10, 200)]
        frames[0].save(d / "turntable_geometry.gif", save_all=True, append_images=frames[1:])
    return d


@pytest.fixture
def beta_sweep(tmp_path: Path) -> Path:
    sweep = tmp_path / "beta"
    n = 0
    for ds in ("torus", "lego"):
        for beta in (0.01, 0.1, 0.5):
            write_job(sweep, n, config(ds, "volsdf", beta=beta, learn_beta=False), psnr=25 - 10 * beta,
                      chamfer=0.01 + beta / 10 if ds == "torus" else None, beta=beta)
            n += 1
        write_job(sweep, n, config(ds, "volsdf", beta=0.05, learn_beta=True), psnr=26.0,
                  chamfer=0.008 if ds == "torus" else None, beta=0.02)
        n += 1
    write_job(sweep, n, config("lego", "volsdf", beta=-1.0, learn_beta=False), status="failed",
              error="model.density.beta: must be positive, got -1.0")
    return sweep


def test_swept_params_are_the_keys_that_differ_not_their_followers(beta_sweep):
    keys = swept_params(load_jobs(beta_sweep))
    # dataset.root follows dataset.name, task.subject duplicates it, sweep_point is bookkeeping
    assert keys == ["dataset.name", "model.density.beta", "model.density.learn_beta"]


def test_report_table_figures_and_failed_job(beta_sweep):
    paths = write_report(beta_sweep)
    md = paths["markdown"].read_text()
    assert "9 jobs: 8 completed, 1 failed." in md
    assert "| 0 | completed | torus | 0.01 | False | 24.90 |" in md
    assert "| 8 | failed | lego | -1.0 | False | — |" in md
    assert "job 8 (lego beta=-1.0 learn_beta=False) failed: ConfigError: model.density.beta" in md
    assert "torus: lowest Chamfer-L1 0.8% of the diagonal — job 3" in md  # the learnt-β job
    assert "torus: surface bias +0.550% at β=0.01 vs +3.000% at β=0.5" in md
    for k in ("metrics", "vs_beta", "psnr_vs_time", "contact_sheet"):
        assert paths[k].is_file() and f"]({paths[k].name})" in md
    assert "vs_s" not in paths and "views" not in paths  # nothing to plot against s or views
    sheet = Image.open(paths["contact_sheet"])
    assert sheet.height >= 9 * 128  # a row per job, the failed one included
    data = json.loads(paths["json"].read_text())
    assert data["counts"] == {"completed": 8, "failed": 1}
    assert data["jobs"][0]["curve"] == [[30.0, 21.9], [60.0, 24.9]]  # the cut last line is skipped
    assert data["jobs"][3]["metrics"]["final_beta"] == 0.02
    csv_rows = paths["csv"].read_text().splitlines()
    assert len(csv_rows) == 10 and csv_rows[0].startswith("job,status,dataset.name,model.density.beta")


def test_views_and_s_figures(tmp_path):
    sweep = tmp_path / "views"
    n = 0
    for dens, extra in (("volsdf", {"beta": 0.05, "learn_beta": True}), ("neus", {"s": 20.0, "learn_s": True})):
        for nv in (20, "all"):
            write_job(sweep, n, config("torus", dens, n_views=nv, **extra), psnr=20 + (nv == "all"),
                      **({"s": 60.0} if dens == "neus" else {"beta": 0.03}))
            n += 1
    paths = write_report(sweep)
    keys = json.loads(paths["json"].read_text())["swept"]
    assert keys == ["model.density.name", "dataset.n_views"]
    assert paths["views"].is_file()
    s_sweep = tmp_path / "s"
    for i, s in enumerate((10.0, 50.0, 100.0)):
        write_job(s_sweep, i, config("torus", "neus_naive", s=s, learn_s=False), psnr=20 + i, s=s)
    write_job(s_sweep, 3, config("torus", "neus", s=20.0, learn_s=True), psnr=24, s=80.0)
    paths = write_report(s_sweep)
    assert paths["vs_s"].is_file() and "vs_beta" not in paths


def test_cli(beta_sweep, tmp_path, capsys):
    assert main([str(beta_sweep)]) == 1  # a failed job: the report is written, the exit says so
    out = capsys.readouterr().out
    assert "| 8 | failed |" in out and "written:" in out
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main([str(empty)]) == 2
    assert "no sweep jobs" in capsys.readouterr().err
    assert main([str(tmp_path / "nope")]) == 2


def test_views_pairs_table_best_job_and_parallel_coordinates(tmp_path):
    """A views sweep (two densities × 20 / all views): the pairs table puts each density's two jobs
    side by side with their change, the best job by PSNR (headline.py's first fit_images metric) is
    starred, and the parallel-coordinates and against-parameter figures are drawn."""
    sweep = tmp_path / "views"
    n = 0
    for dens in ("volsdf", "neus"):
        for nv in (20, "all"):
            write_job(sweep, n, config("torus", dens, n_views=nv), psnr=20 + 2 * (nv == "all") + (dens == "neus"),
                      chamfer=0.02 - 0.01 * (nv == "all"))
            n += 1
    (sweep / "0" / "run.json").write_text((sweep / "0" / "run.json").read_text().replace('"status": "completed"',
                                                                                       '"task": "fit_images", "status": "completed"'))
    paths = write_report(sweep)
    md = paths["markdown"].read_text()
    assert "| 3 ★ | completed | neus | all |" in md  # neus with all views: 23 dB, the best
    assert "★ the best job of its dataset by PSNR" in md
    section = md[md.index("## 20 views against all"):]
    assert "| density.name | PSNR @20 | PSNR @all | PSNR Δ | SSIM @20 | SSIM @all | SSIM Δ | Chamfer-L1 @20 |" in section
    assert "| volsdf | 20.00 dB | 22.00 dB | +2.00 dB | 0.800 | 0.800 | +0.000 | 2.000% | 1.000% | −1.000% |" in section
    assert "| neus | 21.00 dB | 23.00 dB ★ | +2.00 dB | 0.800 | 0.800 | +0.000 |" in section
    for k in ("parallel", "vs_params"):
        img = np.asarray(Image.open(paths[k]).convert("L"), float)
        assert img.std() > 10, k  # drawn, not blank
        assert f"]({paths[k].name})" in md


#: held-out PSNR per (density, n_views) and seed: VolSDF's change beyond the seed spread, NeuS's within
SEEDED_PSNR = {("volsdf", 20): [24.0, 24.4, 23.8], ("volsdf", "all"): [26.0, 26.3, 25.8],
               ("neus", 20): [25.0, 26.5, 24.0], ("neus", "all"): [25.5, 26.0, 24.6]}


def write_seeded_views_sweep(sweep: Path, psnr: dict) -> Path:
    """A torus views sweep repeated over seeds: one completed job per (density, n_views) and
    PSNR in ``psnr`` (its seeds in order); ``dataset.view_seed`` follows the seed."""
    n = 0
    for (dens, nv), ps in psnr.items():
        for seed, p in enumerate(ps):
            cfg = config("torus", dens, n_views=nv)
            cfg["seed"], cfg["dataset"]["view_seed"] = seed, seed
            write_job(sweep, n, cfg, psnr=p, chamfer=0.01)
            n += 1
    return sweep


def test_views_sweep_over_seeds_reports_mean_std_and_whether_the_change_beats_the_spread(tmp_path):
    """``seeds=3``: every configuration three times (seed 0-2; here a key that follows the seed,
    as ``dataset.view_seed: ${seed}`` would). The report shows each configuration once as mean ±
    std, the pairs table puts the means side by side with Welch's verdict on the change,
    report.json carries the same, and the seed (and what follows it) is not taken for a
    configuration parameter."""
    sweep = write_seeded_views_sweep(tmp_path / "views", SEEDED_PSNR)
    paths = write_report(sweep)
    md = paths["markdown"].read_text()
    assert "`seed`" in md and "view_seed" not in md  # the seed numbers the repeats; its follower is hidden
    seeds = md[md.index("## Over seeds"):md.index("## 20 views against all")]
    assert "| density.name | dataset.n_views | seeds | success rate | PSNR |" in seeds or "| dataset.n_views | density.name | seeds |" in seeds
    assert "| 100% (3 of 3 completed) |" in seeds and "of 3 completed)" not in seeds.replace("| 100% (3 of 3 completed) |", "")
    assert "0, 1, 2" in seeds and "24.07 dB ± 0.31 dB" in seeds and "26.03 dB ± 0.25 dB" in seeds
    pairs = md[md.index("## 20 views against all"):]
    assert "| density.name | seeds | PSNR @20 | PSNR @all | PSNR Δ |" in pairs and "PSNR Δ vs seed spread |" in pairs
    volsdf = next(line for line in pairs.splitlines() if line.startswith("| volsdf |"))
    neus = next(line for line in pairs.splitlines() if line.startswith("| neus |"))
    assert "| 3 | 24.07 dB ± 0.31 dB | 26.03 dB ± 0.25 dB | +1.97 dB |" in volsdf and "beyond seed noise (t = +8." in volsdf
    assert "within seed noise" in neus and "★" not in pairs  # a mean is not a job to star
    data = json.loads(paths["json"].read_text())
    v = {p["group"]["model.density.name"]: p for p in data["pairs"]}
    assert v["volsdf"]["beyond_noise"] is True and v["neus"]["beyond_noise"] is False
    assert v["volsdf"]["a"]["n"] == 3 and v["volsdf"]["a"]["jobs"] == ["0", "1", "2"]
    assert v["volsdf"]["delta"] == pytest.approx(26.0333 - 24.0667, abs=1e-3)
    assert any("volsdf: PSNR at n_views=all 26.03 dB ± 0.25 dB against 24.07 dB ± 0.31 dB at 20" in f
               and "beyond seed noise" in f for f in data["findings"])


def collapse(job_dir: Path, status: str = "failed") -> None:
    """Make a job a collapsed fit: ``summary.collapsed`` with its reason and the floor PSNR, recorded
    ``failed`` (fail_on_collapse, the default) or ``completed`` (fail_on_collapse=false)."""
    rec = json.loads((job_dir / "run.json").read_text())
    rec["status"] = status
    rec["summary"] = {"psnr": 9.0, "ssim": 0.1, "steps": 200, "collapsed": True,
                      "collapse_reason": "PSNR 9.0 dB is not above the empty scene's 9.0 dB + 1 dB"}
    rec["error"] = {"type": "CollapseError", "message": "the fit collapsed after 200 steps"} if status == "failed" else None
    (job_dir / "run.json").write_text(json.dumps(rec))


def test_a_configuration_losing_jobs_to_collapse_counts_them_and_never_wins_by_its_survivors(tmp_path):
    """seeds=4: NeuS with all views loses 2 of its 4 fits to collapse (one recorded failed, one
    completed under fail_on_collapse=false), and its 2 survivors average higher than any other
    configuration. The report says 2 of 4 completed (success rate 50%), takes the mean over the
    survivors only, and neither the best configuration, the best job nor the 20-against-all verdict
    goes to it."""
    psnr = {("volsdf", 20): [24.0, 24.2, 23.9, 24.1], ("volsdf", "all"): [26.0, 26.3, 25.8, 26.1],
            ("neus", 20): [25.0, 25.3, 24.9, 25.2], ("neus", "all"): [27.0, 27.5, 27.4, 27.6]}
    sweep = write_seeded_views_sweep(tmp_path / "views", psnr)  # jobs 12-15: neus, all views
    collapse(sweep / "13", "failed")
    collapse(sweep / "15", "completed")
    paths = write_report(sweep)
    md = paths["markdown"].read_text()
    seeds = md[md.index("## Over seeds"):md.index("## 20 views against all")]
    rows = {(line.split(" | ")[0].strip("| "), line.split(" | ")[1]): line for line in seeds.splitlines()
            if line.startswith(("| volsdf", "| neus"))}
    neus_all, volsdf_all = rows[("neus", "all")], rows[("volsdf", "all")]
    assert "| 0, 1, 2, 3 | 50% (2 of 4 completed) | 27.20 dB ± 0.28 dB |" in neus_all  # survivors 27.0, 27.4
    assert "★" not in neus_all and "| 100% (4 of 4 completed) | 26.05 dB ± 0.21 dB ★ |" in volsdf_all
    assert "never wins by its survivors" in seeds
    table = md[:md.index("## Over seeds")]
    assert "| 5 ★ | completed |" in table and "| 14 | completed |" in table  # 26.3 dB wins, not neus's 27.4
    assert "| 13 | failed (collapsed) |" in table and "| 15 | completed (collapsed) |" in table
    pairs = md[md.index("## 20 views against all"):md.index("## Findings")]
    neus = next(line for line in pairs.splitlines() if line.startswith("| neus |"))
    assert "27.20 dB ± 0.28 dB (2 of 4 completed)" in neus
    assert "unequal success: 2 of 4 completed against 4 of 4; no win by survivors (beyond seed noise among them)" in neus
    volsdf = next(line for line in pairs.splitlines() if line.startswith("| volsdf |"))
    assert "beyond seed noise (t = " in volsdf and "unequal" not in volsdf
    findings = md[md.index("## Findings"):]
    assert "torus: highest PSNR 26.3 dB — job 5" in findings
    assert "neus n_views=all: 2 of 4 completed (success rate 50%; failed or collapsed: jobs 13, 15)" in findings
    assert "job 15 (neus seed=3 n_views=all) completed (collapsed): PSNR 9.0 dB is not above" in findings
    assert "16 jobs: 15 completed, 1 failed; 2 collapsed." in md
    data = json.loads(paths["json"].read_text())
    g = {(x["group"]["model.density.name"], str(x["group"]["dataset.n_views"])): x for x in data["seed_groups"]}
    assert (g[("neus", "all")]["n"], g[("neus", "all")]["total"], g[("neus", "all")]["success_rate"]) == (2, 4, 0.5)
    assert g[("neus", "all")]["completed"] == "2 of 4 completed" and g[("neus", "all")]["failed"] == ["13", "15"]
    assert g[("neus", "all")]["metrics"]["psnr"]["mean"] == pytest.approx(27.2)
    assert [k for k, x in g.items() if x["best"]] == [("volsdf", "all")]
    v = {p["group"]["model.density.name"]: p for p in data["pairs"]}
    assert v["neus"]["success_differs"] is True and v["neus"]["winner"] == "20"  # the reliable side, though lower
    assert v["neus"]["b"]["completed"] == "2 of 4 completed" and v["neus"]["b"]["success_rate"] == 0.5
    assert v["volsdf"]["success_differs"] is False and v["volsdf"]["winner"] == "all"
