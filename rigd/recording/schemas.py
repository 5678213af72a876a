"""The MCAP channels' JSON schemas, generated from the record types of :mod:`rigd.core.records`.

pydantic writes the schema of each TypedDict (and of the models whose fields the
``input`` and ``ctl`` events carry). Two rewrites keep them to the plain shape
viewers read: a nullable value is ``"type": ["number", "null"]`` rather than an
``anyOf``, and the events, one channel of several kinds, are one object whose
properties are every kind's (``kind`` says which), not a ``oneOf``.
"""

from __future__ import annotations

import functools
import typing
from typing import Any

from pydantic import TypeAdapter
from typing_extensions import TypedDict

from rigd.core.inputs import RunInputs
from rigd.core.protocol import DecoderStats
from rigd.core.records import (
    EVENT_KINDS,
    CtlEvent,
    CycleRecord,
    InputEvent,
    PreviewRecord,
    StatsRecord,
)
from rigd.core.requests import REQUEST_MODELS

Schema = dict[str, Any]


def _plain(node: Any) -> Any:
    """Titles dropped (they repeat the names); ``anyOf`` of bare types as a type list."""
    if isinstance(node, list):
        return [_plain(n) for n in node]
    if not isinstance(node, dict):
        return node
    out = {k: _plain(v) for k, v in node.items() if k != "title"}
    alts = out.get("anyOf")
    if alts and all(set(a) == {"type"} and isinstance(a["type"], str) for a in alts):
        del out["anyOf"]
        out["type"] = [a["type"] for a in alts]
    return out


def _schema(of: Any) -> Schema:
    schema: Schema = TypeAdapter(of).json_schema()
    return schema


def record_schema(of: Any, title: str) -> Schema:
    """A record's schema: its fields and no others, so that a field written without
    a type fails validation (tests/test_records.py) before it reaches a viewer."""
    schema = _plain(_schema(of))
    body = {k: v for k, v in schema.items() if k != "type"}
    return {"type": "object", "title": title, **body, "additionalProperties": False}


def _merge(props: dict[str, Schema], new: dict[str, Schema]) -> None:
    """Add one kind's properties; a name two kinds type differently takes both."""
    for name, sub in new.items():
        old = props.get(name)
        if old is None or old == sub:
            props[name] = sub
            continue
        types = [t for s in (old, sub) for t in _types(s)]
        if types and len(old) <= 2 and len(sub) <= 2:  # only "type" (and a description)
            props[name] = {"type": sorted(set(types))}
        else:
            props[name] = {"anyOf": [old, sub]}


def _loose(s: Schema) -> Schema:
    return {k: v for k, v in s.items() if k not in ("default", "const")}


def _types(s: Schema) -> list[str]:
    t = s.get("type")
    return [t] if isinstance(t, str) else list(t) if isinstance(t, list) else []


def event_schema() -> Schema:
    props: dict[str, Schema] = {}
    defs: dict[str, Schema] = {}
    kinds: list[str] = []
    for kind in EVENT_KINDS:
        schema = _plain(_schema(kind))
        kinds.append(schema["properties"]["kind"]["const"])
        extra: list[Any] = []
        if kind is InputEvent:  # a named tuple's schema is an array: its fields as an object
            extra = [TypedDict("RunInputs", typing.get_type_hints(RunInputs))]  # type: ignore[operator]
        elif kind is CtlEvent:
            extra = list(REQUEST_MODELS)
        for model in [kind, *extra]:
            s = _plain(_schema(model))
            defs.update(s.get("$defs", {}))
            # A model's defaults and a command's own name are not what the log holds
            fields = {k: _loose(v) for k, v in s["properties"].items() if k != "kind"}
            _merge(props, fields)
    props["kind"] = {"type": "string", "enum": kinds}
    out: Schema = {
        "type": "object",
        "title": "rigd.Event",
        "description": "One event; `kind` says which, and which of the fields it has.",
        "properties": dict(sorted(props.items(), key=lambda kv: kv[0] not in ("t", "kind"))),
        "required": ["t", "kind"],
        "additionalProperties": False,
    }
    if defs:
        out["$defs"] = defs
    return out


def stats_schema() -> Schema:
    schema = record_schema(StatsRecord, "rigd.Stats")
    decoder = record_schema(DecoderStats, "rigd.DecoderStats")
    decoder["properties"]["by_type"] = {
        "type": "object",
        "description": "frames by type code",
        "additionalProperties": {"type": "integer"},
    }
    schema["properties"]["decoder"] = {k: v for k, v in decoder.items() if k != "title"}
    return schema


RAW_SCHEMA: Schema = {
    "type": "object",
    "title": "rigd.Raw",
    "properties": {
        "cycle": {"type": "integer", "description": "index of the cycle that used the bytes"},
        "data": {"type": "string", "contentEncoding": "base64"},
    },
}


@functools.cache
def channels() -> dict[str, Schema]:
    """Every channel's schema, made once per process (pydantic takes ~0.1 s)."""
    return {
        "/rigd/cycle": record_schema(CycleRecord, "rigd.Cycle"),
        "/rigd/preview": record_schema(PreviewRecord, "rigd.Preview"),
        "/rigd/event": event_schema(),
        "/rigd/stats": stats_schema(),
        "/rigd/rx": RAW_SCHEMA,
        "/rigd/tx": RAW_SCHEMA,
    }
