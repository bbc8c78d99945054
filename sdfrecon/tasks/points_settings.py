"""Settings of ``task=fit_points`` (:mod:`sdfrecon.tasks.fit_points`), one default each: those of
``conf/task/fit_points.yaml``, so a caller that leans on a default fits as the app does.

:class:`PointTaskSettings` is the whole ``task`` node: :class:`PointTrainSettings`
(``task.train``, with its :class:`LossWeights`, :class:`CarveSettings` and :class:`ScanFitSettings`),
:class:`PointEvalSettings` (``task.eval``), :class:`MeshSettings` (``task.mesh``),
:class:`~sdfrecon.tasks.fit_settings.MetricsSettings` (``task.metrics``) and :class:`GifSettings`
(``task.gif``); the keys it shares with ``task=fit_images`` are checked in their base classes
(:mod:`sdfrecon.tasks.fit_settings`). Every class is frozen, checks its values on construction and
refuses unknown keys, raising :class:`~sdfrecon.config.errors.ConfigError` with the config key
(``task.train.lr``, ``task.train.carve.clearance``, ``task.mesh.cells_across``, …). Build them
with ``from_config`` from a dict or DictConfig; a missing key takes the default, a null is a value
(``max_seconds`` and ``eikonal_raw`` null: off; ``carve`` null: no carving; ``scan`` null: sensor origins unused; ``checkpoint_every``,
``eval.every_steps`` and ``eval.at_seconds`` null: never), anything else null is refused.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

from sdfrecon.config.errors import ConfigError, require_flags, require_int, set_frozen
from sdfrecon.config.root import to_plain
from sdfrecon.config.settings_base import node_dict, require_number
from sdfrecon.geometry.carving import NEAR_WALLS
from sdfrecon.tasks.fit_settings import (EvalSettings, MarchingCubesSettings, MetricsSettings, TaskSettings,
                                         TrainSettings, TurntableSettings, Weights, nested, step_ramp)


@dataclass(frozen=True)
class LossWeights(Weights):
    """``task.train.weights``: the weight of each loss term (non-negative; 0: the term is off)."""

    surface: float = 1.0
    eikonal: float = 0.1
    off_surface: float = 0.0
    normal: float = 1.0
    free_space: float = 1.0
    unsigned: float = 0.0
    curvature: float = 0.0
    rays: float = 1.0
    residual: float = 0.1


@dataclass(frozen=True)
class CarveSettings:
    """``task.train.carve``: occupancy carving beyond ``clearance`` point spacings from every point
    (0: off) on a ``resolution``³ voxel grid over the network's box."""

    clearance: float = 5.0
    resolution: int = 64

    def __post_init__(self) -> None:
        set_frozen(self, "clearance", require_number("task.train.carve.clearance", self.clearance,
                                                     hint="point spacings; 0: off"))
        require_int("task.train.carve.resolution", self.resolution, 8)

    @classmethod
    def from_config(cls, cfg: Any) -> "CarveSettings":
        """A null node: no carving."""
        cfg = to_plain(cfg)
        return cls(clearance=0.0) if cfg is None else cls(**node_dict("task.train.carve", cfg, cls))


#: what signs the bound behind a scan's points (``task.train.scan.behind_sign``)
BEHIND_SIGNS = ("carving", "rays")


