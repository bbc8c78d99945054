"""Headline metrics (sdfrecon/records/headline.py): per task, defined once, formatted with their units."""
from __future__ import annotations

import pytest

from sdfrecon.records.headline import HEADLINES, headline, metrics_for


def test_headline_per_task_and_formats():
    flat = {"psnr": 27.314, "chamfer_l1_frac": 0.004812, "fscore": 0.97, "components": 1, "beta": 0.0071,
            "views.n_train": 90, "train_seconds": 600.2, "diagonal": 3.2, "tau": 0.03}
    h = headline("fit_images", flat)
    shown = {m.label: m.format(v) for m, v in h}
    assert shown == {"PSNR": "27.31 dB", "Chamfer-L1": "0.481%", "F@1%": "0.970", "components": "1",
                     "β": "0.0071", "training views": "90", "train time": "600 s"}
    assert [m.key for m, _ in h][:2] == ["psnr", "chamfer_l1_frac"]  # constants (diagonal, tau) are not headline
    assert headline("nope", flat) == [] and [m.key for m in HEADLINES["fit_points"][:3]] == \
        ["chamfer_l1_frac", "accuracy_frac", "completeness_frac"]
    assert HEADLINES["fit_images"][0].format(float("nan")) == "—" and HEADLINES["fit_images"][0].format(None) == "—"
    keys = [m.key for m in metrics_for(["fit_points", "fit_images"])]
    assert keys[0] == "chamfer_l1_frac" and keys.count("chamfer_l1_frac") == 1 and "psnr" in keys


def test_metric_groups_of_a_run_page():
    from sdfrecon.records.headline import group_metrics, metric_group

    assert [metric_group(k) for k in ("psnr", "chamfer_l1_frac", "rgb", "eikonal", "loss", "batch_psnr",
                                      "train_seconds", "lr", "sdf_evals_per_ray", "beta", "nan_steps")] == \
        ["quality", "quality", "losses", "losses", "losses", "losses", "speed", "speed", "speed", "other", "other"]
    assert list(group_metrics(["beta", "rgb", "psnr"])) == ["quality", "losses", "other"]


def test_better_best_and_pairs():
    from sdfrecon.records.headline import best_index, better_of, pair_table

    assert [better_of(k) for k in ("psnr", "chamfer_l1_frac", "components", "vertex_error.p95", "fscore_05",
                                   "psnr_empty_scene", "beta", "train_seconds")] == \
        ["higher", "lower", "none", "lower", "higher", "none", "none", "lower"]
    assert best_index([20.0, None, 23.5, "x"], "higher") == 2 and best_index([0.3, 0.1], "lower") == 1
    assert best_index([1.0, 1.0], "higher") is None and best_index([2.0], "higher") is None
    assert best_index([1.0, 2.0], "none") is None
    jobs = [(0, {"d": "volsdf", "n": 20}, {"psnr": 20.0}), (1, {"d": "volsdf", "n": "all"}, {"psnr": 23.0}),
            (2, {"d": "neus", "n": 20.0}, {"psnr": 21.0}), (3, {"d": "neus", "n": "all"}, {"psnr": 24.0}),
            (4, {"d": "neus_naive", "n": 5}, {"psnr": 15.0})]  # alone in its configuration: no pair
    values, rows = pair_table(jobs, "n", ["d", "n"])
    assert values == ["5", "20", "all"]  # numbers ascending (20 and 20.0 alike), then the rest
    assert [(r.group, r.jobs) for r in rows] == [({"d": "volsdf"}, {"20": 0, "all": 1}),
                                                 ({"d": "neus"}, {"20": 2, "all": 3})]
    assert rows[1].metrics["all"]["psnr"] == 24.0


def test_pairs_over_seeds_are_means_with_their_spread():
    """Jobs that differ only in the seed (and what follows it) are one configuration: the pair row
    holds each value's mean, every job of it, the spread and Welch's verdict on the change."""
    from sdfrecon.records.headline import pair_table

    psnr = {(20, 0): 24.0, (20, 1): 24.4, (20, 2): 23.8, ("all", 0): 26.0, ("all", 1): 26.3, ("all", 2): 25.8}
    jobs = [(j, {"d": "volsdf", "n": n, "seed": s, "view_seed": s}, {"psnr": p})
            for j, ((n, s), p) in enumerate(psnr.items())]
    values, rows = pair_table(jobs, "n", ["d", "n", "seed", "view_seed"])
    assert values == ["20", "all"] and len(rows) == 1
    r = rows[0]
    assert r.group == {"d": "volsdf"} and r.seeds == 3 and r.jobs == {"20": 0, "all": 3}
    assert r.runs == {"20": [0, 1, 2], "all": [3, 4, 5]}
    assert r.metrics["20"]["psnr"] == pytest.approx(24.0667, abs=1e-4) and r.stats["all"]["psnr"].n == 3
    d = r.difference("psnr", "20", "all")
    assert d.delta == pytest.approx(26.0333 - 24.0667, abs=1e-3) and d.beyond_noise is True and d.t > 5
    assert r.difference("ssim", "20", "all") is None


def test_pairs_count_failed_jobs_and_unequal_success_names_the_counts():
    """A pair row's value with collapsed jobs: its mean is over the survivors, n of N counts every
    ended job (a running one not yet), and the comparison with a fully completed value names both
    counts and lets the more reliable value win."""
    from sdfrecon.records.headline import pair_table

    jobs = [(j, {"d": "neus", "n": n, "seed": s}, {"psnr": p}, ok) for j, (n, s, p, ok) in enumerate([
        (20, 0, 25.0, True), (20, 1, 25.3, True), (20, 2, 24.9, True), (20, 3, 25.2, True),
        ("all", 0, 27.0, True), ("all", 1, 9.0, False), ("all", 2, 27.4, True), ("all", 3, 9.1, False),
        ("all", 4, None, None)])]
    values, rows = pair_table(jobs, "n", ["d", "n", "seed"])
    r = rows[0]
    assert r.runs == {"20": [0, 1, 2, 3], "all": [4, 6]} and r.failed == {"all": [5, 7]}
    assert r.seeds == 4 and r.completed("all") == "2 of 4 completed" and r.metrics["all"]["psnr"] == pytest.approx(27.2)
    st = r.stats["all"]["psnr"]
    assert (st.n, st.total, st.success_rate) == (2, 4, 0.5)
    d = r.difference("psnr", "20", "all")
    assert d.success_differs and d.winner("higher") == "a" and d.verdict().startswith("unequal success: 2 of 4")
    dead = pair_table([(0, {"n": 20}, {"psnr": 20.0}, True), (1, {"n": "all"}, {"psnr": 9.0}, False)], "n", ["n"])[1]
    assert dead[0].jobs == {"20": 0} and dead[0].failed == {"all": [1]}  # the row stays, its failure shown
