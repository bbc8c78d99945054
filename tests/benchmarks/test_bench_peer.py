"""bench_peer (sdfrecon against nerfstudio, issue 32) and bench_profile: the parts that run without
the peer's environment — the scene it is given, the scoring of its renders, the time-to-PSNR
ratios, the report — and the driver's independence from sdfrecon."""
from __future__ import annotations

import ast
import json
import sys

import numpy as np
import pytest

from tests.benchmarks.helpers import REPO

pytestmark = pytest.mark.bench
sys.path.insert(0, str(REPO / "benchmarks"))

import bench_peer  # noqa: E402


def _sdf_rows():
    return [{"mark": m, "seconds": m, "steps": 10 * i + 10, "psnr": p, "ssim": 0.9, "peak_rss_mib": 900.0}
            for i, (m, p) in enumerate([(60, 25.0), (120, 27.0), (300, 29.0), (600, 30.0)])]


def test_summary_gives_the_gap_and_the_time_ratio_at_each_mark():
    peer = {"status": "completed", "rows": [{"mark": m, "seconds": m, "psnr": p} for m, p in
                                            [(60, 15.0), (120, 20.0), (300, 24.0), (600, 26.0)]]}
    s = bench_peer.summarize(_sdf_rows(), {"nerfacto": peer})["nerfacto"]
    last = s["rows"][-1]
    # 26 dB lies halfway between sdfrecon's 25 dB at 60 s and 27 dB at 120 s
    assert last["sdfrecon_seconds_to_peer_psnr"] == pytest.approx(90.0)
    assert last["speedup"] == pytest.approx(600 / 90) and not last["at_least"]
    assert last["gap_db"] == pytest.approx(4.0)
    first = s["rows"][0]  # sdfrecon was past 15 dB at its first mark: a lower bound
    assert first["at_least"] and first["speedup"] == pytest.approx(1.0)
    assert s["ahead_from_120"] is True
    behind = {"status": "completed", "rows": [{"mark": 120, "seconds": 120, "psnr": 28.0}]}
    b = bench_peer.summarize(_sdf_rows(), {"p": behind})["p"]
    assert b["ahead_from_120"] is False and b["rows"][0]["gap_db"] == pytest.approx(-1.0)
    assert b["rows"][0]["sdfrecon_seconds_to_peer_psnr"] == pytest.approx(210.0)


def test_renders_are_scored_by_sdfrecons_own_metrics(tmp_path):
    from sdfrecon.evaluation.metrics import psnr, ssim

    rng = np.random.default_rng(0)
    gt = rng.random((3, 16, 16, 3)).astype(np.float32)
    rgb = np.clip(gt + rng.normal(0, 0.05, gt.shape), 0, 1).astype(np.float32)
    np.savez(tmp_path / "mark_60.npz", rgb=rgb, step=5, seconds=60.2)
    prog = {"marks": [{"mark": 60.0, "step": 5, "seconds": 60.2, "file": "mark_60.npz", "render_s": 1.0,
                       "peak_rss_mib": 100.0}]}
    rows = bench_peer.score_peer(prog, tmp_path, gt)
    assert rows[0]["psnr"] == pytest.approx(np.mean([psnr(rgb[i], gt[i]) for i in range(3)]))
    assert rows[0]["ssim"] == pytest.approx(np.mean([ssim(rgb[i], gt[i]) for i in range(3)]))
    assert rows[0]["steps"] == 5 and rows[0]["seconds"] == 60.2
    with pytest.raises(ValueError, match="mark_60.npz"):
        bench_peer.score_peer(prog, tmp_path, gt[:, :8])


def test_the_peer_gets_the_training_views_and_evaluates_on_the_held_out_ones(tmp_path):
    from sdfrecon.data.nerf_synthetic import load_nerf_synthetic
    from tests.data.test_multiview import _soft_views

    ds = _soft_views(n=6)
    ds.holdout = [1, 4]
    root = bench_peer.write_scene(ds, tmp_path / "scene")
    test = json.loads((root / "transforms_test.json").read_text())
    assert json.loads((root / "transforms_val.json").read_text()) == test  # nerfstudio evaluates on val
    assert len(test["frames"]) == 2 and len(json.loads((root / "transforms_train.json").read_text())["frames"]) == 4
    back = load_nerf_synthetic(root, size=None, cache=False)
    assert (back.images[back.holdout] - ds.images[[1, 4]]).abs().max() <= 1.5 / 255


