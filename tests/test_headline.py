"""Headline metrics (sdfrecon/headline.py): per task, defined once, formatted with their units."""
from __future__ import annotations

from sdfrecon.headline import HEADLINES, headline, metrics_for


def test_headline_per_task_and_formats():
    flat = {"psnr": 27.314, "chamfer_l1_frac": 0.004812, "fscore": 0.97, "components": 1, "beta": 0.0071,
            "views.n_train": 90, "train_seconds": 600.2, "diagonal": 3.2, "tau": 0.03}
    h = headline("fit_images", flat)
    shown = {m.label: m.format(v) for m, v in h}
    assert shown == {"PSNR": "27.31 dB", "Chamfer-L1": "0.481%", "F@1%": "0.970", "components": "1",
                     "β": "0.0071", "training views": "90", "train time": "600 s"}
    assert [m.key for m, _ in h][:2] == ["psnr", "chamfer_l1_frac"]  # constants (diagonal, tau) are not headline
    assert headline("nope", flat) == [] and HEADLINES["fit_points"][0].key == "held_out_distance"
    assert HEADLINES["fit_images"][0].format(float("nan")) == "—" and HEADLINES["fit_images"][0].format(None) == "—"
    keys = [m.key for m in metrics_for(["fit_points", "fit_images"])]
    assert keys[0] == "held_out_distance" and keys.count("chamfer_l1_frac") == 1 and "psnr" in keys


def test_metric_groups_of_a_run_page():
    from sdfrecon.headline import group_metrics, metric_group

    assert [metric_group(k) for k in ("psnr", "chamfer_l1_frac", "rgb", "eikonal", "loss", "batch_psnr",
                                      "train_seconds", "lr", "sdf_evals_per_ray", "beta", "nan_steps")] == \
        ["quality", "quality", "losses", "losses", "losses", "losses", "speed", "speed", "speed", "other", "other"]
    assert list(group_metrics(["beta", "rgb", "psnr"])) == ["quality", "losses", "other"]
