"""A linear MCAP scan that survives a killed writer and keeps up with long logs.

The ``mcap`` package's seeking reader refuses a file without a footer, and its
record-by-record Python objects cost ≈ 7 µs per message, too slow for an hour
of 500 Hz cycles. This scanner reads the file once, front to back, record by
record: it keeps every chunk whose CRC checks out, stops at the first record
cut short, skips the channels nobody asked for without decoding them, and says
how the file ended. It reads rigd's own files (and any chunked MCAP with zstd,
lz4 or no compression); the tests cross-check it against the ``mcap`` reader.
"""

from __future__ import annotations

import os
import struct
import zlib
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import zstandard

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 1, 2, 3, 4, 5, 6
OP_METADATA, OP_DATA_END = 0x0C, 0x0F
_REC = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")
_CHUNK = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, len(compression)
_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")


@dataclass
class ScanReport:
    """What the scan found out about the file itself."""

    clean: bool = False  # ended with a footer and the closing magic
    library: str = ""  # the header's: who wrote the file ("rigd 0.1.0")
    files: int = 0  # the files read: a split run's parts
    end: str = "not read"  # "clean", or why the scan stopped
    last_log_time: int | None = None
    first_log_time: int | None = None
    chunks: int = 0
    bad_chunks: int = 0  # CRC mismatch or undecodable: skipped
    messages: int = 0
    intact_bytes: int = 0
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    topics: dict[int, str] = field(default_factory=dict)
    schemas: dict[int, tuple[str, str, bytes]] = field(default_factory=dict)
    channels: dict[int, tuple[int, str, str]] = field(default_factory=dict)  # schema, topic, enc


def read_string(buf: bytes | memoryview, pos: int) -> tuple[str, int]:
    """An MCAP string (u32 length, UTF-8) at ``pos``; it and the position after it."""
    (n,) = _U32.unpack_from(buf, pos)
    return bytes(buf[pos + 4 : pos + 4 + n]).decode(), pos + 4 + n


def string_map(buf: bytes | memoryview, pos: int) -> dict[str, str]:
    """An MCAP map of strings to strings (u32 byte length, then the pairs) at ``pos``."""
    (n,) = _U32.unpack_from(buf, pos)
    end, pos, out = pos + 4 + n, pos + 4, {}
    while pos < end:
        k, pos = read_string(buf, pos)
        v, pos = read_string(buf, pos)
        out[k] = v
    return out


