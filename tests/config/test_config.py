"""The Hydra configs under conf/: every YAML file is composed and resolved by a test.

Each option of each config group (conf/<group>/<name>.yaml) is composed with the override
``<group>=<name>`` (``+<group>=<name>`` for groups outside the root defaults list) through
Hydra's compose API, the composed choice is checked, and the config is resolved (all but the
``hydra`` node, whose run dir needs a live Hydra job). Scenes and cameras are built from each
scene config. A final test checks that no file under conf/ was left out.
"""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from sdfrecon.config.schemas import register_resolvers
from sdfrecon.geometry.camera_settings import cameras_from_config
from sdfrecon.render.surface import SurfaceRenderOptions
from sdfrecon.scenes.build import build_scene
from sdfrecon.tasks import TASKS

CONF_DIR = Path(__file__).resolve().parents[2] / "conf"
register_resolvers()  # the CLI registers these at import; the configs use them (e.g. ${stem:})


def _config_files() -> list[Path]:
    return sorted(CONF_DIR.rglob("*.yaml"))


def _option(path: Path) -> tuple[str | None, str]:
    """(group, name) of a config file; group None for the root config.yaml."""
    rel = path.relative_to(CONF_DIR)
    if len(rel.parts) == 1:
        return None, rel.stem
    return "/".join(rel.parts[:-1]), rel.stem


def _root_default_groups() -> set[str]:
    defaults = yaml.safe_load((CONF_DIR / "config.yaml").read_text()).get("defaults", [])
    return {next(iter(d)) for d in defaults if isinstance(d, dict)}


def _is_global(path: Path) -> bool:
    return "@package _global_" in path.read_text().split("\n\n", 1)[0]


def _overrides(group: str, name: str) -> list[str]:
    """The override selecting conf/<group>/<name>.yaml, plus placeholders for its `???` values."""
    path = CONF_DIR / group / f"{name}.yaml"
    sel = f"{group}={name}" if group in _root_default_groups() or group.startswith("hydra/") else f"+{group}={name}"
    package = "" if _is_global(path) else group.replace("/", ".") + "."
    body = yaml.safe_load(path.read_text()) or {}
    fill = [f"{package}{k}=placeholder_{k}.xyz" for k, v in body.items() if v == "???"]
    # a profile tunes task=fit_images' keys (its schema refuses them on other tasks)
    return ["task=fit_images", sel, *fill] if group == "profile" else [sel, *fill]


OPTIONS = [_option(p) for p in _config_files()]
GROUP_OPTIONS = [o for o in OPTIONS if o[0] is not None]
SCENES = [name for group, name in OPTIONS if group == "scene"]
CAMERAS = [name for group, name in OPTIONS if group == "camera"]
COMPOSED: set[tuple[str | None, str]] = set()


def _compose(overrides: list[str], hydra_cfg: bool = True):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name="config", overrides=overrides, return_hydra_config=hydra_cfg)


def _resolve(cfg) -> dict:
    """Resolve every non-hydra key (raises on a broken or missing interpolation)."""
    out = {}
    for k in cfg:
        if k == "hydra":
            continue
        v = cfg[k]  # resolves scalar interpolations
        out[k] = OmegaConf.to_container(v, resolve=True, throw_on_missing=True) \
            if OmegaConf.is_config(v) else v
    return out


def test_root_config_composes_with_its_defaults():
    """conf/config.yaml composes with its defaults (render the torus) and resolves completely."""
    cfg = _compose([])
    choices = cfg.hydra.runtime.choices
    assert (choices.task, choices.scene, choices.camera, choices.renderer) == \
        ("render", "torus", "orbit", "sphere_tracer")
    full = _resolve(cfg)
    assert full["device"] == "auto" and full["runs_dir"] == "runs" and full["sweep_name"] == "adhoc"
    assert full["camera"]["width"] == full["scene"]["view"]["width"]
    # without the hydra node the whole config resolves in one go
    plain = OmegaConf.to_container(_compose([], hydra_cfg=False), resolve=True)
    assert "hydra" not in plain and plain["task"]["name"] == "render"
    COMPOSED.add((None, "config"))