@dataclass(frozen=True)
class ScanFitSettings:
    """``task.train.scan``: what the fit takes from the sensor origins of a scan's points (used
    only where the data has them, :mod:`sdfrecon.geometry.view_rays`). ``orient_normals``: data
    without normals gets normals estimated from its ``normals_k`` nearest points and turned toward
    their sensor, for the oriented normal term, trusted only where the neighbourhood is planar
    (``normals_min_planarity`` ≤ 1 − λ₀/λ₁: a rod a few points across is a line, whose normal is
    any direction around it) and the ray meets it squarely (``normals_min_cos`` ≤ |cos|: a
    grazing return's sign is a guess); the eikonal weight is held at 1 (the normal term holds the
    gradient) only when at least ``hold_eikonal_share`` of the points have a trusted normal, and
    otherwise decays as for a raw cloud (``eikonal_raw``: thin parts sharpen); ``ray_samples`` free-space samples a step on the
    sensor → point segments (0: off), trusted up to ``ray_stop`` × the larger of the estimated
    noise and the point spacing short of their point, with the free-space term signed there;
    ``behind_samples`` a step on the rays' continuation up to ``behind_depth`` × the same behind
    their point (0: off), with the free-space term signed where the carving says outside (a
    surface seen from one side grows no slab beneath it) and, with ``behind_unsigned``, unsigned
    elsewhere (false: no bound where nothing says outside); ``behind_sign``: which outside signs
    it, ``carving`` (the flood from the box's boundary and the crossed voxels) or ``rays`` (the
    crossed voxels alone: the flood runs under a one-sided surface into the solid no sensor saw
    into, and sets its hidden face at the clearance); ``ray_cap``: on the view segments the bound
    is at most this × the same (f ≥ min(δ − margin, ray_cap × reach); null: uncapped): a segment
    passing a surface no sensor saw is nearer to it than to any point, and the full bound pushes
    that surface off (a joint comes apart). The last three were measured on the dev shapes on
    2026-12-24 and left at their defaults (BENCHMARKS.md, the scans' dev table); ``carve_rays``:
    voxels these segments cross are outside in the carving grid; ``block_hidden`` (on: over 14
    dev rows the mean Chamfer-L1 is 0.223% with the plain flood, 0.165% with the enclosed walls,
    README): the carving's flood does not enter the voxels hidden behind the seen surface from
    every sensor (:mod:`sdfrecon.geometry.visibility`: a solid seen from one side is not hollowed
    out through its unseen side; needs at most 64 distinct origins), a sensor's pixel
    without a return counting as unknown within ``unknown_pixels`` pixels of a return (a lost
    grazing return) and as background beyond; ``hidden_bound``: the free-space bound holds in
    those voxels too (false: none there, the data's distance saying nothing about a surface no
    sensor saw); ``hidden_erode``: the hidden voxels eroded by this many voxels first (the flood
    may enter a hidden rim that thin); ``hidden_enclosed``: a hidden voxel walls the flood only where
    at least this share of its 26 rays meets the data through hidden space
    (:func:`~sdfrecon.geometry.visibility.enclosure`; 0: every hidden voxel): a solid's unseen
    inside is enclosed from above and around, a plate's unseen shadow from above alone;
    ``hidden_pairs``: and only where at least this many of its 13 lines (a direction and its
    opposite) meet the data both ways (:func:`~sdfrecon.geometry.visibility.opposite_pairs`; 0: off):
    a solid's seen sides face each other, the wedge under a sloping plate is met one way;
    ``shadow_cap``: in the hidden voxels that are not walls (a plate's open shadow) the free-space
    bound is at most this × the reach (null: uncapped): the nearest data may be far where an
    unseen surface is near; ``rim_thickness``: each trusted point's thickness behind it read off the
    nearest closed rim (with the normals estimated from a scan; :mod:`sdfrecon.geometry.rim_thickness`),
    and ``rim_samples`` samples a step past it along −normal get the bound of the outside (the term ``rim``, weighted by ``weights.rays``);
    ``bound_depth``: with ``hidden_bound``, the bound holds only in the walls farther than this
    many point spacings from the data (0: in all of them); ``near_walls``: in the walls within the
    carving's clearance of the data (where a plate's unseen underside lies) the bound is
    ``lifted`` too, ``bounded``, or (``shadow``) lifted only next to a solid's inside, not next
    to the layer of walls over a plate's open shadow, which keeps the bound too, or (``layer``)
    lifted but in that layer (:func:`~sdfrecon.geometry.carving.scan_carving`); ``residual``: a grid of offsets on the SDF
    MLP (``model.sdf.residual_resolution``) moves, within ``task.train.residual_support`` cells of
    the data, on a scan only, and stays off elsewhere (clean samples: the MLP alone)."""

    orient_normals: bool = True
    normals_k: int = 16
    normals_min_planarity: float = 0.9
    normals_min_cos: float = 0.3
    hold_eikonal_share: float = 0.5
    ray_samples: int = 512
    ray_stop: float = 3.0
    behind_samples: int = 512
    behind_depth: float = 16.0
    behind_unsigned: bool = True
    behind_sign: str = "carving"
    ray_cap: float | None = None
    carve_rays: bool = True
    block_hidden: bool = True
    unknown_pixels: int = 4
    hidden_bound: bool = True
    hidden_erode: int = 0
    hidden_enclosed: float = 0.5
    hidden_pairs: int = 0
    shadow_cap: float | None = None
    rim_thickness: bool = False
    rim_samples: int = 512
    bound_depth: float = 12.0
    near_walls: str = "lifted"
    residual: bool = True

    def __post_init__(self) -> None:
        p = "task.train.scan."
        require_flags(self, p)
        require_int(p + "normals_k", self.normals_k, 3)
        for name in ("normals_min_planarity", "normals_min_cos", "hold_eikonal_share"):
            set_frozen(self, name, require_number(p + name, getattr(self, name), 0.0, 1.0))
        require_int(p + "ray_samples", self.ray_samples, 0)
        require_int(p + "behind_samples", self.behind_samples, 0)
        require_int(p + "unknown_pixels", self.unknown_pixels, 0)
        require_int(p + "hidden_erode", self.hidden_erode, 0)
        require_int(p + "hidden_pairs", self.hidden_pairs, 0)
        require_int(p + "rim_samples", self.rim_samples, 0)
        if self.hidden_pairs > 13:
            raise ConfigError(p + "hidden_pairs", f"counts of the 13 lines through a voxel: 0..13, got {self.hidden_pairs!r}")
        set_frozen(self, "hidden_enclosed", require_number(p + "hidden_enclosed", self.hidden_enclosed, 0.0, 1.0))
        set_frozen(self, "bound_depth", require_number(p + "bound_depth", self.bound_depth, 0.0,
                                                       hint="point spacings"))
        set_frozen(self, "behind_depth", require_number(p + "behind_depth", self.behind_depth, open_low=True,
                                                        hint="noise or spacing multiples"))
        if self.near_walls not in NEAR_WALLS:
            raise ConfigError(p + "near_walls", f"must be one of {', '.join(NEAR_WALLS)}, got {self.near_walls!r}")
        if self.behind_sign not in BEHIND_SIGNS:
            raise ConfigError(p + "behind_sign", f"must be one of {', '.join(BEHIND_SIGNS)}, got {self.behind_sign!r}")
        set_frozen(self, "ray_cap", require_number(p + "ray_cap", self.ray_cap, open_low=True, nullable=True,
                                                   hint="noise or spacing multiples; null: uncapped"))
        set_frozen(self, "shadow_cap", require_number(p + "shadow_cap", self.shadow_cap, open_low=True, nullable=True,
                                                      hint="noise or spacing multiples; null: uncapped"))
        set_frozen(self, "ray_stop", require_number(p + "ray_stop", self.ray_stop, open_low=True,
                                                    hint="noise or spacing multiples"))

    @classmethod
    def from_config(cls, cfg: Any) -> "ScanFitSettings":
        """A null node: the origins unused."""
        cfg = to_plain(cfg)
        if cfg is None:
            return cls(orient_normals=False, ray_samples=0, behind_samples=0, carve_rays=False, block_hidden=False,
                       residual=False)
        return cls(**node_dict("task.train.scan", cfg, cls))

    @property
    def used(self) -> bool:
        """Whether any part of the origins is used."""
        return self.orient_normals or self.ray_samples > 0 or self.behind_samples > 0 or self.carve_rays \
            or self.block_hidden


