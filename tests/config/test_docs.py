"""The configuration's documentation against the schemas: docs/config.md is what
``python -m sdfrecon.config.docs`` generates, and the README's table of groups names exactly the
options under conf/ and, in its "what" column, only keys the group's schemas hold."""
from __future__ import annotations

import re
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig, OmegaConf

from sdfrecon.config.docs import CONF_DIR, DOC_PATH, GROUPS, markdown, options
from sdfrecon.config.schemas import register_resolvers

README = Path(__file__).resolve().parents[2] / "README.md"
register_resolvers()


def test_the_reference_is_current() -> None:
    assert DOC_PATH.read_text() == markdown(), "docs/config.md is stale: run python -m sdfrecon.config.docs"


def _table() -> list[tuple[str, list[str], str]]:
    """The README's group table: (group, options, what) per row."""
    rows = []
    for line in README.read_text().splitlines():
        m = re.match(r"^\| `([a-z_/]+)` \| (.+?) \| (.+) \|$", line)
        if m:
            rows.append((m.group(1), re.findall(r"`([a-z_0-9]+)`", m.group(2)), m.group(3)))
    return rows


def test_the_readme_names_every_option_of_every_group() -> None:
    named: dict[str, set[str]] = {}
    for group, opts, _ in _table():
        named.setdefault(group, set()).update(opts)
    groups = sorted(p.relative_to(CONF_DIR).as_posix() for p in CONF_DIR.rglob("*") if p.is_dir()
                    and any(p.glob("*.yaml")))
    assert sorted(named) == groups
    for group in groups:
        assert named[group] - HYDRA_BUILTINS.get(group, set()) == set(options(group)), group


#: options a group has from Hydra itself, not from conf/
HYDRA_BUILTINS = {"hydra/launcher": {"basic"}}


def _keys(node: DictConfig, prefix: str = "") -> set[str]:
    out = set()
    for k, v in node.items_ex(resolve=False):
        out.add(prefix + str(k))
        out.add(str(k))
        if isinstance(v, DictConfig) and not v._is_none():
            out |= {f"{prefix}{k}.*"} | _keys(v, f"{prefix}{k}.")
    return out


#: words in backticks in the "what" column that are values or files, not keys
VALUES = {"hierarchical", "surface", "turntable.gif", "scene", "auto"}


@pytest.mark.parametrize("group", [g for g in GROUPS if g != "task"])
def test_the_readme_names_only_keys_the_schemas_hold(group: str) -> None:
    keys: set[str] = set()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        for name in options(group):
            cfg = compose(config_name="config", overrides=[f"{group}={name}"])
            keys |= _keys(OmegaConf.select(cfg, group.replace("/", ".")))
    checked = 0
    for g, _, what in _table():
        if g != group:
            continue
        for token in re.findall(r"`([a-z_][a-z_0-9]*(?:\.[a-z_*]+)*)`", what):
            if token in VALUES:
                continue
            assert token in keys, f"README, group {group}: `{token}` is no key of its options"
            checked += 1
    assert checked or group in ("scene", "camera", "model/color", "model/sdf")


def test_the_readme_names_only_task_keys_the_schemas_hold() -> None:
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        keys = {name: _keys(compose(config_name="config", overrides=[f"task={name}"]).task, "task.")
                for name in options("task")}
    for g, opts, what in _table():
        if g != "task":
            continue
        for token in re.findall(r"`(task\.[a-z_.*]+)`", what):
            assert all(token in keys[o] for o in opts), f"README: `{token}` is no key of task={opts}"
