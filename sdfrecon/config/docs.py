"""The configuration reference, ``docs/config.md``, generated from the schemas
(:mod:`sdfrecon.config.schemas`): for every option of every config group that has one, each key with its
type and the value the option gives it (interpolations as written; ``???``: required).

    python -m sdfrecon.config.docs            # rewrite docs/config.md
    python -m sdfrecon.config.docs --check    # exit 1 when docs/config.md is out of date

``tests/config/test_docs.py`` checks that the file is current and that the README's table of
groups names exactly the options under ``conf/`` and only keys the schemas hold.
"""
from __future__ import annotations

import json
import sys
import typing
from typing import Any

from omegaconf import DictConfig, OmegaConf

from sdfrecon.config.root import PROJECT_ROOT
from sdfrecon.config.schemas import register_resolvers

CONF_DIR = PROJECT_ROOT / "conf"
DOC_PATH = PROJECT_ROOT / "docs" / "config.md"
#: the groups whose options have schemas, in the order of the reference
GROUPS = ("task", "dataset", "model/sdf", "model/color", "model/density", "renderer", "scene", "camera")


def options(group: str) -> list[str]:
    """The options of config group ``group`` (its YAML files under ``conf/``), sorted."""
    return sorted(p.stem for p in (CONF_DIR / group).glob("*.yaml"))


def type_name(tp: Any) -> str:
    """A schema field type in words: ``int``, ``float or null``, ``list of float``, ``any``, …"""
    if tp is Any or tp is None:
        return "any"
    if isinstance(tp, type):
        if tp.__name__.endswith("Schema"):
            return "mapping"
        return {"NoneType": "null"}.get(tp.__name__, tp.__name__)
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is typing.Union:
        return " or ".join(type_name(a) for a in args)
    if origin in (list, tuple):
        return f"list of {type_name(args[0])}" if args else "list"
    return str(tp)


def shown_value(value: Any) -> str:
    """A value as the table shows it: YAML-like flow style; a long list or mapping by its size."""
    if value == "???":
        return "required (`???`)"
    text = json.dumps(value, ensure_ascii=False)
    if isinstance(value, (list, dict)) and len(text) > 60:
        return f"{len(value)} {'items' if isinstance(value, list) else 'keys'} (see the YAML)"
    if value is None or isinstance(value, bool) or not isinstance(value, str):
        return f"`{text}`"
    return f"`{value}`"


def _rows(node: DictConfig, prefix: str = "") -> list[tuple[str, str, str]]:
    rows = []
    raw = OmegaConf.to_container(node, resolve=False)  # interpolations as written, ??? as is
    for key in node.keys():
        child = node._get_node(key)  # the node itself: its declared type and its raw value
        ref = child._metadata.ref_type  # type: ignore[union-attr]
        full = f"{prefix}{key}"
        if isinstance(child, DictConfig) and child._metadata.object_type not in (None, dict) \
                and not child._is_none() and not child._is_missing():
            rows += _rows(child, full + ".")
            continue
        value = raw[key]  # type: ignore[index]
        kind = type_name(ref)
        if child._metadata.optional and kind != "any" and not kind.endswith("null"):  # type: ignore[union-attr]
            kind += " or null"
        rows.append((full, kind, shown_value(value)))
    return rows


def option_rows(group: str, name: str) -> list[tuple[str, str, str]]:
    """``(key, type, value)`` of every key of option ``name`` of ``group`` as composed alone
    (the group's package: ``model/sdf`` → ``model.sdf``; a task → ``task``); inside an
    ``initialize_config_dir`` of ``conf/``."""
    from hydra import compose

    cfg = compose(config_name="config", overrides=[f"{group}={name}"])
    return _rows(OmegaConf.select(cfg, group.replace("/", ".")))


def markdown() -> str:
    """The whole reference as Markdown."""
    from hydra import initialize_config_dir

    register_resolvers()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return _markdown()


def _markdown() -> str:
    out = ["# Configuration reference", "",
           "Generated from the schemas (`sdfrecon/config/schemas.py`, derived from the settings classes) by",
           "`python -m sdfrecon.config.docs`; do not edit. Each option of each config group, every key",
           "with its type and the value the option gives it. Composing a config checks these types and",
           "refuses unknown keys; the settings classes check ranges when a task reads its node.", ""]
    for group in GROUPS:
        for name in options(group):
            out += [f"## `{group}={name}`", "", "| key | type | value |", "| --- | --- | --- |"]
            out += [f"| `{k}` | {t} | {v.replace('|', chr(92) + '|')} |" for k, t, v in option_rows(group, name)]
            out.append("")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    text = markdown()
    if "--check" in argv:
        current = DOC_PATH.read_text() if DOC_PATH.is_file() else ""
        if current != text:
            print(f"{DOC_PATH} is out of date: run python -m sdfrecon.config.docs", file=sys.stderr)
            return 1
        return 0
    from sdfrecon.records.atomic import atomic_file

    DOC_PATH.parent.mkdir(parents=True, exist_ok=True)
    with atomic_file(DOC_PATH, "w") as f:
        f.write(text)
    print(f"wrote {DOC_PATH}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
