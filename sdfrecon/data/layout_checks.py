"""Checks of the inputs every layout shares, each raising a
:class:`~sdfrecon.config.errors.ConfigError` that names the key or the file: the view size, the held-out
stride and the background colour (the settings classes' checks, :mod:`sdfrecon.data.settings`), the
dataset's root directory and a JSON file that must hold an object (the readers').
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Sequence

from sdfrecon.config.errors import ConfigError


def _background(background: Any, where: str = "dataset.background") -> tuple[float, float, float]:
    """``background`` (or another colour, named ``where`` in errors) as an RGB triple in [0, 1]."""
    try:
        bg = tuple(float(c) for c in background)
        ok = len(bg) == 3 and all(0.0 <= c <= 1.0 for c in bg)
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ConfigError(where, f"expected an RGB triple in [0, 1], got {background!r}")
    return bg  # type: ignore[return-value]


def _read_json(path: Path) -> dict:
    try:
        with open(path, encoding="utf-8") as f:
            meta = json.load(f)
    except json.JSONDecodeError as e:
        raise ConfigError(str(path), f"not valid JSON ({e})") from e
    except OSError as e:
        raise ConfigError(str(path), f"cannot read ({e})") from e
    if not isinstance(meta, dict):
        raise ConfigError(str(path), f"expected a JSON object, got {type(meta).__name__}")
    return meta


def check_size(size: Any) -> int | None:
    """``size`` (the width views are resized to, pixels) if it is a positive int or None."""
    if size is not None and (isinstance(size, bool) or not isinstance(size, int) or size < 1):
        raise ConfigError("dataset.size", f"must be a positive integer (or null), got {size!r}")
    return size


def check_holdout_every(holdout_every: Any) -> int:
    """``holdout_every`` (every k-th frame held out) if it is an int ≥ 2."""
    if isinstance(holdout_every, bool) or not isinstance(holdout_every, int) or holdout_every < 2:
        raise ConfigError("dataset.holdout_every", f"must be an integer ≥ 2, got {holdout_every!r}")
    return holdout_every


def as_rgb(background: Sequence[float]) -> tuple[float, float, float]:
    """``background`` as the readers take it: a triple of floats (its range is the settings
    class's check, :func:`_background`)."""
    return tuple(float(c) for c in background)  # type: ignore[return-value]


def dataset_root(root: str | os.PathLike) -> Path:
    """``root`` resolved (:func:`~sdfrecon.config.root.resolve_path`) to an existing directory, else
    a ConfigError naming ``dataset.root`` and the path. (The readers take their other arguments
    as the settings class checked them: ``size``, ``holdout_every``, ``background``.)"""
    from sdfrecon.config.root import resolve_path

    root_p = resolve_path(root)
    if not root_p.is_dir():
        raise ConfigError("dataset.root", f"{root_p}: directory not found")
    return root_p