@pytest.mark.parametrize("group,name", GROUP_OPTIONS, ids=[f"{g}={n}" for g, n in GROUP_OPTIONS])
def test_group_option_composes_and_resolves(group, name):
    """Selecting conf/<group>/<name>.yaml composes, records the choice, and resolves."""
    cfg = _compose(_overrides(group, name))
    assert cfg.hydra.runtime.choices[group] == name
    full = _resolve(cfg)
    assert full["task"]["name"] in TASKS
    if group.startswith("hydra/"):  # Hydra's own groups live under cfg.hydra (launchers)
        node = cfg
        for part in group.split("/"):
            node = node[part]
        assert "_target_" in node
    elif not _is_global(CONF_DIR / group / f"{name}.yaml"):
        node = full
        for part in group.split("/"):
            node = node[part]
        assert isinstance(node, dict) and node
    if group == "renderer" and name == "volume":  # task=fit_images' renderer
        from sdfrecon.render.settings import RendererSettings

        assert set(full["renderer"]) <= RendererSettings.KEYS
        assert RendererSettings.from_config(full["renderer"]).volume.sampling.n_coarse > 0
    elif group == "renderer":
        opts = SurfaceRenderOptions.from_config(full["renderer"])
        assert opts.max_iters > 0 and opts.eps > 0
        if name == "brute_force":
            assert (opts.compaction, opts.culling) == (False, False)
    if group == "task":
        assert full["task"]["name"] == name
    if group == "camera":
        cams = cameras_from_config(cfg.camera)
        assert cams and cams[0].width == full["scene"]["view"]["width"]
    if group == "scene":
        assert full["scene"]["name"] == name
    COMPOSED.add((group, name))


@pytest.mark.parametrize("scene", SCENES)
@pytest.mark.parametrize("camera", CAMERAS)
def test_scene_and_cameras_build(scene, camera):
    """Every scene config builds into a scene and every camera config into cameras from the
    scene's view block; the cameras sit outside the scene's bounds."""
    cfg = _compose([f"scene={scene}", f"camera={camera}"], hydra_cfg=False)
    built = build_scene(cfg.scene)
    assert len(built) >= 1 and built.name == scene
    cams = cameras_from_config(cfg.camera)
    view = cfg.scene.view
    assert len(cams) == (view.n_views if camera == "orbit" else 1)
    for cam in cams:
        assert (cam.width, cam.height) == (view.width, view.height)
        assert float((cam.center - built.bound_center).norm()) > built.bound_radius


def test_every_config_file_was_composed():
    """Each YAML file under conf/ is composed: by the tests above, or here for any of them that
    this session did not select (so the check holds under ``-k`` too)."""
    files = {_option(p) for p in _config_files()}
    assert files == set(OPTIONS), "conf/ changed while the tests ran"
    assert set(GROUP_OPTIONS) | {(None, "config")} == files
    for group, name in sorted(files - COMPOSED, key=str):
        if group is None:
            test_root_config_composes_with_its_defaults()
        else:
            test_group_option_composes_and_resolves(group, name)
    assert COMPOSED == files


@pytest.mark.parametrize("value,ok", [("true", True), ("false", True), ("True", True), ("yes", False),
                                      ("on", False), ("1", False), ("3", False), ("null", False)])
def test_a_flag_on_the_command_line_is_written_true_or_false(value, ok):
    """The schemas type flags as booleans, whose node would read yes, on, 1 or 3 as true: the one
    strict parse (check_flag_overrides) refuses them, naming the key; a number key is not a flag."""
    from sdfrecon.config.errors import ConfigError
    from sdfrecon.config.root import check_flag_overrides

    overrides = ["task=fit_images", f"task.eval.zero_level={value}", "task.train.steps=3"]
    cfg = _compose(overrides, hydra_cfg=False) if value != "null" else _compose(overrides[:1], hydra_cfg=False)
    if ok:
        check_flag_overrides(overrides, cfg)
        assert isinstance(cfg.task.eval.zero_level, bool)
        return
    with pytest.raises(ConfigError, match=r"task\.eval\.zero_level: must be true or false"):
        check_flag_overrides(overrides, cfg)


def test_fit_images_default_recipe_builds_its_field():
    """task=fit_images composes to the recipe issue 32 measured (64 coarse samples a ray, the
    schedule on the budget's clock, the colour's 512² triplane) and builds a field whose triplane
    learns at the grids' rate."""
    from sdfrecon.models.field import SurfaceField
    from sdfrecon.render.settings import RendererSettings
    from sdfrecon.tasks.images_settings import ImageTaskSettings

    cfg = _compose(["task=fit_images"], hydra_cfg=False)
    plain = OmegaConf.to_container(cfg, resolve=True)
    assert RendererSettings.from_config(plain["renderer"]).volume.sampling.n_coarse == 64
    assert ImageTaskSettings.from_config(cfg.task).train.schedule_clock == "budget"
    field = SurfaceField.from_config(plain["model"], (0.0, 0.0, 0.0), 1.0)
    assert field.color_net.planes.shape == (3, 4, 512, 512)
    groups = field.param_groups(1e-3, 10.0)
    assert any(p is field.color_net.planes for p in groups[1]["params"]) and groups[1]["lr"] == pytest.approx(1e-2)
