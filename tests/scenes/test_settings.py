"""Scene and camera settings (sdfrecon/scenes/settings.py, sdfrecon/geometry/camera.py): the defaults are
the YAML's (conf/scene/torus.yaml's view, conf/camera/*.yaml), bad values and unknown keys fail
with a ConfigError naming the key by its path, and settings objects build what their nodes do."""
from __future__ import annotations

import pytest
import torch

from sdfrecon.config.errors import ConfigError
from sdfrecon.geometry.camera_settings import (CAMERA_SETTINGS, CameraSettings, FibonacciCameraSettings, ViewSettings,
                                               cameras_from_config)
from sdfrecon.scenes.build import build_scene
from sdfrecon.scenes.settings import BoundsSettings, RingSettings, SceneSettings

TORUS = {"type": "torus", "R": 1.0, "r": 0.25}


def test_scene_yaml_reads_into_its_settings(scene_yaml):
    """torus.yaml: its view is ViewSettings' defaults, its null bounds BoundsSettings'."""
    s = SceneSettings.from_config(scene_yaml("torus"))
    assert s.name == "torus" and s.view == ViewSettings() and s.bounds == BoundsSettings()
    assert len(SceneSettings.from_config(scene_yaml("complex")).objects) == 3
    assert RingSettings(count=3) == RingSettings.from_config({"count": 3, "axis": "z"}, "scene.objects[0].ring")


@pytest.mark.parametrize("cfg,field", [
    ({"objects": [TORUS], "view": {"width": 0}}, "scene.view.width"),
    ({"objects": [TORUS], "view": {"fov_deg": 180.0}}, "scene.view.fov_deg"),
    ({"objects": [TORUS], "view": {"radius": -1.0}}, "scene.view.radius"),
    ({"objects": [TORUS], "view": {"up": "w"}}, "scene.view.up"),
    ({"objects": [TORUS], "view": {"target": [0, 0]}}, "scene.view.target"),
    ({"objects": [TORUS], "view": {"n_views": True}}, "scene.view.n_views"),
    ({"objects": [TORUS], "view": {"heigth": 8}}, "scene.view"),
    ({"objects": [TORUS], "view": 3}, "scene.view"),
    ({"objects": [TORUS], "bounds": {"radius": 1.0, "centre": [0, 0, 0]}}, "scene.bounds"),
    ({"objects": [TORUS], "bounds": 0}, "scene.bounds"),
    ({"objects": [TORUS], "colour": "red"}, "scene"),
    ({"objects": [{"group": [TORUS], "color": [1, 0, 0]}]}, "scene.objects[0]"),
    ({"objects": [{"op": "union", "children": [TORUS], "blend": 1}]}, "scene.objects[0]"),
    ({"objects": [{"op": "union", "children": [TORUS], "k": -1}]}, "scene.objects[0].k"),
    ({"objects": [{"ring": {"count": 2, "spacing": 1.0}, "item": TORUS}]}, "scene.objects[0].ring"),
    ({"objects": [{"ring": {"count": 2}, "item": TORUS, "center": [0, 0, 0]}]}, "scene.objects[0]"),
    ({"objects": [{"ring": {"count": 2, "hue_step": "x"}, "item": TORUS}]}, "scene.objects[0].ring.hue_step"),
    ({"objects": [{"group": [TORUS], "rotation": [0, 0]}]}, "scene.objects[0].rotation"),
])
def test_bad_scene_values_name_their_path(cfg, field):
    with pytest.raises(ConfigError) as e:
        build_scene(cfg)
    assert e.value.field == field, str(e.value)


@pytest.mark.parametrize("cfg,field", [
    ({"kind": "orbit", "n_views": 0}, "camera.n_views"),
    ({"kind": "orbit", "radius": 0.0}, "camera.radius"),
    ({"kind": "orbit", "elevation_deg": float("nan")}, "camera.elevation_deg"),
    ({"kind": "sphere", "min_elevation_deg": 50.0, "max_elevation_deg": 10.0}, "camera.min_elevation_deg"),
    ({"kind": "look_at", "eye": "origin"}, "camera.eye"),
    ({"kind": "orbit", "focal": 0.0}, "camera.focal"),
    ({"kind": "orbit", "fov_deg": 0.0}, "camera.fov_deg"),
    ({"kind": "orbit", "start_azimuth_deg": "north"}, "camera.start_azimuth_deg"),
    ({"kind": "orbit", "bogus": 1}, "camera"),
    ({"kind": 3}, "camera.kind"),
    ("orbit", "camera"),
])
def test_bad_camera_values_name_their_key(cfg, field):
    with pytest.raises(ConfigError) as e:
        cameras_from_config(cfg)
    assert e.value.field == field, str(e.value)


def test_kinds_take_their_defaults_and_one_key_set():
    """Each kind's class holds its own defaults; every kind takes every camera key, so switching
    the kind on the command line keeps the node valid; a kind-less node is an orbit."""
    assert {k: c().kind for k, c in CAMERA_SETTINGS.items()} == {k: k for k in CAMERA_SETTINGS}
    assert CameraSettings.from_config({"n_views": 4}).kind == "orbit"
    fib = CameraSettings.from_config({"kind": "fibonacci", "elevation_deg": 10.0})
    assert isinstance(fib, FibonacciCameraSettings) and (fib.min_elevation_deg, fib.max_elevation_deg) == (-90, 90)
    with pytest.raises(ConfigError, match="camera.kind: expected 'orbit', got 'sphere'"):
        CameraSettings(kind="sphere")


def test_settings_objects_build_what_their_nodes_build(scene_yaml):
    node = {"kind": "orbit", "n_views": 3, "radius": 4.0, "width": 16, "height": 12, "up": "y",
            "target": [0.5, 0, 0]}
    a, b = cameras_from_config(node), cameras_from_config(CameraSettings.from_config(node))
    assert len(a) == 3 and all(torch.equal(x.c2w, y.c2w) and x.fx == y.fx for x, y in zip(a, b))
    vec_up = cameras_from_config({**node, "up": [0.0, 1.0, 0.0]})  # a vector up is the axis it names
    assert all(torch.allclose(x.c2w, y.c2w) for x, y in zip(a, vec_up))
    s = build_scene(SceneSettings.from_config(scene_yaml("complex")))
    assert len(s) == len(build_scene(scene_yaml("complex"))) == 158
