"""What every settings module shares (the renderer's, :mod:`sdfrecon.render.settings`; the fitting
tasks', :mod:`sdfrecon.tasks.fit_settings` and its users): the number check, and reading one
config node into a frozen dataclass whose fields are its keys.

A settings class is a frozen dataclass with one default per setting (the YAML's) that checks its
values in ``__post_init__`` with the checks here and in :mod:`sdfrecon.config.errors` (``require_int``,
``require_flags``, ``set_frozen``), each raising :class:`~sdfrecon.config.errors.ConfigError` with the
setting's full config key (``task.train.lr``, ``renderer.occupancy.lipschitz``, …).
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any, ClassVar, TypeVar

from sdfrecon.config.errors import ConfigError, require_known
from sdfrecon.config.root import to_plain

S = TypeVar("S")


def require_number(field: str, value: object, low: float = 0.0, high: float = math.inf, *,
                   open_low: bool = False, open_high: bool = False, nullable: bool = False,
                   hint: str = "") -> float | None:
    """``value`` as a float if it is a finite number (not a bool) in the interval from ``low`` to
    ``high`` (each end excluded when ``open_low`` / ``open_high``; None passes through when
    ``nullable``); else a ConfigError naming ``field``, its message ending in ``hint`` (what the
    number means, or what null does)."""
    if value is None and nullable:
        return None
    ok = not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value) and \
        (value > low if open_low else value >= low) and (value < high if open_high else value <= high)
    if not ok:
        if math.isinf(high):
            interval = f"{'>' if open_low else '≥'} {low:g}"
        else:
            interval = f"in {'(' if open_low else '['}{low:g}, {high:g}{')' if open_high else ']'}"
        raise ConfigError(field, f"must be {'null or ' if nullable else ''}a number {interval}"
                                 f"{f' ({hint})' if hint else ''}, got {value!r}")
    return float(value)  # type: ignore[arg-type]


def field_names(cls: type | object) -> list[str]:
    """The field names of dataclass ``cls`` (or of an instance), in declaration order."""
    return [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]


def node_dict(where: str, cfg: Any, cls: type) -> dict[str, Any]:
    """Config node ``where`` (``cfg``: a dict or DictConfig) as a plain dict whose keys are all
    fields of dataclass ``cls``; else a ConfigError naming ``where``."""
    cfg = to_plain(cfg)
    if not isinstance(cfg, Mapping):
        raise ConfigError(where, f"expected a mapping, got {cfg!r}")
    require_known(where, cfg, field_names(cls))
    return dict(cfg)


class Node:
    """A settings class read from one config node, ``NODE`` (e.g. ``task.mesh``): ``from_config``
    takes a dict or DictConfig whose keys are all its fields; a missing key takes the default."""

    NODE: ClassVar[str]

    @classmethod
    def from_config(cls: type[S], cfg: Any) -> S:
        return cls(**node_dict(cls.NODE, cfg, cls))  # type: ignore[attr-defined]


def as_settings(cls: type[S], cfg: Any) -> S:
    """``cfg`` itself if it is a ``cls``, else ``cls.from_config(cfg)`` (a dict or DictConfig)."""
    return cfg if isinstance(cfg, cls) else cls.from_config(cfg)  # type: ignore[attr-defined]
