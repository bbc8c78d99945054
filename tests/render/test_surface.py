"""Surface rendering (sdfrecon/render/surface.py, shading.py): images, shading modes, options."""
from __future__ import annotations

import pytest
import torch

from sdfrecon.config.errors import ConfigError
from sdfrecon.render.shading import shade
from sdfrecon.render.surface import SurfaceRenderOptions, render_surface
from sdfrecon.scenes.build import build_scene


def test_outputs_shapes_and_ranges(torus_scene, small_camera):
    """rgb/normal (H, W, 3), depth/mask/iterations (H, W) on the CPU; rgb in [0, 1]; depth 0 and
    the background colour where nothing is hit; unit normals on hits."""
    bg = (0.1, 0.2, 0.3)
    out = render_surface(torus_scene, small_camera, SurfaceRenderOptions(background=bg))
    h, w = 48, 48
    assert out.rgb.shape == out.normal.shape == (h, w, 3)
    assert out.depth.shape == out.mask.shape == out.iterations.shape == (h, w)
    assert out.mask.dtype == torch.bool and out.iterations.dtype == torch.int32
    assert all(t.device.type == "cpu" for t in (out.rgb, out.depth, out.mask))
    assert 0.05 < out.mask.float().mean() < 0.95
    assert out.rgb.min() >= 0 and out.rgb.max() <= 1
    assert torch.all(out.rgb[~out.mask] == torch.tensor(bg))
    assert torch.all(out.depth[~out.mask] == 0) and torch.all(out.depth[out.mask] > 0)
    n = out.normal[out.mask]
    assert torch.allclose(n.norm(dim=-1), torch.ones(len(n)), atol=1e-4)
    assert torch.all(out.normal[~out.mask] == 0)
    assert out.seconds > 0
    assert torch.equal(out.mask.reshape(-1), out.trace.hit)


def test_hit_pixels_are_lit_with_the_primitive_colour(small_camera):
    """Lambert shading with a headlight: hit pixels are the primitive colour scaled by ≤ 1,
    at least the ambient share."""
    colour = torch.tensor([0.9, 0.3, 0.1])
    scene = build_scene({"objects": [{"type": "sphere", "radius": 0.8, "color": colour.tolist()}]})
    out = render_surface(scene, small_camera, SurfaceRenderOptions(ambient=0.25, light_dir=None))
    rgb = out.rgb[out.mask]
    scale = rgb / colour
    assert torch.allclose(scale, scale[:, :1].expand_as(scale), atol=1e-5)  # grey light
    assert float(scale.min()) >= 0.25 - 1e-6 and float(scale.max()) <= 1.0 + 1e-6
    # the pixel facing the camera is fully lit (headlight along the normal)
    assert float(out.rgb[24, 24, 0]) == pytest.approx(0.9, abs=0.02)


def test_color_false_skips_rgb_and_normals(torus_scene, small_camera):
    """color=False renders geometry only: rgb and normal are None, depth and mask unchanged."""
    full = render_surface(torus_scene, small_camera, SurfaceRenderOptions())
    geo = render_surface(torus_scene, small_camera, SurfaceRenderOptions(color=False))
    assert geo.rgb is None and geo.normal is None
    assert torch.equal(geo.mask, full.mask) and torch.equal(geo.depth, full.depth)


@pytest.mark.parametrize("mode", ["lambert", "rainbow", "normals"])
def test_shading_modes(mode, torus_scene, small_camera):
    """Each shading mode renders valid colours; 'normals' encodes the normal as n/2 + 1/2 and
    'rainbow' varies the albedo across the object."""
    out = render_surface(torus_scene, small_camera, SurfaceRenderOptions(shading=mode))
    rgb = out.rgb[out.mask]
    assert rgb.min() >= 0 and rgb.max() <= 1
    if mode == "normals":
        assert torch.allclose(rgb, out.normal[out.mask] * 0.5 + 0.5, atol=1e-6)
    if mode == "rainbow":
        lam = render_surface(torus_scene, small_camera, SurfaceRenderOptions(shading="lambert"))
        assert not torch.allclose(out.rgb, lam.rgb)
        hue = rgb / rgb.sum(-1, keepdim=True).clamp_min(1e-6)
        assert float(hue.std(0).max()) > 0.02


