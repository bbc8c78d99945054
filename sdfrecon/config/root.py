"""The resolver functions the configs under ``conf/`` use (:func:`stem`; registered, with the
schemas, by :func:`sdfrecon.config.schemas.register_resolvers`), the root config's settings
(:class:`RootSettings`), plain conversion, project paths, and the check of command-line values
against their defaults."""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf

from sdfrecon.config.errors import ConfigError

PROJECT_ROOT = Path(__file__).resolve().parents[2]


def stem(path: Any) -> str:
    """A dataset's default name from its path: the file name without directory and suffix
    (``../shared/data/cow.obj`` → ``cow``), or the name of a procedural mesh
    (``procedural:hex_nut`` → ``hex_nut``)."""
    s = str(path)
    return s[len("procedural:"):] if s.startswith("procedural:") else Path(s).stem


@dataclass(frozen=True)
class RootSettings:
    """The keys of the root config (``conf/config.yaml``) besides the config groups, which its
    schema holds as ``Any`` (each group has its own): ``device`` (auto | cpu | cuda | cuda:N),
    ``seed``, ``seeds`` (runs of each configuration in a sweep), ``runs_dir`` (run records),
    ``sweep_name``, ``progress`` (bars), ``resume`` (null, true or a run directory), ``run`` (``task=export``: the run
    directory or id to export),
    ``min_free_mb`` (MB free under ``runs_dir`` to start), ``threads`` (auto or a count), and the
    keys a profile or a sweep sets (``profile``, ``sweep_point``, ``sweep_points``)."""

    dataset: Any = None
    model: Any = None
    scene: Any = None
    camera: Any = None
    renderer: Any = None
    task: Any = None
    device: str = "auto"
    seed: int = 0
    seeds: int = 1
    runs_dir: str = "runs"
    sweep_name: str = "adhoc"
    progress: bool = True
    resume: Any = None
    run: str | None = None
    min_free_mb: float = 512.0
    threads: Any = "auto"
    profile: str | None = None
    sweep_point: Any = None
    sweep_points: Any = None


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


# -- command-line values against the config's defaults -------------------------------------------

#: keys that take several kinds (a name, a count or a list), checked by their loaders
POLYMORPHIC = {"dataset.eval_views", "dataset.n_views"}


def _kind(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "bool"
    if isinstance(v, (int, float)):
        return "number"
    if isinstance(v, str):
        return "string"
    if isinstance(v, (list, tuple, ListConfig)):
        return "list"
    if isinstance(v, (dict, DictConfig)):
        return "mapping"
    return type(v).__name__


def declared_optional(cfg: Any, key: str) -> bool:
    """Whether the schema of the composed ``cfg`` (:mod:`sdfrecon.config.schemas`) declares ``key`` a
    typed field that admits null (``X | None`` in its settings class). Untyped (``Any``) fields
    do not count: their consumers check them."""
    parent_key, _, leaf = key.rpartition(".")
    try:
        parent = OmegaConf.select(cfg, parent_key) if parent_key else cfg
        node = parent._get_node(leaf) if isinstance(parent, DictConfig) else None
    except Exception:  # an interpolation that needs more context
        return False
    if node is None:
        return False
    return bool(node._is_optional()) and node._metadata.ref_type not in (Any, None)


def check_flag_overrides(overrides: list[str], cfg: Any) -> None:
    """The one strict parse of a flag written on the command line (``overrides``: Hydra's
    ``key=value`` strings, a sweep job's own values included): where the schema of the composed
    ``cfg`` types ``key`` a boolean, the value must be written ``true`` or ``false`` (or ``null``
    where the key is optional). OmegaConf's boolean node would read ``yes``, ``on``, ``1`` or
    ``3`` as true and ``no`` or ``0`` as false. Raises :class:`~sdfrecon.config.errors.ConfigError`
    naming the key."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    for o in OverridesParser.create().parse_overrides(list(overrides)):
        key = o.key_or_group
        if o.is_delete() or o.is_sweep_override() or key.startswith("hydra"):
            continue
        parent_key, _, leaf = key.rpartition(".")
        try:
            parent = OmegaConf.select(cfg, parent_key) if parent_key else cfg
            node = parent._get_node(leaf) if isinstance(parent, DictConfig) else None
        except Exception:  # an interpolation that needs more context: its consumer checks it
            continue
        if node is None or node._metadata.ref_type is not bool:
            continue
        value = o.value()
        if not (isinstance(value, bool) or value is None and node._is_optional()):
            raise ConfigError(key, f"must be true or false, got {value!r}")


def check_value_kinds(overrides: list[tuple[str, Any]], defaults: Any, cfg: Any) -> None:
    """Check command-line values (``key=value`` pairs as parsed) against the defaults they
    replace, so that a wrong kind of value fails up front with the key's name rather than deep
    in a task: a number where the default is a number (finite; an integer where it is one), a
    boolean for a boolean, a list for a list, a mapping for a mapping; null only where the
    default is null or the schema declares the key optional (:func:`declared_optional`). String
    defaults and :data:`POLYMORPHIC` keys are left to their consumers. Raises
    :class:`~sdfrecon.config.errors.ConfigError` naming the key."""
    missing = object()
    for key, _ in overrides:
        if key in POLYMORPHIC or key.startswith("hydra"):
            continue
        try:
            default = OmegaConf.select(defaults, key, default=missing)
            value = OmegaConf.select(cfg, key, default=missing)
        except Exception:  # an interpolation that needs more context: its consumer checks it
            continue
        if default is missing or value is missing:
            continue
        dk, vk = _kind(default), _kind(value)
        if dk in ("null", "string") or dk == vk and dk not in ("number",):
            continue
        if vk == "null":
            if declared_optional(cfg, key):
                continue
            raise ConfigError(key, f"must not be null (its default is {default!r})")
        if dk == "number":
            if vk != "number":
                raise ConfigError(key, f"expected a number (default {default!r}), got {value!r}")
            if math.isnan(value):
                raise ConfigError(key, "must be a number, got NaN")
            if isinstance(default, int) and not (math.isfinite(value) and float(value).is_integer()):
                raise ConfigError(key, f"expected an integer (default {default!r}), got {value!r}")
            continue
        names = {"bool": "true or false", "list": "a list", "mapping": "a mapping"}
        raise ConfigError(key, f"expected {names.get(dk, dk)} (default {OmegaConf.to_container(default) if dk in ('list', 'mapping') else default!r}), got {value!r}")