@dataclass(frozen=True, kw_only=True)
class PointTrainSettings(TrainSettings):
    """``task.train``: steps and time, sampling, optimiser and schedule, loss weights and their
    options, initialisation, NaN guard and checkpoints (see ``conf/task/fit_points.yaml``; the
    keys shared with fit_images: :class:`~sdfrecon.tasks.fit_settings.TrainSettings`)."""

    steps: int = 1200
    batch_points: int = 2500
    n_uniform: int = 512
    n_near: int = 512
    near_sigma: float = 0.01
    eikonal_on_surface: bool = False
    weights: LossWeights = field(default_factory=LossWeights)
    estimate_normals_k: int = 0
    #: (start_step, end_step, factor), or None: a constant eikonal weight
    eikonal_raw: tuple[int, int, float] | None = (0, 200, 0.1)
    carve: CarveSettings = field(default_factory=CarveSettings)
    scan: ScanFitSettings = field(default_factory=ScanFitSettings)
    curvature_step: float = 0.01
    free_space_margin: float = 2.0
    residual_support: int = 1
    checkpoint_every: int = 200

    def __post_init__(self) -> None:
        super().__post_init__()
        p = "task.train."
        require_int(p + "batch_points", self.batch_points, 1)
        require_int(p + "residual_support", self.residual_support, -1)
        for name in ("n_uniform", "n_near"):
            require_int(p + name, getattr(self, name), 0)
        for name in ("near_sigma", "curvature_step"):
            set_frozen(self, name, require_number(p + name, getattr(self, name), open_low=True))
        require_flags(self, p)
        nested(self, "weights", LossWeights)
        k = self.estimate_normals_k
        if isinstance(k, bool) or not isinstance(k, int) or k < 0 or 0 < k < 3:
            raise ConfigError(p + "estimate_normals_k", f"must be 0 (off) or an integer ≥ 3, got {k!r}")
        set_frozen(self, "eikonal_raw", step_ramp(p + "eikonal_raw", self.eikonal_raw, with_factor=True))
        nested(self, "carve", CarveSettings)
        nested(self, "scan", ScanFitSettings)
        set_frozen(self, "free_space_margin", require_number(p + "free_space_margin", self.free_space_margin,
                                                             hint="point spacings"))


