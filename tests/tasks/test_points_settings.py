"""``task=fit_points``' settings (sdfrecon/tasks/points_settings.py): one default per setting,
equal to ``conf/task/fit_points.yaml``'s; bad values and unknown keys refused naming their key."""
from __future__ import annotations

import copy
import dataclasses
import re
from pathlib import Path

import pytest
import yaml

from sdfrecon.config.errors import ConfigError
from sdfrecon.tasks.points_settings import (CarveSettings, LossWeights, MeshSettings, PointTaskSettings,
                                            PointTrainSettings)

REPO = Path(__file__).resolve().parents[2]


def yaml_task() -> dict:
    return yaml.safe_load((REPO / "conf/task/fit_points.yaml").read_text())["task"]


def flat_settings(obj, prefix: str = "") -> dict:
    out = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            out |= flat_settings(v, f"{prefix}{f.name}.")
        else:
            out[prefix + f.name] = v
    return out


def flat_yaml(node: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in node.items():
        if isinstance(v, dict):
            out |= flat_yaml(v, f"{prefix}{k}.")
        else:
            out[prefix + k] = v
    return out


def assert_defaults_are_the_yaml(settings, node: dict) -> None:
    """Key by key, ``settings`` (a task's default settings) holds the values of YAML ``node`` (an
    interpolation such as ``subject``'s ``${dataset.name}``: None), and exactly its keys."""
    ours, theirs = flat_settings(settings), flat_yaml(node)
    assert set(ours) == set(theirs)
    for key, value in theirs.items():
        if isinstance(value, str) and value.startswith("${"):
            assert ours[key] is None, key
        elif isinstance(value, list):
            assert list(ours[key]) == value, key
        else:
            assert ours[key] == value and type(ours[key]) in (type(value), float), key


def test_defaults_are_the_yaml_values_key_by_key():
    """Every setting's default is the YAML's value (``subject``, an interpolation of the dataset's
    name there, defaults to None) and the YAML has exactly the settings' keys."""
    assert_defaults_are_the_yaml(PointTaskSettings(), yaml_task())
    # and the YAML read through from_config is the default object
    assert PointTaskSettings.from_config({**yaml_task(), "subject": None}) == PointTaskSettings()
    assert PointTrainSettings.from_config({}) == PointTrainSettings()


def test_the_composed_app_config_reads():
    """The app's resolved ``task`` node (a DictConfig) reads, with the overrides in it."""
    from hydra import compose, initialize_config_dir

    from sdfrecon.config.schemas import register_resolvers

    register_resolvers()
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        cfg = compose("config", overrides=["task=fit_points", "task.train.lr=1e-3", "task.train.carve=null",
                                           "task.train.eikonal_raw=null"])
    s = PointTaskSettings.from_config(cfg.task)
    assert s.subject == "bunny" and s.train.lr == 1e-3 and s.train.eikonal_raw is None
    assert s.train.carve.clearance == 0.0  # null: no carving
    assert dataclasses.replace(s, subject=None, train=PointTrainSettings()) == PointTaskSettings()


def test_nulls_and_normalised_values():
    t = PointTrainSettings.from_config({"checkpoint_every": None, "max_seconds": 30, "eikonal_raw": [1, 2, 1],
                                        "weights": {"normal": 0}, "carve": None})
    assert t.checkpoint_every == 0 and t.max_seconds == 30.0 and t.eikonal_raw == (1, 2, 1.0)
    assert t.weights == LossWeights(normal=0.0) and t.carve == CarveSettings(clearance=0.0)
    assert t.optimizer_cfg()["schedule"] == "cosine"
    with pytest.raises(dataclasses.FrozenInstanceError):
        t.lr = 1.0  # type: ignore[misc]
    assert MeshSettings.from_config({"box": 1}).box == 1.0


def _set(node: dict, dotted: str, value) -> dict:
    node = copy.deepcopy(node)
    *parents, last = dotted.split(".")
    d = node
    for p in parents:
        d = d[p]
    d[last] = value
    return node


BAD = [  # (key under task., a bad value) per family of settings
    ("name", "fit_images"), ("box_fill", 0), ("box_fill", "big"),
    ("train.steps", 0), ("train.batch_points", -1), ("train.n_near", 1.5), ("train.n_uniform", True),
    ("train.max_seconds", -1), ("train.schedule_clock", 1), ("train.max_steps", 0), ("train.lr", -1), ("train.lr", "abc"), ("train.lr", float("nan")),
    ("train.near_sigma", 0), ("train.weight_decay", -0.1), ("train.min_lr_factor", None),
    ("train.eikonal_on_surface", "yes"), ("train.schedule", "linear"), ("train.step_size", 0),
    ("train.warmup_steps", -1), ("train.weights", "heavy"), ("train.weights.normal", -1),
    ("train.weights.eikonal", "abc"), ("train.estimate_normals_k", 2), ("train.eikonal_raw", [300, 100, 0.1]),
    ("train.eikonal_raw", [1, 2]), ("train.eikonal_raw", 5), ("train.carve", 3), ("train.carve.clearance", -1),
    ("train.carve.clearance", "abc"), ("train.carve.resolution", 4), ("train.curvature_step", 0),
    ("train.off_surface_scale", -1), ("train.free_space_margin", -1), ("train.pretrain_sphere_steps", -1),
    ("train.pretrain_radius", 0), ("train.max_nan_steps", 2.5), ("train.checkpoint_every", -5),
    ("train.keep_checkpoint", "all"), ("train.residual_support", -2), ("train.residual_support", 1.5),
    ("train.scan.unknown_pixels", -1), ("train.scan.unknown_pixels", 2.5), ("train.scan.block_hidden", "yes"),
    ("train.scan.hidden_enclosed", -0.1), ("train.scan.hidden_enclosed", 1.5), ("train.scan.hidden_enclosed", "half"),
    ("train.scan.bound_depth", -1), ("train.scan.hidden_pairs", -1), ("train.scan.hidden_pairs", 14),
    ("train.scan.hidden_pairs", 1.5), ("train.scan.shadow_cap", 0), ("train.scan.shadow_cap", "far"),
    ("train.scan.rim_thickness", "yes"), ("train.scan.rim_samples", -1), ("train.scan.rim_samples", 2.5),
    ("train.scan.hidden_bound", 1), ("train.scan.near_walls", "yes"), ("train.scan.near_walls", True),
    ("train.weights.residual", -1), ("train.scan.residual", "yes"),
    ("eval.every_steps", 1.5), ("eval.at_seconds", [-1]), ("eval.at_seconds", 10), ("eval.resolution", 4),
    ("eval.n_samples", 0),
    ("mesh.resolution", 4), ("mesh.max_resolution", 4), ("mesh.cells_across", -1), ("mesh.box", 0),
    ("mesh.block", 0), ("mesh.skip_factor", 0), ("mesh.skip_factor", 0.5), ("mesh.largest_component", 1),
    ("mesh.min_points", -1), ("mesh.min_points", 2.5),
    ("metrics.tau_frac", 0), ("metrics.n_samples", 0),
    ("gif.frames", -1), ("gif.size", 0), ("gif.fps", 0),
]


@pytest.mark.parametrize("key,bad", BAD)
def test_a_bad_value_names_its_key(key, bad):
    with pytest.raises(ConfigError, match=rf"^{re.escape('task.' + key)}: ") as e:
        PointTaskSettings.from_config(_set({**yaml_task(), "subject": "x"}, key, bad))
    assert e.value.field == f"task.{key}" and "\n" not in str(e.value)


@pytest.mark.parametrize("node", ["", "train.", "train.weights.", "train.carve.", "eval.", "mesh.", "metrics.", "gif."])
def test_an_unknown_key_is_refused_by_name(node):
    cfg = _set({**yaml_task(), "subject": "x"}, node + "bogus_key", 1)
    where = ("task." + node).rstrip(".")
    with pytest.raises(ConfigError, match=rf"^{re.escape(where)}: unknown .*bogus_key"):
        PointTaskSettings.from_config(cfg)
