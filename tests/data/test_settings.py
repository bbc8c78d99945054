"""Dataset settings (sdfrecon/data/settings.py): one default per key, equal to the kind's
``conf/dataset/<kind>.yaml``; bad values and unknown keys refused with a ConfigError naming the
key; the readers take the settings objects as well as config nodes."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from sdfrecon.config.errors import ConfigError
from sdfrecon.data import points_settings as PS
from sdfrecon.data import settings as S
from sdfrecon.data.points import load_point_cloud
from sdfrecon.data.split import load_multiview
from sdfrecon.geometry.camera_settings import CameraSettings, SphereCameraSettings
from tests.data.test_multiview import make_blender

REPO = Path(__file__).resolve().parents[2]

#: each dataset YAML, the class its kind reads it into
YAMLS = {"synthetic": S.SyntheticSettings, "nerf_synthetic": S.NerfSyntheticSettings, "lego": S.NerfSyntheticSettings,
         "mesh_views": S.MeshViewsSettings, "dtu": S.DtuSettings, "nerfstudio": S.NerfstudioSettings,
         "colmap": S.ColmapSettings, "bunny": PS.BunnySettings, "points": PS.PointFileSettings,
         "mesh": PS.MeshPointsSettings, "scene": PS.ScenePointsSettings}
#: keys a YAML sets to a value its kind has no default for (the subject's name, the input file)
OWN = {"lego": {"name", "root"}}


def yaml_node(name: str) -> dict:
    node = yaml.safe_load((REPO / "conf" / "dataset" / f"{name}.yaml").read_text())
    if "defaults" in node:  # lego.yaml: nerf_synthetic.yaml, then its own keys
        base = {}
        for d in node.pop("defaults"):
            if not d.startswith("base_"):  # base_*: the schema (sdfrecon/config/schemas.py), no file
                base |= yaml_node(d) if d != "_self_" else node
        return base
    return node


def default(cls: type, name: str):
    f = {f.name: f for f in dataclasses.fields(cls)}[name]
    return f.default_factory() if f.default is dataclasses.MISSING else f.default


def same(ours, theirs) -> bool:
    if isinstance(theirs, list):
        return list(ours) == theirs
    return ours == theirs and type(ours) in (type(theirs), float)


@pytest.mark.parametrize("name", list(YAMLS))
def test_defaults_are_the_yaml_values_key_by_key(name):
    """The YAML has exactly its class's keys, and each literal value is the class default
    (interpolations and ``???`` are the required or derived keys: their default is None)."""
    cls, node = YAMLS[name], yaml_node(name)
    assert set(node) == {f.name for f in dataclasses.fields(cls)}, name
    for key, value in node.items():
        ours = default(cls, key)
        if key in OWN.get(name, ()) or key == "camera" and name == "synthetic":
            continue  # lego's own; the synthetic cameras interpolate the scene's view (below)
        if isinstance(value, str) and (value.startswith("${") or value == "???"):
            assert ours is None, (name, key)
        elif isinstance(value, dict):  # mesh_views' camera block
            assert set(value) == {f.name for f in dataclasses.fields(ours)}
            assert all(same(getattr(ours, k), v) for k, v in value.items()), (name, key)
        else:
            assert same(ours, value), (name, key, ours, value)


def _composed(*overrides: str):
    from hydra import compose, initialize_config_dir

    from sdfrecon.config.root import to_plain
    from sdfrecon.config.schemas import register_resolvers

    register_resolvers()
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        return to_plain(compose(config_name="config", overrides=list(overrides)))


def test_camera_defaults_are_the_composed_yaml_of_the_default_scene():
    """The camera classes' defaults are conf/camera/*.yaml and synthetic.yaml's camera block as
    the default scene (torus) resolves them; the scene's view block is ViewSettings'."""
    from sdfrecon.geometry.camera_settings import LookAtCameraSettings, ViewSettings

    def check(obj, node):
        for key, value in node.items():
            assert same(getattr(obj, key), value), (key, getattr(obj, key), value)

    cfg = _composed("task=fit_images")
    check(SphereCameraSettings(), cfg["dataset"]["camera"])
    check(CameraSettings(), cfg["camera"])
    check(ViewSettings(), cfg["scene"]["view"])
    check(LookAtCameraSettings(), _composed("camera=look_at")["camera"])
    # the composed app configs read into their classes
    assert S.MultiViewSettings.from_config(cfg["dataset"]).camera == SphereCameraSettings(where="dataset.camera")
    for task, ds in (("fit_points", "bunny"), ("fit_points", "mesh"), ("fit_points", "scene"),
                     ("fit_images", "lego"), ("fit_images", "mesh_views")):
        node = _composed(f"task={task}", f"dataset={ds}", "dataset.path=procedural:plane")["dataset"] \
            if ds == "mesh_views" else _composed(f"task={task}", f"dataset={ds}")["dataset"]
        family = PS.PointDatasetSettings if task == "fit_points" else S.MultiViewSettings
        assert isinstance(family.from_config(node), YAMLS[ds])


BASE = {"nerf_synthetic": {"root": "r"}, "synthetic": {"camera": {}}, "mesh_views": {"path": "procedural:plane"},
        "dtu": {"root": "r"}, "nerfstudio": {"root": "r"}, "colmap": {"root": "r"}}

BAD = [
    # every multi-view kind
    ("dtu", "background", [2.0, 0.0, 0.0], "dataset.background"),
    ("dtu", "n_views", 0, "dataset.n_views"),
    ("colmap", "n_views", "most", "dataset.n_views"),
    ("synthetic", "eval_views", -1, "dataset.eval_views"),
    ("synthetic", "eval_views", [0.5], "dataset.eval_views"),
    ("synthetic", "eval_views", "half", "dataset.eval_views"),
    ("nerfstudio", "view_seed", 1.5, "dataset.view_seed"),
    ("mesh_views", "gt_mesh", 3, "dataset.gt_mesh"),
    ("dtu", "n_gt_points", 0, "dataset.n_gt_points"),
    ("colmap", "up", [0.0, 0.0, 0.0], "dataset.up"),
    ("mesh_views", "up", "w", "dataset.up"),
    # synthetic
    ("synthetic", "camera", None, "dataset.camera"),
    ("synthetic", "camera", {"kind": "fisheye"}, "dataset.camera.kind"),
    ("synthetic", "camera", {"width": 0}, "dataset.camera.width"),
    ("synthetic", "camera", {"fov_deg": 200.0}, "dataset.camera.fov_deg"),
    ("synthetic", "camera", {"min_elevation_deg": 80.0}, "dataset.camera.min_elevation_deg"),
    ("synthetic", "camera", {"up": "w"}, "dataset.camera.up"),
    ("synthetic", "camera", {"target": [0, 0]}, "dataset.camera.target"),
    ("synthetic", "camera", {"focal": -1.0}, "dataset.camera.focal"),
    ("synthetic", "camera", {"raduis": 3.0}, "dataset.camera"),
    ("synthetic", "ambient", 2.0, "dataset.ambient"),
    ("synthetic", "light_dir", [0, 0, 0], "dataset.light_dir"),
    ("synthetic", "environment", "fog", "dataset.environment"),
    ("synthetic", "use_masks", "yes", "dataset.use_masks"),
    ("synthetic", "bound_margin", -1.0, "dataset.bound_margin"),
    ("synthetic", "bound_margin", 0.9, "dataset.bound_margin"),  # (≥ 1 for every kind, as mesh_views)
    ("synthetic", "n_gt_points", 5, "dataset.n_gt_points"),
    # mesh_views
    ("mesh_views", "path", None, "dataset.path"),
    ("mesh_views", "camera", None, "dataset.camera"),
    ("mesh_views", "camera", {"kind": "spiral"}, "dataset.camera.kind"),
    ("mesh_views", "camera", {"radius_factor": 1.0}, "dataset.camera.radius_factor"),
    ("mesh_views", "camera", {"n_views": 2.5}, "dataset.camera.n_views"),
    ("mesh_views", "camera", {"elevation_deg": 91.0}, "dataset.camera.elevation_deg"),
    ("mesh_views", "camera", {"fov_deg": "wide"}, "dataset.camera.fov_deg"),
    ("mesh_views", "camera", {"radius": 3.0}, "dataset.camera"),
    ("mesh_views", "supersample", 0, "dataset.supersample"),
    ("mesh_views", "color", [2.0, 0.0, 0.0], "dataset.color"),
    ("mesh_views", "specular_power", 0.0, "dataset.specular_power"),
    ("mesh_views", "smooth_shading", "x", "dataset.smooth_shading"),
    ("mesh_views", "bound_margin", 0.5, "dataset.bound_margin"),
    ("mesh_views", "cache", 1, "dataset.cache"),
    # captures
    ("nerf_synthetic", "size", 0, "dataset.size"),
    ("nerf_synthetic", "cache_dir", 5, "dataset.cache_dir"),
    ("nerf_synthetic", "split", "dev", "dataset.split"),
    ("nerf_synthetic", "eval_split", "later", "dataset.eval_split"),
    ("nerf_synthetic", "holdout_every", 1, "dataset.holdout_every"),
    ("nerf_synthetic", "bound_center", None, "dataset.bound_center"),
    ("nerf_synthetic", "bound_radius", 0.0, "dataset.bound_radius"),
    ("nerf_synthetic", "use_masks", "no", "dataset.use_masks"),
    ("dtu", "use_masks", 1, "dataset.use_masks"),
    ("dtu", "cameras_file", "", "dataset.cameras_file"),
    ("dtu", "bound_radius", None, "dataset.bound_radius"),
    ("nerfstudio", "camera_ratio", 0.0, "dataset.camera_ratio"),
    ("nerfstudio", "holdout_every", 1.5, "dataset.holdout_every"),
    ("nerfstudio", "transforms", None, "dataset.transforms"),
    ("nerfstudio", "bound_center", "abc", "dataset.bound_center"),
    ("colmap", "bound_radius", -1.0, "dataset.bound_radius"),
    ("colmap", "sparse_dir", None, "dataset.sparse_dir"),
    ("colmap", "masks_dir", 3, "dataset.masks_dir"),
    # any kind: keys of another kind, a misspelt key, another kind's class
    ("dtu", "holdout_every", 8, "dataset"),
    ("colmap", "rooot", "r", "dataset"),
    ("nerf_synthetic", "kind", "blender", "dataset.kind"),
]


def _ids(rows: list[tuple]) -> list[str]:
    return [f"{kind}-{key}-{value!r}" for kind, key, value, _ in rows]


@pytest.mark.parametrize("kind,key,value,field", BAD, ids=_ids(BAD))
def test_bad_multiview_values_name_their_key(kind, key, value, field):
    node = {"kind": kind, **BASE[kind], key: value}
    with pytest.raises(ConfigError) as e:
        S.MultiViewSettings.from_config(node)
    assert e.value.field == field, str(e.value)
    assert str(e.value).startswith(f"{field}: ")


BAD_POINTS = [
    ("points", "split", "halves", "dataset.split"),
    ("bunny", "key", 5, "dataset.key"),
    ("mesh", "n_points", 3, "dataset.n_points"),
    ("mesh", "n_points", "many", "dataset.n_points"),
    ("scene", "n_held_out", 0, "dataset.n_held_out"),
    ("scene", "use_normals", "y", "dataset.use_normals"),
    ("mesh", "up", [0.0, 0.0], "dataset.up"),
    ("points", "n_points", 100, "dataset"),
    ("scene", "seed", 3, "dataset"),
    ("bunny", "kind", 5, "dataset.kind"),
]


@pytest.mark.parametrize("kind,key,value,field", BAD_POINTS, ids=_ids(BAD_POINTS))
def test_bad_point_values_name_their_key(kind, key, value, field):
    with pytest.raises(ConfigError) as e:
        load_point_cloud({"kind": kind, key: value})
    assert e.value.field == field, str(e.value)


def test_unknown_options_are_listed_and_kinds_dispatch():
    with pytest.raises(ConfigError, match=r"dataset: unknown option\(s\) \['rooot'\]"):
        S.MultiViewSettings.from_config({"kind": "dtu", "rooot": "x"})
    with pytest.raises(ConfigError, match="dataset.kind: unknown multi-view dataset kind 'blob'"):
        load_multiview({"kind": "blob"})
    with pytest.raises(ConfigError, match="dataset.kind: unknown dataset kind None"):
        load_point_cloud({})
    with pytest.raises(ConfigError, match="dataset.kind: expected 'dtu', got 'colmap'"):
        S.DtuSettings.from_config({"kind": "colmap"})
    assert isinstance(S.DtuSettings.from_config({"root": "x"}), S.DtuSettings)  # a kind's class: kind optional
    with pytest.raises(TypeError, match="family's base"):
        S.MultiViewSettings()
    # a null is a value where the YAML documents one; a missing key takes the default
    s = S.MultiViewSettings.from_config({"kind": "nerf_synthetic", "root": "r", "size": None, "eval_views": [3, 1]})
    assert s.size is None and s.eval_views == (3, 1) and s.holdout_every == 10 and s.up == (0.0, 0.0, 1.0)


def test_readers_take_settings_objects(tmp_path):
    """load_multiview / load_point_cloud read a settings object exactly as its config node."""
    make_blender(tmp_path / "ds", n=5, size=8)
    node = {"kind": "nerf_synthetic", "root": str(tmp_path / "ds"), "size": None, "cache": False, "eval_views": 2}
    a, b = load_multiview(node), load_multiview(S.NerfSyntheticSettings(**{k: v for k, v in node.items()}))
    assert torch.equal(a.full.images, b.full.images) and (a.train_idx, a.eval_idx) == (b.train_idx, b.eval_idx)
    pts = np.random.default_rng(0).normal(size=(64, 3))
    np.save(tmp_path / "p.npy", pts)
    cloud = load_point_cloud(PS.PointFileSettings(path=str(tmp_path / "p.npy"), split="none"))
    assert cloud.name == "points" and np.array_equal(cloud.points, pts)
