"""The training loop shared by the fitting tasks: timed steps (evaluation excluded), logging,
evaluation marks and checkpoints (:func:`train_loop`), the start or resume of a fit, seeding, the
NaN-step guard (:class:`NanGuard`) and the errors that stop training."""
from __future__ import annotations

import random
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from sdfrecon.config.errors import SdfreconError
from sdfrecon.training.checkpoint import load_checkpoint, save_checkpoint


class TrainingError(SdfreconError):
    """Training cannot go on (e.g. too many steps with a NaN or Inf loss)."""


class CollapseError(TrainingError):
    """Training ran to its end but learnt nothing usable: the fit collapsed to an empty scene,
    no surface or a speck (``task=fit_images``' collapse rule). Raised after every output is
    written, so the run is recorded as ``failed`` with its artifacts in place."""


def seed_everything(seed: int) -> None:
    """Seed Python, NumPy and torch."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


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
def timed_step(fitter: Any, device: torch.device | None = None) -> dict[str, float]:
    """Run ``fitter.step()``, add its wall time to ``fitter.train_seconds`` (synchronising the
    device first so a GPU's queued work is counted), and return its losses."""
    import time

    from sdfrecon.config.device import synchronize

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
    from sdfrecon.records.progress import progress as progress_bar

    marks = sorted(m for m in eval_marks if m > fitter.train_seconds)
    bar = progress_bar(total=steps, initial=fitter.step_count, desc=desc, disable=not progress, unit="step")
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
