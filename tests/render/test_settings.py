"""The volume renderer's settings (sdfrecon/render/settings.py): one default per setting, the
YAML's (conf/renderer/volume.yaml); bad values name their config key; the app's settings render
as the exact renderer does, to their skip thresholds."""
from __future__ import annotations

import dataclasses
import inspect
from pathlib import Path

import pytest
import torch
import yaml
from omegaconf import OmegaConf

from sdfrecon.config.errors import ConfigError
from sdfrecon.models.density import NeuSDensity, VolSDFDensity
from sdfrecon.render.settings import (CoarsePhaseSettings, CompositingSettings, EvaluationSettings,
                                      OccupancySettings, Rays, RendererSettings, SamplingSettings, VolumeSettings)
from sdfrecon.render.volume import ray_sphere_near_far
from sdfrecon.render.volume_renderer import render_rays
from tests.render.test_float64_reference import _rays, normal_colour, sphere_sdf

YAML = Path(__file__).resolve().parents[2] / "conf" / "renderer" / "volume.yaml"


def _yaml() -> dict:
    y = yaml.safe_load(YAML.read_text())
    y.pop("defaults")  # the schema (Hydra's defaults list), not a renderer key
    return y


def _flat_keys(cls: type) -> set[str]:
    return {f.name for f in dataclasses.fields(cls)}


def test_every_default_is_the_yaml_value():
    """Key by key: each setting's dataclass default equals conf/renderer/volume.yaml's value, and
    every key of the YAML is a setting (none is read elsewhere with a fallback of its own)."""
    y = _yaml()
    seen = {"name"}
    for cls in (SamplingSettings, CompositingSettings):
        for f in dataclasses.fields(cls):
            if f.name in y:  # ``normals`` is a per-render choice, not a config key
                assert f.default == y[f.name], f"renderer.{f.name}: {f.default!r} != {y[f.name]!r}"
                seen.add(f.name)
    assert VolumeSettings().chunk == y["chunk"]
    seen.add("chunk")
    for f in dataclasses.fields(EvaluationSettings):
        assert f.default == y[f"eval_{f.name}"], f"renderer.eval_{f.name}"
        seen.add(f"eval_{f.name}")
    for node, cls in (("occupancy", OccupancySettings), ("coarse_phase", CoarsePhaseSettings)):
        assert set(y[node]) == _flat_keys(cls), node
        for f in dataclasses.fields(cls):
            assert f.default == y[node][f.name], f"renderer.{node}.{f.name}: {f.default!r} != {y[node][f.name]!r}"
        seen.add(node)
    assert seen == set(y) == RendererSettings.KEYS
    # built from the YAML (plain or DictConfig) or from nothing: the same settings
    assert RendererSettings.from_config(y) == RendererSettings() == RendererSettings.from_config(OmegaConf.create(y))
    assert VolumeSettings.from_config(y) == VolumeSettings()
    # and a caller of render_rays that leans on the default renders with the app's settings
    assert inspect.signature(render_rays).parameters["settings"].default == VolumeSettings()


def test_render_rays_takes_at_most_ten_parameters():
    assert len(inspect.signature(render_rays).parameters) <= 10


@pytest.mark.parametrize("key, value", [
    ("n_coarse", 0), ("n_fine", -1), ("n_fine", 2.5), ("chunk", 0), ("chunk", True), ("trace_iters", 0),
    ("sampler", "magic"), ("surface_width", 0.0), ("surface_width", "wide"), ("perturb", "yes"),
    ("conservative", 1), ("weight_threshold", 1.5), ("skip_opacity", 1.0), ("stop_transmittance", -0.1),
    ("eval_n_coarse", 0), ("eval_n_fine", -2), ("eval_chunk", -4), ("eval_chunk_samples", 0),
    ("occupancy.resolution", 2), ("occupancy.resolution", 1024), ("occupancy.update_every", 0),
    ("occupancy.band_scale", 0.0), ("occupancy.lipschitz", 0.5), ("occupancy.dilate", -1),
    ("occupancy.enabled", "on"), ("occupancy.never_starve", 0), ("coarse_phase.steps", -1),
    ("coarse_phase.n_coarse", 0), ("coarse_phase.n_fine", -1),
])
def test_a_bad_value_names_its_key(key: str, value: object):
    cfg = _yaml()
    node, _, leaf = key.rpartition(".")
    (cfg[node] if node else cfg)[leaf] = value
    with pytest.raises(ConfigError) as err:
        RendererSettings.from_config(cfg)
    assert err.value.field == f"renderer.{key}" and str(err.value).startswith(f"renderer.{key}: ")


def test_unknown_keys_and_other_renderers_are_refused():
    for node in ("", "occupancy", "coarse_phase"):
        where = f"renderer.{node}" if node else "renderer"
        cfg = _yaml()
        (cfg[node] if node else cfg)["bogus"] = 1
        with pytest.raises(ConfigError) as err:
            RendererSettings.from_config(cfg)
        assert err.value.field == where and "bogus" in str(err.value)
    with pytest.raises(ConfigError, match="renderer"):
        RendererSettings.from_config({**_yaml(), "name": "sphere_tracer"})
    with pytest.raises(ConfigError, match="renderer.occupancy"):
        RendererSettings.from_config({**_yaml(), "occupancy": 5})
    with pytest.raises(TypeError, match="bogus"):
        VolumeSettings().replace(bogus=1)