class McapScan:
    """Iterate ``(topic, log_time_ns, data)`` of the chosen topics, in file order."""

    def __init__(
        self,
        path: str | Path | Sequence[Path],
        topics: Iterable[str] | None = None,
        validate_crcs: bool = True,
        progress: Callable[[int], None] | None = None,
    ) -> None:
        # A run split into files (rigd.recording.parts) is read as one: its parts in
        # order, one report. Each part repeats the channels before its messages.
        self.paths = [Path(path)] if isinstance(path, str | Path) else list(path)
        self.path = self.paths[0]
        self.want = None if topics is None else frozenset(topics)
        self.validate_crcs = validate_crcs
        self.report = ScanReport()
        self._zstd = zstandard.ZstdDecompressor()
        self.progress = progress  # called with the bytes of each record read

    def __iter__(self) -> Iterator[tuple[str, int, bytes]]:
        rep, worst = self.report, None
        for n, path in enumerate(self.paths):
            rep.clean, rep.end = False, "not read"
            rep.files += 1
            yield from self._file(path)
            if not rep.clean and worst is None:
                worst = (f"part {n}: " if len(self.paths) > 1 else "") + rep.end
        if worst is not None:  # the run is clean only if every part is
            rep.clean, rep.end = False, worst

    def _file(self, path: Path) -> Iterator[tuple[str, int, bytes]]:
        with path.open("rb") as fh:
            if fh.read(len(MAGIC)) != MAGIC:
                self.report.end = "not an MCAP file (bad magic)"
                return
            try:
                yield from self._records(fh)
            except (struct.error, UnicodeDecodeError) as exc:
                # A length or a string inside a record that its own bytes contradict:
                # a damaged file, read up to the record before.
                self.report.end = f"malformed record after byte {self.report.intact_bytes} ({exc})"

    def _records(self, fh: IO[bytes]) -> Iterator[tuple[str, int, bytes]]:
        rep = self.report
        size = os.fstat(fh.fileno()).st_size
        while True:
            head = fh.read(9)
            if len(head) < 9:
                rep.end = "cut (no footer)"
                return
            op, length = _REC.unpack(head)
            if length > size - fh.tell():  # never allocate a damaged length's bytes
                rep.end = "cut inside a record"
                return
            body = fh.read(length)
            if self.progress is not None:
                self.progress(9 + length)
            if op == OP_CHUNK:
                if self.want is not None and not self.want:
                    continue  # metadata-only pass: nothing inside a chunk is wanted
                yield from self._chunk(body)
            elif op in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE):
                yield from self._walk(head + body)  # one record outside a chunk: rare
            elif op == OP_HEADER:
                _, pos = read_string(body, 0)  # the profile
                rep.library, _ = read_string(body, pos)
            elif op == OP_METADATA:
                name, pos = read_string(body, 0)
                rep.metadata.setdefault(name, string_map(body, pos))  # the first part's
            elif op == OP_FOOTER:
                rep.clean = fh.read(len(MAGIC)) == MAGIC
                rep.end = "clean" if rep.clean else "footer without closing magic"
                return
            rep.intact_bytes = fh.tell()

    def _chunk(self, body: bytes) -> Iterator[tuple[str, int, bytes]]:
        rep = self.report
        try:
            _, _, size, crc, clen = _CHUNK.unpack_from(body, 0)
            compression = body[_CHUNK.size : _CHUNK.size + clen].decode()
            pos = _CHUNK.size + clen
            (n,) = struct.unpack_from("<Q", body, pos)
            data = body[pos + 8 : pos + 8 + n]
            if compression == "zstd":
                data = self._zstd.decompress(data, max_output_size=size)
            elif compression == "lz4":
                import lz4.frame  # optional: rigd writes zstd

                data = lz4.frame.decompress(data)
            elif compression:
                raise ValueError(compression)
        except (zstandard.ZstdError, ValueError, ImportError, struct.error):
            rep.bad_chunks += 1  # a damaged chunk header or body: skipped whole
            return
        if self.validate_crcs and crc and zlib.crc32(data) != crc:
            rep.bad_chunks += 1
            return
        rep.chunks += 1
        yield from self._walk(data)

    def _walk(self, data: bytes) -> Iterator[tuple[str, int, bytes]]:
        """The records in ``data`` (a chunk's, or one outside a chunk), in order."""
        # The messages inline, the rest through _definition: this loop runs once a
        # message (2 M times for an hour's log), and a call per message doubled it.
        rep = self.report
        topics, want = rep.topics, self.want
        unpack_rec, unpack_msg, head = _REC.unpack_from, _MSG.unpack_from, 9 + _MSG.size
        p, end = 0, len(data)
        while p + 9 <= end:
            op, length = unpack_rec(data, p)
            if op == OP_MESSAGE:
                channel, _, log_time, _ = unpack_msg(data, p + 9)
                rep.messages += 1
                if rep.first_log_time is None:
                    rep.first_log_time = log_time
                rep.last_log_time = log_time
                topic = topics.get(channel)
                if topic is not None and (want is None or topic in want):
                    yield topic, log_time, data[p + head : p + 9 + length]
            else:
                self._definition(data, op, p + 9)
            p += 9 + length

    def _definition(self, buf: bytes, op: int, pos: int) -> None:
        """A channel or a schema record at ``pos`` (anything else is skipped)."""
        rep = self.report
        if op == OP_CHANNEL:
            (cid,) = _U16.unpack_from(buf, pos)
            (sid,) = _U16.unpack_from(buf, pos + 2)
            topic, p = read_string(buf, pos + 4)
            encoding, _ = read_string(buf, p)
            rep.topics[cid] = topic
            rep.channels[cid] = (sid, topic, encoding)
        elif op == OP_SCHEMA:
            (sid,) = _U16.unpack_from(buf, pos)
            name, p = read_string(buf, pos + 2)
            encoding, p = read_string(buf, p)
            (n,) = _U32.unpack_from(buf, p)
            rep.schemas[sid] = (name, encoding, bytes(buf[p + 4 : p + 4 + n]))
