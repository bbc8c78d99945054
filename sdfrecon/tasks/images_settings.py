"""Settings of ``task=fit_images`` (:mod:`sdfrecon.tasks.fit_images`), one default each: those of
``conf/task/fit_images.yaml``, so a caller that leans on a default fits as the app does.

:class:`ImageTaskSettings` is the whole ``task`` node: :class:`ImageTrainSettings` (``task.train``,
with its :class:`ImageLossWeights`), :class:`ImageEvalSettings` (``task.eval``, with the collapse
rule's thresholds), :class:`ImageMeshSettings` (``task.mesh``),
:class:`~sdfrecon.tasks.fit_settings.MetricsSettings` (``task.metrics``, fit_points' class: the
keys agree) and :class:`ImageGifSettings` (``task.gif``); the keys shared with ``task=fit_points``
are checked in their base classes (:mod:`sdfrecon.tasks.fit_settings`). The renderer's node is
read apart (:class:`~sdfrecon.render.settings.RendererSettings`). Every class is frozen, checks
its values on construction and refuses unknown keys, raising :class:`~sdfrecon.config.errors.ConfigError`
with the config key (``task.train.hit_fraction``, ``task.eval.collapse_margin_db``, …). Build them
with ``from_config`` from a dict or DictConfig; a missing key takes the default, a null is a value
(``max_seconds``, ``hit_fraction``, ``fd_step``, ``curvature_decay`` and ``eval.n_views``: see
their fields; ``checkpoint_every``, ``eval.every_steps`` and ``eval.at_seconds`` null: never),
anything else null is refused.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from sdfrecon.config.errors import ConfigError, require_flags, require_int, set_frozen
from sdfrecon.config.settings_base import Node, field_names, require_number
from sdfrecon.evaluation.collapse import CollapseRule
from sdfrecon.tasks.fit_settings import (EvalSettings, MarchingCubesSettings, MetricsSettings, TaskSettings,
                                         TrainSettings, TurntableSettings, Weights, nested, step_ramp)

PHOTOMETRIC = ("l1", "mse")
MASK_LOSSES = ("bce", "l1")
GRADIENTS = ("autograd", "numerical")


def _choice(field: str, value: object, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ConfigError(field, f"expected {' or '.join(choices)}, got {value!r}")


@dataclass(frozen=True)
class ImageLossWeights(Weights):
    """``task.train.weights``: the weight of each loss term (non-negative; 0: the term is off):
    photometric ``rgb``, ``eikonal``, the assignment's ``off_surface`` exp(−scale·|d|), ``mask``
    (opacity against coverage), ``curvature`` (mean |Δd| near the surface), ``volume`` (the mean
    occupancy sigmoid(−d/τ) of the renderer's samples: a small inward pressure, so that what no image
    constrains is empty) and, without masks, ``background_match`` (optical depth of rays whose pixel
    the learned background explains)."""

    rgb: float = 1.0
    eikonal: float = 0.1
    off_surface: float = 0.0
    mask: float = 0.01
    curvature: float = 5.0e-4
    volume: float = 0.0
    background_match: float = 0.01


#: the loss terms of ``task.train.weights``
LOSS_TERMS = tuple(field_names(ImageLossWeights))

STARTS = ("auto", "hull", "sphere")


@dataclass(frozen=True)
class HullSettings(Node):
    """``task.train.hull``: the masks' visual hull a fit may start from
    (:func:`sdfrecon.data.visual_hull.visual_hull`): ``resolution``³ vertices over the network's
    box; a vertex is carved where at least ``min_votes`` cameras see it outside their mask, or
    where under ``min_seen`` of the cameras (a share) see it; a pixel is object where its coverage
    exceeds ``threshold`` within ``dilate_px`` pixels."""

    NODE: ClassVar[str] = "task.train.hull"

    resolution: int = 128
    min_votes: int = 2
    dilate_px: int = 1
    threshold: float = 0.05
    min_seen: float = 0.25

    def __post_init__(self) -> None:
        p = "task.train.hull."
        require_int(p + "resolution", self.resolution, 8)
        require_int(p + "min_votes", self.min_votes, 1)
        require_int(p + "dilate_px", self.dilate_px, 0)
        set_frozen(self, "threshold", require_number(p + "threshold", self.threshold, 0.0, 1.0, open_high=True,
                                                     hint="a coverage in [0, 1)"))
        set_frozen(self, "min_seen", require_number(p + "min_seen", self.min_seen, 0.0, 1.0,
                                                    hint="a share of the training cameras"))


@dataclass(frozen=True, kw_only=True)
class ImageTrainSettings(TrainSettings):
    """``task.train`` (see ``conf/task/fit_images.yaml``; the keys shared with fit_points:
    :class:`~sdfrecon.tasks.fit_settings.TrainSettings`): ``batch_rays`` rays a step, at least
    ``hit_fraction`` of them (a share in [0, 1]; null: uniform) from pixels showing the object; the
    ``photometric`` loss (l1 or mse); ``weights``; the mask term's ``mask_loss`` (bce or l1) and the
    ``mask_edge_px`` pixels around a coverage edge it skips; eikonal and curvature by ``gradient``
    (autograd, or numerical: central differences of ``fd_step`` network units, null: the finest
    grid cell in use); the ``volume`` term's width τ ``volume_width`` (network units; null: the
    finite-difference step), its weight falling linearly to 0 over ``volume_decay`` as the curvature's
    over ``curvature_decay``; the curvature weight falling linearly to ``curvature_floor`` (a factor
    in [0, 1]) over the steps ``curvature_decay`` ([start, end]; null: constant); ``n_eik_uniform`` eikonal points uniform in
    the network's box and ``n_eik_near`` from the renderer's samples; the colour's view dependence
    rising linearly from 0 to full over the steps ``view_ramp`` ([start, end]; null: full from step 0;
    :meth:`ColorNet.set_view_weight`); the ``start`` shape (``hull``:
    the training masks' visual hull, with ``hull`` its settings; ``sphere``: ``model.sdf.init_radius``;
    ``auto``: the hull where the views have masks and the SDF a grid to hold it, else the sphere)."""

    steps: int = 3500
    schedule_clock: str = "budget"  # a time budget ends on the schedule's tail on any machine (issue 32)
    batch_rays: int = 1024
    hit_fraction: float | None = 0.25
    photometric: str = "l1"
    weights: ImageLossWeights = field(default_factory=ImageLossWeights)
    mask_loss: str = "bce"
    mask_edge_px: int = 1
    gradient: str = "numerical"
    fd_step: float | None = None
    volume_width: float | None = None
    #: (start_step, end_step), or None: a constant volume weight
    volume_decay: tuple[int, int] | None = None
    #: (start_step, end_step), or None: a constant curvature weight
    curvature_decay: tuple[int, int] | None = (200, 2500)
    #: the curvature weight's factor after ``curvature_decay`` (0: none)
    curvature_floor: float = 0.0
    #: (start_step, end_step), or None: the colour's full view dependence from step 0
    view_ramp: tuple[int, int] | None = (1500, 2500)
    n_eik_uniform: int = 512
    n_eik_near: int = 512
    checkpoint_every: int = 250
    start: str = "auto"
    hull: HullSettings = field(default_factory=HullSettings)

    def __post_init__(self) -> None:
        super().__post_init__()
        p = "task.train."
        require_int(p + "batch_rays", self.batch_rays, 1)
        set_frozen(self, "hit_fraction", require_number(p + "hit_fraction", self.hit_fraction, 0.0, 1.0,
                                                        nullable=True, hint="a share of each batch; null: uniform"))
        _choice(p + "photometric", self.photometric, PHOTOMETRIC)
        nested(self, "weights", ImageLossWeights)
        _choice(p + "mask_loss", self.mask_loss, MASK_LOSSES)
        require_int(p + "mask_edge_px", self.mask_edge_px, 0)
        _choice(p + "gradient", self.gradient, GRADIENTS)
        set_frozen(self, "fd_step", require_number(p + "fd_step", self.fd_step, 0.0, 1.0, open_low=True,
                                                   open_high=True, nullable=True,
                                                   hint="network units; null: the finest grid cell"))
        set_frozen(self, "volume_width", require_number(p + "volume_width", self.volume_width, 0.0, 1.0, open_low=True,
                                                        open_high=True, nullable=True,
                                                        hint="network units; null: the finite-difference step"))
        set_frozen(self, "curvature_decay", step_ramp(p + "curvature_decay", self.curvature_decay))
        set_frozen(self, "curvature_floor", require_number(p + "curvature_floor", self.curvature_floor, 0.0, 1.0,
                                                           hint="a factor of weights.curvature"))
        set_frozen(self, "volume_decay", step_ramp(p + "volume_decay", self.volume_decay))
        set_frozen(self, "view_ramp", step_ramp(p + "view_ramp", self.view_ramp))
        for name in ("n_eik_uniform", "n_eik_near"):
            require_int(p + name, getattr(self, name), 0)
        _choice(p + "start", self.start, STARTS)
        nested(self, "hull", HullSettings)

    @property
    def numerical(self) -> bool:
        """Whether spatial gradients are central differences (``gradient: numerical``)."""
        return self.gradient == "numerical"


#: the collapse rule's defaults, the YAML's (``task.eval.collapse_*``)
_RULE = CollapseRule()


@dataclass(frozen=True, kw_only=True)
class ImageEvalSettings(EvalSettings):
    """``task.eval``: PSNR/SSIM on ``n_views`` evaluation views evenly spaced (null: all; the final
    evaluation always uses all) and, with ``geometry`` where the dataset has an exact surface,
    Chamfer / F-score of a ``resolution``³ mesh on ``n_samples`` samples, every ``every_steps``
    steps and at ``at_seconds``; ``zero_level``: the same fit meshed at the zero level too (its
    figures as ``<metric>_zero_level``: the ablation of ``task.mesh.level``); ``save_meshes``: each
    evaluation's mesh as ``eval/mesh_<at>.ply`` (the input's world). The collapse rule
    (:mod:`sdfrecon.evaluation.collapse`, applied after every output is written):
    ``collapse_margin_db`` (dB over the empty scene's PSNR), ``collapse_min_extent`` (of the
    bounding sphere's diameter), ``collapse_min_recall`` within ``collapse_recall_tau_frac`` of the
    mesh's diagonal; with ``fail_on_collapse`` a collapsed fit fails the run."""

    every_steps: int = 500
    n_views: int | None = 25
    geometry: bool = True
    zero_level: bool = False
    save_meshes: bool = False
    resolution: int = 96
    fail_on_collapse: bool = True
    collapse_margin_db: float = _RULE.margin_db
    collapse_min_extent: float = _RULE.min_extent
    collapse_min_recall: float = _RULE.min_recall
    collapse_recall_tau_frac: float = _RULE.recall_tau_frac

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.n_views is not None:
            require_int("task.eval.n_views", self.n_views, 1)
        require_flags(self, "task.eval.")
        for name in ("collapse_margin_db", "collapse_min_extent", "collapse_min_recall", "collapse_recall_tau_frac"):
            set_frozen(self, name, require_number(f"task.eval.{name}", getattr(self, name)))

    def collapse_rule(self) -> CollapseRule:
        """The collapse rule with these thresholds."""
        return CollapseRule(margin_db=self.collapse_margin_db, min_extent=self.collapse_min_extent,
                            min_recall=self.collapse_min_recall, recall_tau_frac=self.collapse_recall_tau_frac)


@dataclass(frozen=True, kw_only=True)
class ImageMeshSettings(MarchingCubesSettings):
    """``task.mesh``: marching cubes at ``resolution`` points per axis over the bounding sphere's
    cube scaled by ``box`` (bounding-sphere radii); ``vertex_colors``: colour mesh.ply's vertices
    by the colour net, seen head-on from outside; ``fill_cavities``: mesh closed bubbles of positive
    distance inside the solid as solid (:func:`sdfrecon.geometry.meshing.extract_mesh`); ``level``: the
    isosurface meshed, ``auto`` (the level whose silhouettes match the training masks:
    :mod:`sdfrecon.geometry.silhouette_level`) or a number (world units; 0: the zero level)."""

    resolution: int = 192
    vertex_colors: bool = True
    fill_cavities: bool = True
    level: str | float = "auto"

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.level != "auto":
            set_frozen(self, "level", require_number("task.mesh.level", self.level, -1e3, 1e3,
                                                     hint="or auto: the level the training masks' silhouettes give"))


@dataclass(frozen=True, kw_only=True)
class ImageGifSettings(TurntableSettings):
    """``task.gif``: a volume-rendered colour turntable and one of the mesh, ``frames`` frames
    (≤ 1: none) of ``size`` pixels at ``fps``, the cameras ``elevation_deg`` degrees above the
    horizon."""

    size: int = 128
    elevation_deg: float = 30.0

    def __post_init__(self) -> None:
        super().__post_init__()
        set_frozen(self, "elevation_deg", require_number("task.gif.elevation_deg", self.elevation_deg, -90.0, 90.0))


@dataclass(frozen=True, kw_only=True)
class ImageTaskSettings(TaskSettings):
    """The ``task`` node of ``task=fit_images`` as one object. ``subject`` is the run's scene name
    (the YAML's ``${dataset.name}``; None here)."""

    NAME: ClassVar[str] = "fit_images"
    NODES: ClassVar[dict[str, type]] = {"train": ImageTrainSettings, "eval": ImageEvalSettings,
                                        "mesh": ImageMeshSettings, "metrics": MetricsSettings,
                                        "gif": ImageGifSettings}

    name: str = NAME
    train: ImageTrainSettings = field(default_factory=ImageTrainSettings)
    eval: ImageEvalSettings = field(default_factory=ImageEvalSettings)
    mesh: ImageMeshSettings = field(default_factory=ImageMeshSettings)
    metrics: MetricsSettings = field(default_factory=MetricsSettings)
    gif: ImageGifSettings = field(default_factory=ImageGifSettings)
