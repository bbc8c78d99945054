"""Results over records, server side (no browser): a mesh's per-vertex error and ground truth as
the API lists and serves them, the compare page's side-by-side parts and histories against
training time, and the sweep page's 20-views-against-all pairs with the best job marked."""
from __future__ import annotations

import io

import numpy as np
import pytest

from sdfrecon.records import runs
from sdfrecon.evaluation.mesh_error import GroundTruth, write_mesh_error
from sdfrecon.geometry.mesh import Mesh
from tests.service.svc_helpers import make_client, png_bytes, write_run


def sphere(r: float) -> Mesh:
    import pyvista as pv
    p = pv.Sphere(radius=r, theta_resolution=24, phi_resolution=24)
    return Mesh(np.asarray(p.points, float), p.faces.reshape(-1, 4)[:, 1:].astype(np.int64))


def scored_run(root, rel: str, *, psnr: float, chamfer: float, gt: bool = True, views: int | str = "all",
               sweep: dict | None = None, density: str = "volsdf", seed: int | None = None,
               status: str = "completed", collapsed: bool = False):
    """A fit_images run with a mesh (and, with ``gt``, its error against the unit sphere) and an
    evaluation image; metrics rows carry train_seconds. ``collapsed``: a collapsed fit (its
    summary says so, with the reason), recorded with ``status``."""
    d = write_run(root, rel, task="fit_images", scene="sphere", sweep=sweep, status=status,
                  overrides=[f"model/density={density}", f"dataset.n_views={views}"]
                  + ([] if seed is None else [f"seed={seed}"]),
                  summary={"psnr": psnr, "ssim": 0.9, "chamfer_l1_frac": chamfer, "fscore": 0.8, "train_seconds": 60.0,
                           **({"collapsed": True, "collapse_reason": "PSNR at the empty scene's"} if collapsed else {})},
                  error={"type": "CollapseError", "message": "the fit collapsed"} if status == "failed" else None,
                  metrics=[{"step": 10 * k, "kind": "eval", "train_seconds": 5.0 * k, "psnr": psnr - 4 + k}
                           for k in range(1, 5)] + [{"step": 45, "kind": "train", "loss": 0.1}],
                  artifacts=[{"path": "eval/view_000.png", "kind": "image"}])
    (d / "eval").mkdir()
    (d / "eval" / "view_000.png").write_bytes(png_bytes())
    rec = runs.RunRecord(d, runs.read_record(d))
    m = sphere(1.1)
    m.save_ply(d / "mesh.ply")
    rec.add_artifact("mesh.ply", "mesh")
    if gt:
        write_mesh_error(rec, m, GroundTruth(sdf=lambda x: np.linalg.norm(x, axis=1) - 1.0), diagonal=2 * 3 ** 0.5)
    return runs.read_record(d)["id"]


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    root = tmp_path_factory.mktemp("results") / "runs"
    ids = {"a": scored_run(root, "fit_images/sphere/a", psnr=25.0, chamfer=0.012),
           "b": scored_run(root, "fit_images/sphere/b", psnr=27.0, chamfer=0.008, gt=False)}
    sid = "sweeps/views/20990101-000000-000000"
    for job, (dens, nv, psnr) in enumerate([("volsdf", 20, 20.0), ("volsdf", "all", 23.0),
                                            ("neus", 20, 21.0), ("neus", "all", 24.5)]):
        ids[f"job{job}"] = scored_run(root, f"{sid}/{job}", psnr=psnr, chamfer=0.02 - psnr / 2000, views=nv,
                                      density=dens, sweep={"name": "views", "job": job})
    return root, ids


def test_meshes_list_their_error_and_ground_truth_and_both_are_served(tree, tmp_path):
    root, ids = tree
    with make_client(root, tmp_path / "cache") as c:
        d = c.get(f"/api/runs/{ids['a']}").json()
        pred = next(mm for mm in d["meshes"] if mm["role"] == "prediction")
        gt = next(mm for mm in d["meshes"] if mm["role"] == "ground_truth")
        assert pred["path"] == "mesh.ply" and gt["path"] == "gt_mesh.ply"
        assert pred["error_to"] == "sdf" and pred["gt_name"] == "gt_mesh" and pred["gt_glb_url"] == gt["glb_url"]
        r = c.get(pred["error_url"])
        assert r.status_code == 200 and r.headers["content-type"] == "application/octet-stream"
        err = np.load(io.BytesIO(r.content))
        assert err.dtype == np.float32 and len(err) == len(sphere(1.1).vertices)
        assert err == pytest.approx(np.full(len(err), 0.1 / (2 * 3 ** 0.5)), rel=1e-3)  # 0.1 off everywhere
        glb = c.get(gt["glb_url"])
        assert glb.status_code == 200 and glb.content[:4] == b"glTF"
        page = c.get(f"/runs/{ids['a']}").text
        assert f'data-error="{pred["error_url"]}"' in page and f'data-gt="{gt["glb_url"]}"' in page
        assert page.count("<option") == 1  # the ground truth is an overlay, not a second mesh to pick
        plain = c.get(f"/api/runs/{ids['b']}").json()["meshes"]
        assert [mm["error_url"] for mm in plain] == [None] and 'data-error=' not in c.get(f"/runs/{ids['b']}").text


