"""Update a rig.toml in place: keep its comments and layout, never leave it invalid."""

from __future__ import annotations

import os
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from rigd.config import validate
from rigd.errors import ConfigError


def update_config(path: Path, updates: Mapping[str, Mapping[str, Any]], note: str = "") -> None:
    """Set ``updates[section][key]`` in ``path`` (``section`` may be dotted; a value
    that is a mapping is a table whose keys are set one by one, never a table that
    replaces the file's, so ``{"sim": {"imu": {"radius_m": 0}}}`` changes one key
    of [sim.imu] and keeps the rest). The result is validated first and replaces
    the file atomically, so a failure leaves the old file untouched."""
    import tomlkit

    try:
        doc = tomlkit.parse(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomlkit.exceptions.ParseError) as exc:
        raise ConfigError(str(path), "", f"cannot update: {exc}") from None
    for section, values in updates.items():
        table: Any = doc
        for name in section.split("."):  # "control.trajectory": a table in a table
            table = table.setdefault(name, tomlkit.table())
        _set(table, values, note)
    text = tomlkit.dumps(doc)
    validate(tomllib.loads(text), str(path))  # raises ConfigError naming the key
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def _set(table: Any, values: Mapping[str, Any], note: str) -> None:
    """``values`` into ``table`` key by key, into its sub-tables for a mapping."""
    import tomlkit

    for key, value in values.items():
        if isinstance(value, Mapping):
            _set(table.setdefault(key, tomlkit.table()), value, note)
            continue
        item = tomlkit.item(value)
        if note:
            item.comment(note)
        table[key] = item
