"""Settings of ``task=fit_points`` (:mod:`sdfrecon.tasks.fit_points`), one default each: those of
``conf/task/fit_points.yaml``, so a caller that leans on a default fits as the app does.

:class:`PointTaskSettings` is the whole ``task`` node: :class:`PointTrainSettings`
(``task.train``, with its :class:`LossWeights` and :class:`CarveSettings`),
:class:`PointEvalSettings` (``task.eval``), :class:`MeshSettings` (``task.mesh``),
:class:`MetricsSettings` (``task.metrics``) and :class:`GifSettings` (``task.gif``). Every class
is frozen, checks its values on construction and refuses unknown keys, raising
:class:`~sdfrecon.errors.ConfigError` with the config key (``task.train.lr``,
``task.train.carve.clearance``, ``task.mesh.cells_across``, …). Build them with ``from_config``
from a dict or DictConfig; a missing key takes the default, a null is a value (``max_seconds`` and
``eikonal_raw`` null: off; ``carve`` null: no carving; ``checkpoint_every``, ``eval.every_steps``
and ``eval.at_seconds`` null: never), anything else null is refused.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, TypeVar

from sdfrecon.config import to_plain
from sdfrecon.errors import ConfigError, require_flag, require_int, require_known, set_frozen
from sdfrecon.train import check_keep_checkpoint

SCHEDULES = ("constant", "cosine", "exponential", "step")

S = TypeVar("S")


def _number(key: str, value: object, *, positive: bool = False, nullable: bool = False) -> float | None:
    """``value`` as a finite float ≥ 0 (> 0 when ``positive``; None allowed when ``nullable``),
    not a bool; else a ConfigError naming ``key``."""
    if value is None and nullable:
        return None
    ok = not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value) and \
        (value > 0 if positive else value >= 0)
    if not ok:
        kind = "positive" if positive else "non-negative"
        raise ConfigError(key, f"must be a {kind} number{' (or null)' if nullable else ''}, got {value!r}")
    return float(value)  # type: ignore[arg-type]


def _names(cls: type) -> list[str]:
    return [f.name for f in dataclasses.fields(cls)]


def _node(where: str, cfg: Any, cls: type) -> dict[str, Any]:
    """``cfg`` (a dict or DictConfig) as a plain dict whose keys are all fields of ``cls``."""
    cfg = to_plain(cfg)
    if not isinstance(cfg, Mapping):
        raise ConfigError(where, f"expected a mapping, got {cfg!r}")
    require_known(where, cfg, _names(cls))
    return dict(cfg)


class _Node:
    """A settings class read from one config node (``NODE``, e.g. ``task.mesh``): ``from_config``
    takes a dict or DictConfig whose keys are all its fields."""

    NODE: ClassVar[str]

    @classmethod
    def from_config(cls: type[S], cfg: Any) -> S:
        return cls(**_node(cls.NODE, cfg, cls))  # type: ignore[attr-defined]


def as_settings(cls: type[S], cfg: Any) -> S:
    """``cfg`` itself if it is a ``cls``, else ``cls.from_config(cfg)`` (a dict or DictConfig)."""
    return cfg if isinstance(cfg, cls) else cls.from_config(cfg)  # type: ignore[attr-defined]


@dataclass(frozen=True)
class LossWeights:
    """``task.train.weights``: the weight of each loss term (non-negative; 0: the term is off)."""

    surface: float = 1.0
    eikonal: float = 0.1
    off_surface: float = 0.0
    normal: float = 1.0
    free_space: float = 1.0
    unsigned: float = 0.0
    curvature: float = 0.0

    def __post_init__(self) -> None:
        for name in _names(self):
            set_frozen(self, name, _number(f"task.train.weights.{name}", getattr(self, name)))

    @classmethod
    def from_config(cls, cfg: Any) -> "LossWeights":
        cfg = to_plain(cfg)
        if not isinstance(cfg, Mapping):
            raise ConfigError("task.train.weights", f"expected a mapping of loss terms, got {cfg!r}")
        unknown = set(cfg) - set(_names(cls))
        if unknown:
            raise ConfigError("task.train.weights", f"unknown loss term(s) {sorted(unknown)}")
        return cls(**cfg)

    def as_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class CarveSettings:
    """``task.train.carve``: occupancy carving beyond ``clearance`` point spacings from every point
    (0: off) on a ``resolution``³ voxel grid over the network's box."""

    clearance: float = 5.0
    resolution: int = 64

    def __post_init__(self) -> None:
        if isinstance(self.clearance, bool) or not isinstance(self.clearance, (int, float)) \
                or not self.clearance >= 0 or not math.isfinite(self.clearance):
            raise ConfigError("task.train.carve.clearance", f"must be a non-negative number of point spacings "
                              f"(0: off), got {self.clearance!r}")
        set_frozen(self, "clearance", float(self.clearance))
        require_int("task.train.carve.resolution", self.resolution, 8)

    @classmethod
    def from_config(cls, cfg: Any) -> "CarveSettings":
        """A null node: no carving."""
        cfg = to_plain(cfg)
        if cfg is None:
            return cls(clearance=0.0)
        if not isinstance(cfg, Mapping):
            raise ConfigError("task.train.carve", f"expected a mapping (or null: off), got {cfg!r}")
        unknown = set(cfg) - set(_names(cls))
        if unknown:
            raise ConfigError("task.train.carve", f"unknown key(s) {sorted(unknown)}; expected clearance, resolution")
        return cls(**cfg)


