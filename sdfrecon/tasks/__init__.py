"""Tasks: one module per ``task=`` value, each exposing ``run(cfg, record) -> None``."""
import importlib
from types import ModuleType

from sdfrecon.config.errors import ConfigError

TASKS = ("render", "fit_points", "fit_images", "export")


def get_task(name: str) -> ModuleType:
    """Return the module implementing task ``name``; raise ConfigError for an unknown task."""
    if name not in TASKS:
        raise ConfigError("task.name", f"unknown task {name!r}; expected one of {TASKS}")
    return importlib.import_module(f"sdfrecon.tasks.{name}")
