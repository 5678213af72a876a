"""The run's summary that its log carries (rigd.recording.digest), read in a
few kilobytes: the footer, the summary offsets, the metadata index, and the one
metadata record, each by a seek. A listing of a lab's runs reads no chunk.

A file cut by a crash has no footer, so no summary: :func:`run_summary` then
takes the one in the run's last whole part (the run up to it) and says the run
is cut; a run cut in its only part has none (``rigd replay`` still reads it,
and ``--salvage`` makes it whole).
"""

from __future__ import annotations

import struct
from pathlib import Path
from typing import IO, Any

import orjson

from rigd.recording.digest import SUMMARY
from rigd.recording.parts import following_parts, part_of
from rigd.replay.mcapscan import MAGIC, OP_FOOTER, read_string, string_map

OP_METADATA_INDEX, OP_SUMMARY_OFFSET = 0x0D, 0x0E
_REC = struct.Struct("<BQ")  # opcode, length
_FOOTER = struct.Struct("<QQI")  # summary start, summary offset start, summary CRC
_OFFSET = struct.Struct("<BQQ")  # group opcode, group start, group length
_INDEX = struct.Struct("<QQ")  # offset, length (then the name)
_TAIL = _REC.size + _FOOTER.size + len(MAGIC)


def _records(buf: bytes) -> list[tuple[int, bytes]]:
    out, pos = [], 0
    while pos + _REC.size <= len(buf):
        op, n = _REC.unpack_from(buf, pos)
        out.append((op, buf[pos + _REC.size : pos + _REC.size + n]))
        pos += _REC.size + n
    return out


def _read_at(f: IO[bytes], offset: int, n: int) -> bytes:
    f.seek(offset)
    return f.read(n)


def _summary_index(f: IO[bytes], size: int) -> tuple[int, int] | None:
    """Where the summary's metadata record is: (offset, length), from the footer."""
    if size < len(MAGIC) + _TAIL:
        return None
    tail = _read_at(f, size - _TAIL, _TAIL)
    if tail[-len(MAGIC) :] != MAGIC or tail[0] != OP_FOOTER:
        return None  # cut: no footer
    _, offsets_at, _ = _FOOTER.unpack_from(tail, _REC.size)
    if offsets_at == 0:
        return None
    groups = _records(_read_at(f, offsets_at, size - _TAIL - offsets_at))
    for op, body in groups:
        group_op, start, length = _OFFSET.unpack_from(body)
        if op != OP_SUMMARY_OFFSET or group_op != OP_METADATA_INDEX:
            continue
        found = None
        for _, index in _records(_read_at(f, start, length)):
            name, _ = read_string(index, _INDEX.size)
            if name == SUMMARY:
                found = _INDEX.unpack_from(index)  # the last one: the latest
        return found
    return None


def is_whole(path: str | Path) -> bool:
    """The file ends with its footer and magic (finished, not cut)."""
    with open(path, "rb") as f:
        size = f.seek(0, 2)
        if size < len(MAGIC) + _TAIL:
            return False
        tail = _read_at(f, size - _TAIL, _TAIL)
    return tail[-len(MAGIC) :] == MAGIC and tail[0] == OP_FOOTER


def file_summary(path: str | Path) -> dict[str, Any] | None:
    """The summary in one file, or None (cut, or written before summaries were)."""
    with open(path, "rb") as f:
        size = f.seek(0, 2)
        where = _summary_index(f, size)
        if where is None:
            return None
        record = _read_at(f, *where)
    _, pos = read_string(record, _REC.size)  # the record's name
    data: dict[str, Any] = orjson.loads(string_map(record, pos)["json"])
    return data


def run_summary(path: str | Path) -> dict[str, Any] | None:
    """The summary of the run that ``path`` (any of its parts) belongs to, with
    ``cut`` (no whole summary at its end) and ``parts_found``; None when no part of
    it has one."""
    first, _ = part_of(Path(path))
    parts = following_parts(first) if first.is_file() else [Path(path)]
    for k in range(len(parts) - 1, -1, -1):
        found = file_summary(parts[k])
        if found is not None:
            # a part cut after this one, or a run that never said its end
            cut = k < len(parts) - 1 or not found.get("complete", False)
            return found | {"cut": cut, "parts_found": len(parts)}
    return None