@dataclass(frozen=True)
class PointTrainSettings:
    """``task.train``: steps and time, sampling, optimiser and schedule, loss weights and their
    options, initialisation, NaN guard and checkpoints (see ``conf/task/fit_points.yaml``)."""

    steps: int = 1200
    max_seconds: float | None = None
    batch_points: int = 2500
    n_uniform: int = 512
    n_near: int = 512
    near_sigma: float = 0.01
    eikonal_on_surface: bool = False
    lr: float = 3.0e-3
    weight_decay: float = 0.0
    schedule: str = "cosine"
    min_lr_factor: float = 0.1
    gamma: float = 0.1
    step_size: int = 1000
    warmup_steps: int = 0
    weights: LossWeights = field(default_factory=LossWeights)
    estimate_normals_k: int = 0
    #: (start_step, end_step, factor), or None: a constant eikonal weight
    eikonal_raw: tuple[int, int, float] | None = (0, 200, 0.1)
    carve: CarveSettings = field(default_factory=CarveSettings)
    curvature_step: float = 0.01
    off_surface_scale: float = 100.0
    free_space_margin: float = 2.0
    pretrain_sphere_steps: int = 0
    pretrain_radius: float = 0.5
    max_nan_steps: int = 20
    checkpoint_every: int = 200
    keep_checkpoint: str = "weights"

    def __post_init__(self) -> None:
        p = "task.train."
        for name in ("batch_points", "n_uniform", "n_near", "steps"):
            v = getattr(self, name)
            positive = name in ("batch_points", "steps")
            if isinstance(v, bool) or not isinstance(v, int) or v < 0 or (positive and v == 0):
                raise ConfigError(p + name, f"must be a {'positive' if positive else 'non-negative'} integer, got {v!r}")
        set_frozen(self, "max_seconds", _number(p + "max_seconds", self.max_seconds, nullable=True))
        for name in ("near_sigma", "lr", "curvature_step", "off_surface_scale", "pretrain_radius"):
            set_frozen(self, name, _number(p + name, getattr(self, name), positive=True))
        for name in ("weight_decay", "min_lr_factor", "gamma"):
            set_frozen(self, name, _number(p + name, getattr(self, name)))
        require_flag(p + "eikonal_on_surface", self.eikonal_on_surface)
        if self.schedule not in SCHEDULES:
            raise ConfigError(p + "schedule", f"unknown schedule {self.schedule!r}; expected constant, cosine, "
                              "exponential or step")
        require_int(p + "step_size", self.step_size, 1)
        require_int(p + "warmup_steps", self.warmup_steps, 0)
        if not isinstance(self.weights, LossWeights):
            set_frozen(self, "weights", LossWeights.from_config(self.weights))
        k = self.estimate_normals_k
        if isinstance(k, bool) or not isinstance(k, int) or k < 0 or 0 < k < 3:
            raise ConfigError(p + "estimate_normals_k", f"must be 0 (off) or an integer ≥ 3, got {k!r}")
        set_frozen(self, "eikonal_raw", self._schedule(self.eikonal_raw))
        if not isinstance(self.carve, CarveSettings):
            set_frozen(self, "carve", CarveSettings.from_config(self.carve))
        m = self.free_space_margin
        if isinstance(m, bool) or not isinstance(m, (int, float)) or not m >= 0 or not math.isfinite(m):
            raise ConfigError(p + "free_space_margin", f"must be a non-negative number, got {m!r}")
        set_frozen(self, "free_space_margin", float(m))
        require_int(p + "pretrain_sphere_steps", self.pretrain_sphere_steps, 0)
        require_int(p + "max_nan_steps", self.max_nan_steps, 0)
        set_frozen(self, "checkpoint_every", require_int(p + "checkpoint_every",
                                                   0 if self.checkpoint_every is None else self.checkpoint_every, 0))
        check_keep_checkpoint(self.keep_checkpoint)

    @staticmethod
    def _schedule(sched: Any) -> tuple[int, int, float] | None:
        if sched is None:
            return None
        try:
            a, b, f = sched
            ok = all(not isinstance(x, bool) for x in (a, b, f)) and isinstance(a, int) and isinstance(b, int) \
                and isinstance(f, (int, float)) and 0 <= a <= b and 0 <= f and math.isfinite(f)
        except (TypeError, ValueError):
            ok = False
        if not ok:
            shown = list(sched) if isinstance(sched, (list, tuple)) else sched
            raise ConfigError("task.train.eikonal_raw", f"expected null or [start_step, end_step, factor] with "
                              f"0 ≤ start ≤ end and factor ≥ 0, got {shown!r}")
        return int(a), int(b), float(f)

    @classmethod
    def from_config(cls, cfg: Any) -> "PointTrainSettings":
        """Build from a ``task.train`` node (a dict or DictConfig); missing keys take the defaults."""
        return cls(**_node("task.train", cfg, cls))

    def optimizer_cfg(self) -> dict[str, Any]:
        """The keys :func:`~sdfrecon.train.make_optimizer` and :func:`~sdfrecon.train.make_scheduler` read."""
        return {k: getattr(self, k) for k in ("lr", "weight_decay", "schedule", "min_lr_factor", "gamma",
                                              "step_size", "warmup_steps")}


