"""``task=fit_images``' settings (sdfrecon/tasks/images_settings.py): one default per setting,
equal to ``conf/task/fit_images.yaml``'s; bad values and unknown keys refused naming their key."""
from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import pytest
import yaml

from sdfrecon.config.errors import ConfigError
from sdfrecon.evaluation.collapse import CollapseRule
from sdfrecon.tasks.fit_settings import MetricsSettings
from sdfrecon.tasks.images_settings import (ImageEvalSettings, ImageGifSettings, ImageLossWeights, ImageMeshSettings,
                                            ImageTaskSettings, ImageTrainSettings)
from sdfrecon.tasks.points_settings import PointTaskSettings
from tests.tasks.test_points_settings import _set, assert_defaults_are_the_yaml, flat_yaml

REPO = Path(__file__).resolve().parents[2]


def yaml_task() -> dict:
    return yaml.safe_load((REPO / "conf/task/fit_images.yaml").read_text())["task"]


def composed_task(*overrides: str):
    """The app's resolved ``task`` node (a DictConfig) of ``task=fit_images`` with ``overrides``."""
    from hydra import compose, initialize_config_dir

    from sdfrecon.config.schemas import register_resolvers

    register_resolvers()
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        return compose("config", overrides=["task=fit_images", *overrides]).task


def test_defaults_are_the_yaml_values_key_by_key():
    """Every setting's default is the YAML's value (``subject``, an interpolation of the dataset's
    name there, defaults to None) and the YAML has exactly the settings' keys."""
    assert_defaults_are_the_yaml(ImageTaskSettings(), yaml_task())
    assert ImageTaskSettings.from_config({**yaml_task(), "subject": None}) == ImageTaskSettings()
    for cls in (ImageTrainSettings, ImageEvalSettings, ImageMeshSettings, ImageGifSettings, ImageLossWeights):
        assert cls.from_config({}) == cls(), cls.__name__


def test_the_composed_app_config_reads_as_the_defaults():
    """Hydra's composition of conf/task/fit_images.yaml (a DictConfig, interpolations resolved) is
    the default object, and overrides come through."""
    s = ImageTaskSettings.from_config(composed_task())
    assert s.subject == "torus" and dataclasses.replace(s, subject=None) == ImageTaskSettings()
    s = ImageTaskSettings.from_config(composed_task("task.train.lr=1e-3", "task.train.curvature_decay=null",
                                                    "task.eval.n_views=null", "task.train.weights.mask=0"))
    assert s.train.lr == 1e-3 and s.train.curvature_decay is None and s.eval.n_views is None
    assert s.train.weights == ImageLossWeights(mask=0.0)


def test_the_collapse_rule_and_the_shared_classes():
    """The collapse thresholds default to the rule's own, and read into it; metrics is fit_points'
    class (the keys agree); the optimiser keys default alike in both tasks."""
    assert ImageEvalSettings().collapse_rule() == CollapseRule()
    rule = ImageEvalSettings.from_config({"collapse_margin_db": 3, "collapse_min_recall": 0}).collapse_rule()
    assert rule == CollapseRule(margin_db=3.0, min_recall=0.0)
    assert ImageTaskSettings.NODES["metrics"] is PointTaskSettings.NODES["metrics"] is MetricsSettings
    assert ImageTrainSettings().optimizer_cfg() == PointTaskSettings().train.optimizer_cfg()


def test_nulls_and_normalised_values():
    t = ImageTrainSettings.from_config({"checkpoint_every": None, "max_seconds": 30, "hit_fraction": None,
                                        "fd_step": 0.01, "curvature_decay": [0, 10], "weights": {"rgb": 2}})
    assert t.checkpoint_every == 0 and t.max_seconds == 30.0 and t.hit_fraction is None
    assert t.fd_step == 0.01 and t.curvature_decay == (0, 10) and t.weights.rgb == 2.0
    assert t.numerical and not ImageTrainSettings(gradient="autograd").numerical
    ev = ImageEvalSettings.from_config({"every_steps": None, "at_seconds": [60, 120], "n_views": None})
    assert ev.every_steps == 0 and ev.at_seconds == (60.0, 120.0) and ev.n_views is None
    assert ImageEvalSettings.from_config({"at_seconds": None}).at_seconds == ()
    assert ImageGifSettings.from_config({"fps": 12}).fps == 12.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        t.lr = 1.0  # type: ignore[misc]