def test_missing_and_null_keys_take_the_defaults():
    """A partial node takes the defaults (the YAML's); null sub-nodes turn their feature off."""
    s = RendererSettings.from_config({"n_coarse": 8, "skip_opacity": None})
    assert s.volume == VolumeSettings().replace(n_coarse=8)
    assert s.occupancy == OccupancySettings() and s.coarse_phase == CoarsePhaseSettings()
    off = RendererSettings.from_config({"occupancy": None, "coarse_phase": None})
    assert not off.occupancy.enabled and off.coarse_phase.steps == 0


def test_training_and_evaluation_settings():
    """Training: the configured settings, sample counts capped while the coarse phase lasts.
    Evaluation: no jitter, the eval_* counts (null: the training ones), chunk eval_chunk or
    eval_chunk_samples // samples per ray."""
    s = RendererSettings.from_config(_yaml())
    early, late = s.for_training(0), s.for_training(400)
    assert (early.sampling.n_coarse, early.sampling.n_fine) == (24, 16)
    assert late == s.volume and late.sampling.perturb
    assert dataclasses.replace(early, sampling=late.sampling) == late  # only the counts differ
    ev = s.for_evaluation()
    assert not ev.sampling.perturb and ev.chunk == 65536 // (64 + 32)
    assert ev.compositing == s.volume.compositing and (ev.sampling.n_coarse, ev.sampling.n_fine) == (64, 32)
    s2 = RendererSettings.from_config({**_yaml(), "eval_n_coarse": 48, "eval_n_fine": 0, "eval_chunk_samples": 480})
    ev2 = s2.for_evaluation()
    assert (ev2.sampling.n_coarse, ev2.sampling.n_fine, ev2.chunk) == (48, 0, 10)
    assert RendererSettings.from_config({**_yaml(), "eval_chunk": 7}).for_evaluation().chunk == 7


def test_settings_are_frozen_and_normalised():
    s = CompositingSettings(weight_threshold=0, skip_opacity=0, stop_transmittance=0)
    assert isinstance(s.skip_opacity, float)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.skip_opacity = 0.5  # type: ignore[misc]
    assert SamplingSettings(surface_width=1).surface_width == 1.0


@pytest.mark.parametrize("density", [VolSDFDensity(beta=0.02, learn_beta=False), NeuSDensity(s=100.0, learn_s=False)],
                         ids=["volsdf", "neus"])
def test_the_apps_settings_render_as_the_float64_reference_to_their_thresholds(density):
    """The app's evaluation settings (32 + 32 samples, conservative placement, every skip on), in
    float32, against test_float64_reference's scene rendered in float64 with the same sample
    placement and no skip: the colour differs by at most what the skips may drop
    (skip_opacity + stop_transmittance of the light, weight_threshold per sample; measured
    2e-3 / 7e-4), opacity by the first two (3e-4 / 1e-5); chunking changes nothing; the skips
    save work. And the picture is that of a 256 + 256-sample float64 render up to the
    quadrature error of 64 samples a ray (measured 0.013 / 0.031)."""
    def rays(dtype: torch.dtype) -> Rays:
        o, d = _rays(dtype)
        near, far, _ = ray_sphere_near_far(o, d, (0.0, 0.0, 0.0), 1.0)
        return Rays(o, d, near, far)

    app = RendererSettings.from_config(_yaml()).for_evaluation()
    c, n = app.compositing, app.sampling.samples_per_ray
    no_skip = app.replace(skip_opacity=0.0, stop_transmittance=0.0, weight_threshold=0.0)
    fine = no_skip.replace(n_coarse=256, n_fine=256, conservative=False)
    with torch.no_grad():
        out = render_rays(sphere_sdf, normal_colour, density, rays(torch.float32), app)
        small = render_rays(sphere_sdf, normal_colour, density, rays(torch.float32), app.replace(chunk=5))
        ref = render_rays(sphere_sdf, normal_colour, density, rays(torch.float64), no_skip)
        best = render_rays(sphere_sdf, normal_colour, density, rays(torch.float64), fine)
    assert ref.rgb.dtype == torch.float64 and (ref.opacity > 0.99).any() and (ref.opacity < 0.01).any()
    light = c.skip_opacity + c.stop_transmittance
    assert float((out.rgb.double() - ref.rgb).abs().max()) <= light + n * c.weight_threshold
    assert float((out.opacity.double() - ref.opacity).abs().max()) <= light
    hit = ref.opacity > 0.99
    assert float((out.depth.double() - ref.depth)[hit].abs().max()) < 1e-4
    assert out.sdf_evals < 0.6 * ref.sdf_evals  # measured 0.45 / 0.35
    for name in ("rgb", "depth", "normal", "opacity", "t", "weights"):
        assert torch.allclose(getattr(out, name), getattr(small, name), atol=1e-6), name
    assert float((out.rgb.double() - best.rgb).abs().max()) < 0.05


def test_rays_slice_and_check_their_shapes():
    o, d = _rays(torch.float32)
    near, far = torch.zeros(64), torch.ones(64)
    rays = Rays(o, d, near, far, skippable=torch.arange(64) % 2 == 0)
    part = rays[8:12]
    assert len(part) == 4 and torch.equal(part.origins, o[8:12]) and torch.equal(part.skippable, rays.skippable[8:12])
    t = torch.rand(4, 5)
    assert torch.allclose(part.points(t), o[8:12, None] + t[..., None] * d[8:12, None])
    with pytest.raises(ValueError, match="directions"):
        Rays(o, d[:, :2], near, far)
    with pytest.raises(ValueError, match="skippable"):
        Rays(o, d, near, far, skippable=torch.ones(3, dtype=torch.bool))