@dataclass(frozen=True)
class PointEvalSettings(_Node):
    """``task.eval``: mesh + metrics every ``every_steps`` steps (0: never) and when training time
    passes each of ``at_seconds``, at ``resolution`` with ``n_samples`` samples."""

    NODE: ClassVar[str] = "task.eval"

    every_steps: int = 400
    at_seconds: tuple[float, ...] = ()
    resolution: int = 128
    n_samples: int = 20000

    def __post_init__(self) -> None:
        set_frozen(self, "every_steps", require_int("task.eval.every_steps",
                                              0 if self.every_steps is None else self.every_steps, 0))
        marks = () if self.at_seconds is None else self.at_seconds
        if not isinstance(marks, (list, tuple)):
            raise ConfigError("task.eval.at_seconds", f"expected a list of training seconds, got {marks!r}")
        set_frozen(self, "at_seconds", tuple(_number("task.eval.at_seconds", x) for x in marks))
        require_int("task.eval.resolution", self.resolution, 8)
        require_int("task.eval.n_samples", self.n_samples, 1)



@dataclass(frozen=True)
class MeshSettings(_Node):
    """``task.mesh``: marching cubes over [-``box``, ``box``]³ at ``resolution`` points per axis,
    raised until the thinnest part spans ``cells_across`` cells (0: fixed), at most
    ``max_resolution``; ``block``, ``skip_factor`` (the sparse evaluation) and
    ``largest_component`` are :func:`~sdfrecon.meshing.extract_mesh`'s."""

    NODE: ClassVar[str] = "task.mesh"

    resolution: int = 256
    cells_across: float = 3.0
    max_resolution: int = 512
    box: float = 1.0
    block: int = 8
    skip_factor: float = 1.5
    largest_component: bool = False

    def __post_init__(self) -> None:
        for key in ("resolution", "max_resolution"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or v < 8:
                raise ConfigError(f"task.mesh.{key}", f"must be an integer ≥ 8, got {v!r}")
        a = self.cells_across
        if isinstance(a, bool) or not isinstance(a, (int, float)) or not a >= 0 or not math.isfinite(a):
            raise ConfigError("task.mesh.cells_across", f"must be a non-negative number (0: fixed resolution), got {a!r}")
        set_frozen(self, "cells_across", float(a))
        set_frozen(self, "box", _number("task.mesh.box", self.box, positive=True))
        require_int("task.mesh.block", self.block, 1)
        set_frozen(self, "skip_factor", _number("task.mesh.skip_factor", self.skip_factor, positive=True))
        require_flag("task.mesh.largest_component", self.largest_component)



@dataclass(frozen=True)
class MetricsSettings(_Node):
    """``task.metrics``: the F-score threshold ``tau_frac`` (a fraction of the ground truth's
    diagonal) and the ``n_samples`` surface samples of the final metrics."""

    NODE: ClassVar[str] = "task.metrics"

    tau_frac: float = 0.01
    n_samples: int = 50000

    def __post_init__(self) -> None:
        set_frozen(self, "tau_frac", _number("task.metrics.tau_frac", self.tau_frac, positive=True))
        require_int("task.metrics.n_samples", self.n_samples, 1)



@dataclass(frozen=True)
class GifSettings(_Node):
    """``task.gif``: turntables of ``frames`` frames (≤ 1: none) of ``size`` pixels at ``fps``."""

    NODE: ClassVar[str] = "task.gif"

    frames: int = 24
    size: int = 256
    fps: float = 12.0

    def __post_init__(self) -> None:
        require_int("task.gif.frames", self.frames, 0)
        require_int("task.gif.size", self.size, 1)
        set_frozen(self, "fps", _number("task.gif.fps", self.fps, positive=True))



@dataclass(frozen=True)
class PointTaskSettings:
    """The ``task`` node of ``task=fit_points`` as one object. ``subject`` is the run's scene name
    (the YAML's ``${dataset.name}``; None here); ``box_fill``: the input's largest half-extent maps
    to this in the network's [-1, 1]³."""

    name: str = "fit_points"
    subject: str | None = None
    box_fill: float = 0.8
    train: PointTrainSettings = field(default_factory=PointTrainSettings)
    eval: PointEvalSettings = field(default_factory=PointEvalSettings)
    mesh: MeshSettings = field(default_factory=MeshSettings)
    metrics: MetricsSettings = field(default_factory=MetricsSettings)
    gif: GifSettings = field(default_factory=GifSettings)

    #: the sub-nodes and their classes
    NODES = {"train": PointTrainSettings, "eval": PointEvalSettings, "mesh": MeshSettings,
             "metrics": MetricsSettings, "gif": GifSettings}

    def __post_init__(self) -> None:
        if self.name != "fit_points":
            raise ConfigError("task.name", f"expected fit_points, got {self.name!r}")
        if self.subject is not None and not isinstance(self.subject, str):
            raise ConfigError("task.subject", f"must be a string, got {self.subject!r}")
        b = self.box_fill
        if isinstance(b, bool) or not isinstance(b, (int, float)) or not 0 < b <= 1:
            raise ConfigError("task.box_fill", f"must be a number in (0, 1], got {b!r}")
        set_frozen(self, "box_fill", float(b))
        for name, cls in self.NODES.items():
            if not isinstance(getattr(self, name), cls):
                set_frozen(self, name, cls.from_config(getattr(self, name)))

    @classmethod
    def from_config(cls, cfg: Any) -> "PointTaskSettings":
        """Build from the resolved ``task`` node (a dict or DictConfig); unknown keys, here or in a
        sub-node, raise a ConfigError naming them."""
        return cls(**_node("task", cfg, cls))
