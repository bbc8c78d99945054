"""The optimiser and learning-rate schedule of a fit from config (:class:`OptimizerSettings`, the
keys of ``task.train``), and the schedule clock both fitting tasks' ramps share (:func:`schedule_step`,
:func:`ramp`)."""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Callable, ClassVar

import torch

from sdfrecon.config.errors import ConfigError, require_int, set_frozen
from sdfrecon.config.settings_base import Node, as_settings, field_names, require_number


SCHEDULES = ("constant", "cosine", "exponential", "step")


@dataclass(frozen=True)
class OptimizerSettings(Node):
    """The optimiser and learning-rate schedule of a fit (keys of ``task.train``; defaults those of
    both fitting tasks' YAML): Adam at ``lr`` with ``weight_decay``; ``schedule`` constant, cosine
    (to ``lr·min_lr_factor`` over the run), exponential (×``gamma`` over the run) or step
    (×``gamma`` every ``step_size`` steps), after a linear warm-up of ``warmup_steps`` steps.
    ``from_config`` takes a mapping of some of its keys (a subclass's: of the whole node)."""

    NODE: ClassVar[str] = "task.train"

    lr: float = 3.0e-3
    weight_decay: float = 0.0
    schedule: str = "cosine"
    min_lr_factor: float = 0.1
    gamma: float = 0.1
    step_size: int = 1000
    warmup_steps: int = 0

    def __post_init__(self) -> None:
        p = "task.train."
        set_frozen(self, "lr", require_number(p + "lr", self.lr, open_low=True))
        for name in ("weight_decay", "min_lr_factor", "gamma"):
            set_frozen(self, name, require_number(p + name, getattr(self, name)))
        if self.schedule not in SCHEDULES:
            raise ConfigError(p + "schedule", f"unknown schedule {self.schedule!r}; expected constant, cosine, "
                              "exponential or step")
        require_int(p + "step_size", self.step_size, 1)
        require_int(p + "warmup_steps", self.warmup_steps, 0)

    def optimizer_cfg(self) -> dict[str, Any]:
        """These settings alone, as a plain dict (of a subclass too: e.g. to record them)."""
        return {k: getattr(self, k) for k in field_names(OptimizerSettings)}


def make_optimizer(params, cfg: OptimizerSettings | Mapping[str, Any]) -> torch.optim.Optimizer:
    """Return Adam with ``cfg.lr`` and ``cfg.weight_decay`` (``cfg``: the settings, or a mapping of
    some of their keys)."""
    s = as_settings(OptimizerSettings, cfg)
    params = list(params)
    first = params[0]["params"][0] if params and isinstance(params[0], dict) else (params[0] if params else None)
    # the fused kernel: one pass over each tensor instead of a dozen (large grids make Adam a
    # visible share of a step); it needs every parameter on one floating device type
    fused = first is not None and first.is_floating_point() and first.device.type in ("cpu", "cuda")
    return torch.optim.Adam(params, lr=s.lr, weight_decay=s.weight_decay, fused=fused or None)


def schedule_step(step: int, steps: int, train_seconds: float, max_seconds: float | None, clock: str) -> float:
    """Where a fit stands in its schedules (learning rate, loss-weight ramps), in steps of a
    ``steps``-long schedule: ``step`` itself with ``clock="steps"``; with ``clock="budget"`` and a
    time budget ``max_seconds``, the larger of ``step`` and ``steps · train_seconds / max_seconds``
    (capped at ``steps``), so that a run the budget ends reaches its schedule's tail (the low
    learning rate, the decayed ramps) by then instead of stopping part-way at a high rate."""
    if clock != "budget" or not max_seconds:
        return float(step)
    return max(float(step), float(steps) * min(float(train_seconds) / float(max_seconds), 1.0))


def ramp(step: float, start: float, end: float, final: float = 0.0) -> float:
    """A loss weight's factor at schedule step ``step``: 1 until ``start``, then linear to
    ``final`` at ``end``, and ``final`` after it."""
    if step <= start:
        return 1.0
    return final if step >= end else 1.0 + (final - 1.0) * (step - start) / max(end - start, 1)


def make_scheduler(opt: torch.optim.Optimizer, cfg: OptimizerSettings | Mapping[str, Any],
                   total_steps: int, clock: Callable[[int], float] | None = None
                   ) -> torch.optim.lr_scheduler.LRScheduler:
    """Return the schedule ``cfg.schedule`` (see :class:`OptimizerSettings`; ``cfg``: the settings,
    or a mapping of some of their keys) over ``total_steps``. Stepped once per training step;
    ``clock(step)`` (default: the step itself) gives the schedule's position for the scheduler's
    step count (:func:`schedule_step`: a time budget's). The warm-up counts steps."""
    s = as_settings(OptimizerSettings, cfg)
    kind, warm, floor, gamma, size = s.schedule, s.warmup_steps, s.min_lr_factor, s.gamma, s.step_size
    total = max(int(total_steps), 1)

    def factor(count: int) -> float:
        w = min(1.0, (count + 1) / warm) if warm > 0 else 1.0
        step = count if clock is None else clock(count)
        if kind == "constant":
            return w
        if kind == "cosine":
            t = min(step / total, 1.0)
            return w * (floor + (1 - floor) * 0.5 * (1 + math.cos(math.pi * t)))
        if kind == "exponential":
            return w * gamma ** (step / total)
        return w * gamma ** (int(step) // size)  # "step": the settings admit no other kind

    return torch.optim.lr_scheduler.LambdaLR(opt, factor)
