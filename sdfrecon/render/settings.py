"""Settings of the volume renderer (:func:`sdfrecon.render.volume_renderer.render_rays`), one
default each: those of ``conf/renderer/volume.yaml``, so a caller that leans on a default renders
as the app does.

Split as nerfacc splits its estimators: :class:`SamplingSettings` (where samples go along a ray),
:class:`CompositingSettings` (what is evaluated and composited), grouped with the chunk size in
:class:`VolumeSettings`, the one object ``render_rays`` takes. :class:`RendererSettings` is the
whole ``renderer`` config node of ``task=fit_images``: the volume settings plus the occupancy grid
(:class:`OccupancySettings`), the early coarse phase and the evaluation sample counts; it derives
the :class:`VolumeSettings` of a training step or of evaluation. Every class is frozen and checks
its values on construction, raising :class:`~sdfrecon.config.errors.ConfigError` with the config key
(``renderer.n_coarse``, ``renderer.occupancy.resolution``, …). :class:`Rays` groups the per-ray
inputs of a render.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from torch import Tensor

from sdfrecon.config.errors import ConfigError, require_flags, require_int, require_known, set_frozen
from sdfrecon.config.settings_base import field_names, node_dict, require_number

SAMPLERS = ("hierarchical", "surface")


def _pick(cls: type, cfg: Mapping[str, Any], prefix: str = "", names: tuple[str, ...] | None = None
          ) -> dict[str, Any]:
    """The keyword arguments of dataclass ``cls`` (those in ``names``, default all) found in
    ``cfg`` as ``prefix + field name``; a missing key or a null is left out, so it takes the
    dataclass's default (nullable fields default to null): the one default of each setting."""
    out = {}
    for name in field_names(cls):
        key = prefix + name
        if (names is None or name in names) and key in cfg and cfg[key] is not None:
            out[name] = cfg[key]
    return out


def _sub_node(cfg: Mapping[str, Any], key: str, cls: type, **off: Any) -> Any:
    """Sub-node ``key`` of a ``renderer`` node as a ``cls``: a missing one takes the defaults, a
    null one turns its feature off (``cls(**off)``), missing or null keys in it take the defaults."""
    node = cfg[key] if key in cfg else {}
    if node is None:
        return cls(**off)
    if not isinstance(node, Mapping):
        raise ConfigError(f"renderer.{key}", f"expected a mapping (or null: off), got {node!r}")
    return cls(**_pick(cls, node_dict(f"renderer.{key}", node, cls)))


@dataclass(frozen=True)
class SamplingSettings:
    """Where the samples of each ray go.

    ``sampler``: ``hierarchical`` (``n_coarse`` stratified samples over ``[near, far]`` without
    gradients, then ``n_fine`` importance samples from their weights) or ``surface`` (sphere-trace
    each ray's first crossing in ``trace_iters`` steps; ``n_fine`` samples within
    ``surface_width`` (world units; None: 6 widths of the density, at least 1% of the longest ray)
    of it and ``n_coarse`` spread in front). ``perturb``: jitter the samples within their bins
    (training). ``conservative``: place fine samples, and decide which rays are empty, by the
    lowest SDF a 1-Lipschitz field can reach between coarse samples (thin sheets are not missed)."""

    sampler: str = "hierarchical"
    n_coarse: int = 64
    n_fine: int = 32
    perturb: bool = True
    conservative: bool = True
    surface_width: float | None = None
    trace_iters: int = 32

    def __post_init__(self) -> None:
        if self.sampler not in SAMPLERS:
            raise ConfigError("renderer.sampler", f"expected hierarchical or surface, got {self.sampler!r}")
        require_int("renderer.n_coarse", self.n_coarse, 1)
        require_int("renderer.n_fine", self.n_fine, 0)
        require_int("renderer.trace_iters", self.trace_iters, 1)
        require_flags(self, "renderer.")
        set_frozen(self, "surface_width", require_number("renderer.surface_width", self.surface_width, open_low=True,
                                                         nullable=True, hint="null: from the density"))

    @property
    def samples_per_ray(self) -> int:
        return self.n_coarse + self.n_fine


@dataclass(frozen=True)
class CompositingSettings:
    """What the final pass evaluates and composites; every skip is exact up to its threshold.

    ``weight_threshold``: the colour net runs only on samples of larger weight (the others get
    colour 0). ``skip_opacity``: rays whose coarse opacity is at most this are left to the
    background (with a ray's ``skippable`` flag, only the rays marked); 0 turns it off.
    ``stop_transmittance``: samples one coarse bin past the point where the coarse transmittance
    falls below this are skipped (hierarchical sampler only); 0 turns it off. ``normals``:
    evaluate the SDF's spatial gradient (normals, eikonal norms; needed by a colour net that
    takes normals); False: ``normal`` and ``grad_norm`` come back zero. All in [0, 1)."""

    weight_threshold: float = 1e-4
    skip_opacity: float = 1e-3
    stop_transmittance: float = 1e-3
    normals: bool = True

    def __post_init__(self) -> None:
        for name in ("weight_threshold", "skip_opacity", "stop_transmittance"):
            set_frozen(self, name, require_number(f"renderer.{name}", getattr(self, name), 0.0, 1.0, open_high=True))
        require_flags(self, "renderer.")


