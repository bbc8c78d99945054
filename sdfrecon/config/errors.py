"""Errors that name the offending input, so a user can fix the file, field or value."""
from __future__ import annotations

import dataclasses
from typing import Any, Iterable


class SdfreconError(Exception):
    """Base class of the errors this project raises on bad input."""


class ConfigError(SdfreconError, ValueError):
    """A configuration value is invalid. ``field`` is its dotted path, e.g. ``scene.primitives[3].r``."""

    def __init__(self, field: str, message: str):
        self.field = field
        super().__init__(f"{field}: {message}")


def require_int(field: str, value: object, minimum: int) -> int:
    """Return ``value`` if it is an integer (not a bool) ≥ ``minimum``; else raise a ConfigError
    naming ``field``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ConfigError(field, f"must be an integer ≥ {minimum}, got {value!r}")
    return value


def require_flag(field: str, value: object) -> bool:
    """Return ``value`` if it is a bool; else raise a ConfigError naming ``field``."""
    if not isinstance(value, bool):
        raise ConfigError(field, f"must be true or false, got {value!r}")
    return value


#: how a flag's annotation reads (``from __future__ import annotations``: as written), with spaces dropped
_FLAG_TYPES = {"bool": False, "bool|None": True, "Optional[bool]": True}


def require_flags(obj: object, prefix: str) -> None:
    """Every field of dataclass ``obj`` annotated ``bool`` holds a bool (``bool | None``: or None),
    else a ConfigError naming ``prefix + name``. The flags' one check in a settings object: a
    composed config's flags are booleans already (the schemas type them; on the command line
    :func:`sdfrecon.config.root.check_flag_overrides` refuses ``yes`` or ``3``), so this guards
    what the Python API is given (a dict, keyword arguments)."""
    for f in dataclasses.fields(obj):  # type: ignore[arg-type]
        written = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", repr(f.type))
        nullable = _FLAG_TYPES.get(written.replace(" ", ""))
        if nullable is None:
            continue
        value = getattr(obj, f.name)
        if not (value is None and nullable):
            require_flag(prefix + f.name, value)


def require_known(field: str, cfg: Any, keys: Iterable[str]) -> None:
    """Raise a ConfigError naming ``field`` when mapping ``cfg`` has keys outside ``keys``."""
    keys = list(keys)
    unknown = set(cfg) - set(keys)
    if unknown:
        raise ConfigError(field, f"unknown option(s) {sorted(unknown)}; expected {keys}")


def set_frozen(obj: object, name: str, value: object) -> None:
    """Set field ``name`` of frozen dataclass ``obj``: a settings object normalising its own
    values in ``__post_init__``."""
    object.__setattr__(obj, name, value)
