"""Errors that name the offending input, so a user can fix the file, field or value."""
from __future__ import annotations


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