def test_report_names_a_peer_that_could_not_run_and_why(tmp_path):
    sdf = _sdf_rows()
    peers = {"nerfacto": {"status": "completed", "rows": [
                 {"mark": m, "seconds": m, "steps": 5, "psnr": p, "ssim": 0.8, "render_s": 1.0, "peak_rss_mib": 3000.0}
                 for m, p in [(60, 15.0), (120, 20.0), (300, 24.0), (600, 26.0)]]},
             "neus-facto": {"status": "failed", "error": "RuntimeError: neus-facto cannot run on the CPU: tiny-cuda-nn",
                            "rows": [], "peak_rss_mib": 700.0}}
    data = {"meta": {"time": "2026-12-24T09:00:00", "cpu": "AMD EPYC", "torch": "2.13.0"}, "marks": [60, 120, 300, 600],
            "sdfrecon": sdf, "peers": peers, "peer_versions": {"nerfstudio": "1.1.5", "torch": "2.14.1"}}
    data["summary"] = bench_peer.summarize(sdf, peers)
    md, png = tmp_path / "B.md", tmp_path / "peer.png"
    bench_peer.plot(data, png)
    bench_peer.write_md(data, md)
    text = md.read_text()
    assert png.is_file() and "| sdfrecon (default) | 25.00 dB / 0.900 |" in text and "(results/peer.png)" in text
    assert "**neus-facto did not run:** RuntimeError: neus-facto cannot run on the CPU" in text
    assert "| 600 s | 26.00 | 30.00 | +4.00 | 90 s | 6.7× |" in text
    assert "| 60 s | 15.00 | 25.00 | +10.00 | ≤ 60 s | ≥ 1.0× |" in text
    assert "Ahead at every mark from 120 s: yes." in text and "AMD EPYC" in text
    assert "Why nerfacto is behind here" in text and "sdfrecon 0.1 steps/s (1,024 rays a step); nerfacto 0.01 steps/s (— rays)" in text
    # a peer ahead at a mark: the gap is shown and no reason for it being behind is given
    peers["nerfacto"]["rows"][-1]["psnr"] = 31.0
    data["summary"] = bench_peer.summarize(sdf, peers)
    bench_peer.write_md(data, md)
    text = md.read_text()
    assert "| 600 s | 31.00 | 30.00 | -1.00 |" in text and "Ahead at every mark from 120 s: **no**." in text
    assert "Why nerfacto is behind here" not in text
    # a peer that stopped after some marks, and an sdfrecon run that collapsed: each row says so
    peers["nerfacto"].update(status="failed", error="timed out after 3600 s")
    data["sdfrecon"] = [dict(r, status="collapsed") for r in sdf]
    bench_peer.write_md(data, md)
    text = md.read_text()
    assert "| nerfstudio nerfacto (failed: timed out after 3600 s) | 15.00 dB / 0.800 |" in text
    assert "| sdfrecon (default) (collapsed) | 25.00 dB / 0.900 |" in text


