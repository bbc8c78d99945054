"""Training utilities shared by the fitting tasks: optimiser and schedule from config, exact
checkpoints (model, optimiser, schedule, RNG states, counters), and the NaN-step guard."""
from __future__ import annotations

import math
import os
import random
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, ClassVar

import numpy as np
import torch
from torch import nn

from sdfrecon.errors import ConfigError, SdfreconError, require_int, set_frozen
from sdfrecon.runs import atomic_file
from sdfrecon.settings_base import Node, as_settings, field_names, require_number

CHECKPOINT_NAME = "checkpoint.pt"


class TrainingError(SdfreconError):
    """Training cannot go on (e.g. too many steps with a NaN or Inf loss)."""


class CollapseError(TrainingError):
    """Training ran to its end but learnt nothing usable: the fit collapsed to an empty scene,
    no surface or a speck (``task=fit_images``' collapse rule). Raised after every output is
    written, so the run is recorded as ``failed`` with its artifacts in place."""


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


def seed_everything(seed: int) -> None:
    """Seed Python, NumPy and torch."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def rng_state() -> dict[str, Any]:
    """Return the RNG states of Python, NumPy and torch (CPU and CUDA)."""
    state = {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict[str, Any]) -> None:
    """Restore states saved by :func:`rng_state`."""
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def save_checkpoint(path: str | os.PathLike, **state: Any) -> Path:
    """Write ``state`` with torch.save atomically (temporary file in the same directory, fsync,
    rename): a crash mid-write leaves the previous checkpoint intact."""
    path = Path(path)
    with atomic_file(path) as f:
        torch.save(state, f)
    return path


def load_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint`; errors name the file."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError("resume", f"{path}: no checkpoint to resume from")
    try:
        return torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:
        raise ConfigError("resume", f"{path}: unreadable checkpoint ({e})") from e


class NanGuard:
    """Counts steps whose loss or gradients are not finite; those steps are skipped. Raises
    :class:`TrainingError` once more than ``max_bad_steps`` have been seen."""

    def __init__(self, max_bad_steps: int = 20, count: int = 0):
        self.max_bad_steps = int(max_bad_steps)
        self.count = int(count)

    def check(self, loss: torch.Tensor, model: nn.Module, step: int) -> bool:
        """Return True when the step may be applied; False (and count it) when it must be skipped."""
        ok = bool(torch.isfinite(loss))
        if ok:
            # one sum per tensor, not an elementwise isfinite: a sum is NaN or ±Inf exactly when
            # some element is (or when the gradient is so large that the step is bad anyway)
            sums = [p.grad.sum() for p in model.parameters() if p.grad is not None]
            ok = not sums or bool(torch.isfinite(torch.stack(sums).sum()))
        if ok:
            return True
        self.count += 1
        if self.count & (self.count - 1) == 0:  # the 1st, 2nd, 4th, ... bad step: said, not silent
            print(f"warning: step {step}: NaN or Inf loss or gradient, step skipped ({self.count} so far; "
                  f"the run stops after train.max_nan_steps={self.max_bad_steps}; a smaller train.lr "
                  f"usually helps)", file=sys.stderr)
        if self.count > self.max_bad_steps:
            raise TrainingError(
                f"{self.count} training steps had a NaN or Inf loss or gradient (the last at step "
                f"{step}; train.max_nan_steps={self.max_bad_steps}); the learning rate "
                f"(train.lr) is probably too high or the data is degenerate")
        return False


#: a weights-only checkpoint stores floating tensors at least this large (the dense feature grids:
#: lego's 64³ and 128³ levels) in float16 — half their bytes, lego's weights 38.6 → ~20 MB, so a
#: completed run keeps ≤ 40 MB — and loading casts them back. Rounding moves a grid feature by
#: ≤ 2⁻¹¹ of itself, the SDF by far less than a marching-cubes cell; smaller tensors (the MLPs)
#: stay exact. Continuing from weights is not exact anyway (fresh optimiser moments).
HALF_MIN_NUMEL = 1 << 20


def compact_weights(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """``state`` (a state dict) with its float32 tensors of ≥ :data:`HALF_MIN_NUMEL` elements in
    float16."""
    return {k: v.half() if isinstance(v, torch.Tensor) and v.dtype == torch.float32
            and v.numel() >= HALF_MIN_NUMEL else v for k, v in state.items()}


class CheckpointMixin:
    """Exact checkpoints for a fitter: it has ``opt``, ``sched``, ``guard``, ``model_cfg``,
    ``step_count``, ``train_seconds``, ``pretrained`` and a trained :meth:`module`; subclasses
    may add to :meth:`extra_state`."""

    def module(self) -> nn.Module:  # pragma: no cover - every fitter overrides it
        raise NotImplementedError

    def extra_state(self) -> dict[str, Any]:
        """Additional JSON-able or tensor state a subclass saves (informational)."""
        return {}

    def state(self) -> dict[str, Any]:
        """Everything needed to continue exactly (model, optimiser, schedule, RNG, counters)."""
        return {"step": self.step_count, "train_seconds": self.train_seconds, "pretrained": self.pretrained,
                "model": self.module().state_dict(), "optimizer": self.opt.state_dict(),
                "scheduler": self.sched.state_dict(), "nan_steps": self.guard.count, "rng": rng_state(),
                "model_cfg": self.model_cfg, **self.extra_state()}

    def weights_state(self) -> dict[str, Any]:
        """What a completed run keeps by default (``keep_checkpoint=weights``): the model (its large
        grids in float16: :func:`compact_weights`), the counters and :meth:`extra_state`, without
        the optimiser's moments (twice the model's size) or the RNG."""
        return {"weights_only": True, "step": self.step_count, "train_seconds": self.train_seconds,
                "pretrained": self.pretrained, "model": compact_weights(self.module().state_dict()),
                "nan_steps": self.guard.count,
                "model_cfg": self.model_cfg, **self.extra_state()}

    def load_state(self, st: dict[str, Any]) -> None:
        """Restore a :meth:`state` exactly; a :meth:`weights_state` restores the model and the
        counters, fast-forwards the schedule and starts the optimiser afresh (with a warning: the
        continuation is not bit-exact). A checkpoint of another model config is refused."""
        if st.get("model_cfg") != self.model_cfg:
            raise ConfigError("resume", "the checkpoint was made with a different model config")
        own = self.module().state_dict()
        # a weights-only checkpoint's float16 grids back to the model's dtypes
        self.module().load_state_dict({k: v.to(own[k].dtype) if k in own and isinstance(v, torch.Tensor) else v
                                       for k, v in st["model"].items()})
        self.step_count = int(st["step"])
        self.train_seconds = float(st["train_seconds"])
        self.pretrained = bool(st["pretrained"])
        self.guard.count = int(st["nan_steps"])
        if st.get("weights_only"):
            import warnings

            with warnings.catch_warnings():  # "scheduler.step() before optimizer.step()": on purpose
                warnings.simplefilter("ignore", UserWarning)
                for _ in range(self.step_count):
                    self.sched.step()
            print(f"warning: resuming from a weights-only checkpoint (step {self.step_count}): the "
                  "optimiser's moments restart, so the continuation is close to but not exactly an "
                  "uninterrupted run's (task.train.keep_checkpoint=full keeps everything)", file=sys.stderr)
            return
        self.opt.load_state_dict(st["optimizer"])
        self.sched.load_state_dict(st["scheduler"])
        set_rng_state(st["rng"])


KEEP_CHECKPOINT = ("full", "weights", "none")


def check_keep_checkpoint(value: Any) -> str:
    """Validate ``task.train.keep_checkpoint`` (full, weights or none) before any work."""
    if value not in KEEP_CHECKPOINT:
        raise ConfigError("task.train.keep_checkpoint", f"expected one of {KEEP_CHECKPOINT}, got {value!r}")
    return str(value)


def keep_checkpoint(fitter: Any, record: Any, path: Path, keep: str) -> None:
    """Shrink a completed run's checkpoint to what ``keep`` says: ``full`` (everything: exact
    continuation), ``weights`` (:meth:`CheckpointMixin.weights_state`: about a third of the size for
    Adam-trained grids) or ``none`` (removed, and from the record's artifacts). Interrupted and
    failed runs never get here: their last full checkpoint stays for an exact resume."""
    keep = check_keep_checkpoint(keep)
    if keep == "full":
        return
    if keep == "none":
        path.unlink(missing_ok=True)
        record.remove_artifact(path)
        return
    save_checkpoint(path, **fitter.weights_state())
    record.add_artifact(path, "checkpoint", "model weights and counters (keep_checkpoint=weights)")


def timed_step(fitter: Any, device: torch.device | None = None) -> dict[str, float]:
    """Run ``fitter.step()``, add its wall time to ``fitter.train_seconds`` (synchronising the
    device first so a GPU's queued work is counted), and return its losses."""
    import time

    from sdfrecon.device import synchronize

    if device is not None:
        synchronize(device)
    t0 = time.perf_counter()
    losses = fitter.step()
    if device is not None:
        synchronize(device)
    fitter.train_seconds += time.perf_counter() - t0
    return losses


def start_training(fitter: Any, record: Any = None, checkpoint_path: Path | None = None,
                   resume: bool = False) -> None:
    """Begin a fit: with ``resume``, restore ``checkpoint_path`` and drop the record's metrics rows
    after its step; otherwise run the fitter's pre-training, timed into ``train_seconds``."""
    import time

    if resume:
        fitter.load_state(load_checkpoint(checkpoint_path))
        if record is not None:
            record.truncate_metrics(after_step=fitter.step_count)
        return
    t0 = time.perf_counter()
    fitter.pretrain_sphere()
    fitter.train_seconds += time.perf_counter() - t0


def train_until(fitter: Any, seconds: float, max_steps: int | None = None) -> None:
    """Step until ``fitter.train_seconds`` reaches ``seconds`` (or ``max_steps`` steps)."""
    while fitter.train_seconds < seconds and (max_steps is None or fitter.step_count < max_steps):
        timed_step(fitter)


def train_loop(fitter: Any, record: Any, *, steps: int, max_seconds: float | None, eval_every: int,
               eval_marks: list[float], checkpoint_every: int, checkpoint_path: Path,
               log_eval: Any, device: torch.device, desc: str, progress: bool,
               postfix: Any = None) -> None:
    """Run ``fitter.step()`` until ``steps`` (or ``max_seconds`` of training time, evaluation
    excluded), timing each step; every 10 steps log the losses to ``record``; call
    ``log_eval(tag)`` every ``eval_every`` steps and when training time passes each of
    ``eval_marks``; checkpoint every ``checkpoint_every`` steps (heartbeat too). ``postfix(losses)``
    gives the progress bar's postfix (default: every loss term)."""
    from tqdm import tqdm

    marks = sorted(m for m in eval_marks if m > fitter.train_seconds)
    bar = tqdm(total=steps, initial=fitter.step_count, desc=desc, disable=not progress, unit="step")
    while fitter.step_count < steps:
        if max_seconds is not None and fitter.train_seconds >= float(max_seconds):
            break
        losses = timed_step(fitter, device)
        bar.update(1)
        if fitter.step_count % 10 == 0 or fitter.step_count == steps:
            bar.set_postfix(postfix(losses) if postfix else {k: f"{v:.2e}" for k, v in losses.items()})
            record.log_metrics(step=fitter.step_count, kind="train", train_seconds=fitter.train_seconds,
                               lr=fitter.sched.get_last_lr()[0], nan_steps=fitter.guard.count, **losses)
        if eval_every and fitter.step_count % eval_every == 0 and fitter.step_count < steps:
            log_eval(f"step {fitter.step_count}")
        while marks and fitter.train_seconds >= marks[0]:
            log_eval(f"{marks.pop(0):g}s")
        if checkpoint_every and fitter.step_count % checkpoint_every == 0:
            save_checkpoint(checkpoint_path, **fitter.state())
            record.heartbeat()
    bar.close()
    save_checkpoint(checkpoint_path, **fitter.state())
    record.add_artifact(checkpoint_path, "checkpoint")
