"""The settings both fitting tasks share (``task=fit_points``: :mod:`sdfrecon.tasks.points_settings`;
``task=fit_images``: :mod:`sdfrecon.tasks.images_settings`): the base classes of their ``task``
nodes, holding the keys the two YAMLs have in common and their checks.

A key whose default differs between ``conf/task/fit_points.yaml`` and ``conf/task/fit_images.yaml``
(``train.steps``, ``mesh.resolution``, …) has no default here: each task's subclass gives its own,
so every setting still has exactly one default (those classes are keyword-only, which lets a field
without a default follow defaulted ones). The classes are frozen, check their values on
construction and refuse unknown keys, raising :class:`~sdfrecon.config.errors.ConfigError` with the
config key (``task.train.steps``, ``task.mesh.box``, …).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

from sdfrecon.config.errors import ConfigError, require_flags, require_int, set_frozen
from sdfrecon.config.settings_base import Node, as_settings, field_names, require_number
from sdfrecon.training.checkpoint import check_keep_checkpoint
from sdfrecon.training.optim import OptimizerSettings, schedule_step


def nested(obj: object, name: str, cls: type) -> None:
    """Make field ``name`` of frozen settings ``obj`` a ``cls``, read from the mapping (or null,
    where ``cls`` takes one) given for it."""
    set_frozen(obj, name, as_settings(cls, getattr(obj, name)))


def never_or_count(field: str, value: object) -> int:
    """A count of steps where null (or 0) means never: ``value`` as an integer ≥ 0 (null: 0)."""
    return require_int(field, 0 if value is None else value, 0)


def step_ramp(field: str, value: Any, with_factor: bool = False) -> tuple[Any, ...] | None:
    """A schedule over training steps: null (none), or ``[start_step, end_step]`` (with
    ``with_factor``: ``[start_step, end_step, factor]``, factor ≥ 0) with 0 ≤ start ≤ end, as a
    tuple of ints (and a float factor); else a ConfigError naming ``field``."""
    if value is None:
        return None
    items = list(value) if isinstance(value, (list, tuple)) else []
    ok = len(items) == (3 if with_factor else 2) and not any(isinstance(x, bool) for x in items) and \
        all(isinstance(x, int) for x in items[:2]) and 0 <= items[0] <= items[1]
    if ok and with_factor:
        f = items[2]
        ok = isinstance(f, (int, float)) and math.isfinite(f) and f >= 0
    if not ok:
        what = "[start_step, end_step, factor] with factor ≥ 0 and" if with_factor else "[start_step, end_step] with"
        raise ConfigError(field, f"expected null or {what} 0 ≤ start ≤ end, got {value!r}")
    return (int(items[0]), int(items[1])) + ((float(items[2]),) if with_factor else ())


@dataclass(frozen=True)
class Weights(Node):
    """``task.train.weights``: the weight of each loss term (every field a term; non-negative,
    0: the term is off). Subclasses declare the terms of their task."""

    NODE: ClassVar[str] = "task.train.weights"

    def __post_init__(self) -> None:
        for name in field_names(self):
            set_frozen(self, name, require_number(f"{self.NODE}.{name}", getattr(self, name)))

    def as_dict(self) -> dict[str, float]:
        return {name: getattr(self, name) for name in field_names(self)}


#: what a fit's schedules run on (:func:`sdfrecon.training.optim.schedule_step`)
SCHEDULE_CLOCKS = ("budget", "steps")


@dataclass(frozen=True, kw_only=True)
class TrainSettings(OptimizerSettings):
    """The ``task.train`` keys both tasks share: ``steps`` (each task's default; the learning-rate
    schedule's length, and where training stops unless ``max_steps`` says otherwise), ``max_steps``
    (stop after this many steps; null: ``steps``; past ``steps`` the schedule goes on by its rule, a
    cosine at its floor, so that ``max_seconds`` alone can end a run, as a time budget), ``max_seconds`` of training time
    (seconds, evaluation excluded; null: no limit), ``schedule_clock`` (``steps``: the schedules
    run on steps alone, a budget cuts them short; ``budget``: with ``max_seconds``, on the larger
    of the step's and the time's share of the budget, :func:`~sdfrecon.training.optim.schedule_step`, so a
    time budget ends on the schedule's tail), the optimiser and schedule
    (:class:`~sdfrecon.training.optim.OptimizerSettings`), ``off_surface_scale`` (the assignment's
    exp(−scale·|f|) term), the sphere pre-training (``pretrain_sphere_steps`` steps towards the
    SDF of a sphere of ``pretrain_radius`` network units), the NaN guard (abort after
    ``max_nan_steps`` skipped steps), a checkpoint every ``checkpoint_every`` steps (each task's
    default; null or 0: only at the end) and what a completed run keeps (``keep_checkpoint``)."""

    steps: int
    max_steps: int | None = None
    max_seconds: float | None = None
    schedule_clock: str = "steps"
    off_surface_scale: float = 100.0
    pretrain_sphere_steps: int = 0
    pretrain_radius: float = 0.5
    max_nan_steps: int = 20
    checkpoint_every: int
    keep_checkpoint: str = "weights"

    def __post_init__(self) -> None:
        super().__post_init__()
        p = "task.train."
        require_int(p + "steps", self.steps, 1)
        if self.max_steps is not None:
            require_int(p + "max_steps", self.max_steps, 1)
        set_frozen(self, "max_seconds", require_number(p + "max_seconds", self.max_seconds, nullable=True,
                                                       hint="null: no limit"))
        if self.schedule_clock not in SCHEDULE_CLOCKS:
            raise ConfigError(p + "schedule_clock", f"expected {' or '.join(SCHEDULE_CLOCKS)}, got {self.schedule_clock!r}")
        for name in ("off_surface_scale", "pretrain_radius"):
            set_frozen(self, name, require_number(p + name, getattr(self, name), open_low=True))
        require_int(p + "pretrain_sphere_steps", self.pretrain_sphere_steps, 0)
        require_int(p + "max_nan_steps", self.max_nan_steps, 0)
        set_frozen(self, "checkpoint_every", never_or_count(p + "checkpoint_every", self.checkpoint_every))
        check_keep_checkpoint(self.keep_checkpoint)

    def schedule_step(self, step: int, train_seconds: float) -> float:
        """The schedules' position, in steps, at ``step`` after ``train_seconds`` of training."""
        return schedule_step(step, self.steps, train_seconds, self.max_seconds, self.schedule_clock)

    @property
    def stop_steps(self) -> int:
        """Where training stops: ``max_steps``, or ``steps``."""
        return self.steps if self.max_steps is None else self.max_steps


@dataclass(frozen=True, kw_only=True)
class EvalSettings(Node):
    """The ``task.eval`` keys both tasks share: evaluate every ``every_steps`` steps (each task's
    default; null or 0: never) and when training time passes each of ``at_seconds`` (seconds),
    meshing at ``resolution`` points per axis (each task's default) and scoring on ``n_samples``
    surface samples."""

    NODE: ClassVar[str] = "task.eval"
    #: whether ``resolution`` may be null (a task's own meaning: fit_points, the final mesh's)
    RESOLUTION_NULLABLE: ClassVar[bool] = False

    every_steps: int
    at_seconds: tuple[float, ...] = ()
    resolution: int
    n_samples: int = 20000

    def __post_init__(self) -> None:
        set_frozen(self, "every_steps", never_or_count("task.eval.every_steps", self.every_steps))
        marks = () if self.at_seconds is None else self.at_seconds
        if not isinstance(marks, (list, tuple)):
            raise ConfigError("task.eval.at_seconds", f"expected a list of training seconds, got {marks!r}")
        set_frozen(self, "at_seconds", tuple(require_number("task.eval.at_seconds", x) for x in marks))
        if self.resolution is not None or not self.RESOLUTION_NULLABLE:
            require_int("task.eval.resolution", self.resolution, 8)
        require_int("task.eval.n_samples", self.n_samples, 1)


@dataclass(frozen=True, kw_only=True)
class MarchingCubesSettings(Node):
    """The ``task.mesh`` keys both tasks share: marching cubes at ``resolution`` points per axis
    (each task's default) over a cube of half-size ``box`` (network units for fit_points,
    bounding-sphere radii for fit_images); ``block``, ``skip_factor`` (the sparse evaluation) and
    ``largest_component`` are :func:`~sdfrecon.geometry.meshing.extract_mesh`'s."""

    NODE: ClassVar[str] = "task.mesh"

    resolution: int
    box: float = 1.0
    block: int = 8
    skip_factor: float = 1.5
    largest_component: bool = False

    def __post_init__(self) -> None:
        require_int("task.mesh.resolution", self.resolution, 8)
        set_frozen(self, "box", require_number("task.mesh.box", self.box, open_low=True))
        require_int("task.mesh.block", self.block, 1)
        set_frozen(self, "skip_factor", require_number("task.mesh.skip_factor", self.skip_factor, 1.0,
                                                        hint="≥ 1: 1 is exact for a true SDF"))
        require_flags(self, "task.mesh.")  # (a subclass's flags too)


@dataclass(frozen=True)
class MetricsSettings(Node):
    """``task.metrics`` (the same in both tasks): the F-score threshold ``tau_frac`` (a fraction
    of the ground truth's diagonal) and the ``n_samples`` surface samples of the final metrics."""

    NODE: ClassVar[str] = "task.metrics"

    tau_frac: float = 0.01
    n_samples: int = 50000

    def __post_init__(self) -> None:
        set_frozen(self, "tau_frac", require_number("task.metrics.tau_frac", self.tau_frac, open_low=True))
        require_int("task.metrics.n_samples", self.n_samples, 1)


@dataclass(frozen=True, kw_only=True)
class TurntableSettings(Node):
    """The ``task.gif`` keys both tasks share: turntables of ``frames`` frames (≤ 1: none) of
    ``size`` pixels square (each task's default) at ``fps`` frames a second."""

    NODE: ClassVar[str] = "task.gif"

    frames: int = 24
    size: int
    fps: float = 12.0

    def __post_init__(self) -> None:
        require_int("task.gif.frames", self.frames, 0)
        require_int("task.gif.size", self.size, 1)
        set_frozen(self, "fps", require_number("task.gif.fps", self.fps, open_low=True))


@dataclass(frozen=True, kw_only=True)
class TaskSettings(Node):
    """The ``task`` node of a fitting task as one object: its ``name`` (``NAME``), ``subject`` (the
    run's scene name, the YAML's ``${dataset.name}``; None here) and the sub-nodes of ``NODES``
    (``train``, ``eval``, ``mesh``, ``metrics``, ``gif``), each read into its class (``from_config``:
    unknown keys, here or in a sub-node, raise a ConfigError naming them)."""

    NODE: ClassVar[str] = "task"
    NAME: ClassVar[str]
    #: the sub-nodes and their classes
    NODES: ClassVar[dict[str, type]]

    name: str
    subject: str | None = None

    def __post_init__(self) -> None:
        if self.name != self.NAME:
            raise ConfigError("task.name", f"expected {self.NAME}, got {self.name!r}")
        if self.subject is not None and not isinstance(self.subject, str):
            raise ConfigError("task.subject", f"must be a string, got {self.subject!r}")
        for name, cls in self.NODES.items():
            nested(self, name, cls)