def test_seeds_give_a_mean_that_counts_every_run_and_a_success_rate(tmp_path):
    def rows(p600, status="completed", upto=600):
        return [{"mark": m, "seconds": m, "steps": 10 * m, "psnr": p, "ssim": 0.9, "peak_rss_mib": 1000.0,
                 "status": status} for m, p in [(60, 24.0), (120, 25.0), (300, 28.0), (600, p600)] if m <= upto]

    # a file from before --seeds: its one run is seed 0, with the file's date
    old = {"meta": {"time": "2026-12-23T12:00:00"}, "sdfrecon": rows(29.9)}
    runs = bench_peer.sdfrecon_runs(old)
    assert list(runs) == ["0"] and runs["0"]["measured"] == "2026-12-23T12:00:00"
    runs["1"] = {"rows": rows(30.5), "measured": "2026-12-24T14:00:00"}
    runs["2"] = {"rows": rows(30.3), "measured": "2026-12-24T14:15:00"}
    st = bench_peer.seed_stats(runs, [60, 120, 300, 600])
    last = st["marks"][-1]
    assert st["seeds"] == ["0", "1", "2"] and last["n"] == 3 and last["complete"]
    assert abs(last["mean_psnr"] - (29.9 + 30.5 + 30.3) / 3) < 1e-9 and (last["min_psnr"], last["max_psnr"]) == (29.9, 30.5)
    assert st["reached"] == 2 and st["target_met"] is True
    # a collapsed run counts with what it measured and is no success; one that failed before 600 s counts 0 dB there
    runs["3"] = {"rows": rows(31.0, status="collapsed"), "measured": "x"}
    runs["10"] = {"rows": rows(0, status="failed", upto=300), "measured": "y"}
    st = bench_peer.seed_stats(runs, [60, 120, 300, 600])
    last = st["marks"][-1]
    assert st["seeds"] == ["0", "1", "2", "3", "10"] and not last["complete"] and st["reached"] == 2
    assert abs(last["mean_psnr"] - (29.9 + 30.5 + 30.3 + 31.0 + 0.0) / 5) < 1e-9 and st["target_met"] is False
    assert st["marks"][2]["complete"] and st["marks"][2]["mean_psnr"] == 28.0
    # the report: a row a seed, the mean, the success rate, and when each was measured
    del runs["3"], runs["10"]
    data = {"meta": {"time": "2026-12-24T14:15:00", "cpu": "AMD EPYC", "torch": "2.13.0"}, "marks": [60, 120, 300, 600],
            "sdfrecon": runs["0"]["rows"], "sdfrecon_runs": runs, "peers": {},
            "seed_stats": bench_peer.seed_stats(runs, [60, 120, 300, 600])}
    data["summary"] = {}
    text = "\n".join(bench_peer.section(data))
    assert "| 1 | 2026-12-24T14:00:00 | 24.00 | 25.00 | 28.00 | 30.50 | 6,000 |" in text
    assert "| **mean** (3 runs) | | **24.00** | **25.00** | **28.00** | **30.23** | |" in text
    assert "| lowest – highest | | 24.00 – 24.00 | 25.00 – 25.00 | 28.00 – 28.00 | 29.90 – 30.50 | |" in text
    assert "At 600 s: mean 30.23 dB over 3 runs (target ≥ 30 dB: yes); 2 of 3 runs reached 30 dB on their own." in text
    # one seed: no seed table
    data["sdfrecon_runs"] = {"0": runs["0"]}
    data["seed_stats"] = bench_peer.seed_stats(data["sdfrecon_runs"], [60, 120, 300, 600])
    assert "**mean**" not in "\n".join(bench_peer.section(data))


def test_the_peer_driver_runs_without_sdfrecon_and_knows_the_same_peers():
    """The driver runs in nerfstudio's environment: it may not import sdfrecon (or its torch pin)."""
    path = REPO / "benchmarks" / "peer" / "nerfstudio_run.py"
    tree = ast.parse(path.read_text())
    imported = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    imported |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    assert "sdfrecon" not in imported and "nerfstudio" in imported
    peers = next(n for n in tree.body if isinstance(n, ast.Assign) and getattr(n.targets[0], "id", "") == "PEERS")
    assert [k.value for k in peers.value.keys] == list(bench_peer.PEERS)
    pins = (REPO / "benchmarks" / "peer" / "requirements.txt").read_text().splitlines()
    assert "nerfstudio==1.1.5" in pins and "torch==2.14.1" in pins
    assert all("==" in p for p in pins if p and not p.startswith("#"))


def test_bench_profile_breaks_a_step_down(tmp_path):
    """Two profiled steps of a small synthetic fit: phases and parts add up to the step."""
    out = tmp_path / "profile.json"
    from tests.benchmarks.helpers import _run

    _run("bench_profile.py", "--warmup", "2", "--steps", "2", "--out", str(out), "--md", str(tmp_path / "B.md"),
         "--dataset", "synthetic", "--extra",
         "scene=torus dataset.camera.n_views=20 dataset.camera.width=32 dataset.camera.height=32")
    data = json.loads(out.read_text())
    assert sum(data["phases_ms"].values()) == pytest.approx(data["step_ms"], rel=1e-6)
    assert data["phases_ms"]["backward"] > 0 and data["matmul"]["gflop_per_step"] > 0
    assert 0 < data["matmul"]["share_of_peak"] < 1.5
    assert any("grid SDF" in k or "SDF network" in k for k in data["forward_ms"])
    assert "Matrix products" in (tmp_path / "B.md").read_text()
