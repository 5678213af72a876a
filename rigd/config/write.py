"""Update a rig.toml in place: keep its comments and layout, never leave it invalid."""

from __future__ import annotations

import os
import tomllib
from pathlib import Path
from typing import Any

from rigd.config import validate
from rigd.errors import ConfigError


def update_config(path: Path, updates: dict[str, dict[str, float]], note: str = "") -> None:
    """Set ``updates[section][key]`` in ``path`` (``section`` may be dotted). The
    result is validated first and replaces the file atomically, so a failure
    leaves the old file untouched."""
    import tomlkit

    try:
        doc = tomlkit.parse(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomlkit.exceptions.ParseError) as exc:
        raise ConfigError(str(path), "", f"cannot update: {exc}") from None
    for section, values in updates.items():
        table: Any = doc
        for name in section.split("."):  # "control.trajectory": a table in a table
            table = table.setdefault(name, tomlkit.table())
        for key, value in values.items():
            item = tomlkit.item(value)
            if note:
                item.comment(note)
            table[key] = item
    text = tomlkit.dumps(doc)
    validate(tomllib.loads(text), str(path))  # raises ConfigError naming the key
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