def test_compare_series_against_training_time(tree, tmp_path):
    root, ids = tree
    with make_client(root, tmp_path / "cache") as c:
        r = c.get("/api/compare", params=[("run", ids["a"]), ("run", ids["b"]), ("metric", "psnr"),
                                          ("x", "train_seconds")]).json()
        assert r["x"] == "train_seconds"
        s = r["runs"][0]["series"]["psnr"]
        assert s["steps"] == [5.0, 10.0, 15.0, 20.0] and s["values"] == [22.0, 23.0, 24.0, 25.0]
        missing = c.get("/api/compare", params=[("run", ids["a"]), ("metric", "psnr"), ("x", "nope")]).json()
        assert missing["runs"][0]["series"] == {}  # no such x: no series (not a wrong one)
        assert c.get("/api/compare", params=[("run", ids["a"]), ("x", "")]).status_code == 422


def test_compare_page_sets_runs_side_by_side(tree, tmp_path):
    root, ids = tree
    with make_client(root, tmp_path / "cache") as c:
        html = c.get("/compare", params=[("run", ids["a"]), ("run", ids["b"])]).text
        head = html[html.index('id="compare-headline"'):html.index("</table>", html.index('id="compare-headline"'))]
        assert head.count("<tr data-run") == 2 and "PSNR" in head and "Chamfer-L1" in head
        assert "27.00 dB ★" in head and "0.800% ★" in head and "25.00 dB ★" not in head
        assert "SSIM" in head and "0.900 ★" not in head  # a tie marks nobody
        images = html[html.index('id="compare-images"'):]
        assert images.count('eval/view_000.png"') == 2 * 2  # a link and an image per run, one row
        assert html.count('class="viewer"') == 2 and 'id="viewer-tools"' in html
        assert 'id="compare-time"' in html and "x=train_seconds" in html
        many = c.get("/compare", params=[("run", i) for i in ids.values()]).text
        assert "the first 4 side by side" in many and many.count("<tr data-run") == 4


def test_sweep_page_pairs_views_and_marks_the_best(tree, tmp_path):
    root, ids = tree
    with make_client(root, tmp_path / "cache") as c:
        html = c.get("/sweeps/sweeps--views--20990101-000000-000000").text
        pairs = html[html.index('id="sweep-pairs"'):html.index("</table>", html.index('id="sweep-pairs"'))]
        assert "20 against all" in html
        assert pairs.count("<tr>") == 2 + 2  # two header rows, one row per density
        assert "+3.00 dB" in pairs and "+3.50 dB" in pairs and "24.50 dB</span> ★" in pairs
        assert 'class="num delta good"' in pairs
        table = html[html.index('id="sweep-table"'):]
        assert 'data-job="3" class="best"' in table and "best job by PSNR" in table
        head = table[:table.index("</tr>")]
        assert head.index("PSNR") < head.index("Chamfer-L1 %")  # headline columns first
        options = html[html.index('id="sweep-metric"'):]
        assert options.index("<option>psnr</option>") < options.index("<option>ssim</option>")


def test_sweep_over_seeds_shows_mean_std_and_the_verdict(tmp_path):
    """A views sweep run with seeds=3: the page and the API give each configuration once as mean ±
    std over its seeds, and the pairs table says whether the change exceeds the seed spread."""
    root = tmp_path / "runs"
    sid = "sweeps/views/20990102-000000-000000"
    psnr = {("volsdf", 20): [24.0, 24.4, 23.8], ("volsdf", "all"): [26.0, 26.3, 25.8],
            ("neus", 20): [25.0, 26.5, 24.0], ("neus", "all"): [25.5, 26.0, 24.6]}
    job = 0
    for (dens, nv), ps in psnr.items():
        for seed, p in enumerate(ps):
            scored_run(root, f"{sid}/{job}", psnr=p, chamfer=0.01, views=nv, density=dens, seed=seed,
                       sweep={"name": "views", "job": job})
            job += 1
    with make_client(root, tmp_path / "cache") as c:
        html = c.get("/sweeps/sweeps--views--20990102-000000-000000").text
        seeds = html[html.index('id="sweep-seeds"'):html.index("</table>", html.index('id="sweep-seeds"'))]
        assert seeds.count("<tr") == 1 + 4 and "24.07 dB ± 0.31 dB" in seeds and 'title="jobs 0, 1, 2"' in seeds
        pairs = html[html.index('id="sweep-pairs"'):html.index("</table>", html.index('id="sweep-pairs"'))]
        assert pairs.count("<tr>") == 2 + 2 and "26.03 dB ± 0.25 dB" in pairs
        assert "beyond seed noise (t = +8." in pairs and "within seed noise" in pairs and "★" not in pairs
        assert 'title="jobs 3, 4, 5"' in pairs
        api = c.get("/api/sweeps/sweeps--views--20990102-000000-000000").json()
        groups = {(g["params"]["model/density"], str(g["params"]["dataset.n_views"])): g for g in api["seed_groups"]}
        assert len(groups) == 4 and groups[("volsdf", "20")]["jobs"] == [0, 1, 2]
        st = groups[("volsdf", "20")]["metrics"]["psnr"]
        assert st["n"] == 3 and st["mean"] == pytest.approx(24.0667, abs=1e-4) and st["std"] == pytest.approx(0.3055, abs=1e-4)
        plain = c.get("/api/sweeps/sweeps--views--20990101-000000-000000")
        assert plain.status_code == 404 or plain.json()["seed_groups"] == []