def test_light_direction_and_normal_methods(torus_scene, small_camera):
    """A fixed light from +z lights the top brighter than a light from −z; central-difference
    normals give (almost) the same image as autograd normals."""
    top = render_surface(torus_scene, small_camera, SurfaceRenderOptions(light_dir=(0.0, 0.0, 1.0)))
    bottom = render_surface(torus_scene, small_camera, SurfaceRenderOptions(light_dir=(0.0, 0.0, -1.0)))
    assert float(top.rgb[top.mask].mean()) > float(bottom.rgb[bottom.mask].mean())
    auto = render_surface(torus_scene, small_camera, SurfaceRenderOptions(normals="autograd"))
    cent = render_surface(torus_scene, small_camera, SurfaceRenderOptions(normals="central"))
    assert float((auto.rgb - cent.rgb).abs().max()) < 0.02


def test_shade_rejects_unknown_mode_and_rainbow_needs_points():
    """An unknown shading is refused (renderer.shading is SurfaceRenderOptions' to check); rainbow
    without points/bounds is a usage error."""
    n = torch.tensor([[0.0, 0.0, 1.0]])
    with pytest.raises(ValueError, match="unknown shading 'toon'"):
        shade("toon", n, -n)
    with pytest.raises(ValueError):
        shade("rainbow", n, -n)


def test_options_from_config_defaults_match_the_yaml(conf_dir):
    """from_config on conf/renderer/sphere_tracer.yaml gives the dataclass defaults (and ignores
    `name`)."""
    import yaml

    cfg = yaml.safe_load((conf_dir / "renderer" / "sphere_tracer.yaml").read_text())
    cfg.pop("defaults")  # the schema (Hydra's defaults list)
    opts = SurfaceRenderOptions.from_config(cfg)
    assert opts == SurfaceRenderOptions()
    assert SurfaceRenderOptions.from_config({"name": "x", "light_dir": [0, 0, 1]}).light_dir == (0.0, 0.0, 1.0)


def test_options_from_config_rejects_unknown_keys():
    """A typo in a renderer key is an error naming the key."""
    with pytest.raises(ConfigError) as exc:
        SurfaceRenderOptions.from_config({"max_iter": 10})
    assert exc.value.field == "renderer" and "max_iter" in str(exc.value)


@pytest.mark.parametrize("key,value", [
    ("max_iters", 0), ("max_iters", -3), ("max_iters", 1.5), ("max_iters", True),
    ("eps", 0.0), ("eps", -1.0), ("eps", "small"),
    ("normals", "sobel"), ("shading", "toon"),
    ("cull_grid", 0), ("cull_grid", 2.5),
    ("ambient", 1.5), ("ambient", -0.1),
    ("background", [1.0, 1.0]),
])
def test_options_reject_bad_values(key, value):
    """Bad values are ConfigErrors naming renderer.<field>."""
    with pytest.raises(ConfigError) as exc:
        SurfaceRenderOptions.from_config({key: value})
    assert exc.value.field == f"renderer.{key}"


# Bad values that would otherwise crash later with an unnamed error, or silently render NaN,
# out-of-range colours or the wrong setting: each must be a ConfigError naming the field.
def _bad(key, value, why):
    return pytest.param(key, value, id=f"{key}={value}")


@pytest.mark.parametrize("key,value", [
    _bad("light_dir", [0.0, 0.0], "accepted; render_surface then raises a torch RuntimeError "
                                  "(expand 2 -> 3) in shade()"),
    _bad("light_dir", [0.0, 0.0, 0.0], "accepted; shade() divides by |l| = 0, hit pixels are NaN"),
    _bad("light_dir", [float("nan"), 0.0, 1.0], "accepted; hit pixels are NaN"),
    _bad("background", [2.0, -1.0, 0.0], "components outside [0, 1] accepted; rgb leaves [0, 1]"),
    _bad("ambient", "bright", "float('bright') raises a plain ValueError naming no field"),
    _bad("culling", "no", "a non-bool string is accepted and is truthy: culling stays on"),
])
def test_options_validate_light_background_ambient_and_flags(key, value):
    """Every renderer option is validated up front: a bad value is a ConfigError naming it."""
    with pytest.raises(ConfigError) as exc:
        SurfaceRenderOptions.from_config({key: value})
    assert exc.value.field == f"renderer.{key}"


def test_fixed_light_makes_a_torus_turntable_move(torus_scene, orbit_cameras):
    """The torus is symmetric about z: with a headlight every turntable frame is the same image
    (and GIF encoders drop repeated frames); the default fixed world light makes them differ."""
    a, b = orbit_cameras(2, 3.0, size=32)
    head = [render_surface(torus_scene, c, SurfaceRenderOptions(light_dir=None)).rgb for c in (a, b)]
    fixed = [render_surface(torus_scene, c, SurfaceRenderOptions()).rgb for c in (a, b)]
    assert torch.allclose(head[0], head[1], atol=1e-4)
    assert float((fixed[0] - fixed[1]).abs().max()) > 0.1
