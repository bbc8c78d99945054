"""The render task (sdfrecon/tasks/render.py) run in-process on a composed config.

Faster than the CLI tests, so the options that switch outputs on and off are covered here.
"""
from __future__ import annotations

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from sdfrecon.config.errors import ConfigError
from sdfrecon.records.runs import RunRecord, read_metrics, read_record
from sdfrecon.tasks import get_task

CONF_DIR = Path(__file__).resolve().parents[2] / "conf"
TINY = ["camera.n_views=3", "scene.view.width=24", "scene.view.height=20", "progress=false",
        "device=cpu"]


def _render(tmp_path, *overrides):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["task=render", *TINY, *overrides])
    record = RunRecord.create(tmp_path / "run", task="render", runs_root=tmp_path)
    get_task("render").run(cfg, record)
    record.finish()
    return record.dir, read_record(record.dir)


def test_render_writes_views_gif_metrics_and_summary(tmp_path):
    """Per view: rgb and depth PNGs and one metrics row; a turntable GIF; the summary."""
    run_dir, rec = _render(tmp_path, "scene=complex")
    paths = [a["path"] for a in rec["artifacts"]]
    assert paths == ["views/rgb_000.png", "views/depth_000.png", "views/rgb_001.png",
                     "views/depth_001.png", "views/rgb_002.png", "views/depth_002.png",
                     "turntable.gif"]
    assert all((run_dir / p).is_file() for p in paths)
    assert [r["step"] for r in read_metrics(run_dir)] == [0, 1, 2]
    s = rec["summary"]
    assert (s["n_views"], s["width"], s["height"], s["n_primitives"]) == (3, 24, 20, 158)
    assert 0 < s["hit_rate"] < 1 and 0 < s["traced_fraction"] <= 1
    assert s["seconds_per_frame"] > 0 and s["first_frame_seconds"] > 0
    assert s["rays_per_second"] == pytest.approx(24 * 20 / s["seconds_per_frame"])


def test_outputs_can_be_switched_off(tmp_path):
    """save_views=false and gif=false write no pictures; metrics are still logged."""
    run_dir, rec = _render(tmp_path, "task.save_views=false", "task.gif=false")
    assert rec["artifacts"] == []
    assert not (run_dir / "views").exists() and not (run_dir / "turntable.gif").exists()
    assert len(read_metrics(run_dir)) == 3


def test_no_depth_and_geometry_only(tmp_path):
    """save_depth=false skips depth PNGs; renderer.color=false has no RGB, hence no views or GIF."""
    _, rec = _render(tmp_path / "a", "task.save_depth=false")
    assert [a["path"] for a in rec["artifacts"]] == ["views/rgb_000.png", "views/rgb_001.png",
                                                     "views/rgb_002.png", "turntable.gif"]
    _, rec = _render(tmp_path / "b", "renderer.color=false", "task.save_depth=false")
    assert rec["artifacts"] == [] and rec["summary"]["hit_rate"] > 0


def test_bad_renderer_value_raises_config_error(tmp_path):
    """The task raises ConfigError naming the field (the CLI turns it into a failed record)."""
    with pytest.raises(ConfigError) as exc:
        _render(tmp_path, "renderer.eps=0")
    assert exc.value.field == "renderer.eps"


def test_unknown_task_name():
    """get_task refuses an unknown task, naming task.name."""
    with pytest.raises(ConfigError) as exc:
        get_task("paint")
    assert exc.value.field == "task.name"


def test_zero_fps_is_a_config_error(tmp_path):
    """task.fps must be positive; bad input is reported as a ConfigError naming the field."""
    with pytest.raises(ConfigError) as exc:
        _render(tmp_path, "task.fps=0")
    assert exc.value.field == "task.fps"
