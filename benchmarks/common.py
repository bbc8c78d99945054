"""Helpers shared by the benchmark scripts: composing the project's Hydra config, machine facts."""
from __future__ import annotations

import os
import platform
import time
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir

from sdfrecon.schemas import register_resolvers

ROOT = Path(__file__).resolve().parents[1]


def compose_cfg(overrides: list[str]):
    """Return the project's config composed with ``overrides`` (as the command line would)."""
    register_resolvers()
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose(config_name="config", overrides=overrides)


def machine_meta(benchmark: str, targets: dict[str, str]) -> dict:
    """The ``meta`` block of a results JSON: what ran, when, on which machine, against which targets."""
    return {"benchmark": benchmark, "time": time.strftime("%Y-%m-%dT%H:%M:%S"), "python": platform.python_version(),
            "torch": torch.__version__, "threads": torch.get_num_threads(), "cpu_count": os.cpu_count(),
            "processor": platform.processor(), "targets": targets}
