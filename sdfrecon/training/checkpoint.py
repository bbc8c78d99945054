"""Exact checkpoints of a fit (model, optimiser, schedule, RNG states, counters), written atomically:
:class:`CheckpointMixin` for the fitters, the RNG states, the compact weights-only form a completed
run keeps (``keep_checkpoint``)."""
from __future__ import annotations

import os
import random
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from sdfrecon.config.errors import ConfigError
from sdfrecon.records.atomic import atomic_file

CHECKPOINT_NAME = "checkpoint.pt"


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
