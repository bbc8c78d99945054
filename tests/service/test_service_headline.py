"""Results, not records: the runs list shows the listed tasks' headline metrics (sdfrecon/records/headline.py)
by default and the columns asked for on request; a run page leads with its headline numbers and
its evaluation strip and keeps the raw summary folded."""
from __future__ import annotations

from tests.service.svc_helpers import make_client, png_bytes, write_run


def _tree(root):
    noise = {f"views.name_{i}": f"r_{i}" for i in range(40)}
    for i, (psnr, cd) in enumerate([(27.31, 0.00481), (24.02, 0.0102)]):
        d = write_run(root, f"fit_images/lego/2026121{i}-000000-000000", task="fit_images", scene="lego", summary={
            "views": {"n_total": 100, "n_train": 90, "n_eval": 10, "bound_radius": 1.5}, **noise,
            "psnr": psnr, "ssim": 0.93, "chamfer_l1_frac": cd, "fscore": 0.9, "normal_consistency": 0.97,
            "components": 1, "beta": 0.007, "train_seconds": 600.0, "diagonal": 3.1, "tau": 0.03},
            artifacts=[{"path": f"eval/r_{k}.png", "kind": "image"} for k in range(6)])
        (d / "eval").mkdir()
        for k in range(6):
            (d / "eval" / f"r_{k}.png").write_bytes(png_bytes())
    write_run(root, "render/torus/20261201-000000-000000", summary={"seconds_per_frame": 0.5, "hit_rate": 0.4})


def test_list_shows_headline_columns_and_picked_ones(tmp_path):
    _tree(tmp_path / "runs")
    with make_client(tmp_path / "runs", tmp_path / "cache") as c:
        html = c.get("/?task=fit_images").text
        head = html[html.index("<thead>"):html.index("</thead>")]
        assert "PSNR" in head and "Chamfer-L1" in head and "views.n_total" not in head and "diagonal" not in head
        assert head.index("PSNR") < head.index("Chamfer-L1")
        assert "27.31 dB" in html and "0.481%" in html
        both = c.get("/").text  # two tasks: the headline of each, where some run has the metric
        assert "PSNR" in both and "s/frame" in both and "0.5 s" in both
        picked = c.get("/?task=fit_images&col=views.n_total&col=psnr").text
        head = picked[picked.index("<thead>"):picked.index("</thead>")]
        assert "views.n_total" in head and "PSNR" in head and "Chamfer-L1" not in head


def test_run_page_leads_with_headline_and_evaluation_strip(tmp_path):
    _tree(tmp_path / "runs")
    with make_client(tmp_path / "runs", tmp_path / "cache") as c:
        html = c.get("/runs/fit_images--lego--20261210-000000-000000").text
        top = html.index('class="headline"')
        assert top < html.index("Summary") and "27.31 dB" in html[top:top + 2000]
        strip = html[html.index('class="card strip"'):]
        assert strip.count("<img") >= 4 and "eval/r_0.png" in strip
        assert "<details" in html[html.index("<h2>Summary"):] and "all 54 summary values" in html