def test_sweep_over_seeds_counts_collapsed_jobs_and_ranks_success_first(tmp_path):
    """seeds=4: NeuS with all views loses 2 of its 4 fits to collapse (one recorded failed, one
    completed under fail_on_collapse=false) and its 2 survivors average the highest PSNR. The API
    and the page give its success rate (2 of 4 completed), its mean over the survivors only, and
    rank it last: neither the best configuration, the best job nor the pair verdict goes to it."""
    root = tmp_path / "runs"
    sid = "sweeps/views/20990103-000000-000000"
    psnr = {("volsdf", 20): [24.0, 24.2, 23.9, 24.1], ("volsdf", "all"): [26.0, 26.3, 25.8, 26.1],
            ("neus", 20): [25.0, 25.3, 24.9, 25.2], ("neus", "all"): [27.0, 9.0, 27.4, 9.1]}
    job = 0
    for (dens, nv), ps in psnr.items():
        for seed, p in enumerate(ps):
            fate = {13: ("failed", True), 15: ("completed", True)}.get(job, ("completed", False))
            scored_run(root, f"{sid}/{job}", psnr=p, chamfer=0.01, views=nv, density=dens, seed=seed, gt=False,
                       sweep={"name": "views", "job": job}, status=fate[0], collapsed=fate[1])
            job += 1
    with make_client(root, tmp_path / "cache") as c:
        api = c.get("/api/sweeps/sweeps--views--20990103-000000-000000").json()
        assert api["rank_metric"] == "psnr" and api["rank_better"] == "higher"
        groups = {(g["params"]["model/density"], str(g["params"]["dataset.n_views"])): g for g in api["seed_groups"]}
        flaky = groups[("neus", "all")]
        assert (flaky["n_jobs"], flaky["n_completed"], flaky["success_rate"], flaky["completed"]) == (4, 2, 0.5, "2 of 4 completed")
        assert flaky["jobs"] == [12, 14] and flaky["failed"] == [13, 15]
        st = flaky["metrics"]["psnr"]
        assert (st["n"], st["total"], st["success_rate"], st["completed"]) == (2, 4, 0.5, "2 of 4 completed")
        assert st["mean"] == pytest.approx(27.2)  # the collapsed floors are not averaged in
        assert flaky["rank"] == 4 and not flaky["best"]  # the highest mean, ranked last: success rate first
        assert groups[("volsdf", "all")]["rank"] == 1 and groups[("volsdf", "all")]["best"]
        assert groups[("volsdf", "all")]["success_rate"] == 1.0
        jobs = {j["job"]: j for j in api["jobs"]}
        assert (jobs[13]["status"], jobs[13]["collapsed"], jobs[13]["survived"]) == ("failed", True, False)
        assert (jobs[15]["status"], jobs[15]["collapsed"], jobs[15]["survived"]) == ("completed", True, False)
        assert jobs[14]["survived"] and jobs[14]["group"] == jobs[13]["group"] == api["seed_groups"].index(flaky)
        html = c.get("/sweeps/sweeps--views--20990103-000000-000000").text
        seeds = html[html.index('id="sweep-seeds"'):html.index("</table>", html.index('id="sweep-seeds"'))]
        assert "success rate" in seeds and "50% (2 of 4 completed)" in seeds and "27.20 dB ± 0.28 dB" in seeds
        best_row = seeds[seeds.index('class="best"'):]
        best_row = best_row[:best_row.index("</tr>")]
        assert "100% (4 of 4 completed)" in best_row and "26.05 dB ± 0.21 dB ★" in best_row and seeds.count("★") == 1
        table = html[html.index('id="sweep-table"'):]
        assert 'data-job="5" class="best"' in table and 'data-job="14" class="best"' not in table  # 26.3, not 27.4
        pairs = html[html.index('id="sweep-pairs"'):html.index("</table>", html.index('id="sweep-pairs"'))]
        assert "27.20 dB ± 0.28 dB (2 of 4 completed)" in pairs
        assert "unequal success: 2 of 4 completed against 4 of 4; no win by survivors" in pairs
        assert 'class="verdict unequal"' in pairs and 'class="verdict beyond"' in pairs  # volsdf: equal rates
