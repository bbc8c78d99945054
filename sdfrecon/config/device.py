"""Choice of the torch device from the ``device=auto|cpu|cuda[:N]`` setting."""
from __future__ import annotations

import torch

from sdfrecon.config.errors import ConfigError


def resolve_device(name: str | None = "auto") -> torch.device:
    """Return the torch device for ``name``: ``auto`` picks CUDA when available, else the CPU."""
    name = (name or "auto").strip().lower()
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cpu":
        return torch.device("cpu")
    if name.startswith("cuda"):
        if not torch.cuda.is_available():
            raise ConfigError("device", f"{name!r} requested but CUDA is not available on this machine")
        return torch.device(name)
    raise ConfigError("device", f"unknown device {name!r}; expected auto, cpu or cuda[:N]")


def synchronize(device: torch.device) -> None:
    """Wait for queued kernels on ``device`` (a no-op on the CPU); used around timings."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)