BAD = [  # (key under task., a bad value) per family of settings
    ("name", "fit_points"), ("subject", 3),
    ("train", 5), ("train.steps", 0), ("train.steps", 2.5), ("train.max_steps", 0), ("train.max_steps", 1.5),
    ("train.max_seconds", -1), ("train.schedule_clock", "wall"), ("train.batch_rays", 0),
    ("train.batch_rays", 1.5), ("train.hit_fraction", 1.5), ("train.hit_fraction", "most"),
    ("train.photometric", "l3"), ("train.lr", 0), ("train.lr", "abc"), ("train.lr", float("nan")),
    ("train.weight_decay", -1), ("train.schedule", "linear"), ("train.min_lr_factor", None),
    ("train.gamma", True), ("train.step_size", 0), ("train.warmup_steps", -1),
    ("train.weights", "heavy"), ("train.weights.rgb", -1), ("train.weights.mask", "abc"),
    ("train.weights.curvature", float("inf")), ("train.weights.background_match", -0.1),
    ("train.weights.volume", -0.01), ("train.volume_width", 0), ("train.volume_width", "wide"),
    ("train.volume_decay", [10, 5]), ("train.volume_decay", 3),
    ("train.view_ramp", [2500, 1500]), ("train.view_ramp", 7), ("train.curvature_floor", -0.1),
    ("train.curvature_floor", 2), ("train.curvature_floor", "half"),
    ("train.mask_loss", "dice"), ("train.mask_edge_px", -1),
    ("train.mask_edge_px", 0.5), ("train.gradient", "forward"), ("train.fd_step", 0), ("train.fd_step", 1),
    ("train.fd_step", True), ("train.curvature_decay", [100, 10]), ("train.curvature_decay", [1, 2, 3]),
    ("train.curvature_decay", 5), ("train.curvature_decay", [1.5, 2]), ("train.curvature_decay", [-1, 2]),
    ("train.n_eik_uniform", -1), ("train.n_eik_near", True), ("train.off_surface_scale", 0),
    ("train.pretrain_sphere_steps", -1), ("train.pretrain_radius", 0), ("train.max_nan_steps", 2.5),
    ("train.checkpoint_every", -5), ("train.keep_checkpoint", "all"),
    ("train.start", "cube"), ("train.start", None), ("train.hull", 3), ("train.hull.resolution", 4),
    ("train.hull.min_votes", 0), ("train.hull.dilate_px", -1), ("train.hull.threshold", 1.0),
    ("train.hull.min_seen", 1.5), ("train.hull.resolution", True),
    ("eval", [1]), ("eval.every_steps", 1.5), ("eval.at_seconds", [-1]), ("eval.at_seconds", 10),
    ("eval.n_views", 0), ("eval.n_views", "all"), ("eval.geometry", "yes"), ("eval.zero_level", 1), ("eval.save_meshes", "no"), ("eval.resolution", 4),
    ("eval.resolution", None),
    ("eval.n_samples", 0), ("eval.fail_on_collapse", "sometimes"), ("eval.collapse_margin_db", -1),
    ("eval.collapse_min_extent", "big"), ("eval.collapse_min_recall", True),
    ("eval.collapse_recall_tau_frac", float("inf")),
    ("mesh", None), ("mesh.resolution", 4), ("mesh.box", 0), ("mesh.block", 0), ("mesh.skip_factor", 0),
    ("mesh.skip_factor", 0.5),
    ("mesh.largest_component", 1), ("mesh.vertex_colors", 3), ("mesh.fill_cavities", "yes"),
    ("mesh.level", "high"), ("mesh.level", float("nan")), ("mesh.level", True),
    ("metrics.tau_frac", 0), ("metrics.n_samples", 0),
    ("gif.frames", -1), ("gif.size", 0), ("gif.fps", 0), ("gif.elevation_deg", 100), ("gif.elevation_deg", "up"),
]


@pytest.mark.parametrize("key,bad", BAD)
def test_a_bad_value_names_its_key(key, bad):
    with pytest.raises(ConfigError, match=rf"^{re.escape('task.' + key)}: ") as e:
        ImageTaskSettings.from_config(_set({**yaml_task(), "subject": "x"}, key, bad))
    assert e.value.field == f"task.{key}" and "\n" not in str(e.value)


def test_every_setting_has_a_bad_value_in_the_table():
    """The table above covers each key of the YAML (so a new setting gets its check tested)."""
    missing = set(flat_yaml(yaml_task())) - {k for k, _ in BAD}
    missing -= {"train.weights.eikonal", "train.weights.off_surface"}  # as rgb and mask: one loop checks them
    assert not missing, sorted(missing)


@pytest.mark.parametrize("node", ["", "train.", "train.weights.", "eval.", "mesh.", "metrics.", "gif."])
def test_an_unknown_key_is_refused_by_name(node):
    cfg = _set({**yaml_task(), "subject": "x"}, node + "bogus_key", 1)
    where = ("task." + node).rstrip(".")
    with pytest.raises(ConfigError, match=rf"^{re.escape(where)}: unknown .*bogus_key"):
        ImageTaskSettings.from_config(cfg)


def test_fit_points_keys_are_not_fit_images_keys():
    """The classes of keys that differ stay apart: fit_points' mesh options are refused here."""
    for key in ("cells_across", "max_resolution"):
        with pytest.raises(ConfigError, match=rf"^task\.mesh: unknown .*{key}"):
            ImageMeshSettings.from_config({key: 3})
    assert math.isclose(ImageMeshSettings().box, PointTaskSettings().mesh.box)
