"""What the settings of every ``dataset`` node share (:mod:`sdfrecon.data.settings`, the multi-view
datasets; :mod:`sdfrecon.data.points_settings`, the point datasets): a family of frozen settings
classes, one per ``dataset.kind`` (:class:`_Kinds`: ``from_config`` on the family's base picks the
kind's class), the value checks they use, and :func:`as_settings`.

Every class is frozen, checks its values on construction and refuses unknown keys, raising
:class:`~sdfrecon.config.errors.ConfigError` with the config key (``dataset.eval_views``,
``dataset.camera.fov_deg``, …). ``from_config`` takes a dict or DictConfig; on the base classes it
picks the class of the node's ``kind``. A missing key takes the default, a null is a value (where
the YAML documents one: ``size``, ``cache_dir``, ``gt_mesh``, ``bound_center`` …). Where files
are checked (``root``, ``path``) is the loaders' business, not these classes'.
"""
from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import fields
from typing import Any, ClassVar, TypeVar

import numpy as np

from sdfrecon.config.errors import ConfigError, require_known
from sdfrecon.config.root import to_plain
from sdfrecon.geometry.poses import axis_vector

MIN_POINTS = 16  # the fewest points a point dataset trains on

Vec3 = tuple[float, float, float]
S = TypeVar("S")


# -- value checks -------------------------------------------------------------------------------

def _vec3(v: Any, where: str) -> Vec3:
    """A non-zero finite 3-vector, or an axis name (``x``, ``-y``, …) turned into one."""
    if isinstance(v, str):
        try:
            return tuple(axis_vector(v).tolist())  # type: ignore[return-value]
        except ConfigError as e:
            raise ConfigError(where, str(e)[len(e.field) + 2:]) from e
    try:
        a = np.asarray(list(v), dtype=np.float64)
        ok = a.shape == (3,) and bool(np.isfinite(a).all()) and float(np.linalg.norm(a)) > 0
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ConfigError(where, f"expected a non-zero 3-vector or an axis name, got {v!r}")
    return tuple(float(x) for x in a)  # type: ignore[return-value]


def _text(key: str, value: Any, nullable: bool = False) -> str | None:
    """A non-empty string (a file or directory name), or None when ``nullable``."""
    if value is None and nullable:
        return None
    if isinstance(value, os.PathLike):
        value = os.fspath(value)
    if not isinstance(value, str) or not value:
        raise ConfigError(key, f"expected a name{' (or null)' if nullable else ''}, got {value!r}")
    return value


def _names(cls: type) -> list[str]:
    return [f.name for f in fields(cls)]


def _node(cfg: Any) -> dict[str, Any]:
    """``cfg`` (a dict or DictConfig) as a plain dict."""
    cfg = to_plain(cfg)
    if not isinstance(cfg, Mapping):
        raise ConfigError("dataset", f"expected a mapping, got {cfg!r}")
    return dict(cfg)


class _Kinds:
    """A family of settings classes, one per ``dataset.kind`` (``KINDS``; each sets the default of
    its ``kind`` field): ``from_config`` on the family's base picks the kind's class, on a kind's
    class builds that class."""

    KINDS: ClassVar[dict[str, type]]
    EXPECTED: ClassVar[str]  # the kinds, for the message

    def _check_kind(self) -> None:
        want = getattr(type(self), "kind", None)  # (the class attribute: the kind's default)
        if want is None:
            raise TypeError(f"{type(self).__name__} is a family's base: build a kind's class, or use from_config")
        if self.kind != want:  # type: ignore[attr-defined]
            raise ConfigError("dataset.kind", f"expected {want!r}, got {self.kind!r}")  # type: ignore[attr-defined]

    @classmethod
    def from_config(cls: type[S], cfg: Any) -> S:
        """Build from a ``dataset`` node (a dict or DictConfig); unknown keys raise a ConfigError."""
        node = _node(cfg)
        target: type = cls
        if "kind" not in _names(cls):  # a family's base: the class of the node's kind
            kind = node.get("kind")
            if not isinstance(kind, str) or kind not in cls.KINDS:  # type: ignore[attr-defined]
                raise ConfigError("dataset.kind", "unknown " + cls.EXPECTED.format(kind=kind))  # type: ignore[attr-defined]
            target = cls.KINDS[kind]  # type: ignore[attr-defined]
        require_known("dataset", node, _names(target))
        return target(**node)


def as_settings(cls: type[S], cfg: Any) -> S:
    """``cfg`` itself if it is a ``cls``, else ``cls.from_config(cfg)`` (a dict or DictConfig)."""
    return cfg if isinstance(cfg, cls) else cls.from_config(cfg)  # type: ignore[attr-defined]