@dataclass(frozen=True, kw_only=True)
class PointEvalSettings(EvalSettings):
    """``task.eval``: mesh + metrics every ``every_steps`` steps (0: never) and when training time
    passes each of ``at_seconds``, at ``resolution`` (null: the final mesh's, raised for thin
    parts as ``task.mesh`` says) with ``n_samples`` samples."""

    every_steps: int = 400
    resolution: int | None = 128
    RESOLUTION_NULLABLE: ClassVar[bool] = True


@dataclass(frozen=True, kw_only=True)
class MeshSettings(MarchingCubesSettings):
    """``task.mesh``: marching cubes over [-``box``, ``box``]³ at ``resolution`` points per axis,
    raised until the thinnest part spans ``cells_across`` cells (0: fixed), at most
    ``max_resolution``; ``block``, ``skip_factor`` (the sparse evaluation) and
    ``largest_component`` are :func:`~sdfrecon.geometry.meshing.extract_mesh`'s; components fewer
    than ``min_points`` data points support are dropped
    (:func:`~sdfrecon.geometry.mesh_clean.drop_unsupported_components`; 0: none)."""

    resolution: int = 256
    cells_across: float = 3.0
    max_resolution: int = 512
    min_points: int = 16

    def __post_init__(self) -> None:
        super().__post_init__()
        require_int("task.mesh.max_resolution", self.max_resolution, 8)
        require_int("task.mesh.min_points", self.min_points, 0)
        set_frozen(self, "cells_across", require_number("task.mesh.cells_across", self.cells_across,
                                                        hint="0: fixed resolution"))


@dataclass(frozen=True, kw_only=True)
class GifSettings(TurntableSettings):
    """``task.gif``: turntables of the mesh and of the points, ``frames`` frames (≤ 1: none) of
    ``size`` pixels at ``fps``."""

    size: int = 256


@dataclass(frozen=True, kw_only=True)
class PointTaskSettings(TaskSettings):
    """The ``task`` node of ``task=fit_points`` as one object. ``subject`` is the run's scene name
    (the YAML's ``${dataset.name}``; None here); ``box_fill``: the input's largest half-extent maps
    to this in the network's [-1, 1]³."""

    NAME: ClassVar[str] = "fit_points"
    NODES: ClassVar[dict[str, type]] = {"train": PointTrainSettings, "eval": PointEvalSettings,
                                        "mesh": MeshSettings, "metrics": MetricsSettings, "gif": GifSettings}

    name: str = NAME
    box_fill: float = 0.8
    train: PointTrainSettings = field(default_factory=PointTrainSettings)
    eval: PointEvalSettings = field(default_factory=PointEvalSettings)
    mesh: MeshSettings = field(default_factory=MeshSettings)
    metrics: MetricsSettings = field(default_factory=MetricsSettings)
    gif: GifSettings = field(default_factory=GifSettings)

    def __post_init__(self) -> None:
        super().__post_init__()
        set_frozen(self, "box_fill", require_number("task.box_fill", self.box_fill, 0.0, 1.0, open_low=True))