@dataclass(frozen=True)
class VolumeSettings:
    """Everything :func:`~sdfrecon.render.volume_renderer.render_rays` needs besides the fields
    and the rays: ``sampling``, ``compositing`` and ``chunk``, the rays rendered at once (memory
    is bounded by ``chunk · sampling.samples_per_ray`` samples whatever the number of rays)."""

    sampling: SamplingSettings = field(default_factory=SamplingSettings)
    compositing: CompositingSettings = field(default_factory=CompositingSettings)
    chunk: int = 65536

    def __post_init__(self) -> None:
        require_int("renderer.chunk", self.chunk, 1)

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> "VolumeSettings":
        """Build from a resolved ``renderer`` node (a dict or DictConfig) with the flat keys of
        ``conf/renderer/volume.yaml``; missing or null keys take the defaults, keys that are not
        volume settings (``name``, ``occupancy``, ``eval_*``, …) are ignored."""
        return cls(SamplingSettings(**_pick(SamplingSettings, cfg)),
                   CompositingSettings(**_pick(CompositingSettings, cfg)), **_pick(cls, cfg, names=("chunk",)))

    def replace(self, **changes: Any) -> "VolumeSettings":
        """A copy with flat settings changed, e.g. ``replace(n_coarse=8, normals=False)``
        (sampling and compositing fields by name, or ``chunk``)."""
        groups = {"sampling": self.sampling, "compositing": self.compositing}
        top: dict[str, Any] = {}
        per: dict[str, dict[str, Any]] = {"sampling": {}, "compositing": {}}
        names = {g: set(field_names(v)) for g, v in groups.items()}
        for k, v in changes.items():
            group = next((g for g, n in names.items() if k in n), None)
            if group is None and k != "chunk":
                raise TypeError(f"VolumeSettings.replace: unknown setting {k!r}")
            (per[group] if group else top)[k] = v
        return dataclasses.replace(self, **top, **{g: dataclasses.replace(groups[g], **kw)
                                                   for g, kw in per.items() if kw})


@dataclass(frozen=True)
class OccupancySettings:
    """The occupancy grid (:class:`~sdfrecon.render.occupancy.OccupancyGrid`): ``resolution``³
    cells over the bounding sphere's cube, rebuilt every ``update_every`` training steps, keeping
    cells within ``lipschitz``·(half diagonal) + ``band_scale``·β (or /s) of the surface, grown by
    ``dilate`` cells; ``never_starve``: training rays that should show a surface but whose kept
    cells hold almost no opacity are evaluated everywhere. ``enabled`` False: no grid."""

    enabled: bool = True
    resolution: int = 64
    update_every: int = 16
    band_scale: float = 10.0
    lipschitz: float = 1.5
    dilate: int = 1
    never_starve: bool = True

    def __post_init__(self) -> None:
        require_flags(self, "renderer.occupancy.")
        if require_int("renderer.occupancy.resolution", self.resolution, 4) > 512:
            raise ConfigError("renderer.occupancy.resolution",
                              f"must be an integer in [4, 512], got {self.resolution!r}")
        require_int("renderer.occupancy.update_every", self.update_every, 1)
        require_int("renderer.occupancy.dilate", self.dilate, 0)
        set_frozen(self, "band_scale", require_number("renderer.occupancy.band_scale", self.band_scale, open_low=True))
        set_frozen(self, "lipschitz", require_number("renderer.occupancy.lipschitz", self.lipschitz, 1.0))


@dataclass(frozen=True)
class CoarsePhaseSettings:
    """The first ``steps`` training steps use at most ``n_coarse`` + ``n_fine`` samples (the field
    is still blurry; a step costs less). 0 steps: off."""

    steps: int = 400
    n_coarse: int = 24
    n_fine: int = 16

    def __post_init__(self) -> None:
        require_int("renderer.coarse_phase.steps", self.steps, 0)
        require_int("renderer.coarse_phase.n_coarse", self.n_coarse, 1)
        require_int("renderer.coarse_phase.n_fine", self.n_fine, 0)


@dataclass(frozen=True)
class EvaluationSettings:
    """Sample counts and chunking of evaluation renders (keys ``renderer.eval_*``): ``n_coarse``
    and ``n_fine`` (None: the training ones), ``chunk`` rays at once (None: ``chunk_samples`` //
    samples per ray; about 64k samples keep the MLP's activations near the cache)."""

    n_coarse: int | None = None
    n_fine: int | None = None
    chunk: int | None = None
    chunk_samples: int = 65536

    def __post_init__(self) -> None:
        for name, minimum in (("n_coarse", 1), ("n_fine", 0), ("chunk", 1)):
            if getattr(self, name) is not None:
                require_int(f"renderer.eval_{name}", getattr(self, name), minimum)
        require_int("renderer.eval_chunk_samples", self.chunk_samples, 1)


