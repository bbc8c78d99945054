"""``python -m sdfrecon.records.status`` (sdfrecon/records/status.py): a sweep's state from its records alone."""
from __future__ import annotations

import json

from sdfrecon.records.runs import RunRecord
from sdfrecon.records.status import collect, exit_code, main, render


def _sweep(tmp_path):
    root = tmp_path / "sweep"
    done = RunRecord.create(root / "0", task="fit_images", runs_root=root)
    done.update_summary(steps=900, train_seconds=212.4, psnr=27.31, chamfer_l1_frac=0.00481)
    done.finish()
    bad = RunRecord.create(root / "1", task="fit_images", runs_root=root)
    bad.finish("failed", RuntimeError("the fit collapsed after 500 steps\nmore lines"))
    live = RunRecord.create(root / "2", task="fit_images", runs_root=root)
    lost = RunRecord.create(root / "3", task="fit_images", runs_root=root)  # its node died: no heartbeat
    lost.data["heartbeat_at"] = "2026-01-01T00:00:00+00:00"
    lost.save()
    (root / "4").mkdir()
    (root / "4" / "run.json").write_text("{half")
    return root, live


def test_status_table_counts_and_exit_codes(tmp_path, capsys):
    root, live = _sweep(tmp_path)
    rows = {r["run"]: r for r in collect(root)}
    assert [rows[k]["status"] for k in "01234"] == ["completed", "failed", "running", "stale", "error"]
    assert rows["0"]["psnr"] == 27.31 and abs(rows["0"]["chamfer_pct"] - 0.481) < 1e-9
    assert rows["1"]["error"] == "the fit collapsed after 500 steps" and rows["0"]["host"]
    text = render(list(rows.values()))
    assert "27.31" in text and "0.481" in text and "5 runs: 1 completed, 1 error, 1 failed, 1 running, 1 stale" in text
    assert exit_code(list(rows.values())) == 1
    assert main([str(root)]) == 1 and "stale" in capsys.readouterr().out
    # only the live run and the finished one: 3 while it runs, 0 once it completes
    for k in "134":
        for f in (root / k).iterdir():
            f.unlink()
        (root / k).rmdir()
    assert main([str(root), "--json"]) == 3
    assert {r["status"] for r in json.loads(capsys.readouterr().out)} == {"completed", "running"}
    live.finish()
    assert main([str(root)]) == 0
    assert main([str(tmp_path / "nope")]) == 2


def test_a_retried_job_shows_its_tries(tmp_path):
    root = tmp_path / "sweep"
    RunRecord.create(root / "0", task="fit_images", runs_root=root).finish()
    retried = RunRecord.create(root / "1", task="fit_images", runs_root=root)
    retried.data["attempts"] = [{"node": {"id": "ab" * 28}, "status": "running", "last_step": 40}]
    retried.finish()
    rows = collect(root)
    assert [r["tries"] for r in rows] == [1, 2]
    head, first, second = render(rows).splitlines()[:3]
    assert head.split()[:3] == ["run", "status", "tries"] and second.split()[:3] == ["1", "completed", "2"]
    assert "tries" not in render(rows[:1])  # no column where nothing was retried
