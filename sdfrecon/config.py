"""OmegaConf resolvers used by the configs under ``conf/`` (registered once, idempotently)."""
from __future__ import annotations

from pathlib import Path

from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf

PROJECT_ROOT = Path(__file__).resolve().parent.parent


def register_resolvers() -> None:
    """Register ``${stem:path}`` (a file name without directory and suffix)."""
    if not OmegaConf.has_resolver("stem"):
        OmegaConf.register_new_resolver("stem", lambda p: Path(str(p)).stem)


def to_plain(cfg: Any) -> Any:
    """Return OmegaConf containers as plain Python (resolved); anything else unchanged."""
    if isinstance(cfg, (DictConfig, ListConfig)):
        return OmegaConf.to_container(cfg, resolve=True)
    return cfg


def resolve_path(path: str | Path) -> Path:
    """Return ``path`` as given if it exists, else relative to the project root (so data paths
    such as ``../shared/data/...`` work from any working directory)."""
    p = Path(str(path)).expanduser()
    if p.exists() or p.is_absolute():
        return p
    alt = PROJECT_ROOT / p
    return alt if alt.exists() else p