@dataclass(frozen=True)
class RendererSettings:
    """The ``renderer`` node of ``task=fit_images`` (``conf/renderer/volume.yaml``) as one object:
    ``volume`` (the training renderer), ``occupancy``, ``coarse_phase``, ``evaluation``."""

    volume: VolumeSettings = field(default_factory=VolumeSettings)
    occupancy: OccupancySettings = field(default_factory=OccupancySettings)
    coarse_phase: CoarsePhaseSettings = field(default_factory=CoarsePhaseSettings)
    evaluation: EvaluationSettings = field(default_factory=EvaluationSettings)

    #: every key of the node (flat volume keys, eval_* keys, the two sub-nodes, ``name``)
    KEYS = frozenset({"name", "chunk", "occupancy", "coarse_phase", "eval_n_coarse", "eval_n_fine", "eval_chunk",
                      "eval_chunk_samples", *field_names(SamplingSettings),
                      *(n for n in field_names(CompositingSettings) if n != "normals")})

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> "RendererSettings":
        """Build from the resolved ``renderer`` node (a dict or DictConfig). Unknown keys, here or
        in ``occupancy`` / ``coarse_phase``, and a renderer other than ``volume`` raise a
        ConfigError; missing or null keys take the defaults, except that a null ``occupancy``
        means no grid and a null ``coarse_phase`` no coarse phase."""
        require_known("renderer", cfg, sorted(set(cls.KEYS)))
        if "name" in cfg and cfg["name"] != "volume":
            raise ConfigError("renderer", f"expected the volume renderer (renderer=volume), got {cfg['name']!r}")
        return cls(VolumeSettings.from_config(cfg),
                   _sub_node(cfg, "occupancy", OccupancySettings, enabled=False),
                   _sub_node(cfg, "coarse_phase", CoarsePhaseSettings, steps=0),
                   EvaluationSettings(**_pick(EvaluationSettings, cfg, "eval_")))

    def for_training(self, step: int) -> VolumeSettings:
        """The volume settings of training step ``step``: the configured ones, sample counts capped
        by the coarse phase while ``step < coarse_phase.steps``."""
        s, cp = self.volume.sampling, self.coarse_phase
        if step < cp.steps:
            return self.volume.replace(n_coarse=min(s.n_coarse, cp.n_coarse), n_fine=min(s.n_fine, cp.n_fine))
        return self.volume

    def for_evaluation(self) -> VolumeSettings:
        """The volume settings of an evaluation render: no jitter, the ``eval_*`` sample counts
        (or the training ones) and chunk (or ``eval_chunk_samples`` // samples per ray)."""
        s, ev = self.volume.sampling, self.evaluation
        nc = s.n_coarse if ev.n_coarse is None else ev.n_coarse
        nf = s.n_fine if ev.n_fine is None else ev.n_fine
        chunk = ev.chunk if ev.chunk is not None else max(1, ev.chunk_samples // (nc + nf))
        return self.volume.replace(n_coarse=nc, n_fine=nf, perturb=False, chunk=chunk)


@dataclass(frozen=True)
class Rays:
    """R rays ``origins + t·directions`` for ``t`` in ``[near, far]``: ``origins`` (R, 3) and unit
    ``directions`` (R, 3) in the fields' coordinates (world unless the caller maps them), ``near``
    and ``far`` (R,) distances along them (e.g. from ``volume.ray_sphere_near_far``);
    ``skippable`` (R,) bool or None: the rays ``skip_opacity`` may leave to the background (None:
    all; training marks the rays whose target is the background, so a ray that should show a
    surface keeps its gradient while the field is still empty there)."""

    origins: Tensor
    directions: Tensor
    near: Tensor
    far: Tensor
    skippable: Tensor | None = None

    def __post_init__(self) -> None:
        r = self.origins.shape[0] if self.origins.ndim == 2 else -1
        if self.origins.shape != (r, 3) or self.directions.shape != (r, 3):
            raise ValueError(f"Rays: origins and directions must be (R, 3), got {tuple(self.origins.shape)} "
                             f"and {tuple(self.directions.shape)}")
        for name in ("near", "far", "skippable"):
            x = getattr(self, name)
            if x is not None and x.shape != (r,):
                raise ValueError(f"Rays: {name} must be ({r},), got {tuple(x.shape)}")

    def __len__(self) -> int:
        return int(self.origins.shape[0])

    def __getitem__(self, index: slice) -> "Rays":
        """The rays of ``index`` (a slice; views, no copy)."""
        return Rays(self.origins[index], self.directions[index], self.near[index], self.far[index],
                    None if self.skippable is None else self.skippable[index])

    def points(self, t: Tensor) -> Tensor:
        """Points (R, S, 3) at distances ``t`` (R, S) along the rays."""
        return self.origins[:, None, :] + t[..., None] * self.directions[:, None, :]
