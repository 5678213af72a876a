"""The MCAP log: one file per run, written off the control path.

:class:`McapFile` is the file: channels, metadata, encoding (orjson, cycle
values to the precision they have), zstd chunks, one flush about once a second
so that a crash loses at most about a second of log, and as each part closes
the run's summary (:mod:`rigd.recording.digest`). Two sinks own one:

- :class:`McapSink`, a writer thread in this process, for offline runs. The
  control path only appends to a bounded deque (no lock, no wake-up, never a
  wait: a full queue drops the record and counts it).
- :class:`rigd.recording.writer.ProcessMcapSink`, a writer *process*, for the daemon. A
  thread shares the GIL: whenever the loop released it (each syscall), the
  writer took it, and the loop waited up to a switch interval to get it back.
"""

from __future__ import annotations

import base64
import contextlib
import json
import math
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import mcap.writer
import orjson
import zstandard
from mcap.writer import CompressionType, Writer

from rigd import __version__
from rigd.config import RigConfig
from rigd.core.records import CycleRecord, LogEvent, RetentionEvent, StatsRecord
from rigd.errors import LogError
from rigd.recording.digest import SUMMARY, RunDigest
from rigd.recording.parts import NO_SPLIT, Split, part_metadata, part_path
from rigd.recording.preview import Preview
from rigd.recording.retention import KEEP_ALL, Keep, enforce
from rigd.recording.schemas import channels

CYCLE, PREVIEW, EVENT = "/rigd/cycle", "/rigd/preview", "/rigd/event"
_SECONDS = ("t", "frame_age", "late", "frame_age_max", "late_max")  # kept to the microsecond
_ANGLES = ("theta", "theta_matrix", "setpoint", "theta_min", "theta_max")  # 6 significant digits
# 5 significant digits
_DERIVED = (
    "omega",
    "omega_fit",
    "omega_ref",
    "tilt",
    "error",
    "p",
    "i",
    "d",
    "ff",
    "u",
    "u_min",
    "u_max",
)


def compact_cycle(record: CycleRecord) -> dict[str, Any]:
    """A cycle record as logged: times to 1 µs, the angle and setpoint to 6
    significant digits (1e-5 rad, finer than ORIENT16 resolves), the values
    derived from them (rate, tilt, PID terms, throttle) to 5: a relative 1e-5,
    far below their noise (the rate is a fit through quantised angles). The
    digits below that are noise, and noise does not compress: it was most of the
    log's size. The 6th digit of the derived values cost 1.9 B a cycle."""
    out: dict[str, Any] = dict(record)
    for key in _SECONDS:
        v = out.get(key)
        if isinstance(v, float):
            out[key] = round(v, 6)
    for key in _ANGLES:
        v = out.get(key)
        if isinstance(v, float) and math.isfinite(v):
            out[key] = float(f"{v:.6g}")
    for key in _DERIVED:
        v = out.get(key)
        if isinstance(v, float) and math.isfinite(v):
            out[key] = float(f"{v:.5g}")
    return out


def run_metadata(
    cfg: RigConfig,
    port: str,
    wall0_ns: int,
    duration_s: float | None,
    experiment: str = "",
    rig: str = "",
) -> dict[str, dict[str, str]]:
    """The MCAP metadata of a run: who wrote it, when, on what stand (``[log] rig``,
    else ``rig``), with which config, and which ``rigd experiment`` it was (empty
    for an ordinary run)."""
    return {
        "rigd": {
            "version": __version__,
            "rig": cfg.log.rig or rig,
            "start_wall_ns": str(wall0_ns),
            "start_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(wall0_ns / 1e9)),
            "port": port,
            "frame_type": cfg.serial.frame_type,
            "rate_hz": str(cfg.loop.rate_hz),
            "duration_s": "" if duration_s is None else str(duration_s),
            "experiment": experiment,
        },
        "config": {"json": cfg.model_dump_json()},
    }


def log_path(log_dir: str | Path, wall_start_s: float) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime(wall_start_s))
    millis = int((wall_start_s % 1) * 1000)
    return Path(log_dir) / f"rigd-{stamp}.{millis:03d}Z.mcap"


ZSTD_MAX_SEARCH_LOG = 2


class _LevelledZstd:
    """Stands in for the ``zstandard`` module inside ``mcap.writer``, which calls
    ``zstandard.compress(data)`` at zstd's default level and has no option for it.
    The level is the one of the last file opened: one per process in practice.

    The level's search depth is capped at 2² candidates (level 15's own is 2⁶):
    on 1 s chunks of cycle records that costs at most 0.25 B/cycle and saves a
    third of the compression time (docs/performance.md)."""

    level = 15

    @classmethod
    def compress(cls, data: bytes) -> bytes:
        params = zstandard.ZstdCompressionParameters.from_level(cls.level, source_size=len(data))
        if params.search_log > ZSTD_MAX_SEARCH_LOG:
            params = zstandard.ZstdCompressionParameters.from_level(
                cls.level, source_size=len(data), search_log=ZSTD_MAX_SEARCH_LOG
            )
        return zstandard.ZstdCompressor(compression_params=params).compress(data)


def _set_zstd_level(level: int) -> None:
    _LevelledZstd.level = level
    if getattr(mcap.writer, "zstandard", None) is not _LevelledZstd:
        mcap.writer.zstandard = _LevelledZstd  # type: ignore[attr-defined,assignment]


class McapFile:
    """The log file itself: channels, metadata, encoding, chunks. One owner at a
    time (the writer thread, or the writer process of :mod:`rigd.recording.writer`).
    With a :class:`~rigd.recording.parts.Split`, the run goes on in a new file,
    complete on its own, when the part is due (between cycles, so each holds whole
    cycles with their bytes and events); ``path`` stays the run's first file. A
    part split by size may pass ``split_mib`` by up to a chunk, which is in memory
    until it closes."""

    def __init__(
        self,
        path: Path,
        metadata: dict[str, dict[str, str]],
        wall_start_ns: int,
        chunk_kib: int = 128,
        raw: bool = True,
        zstd_level: int = 15,
        split: Split = NO_SPLIT,
        keep: Keep = KEEP_ALL,
    ) -> None:
        self.path = path
        self.wall_start_ns = wall_start_ns
        self.part = 0
        self._metadata, self._chunk_kib, self._raw, self._split = metadata, chunk_kib, raw, split
        self._keep = keep
        self._t_ns = 0  # the latest record's, for the writer's own events
        _set_zstd_level(zstd_level)
        self._preview = Preview()
        self._digest = RunDigest(metadata)  # the run's summary, into each part as it closes
        self._open(path)
        self._seq = dict.fromkeys(self._channels, 0)
        self._part_t0_ns: int | None = None
        self._part_due = False
        # Each message as written, also to the live view (rigd run --live).
        self.on_message: Callable[[str, int, bytes], None] | None = None
        self._retain()

    def _open(self, path: Path) -> None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._file: IO[bytes] = open(path, "wb")  # noqa: SIM115 - closed by finish/abandon
        except OSError as exc:
            raise LogError(f"cannot create log {path}: {exc.strerror or exc}") from exc
        self._writer = Writer(
            self._file,
            chunk_size=self._chunk_kib * 1024,
            compression=CompressionType.ZSTD,
        )
        self._writer.start(profile="", library=f"rigd {__version__}")
        self._channels: dict[str, int] = {}
        for topic, schema in channels().items():
            if not self._raw and topic in ("/rigd/rx", "/rigd/tx"):
                continue  # not recorded: no empty channels to puzzle a reader
            sid = self._writer.register_schema(
                topic.rsplit("/", 1)[1], "jsonschema", json.dumps(schema).encode()
            )
            self._channels[topic] = self._writer.register_channel(topic, "json", sid)
        meta = part_metadata(self._metadata, self.path, self.part, self._split)
        for name, data in meta.items():
            self._writer.add_metadata(name, data)

    def _next_part(self) -> None:
        """Finish this file (its last preview window, summary and footer) and go on
        in the next."""
        self._close_preview_window()
        self._finish_part()
        self.part += 1
        self._part_due, self._part_t0_ns = False, None
        self._open(part_path(self.path, self.part))
        self._retain()

    def _retain(self) -> None:
        """As a part opens: the oldest whole runs out of the directory, within
        ``[log] keep_days`` and ``keep_gib`` (rigd.recording.retention), said in
        an event of the log and on stderr (the journal)."""
        if not self._keep.enabled:
            return
        done = enforce(self.path.parent, self.path, time.time(), self._keep)
        if not done.removed and not done.still_over:
            return
        names = [p.name for run in done.removed for p, _ in run.parts]
        event: RetentionEvent = {
            "t": round(self._t_ns / 1e9, 6),
            "kind": "retention",
            "removed": names,
            "removed_bytes": sum(run.size for run in done.removed),
            "reason": done.reason,
            "left_bytes": done.left_bytes,
            "still_over": done.still_over,
        }
        self._add(EVENT, self._t_ns, event)
        over = "; this run alone is over keep_gib" if done.still_over else ""
        print(
            f"rigd log: removed {len(done.removed)} old runs ({len(names)} files, "
            f"{event['removed_bytes'] / 2**20:.1f} MiB; {done.reason or 'none'}){over}",
            file=sys.stderr,
            flush=True,
        )

    @property
    def channels(self) -> dict[str, dict[str, Any]]:
        """The recorded topics and their JSON schemas."""
        table = channels()
        return {topic: table[topic] for topic in self._channels}

    @staticmethod
    def encode(topic: str, payload: Any) -> bytes:
        if topic in (CYCLE, PREVIEW):
            payload = compact_cycle(payload)
        elif topic in ("/rigd/rx", "/rigd/tx"):
            cycle, data = payload
            payload = {"cycle": cycle, "data": base64.b64encode(data).decode()}
        # orjson writes NaN and infinities as null, which JSON readers accept.
        return orjson.dumps(payload, option=orjson.OPT_SERIALIZE_NUMPY)

    def write(self, item: tuple[str, int, Any]) -> None:
        topic, t_ns, payload = item
        self._t_ns = t_ns
        if self._part_due:
            self._next_part()  # before the next cycle's bytes, events and record
        if topic == CYCLE:
            window = self._preview.add(t_ns, payload)
            if window is not None:
                self._add(PREVIEW, *window)
        self._add(topic, t_ns, payload)
        if topic == CYCLE and self._split.enabled:
            # Decided at a cycle's record, acted on at the next item: the runner hands
            # a cycle's raw bytes and events over before its record, so a part holds
            # whole cycles, each with its bytes.
            if self._part_t0_ns is None:
                self._part_t0_ns = t_ns
            self._part_due = self._split.due(t_ns - self._part_t0_ns, self._file.tell())

    def _add(self, topic: str, t_ns: int, payload: Any) -> None:
        log_time = self.wall_start_ns + t_ns
        seq = self._seq[topic]
        self._seq[topic] = seq + 1
        data = self.encode(topic, payload)
        self._writer.add_message(self._channels[topic], log_time, data, log_time, sequence=seq)
        self._digest.add(topic, data)
        if self.on_message is not None:
            self.on_message(topic, log_time, data)

    def flush(self) -> None:
        """Close the chunk: what is written so far survives a crash."""
        self._writer.flush()

    def finish(self) -> None:
        """The summary and footer, then close."""
        try:
            self._close_preview_window()
        finally:
            self._finish_part()

    def _close_preview_window(self) -> None:
        """The open preview window's record, into the part its cycles are in."""
        window = self._preview.flush()
        if window is not None:
            self._add(PREVIEW, *window)

    def _finish_part(self) -> None:
        try:
            files = [part_path(self.path, n).name for n in range(self.part + 1)]
            self._writer.add_metadata(SUMMARY, self._digest.record(files))
            self._writer.finish()
        finally:
            self._file.close()

    def abandon(self) -> None:
        """Close without finishing, after a write failed. Closing flushes the file's
        buffer, which fails again on a full disk: the file is closed all the same."""
        with contextlib.suppress(OSError):
            self._file.close()


class TopicSink:
    """What both MCAP sinks share: each record becomes (topic, t_ns, payload) for
    the backend's ``_put``, which must not block; the drop count goes in the stats."""

    dropped = 0

    def _put(self, item: tuple[str, int, Any]) -> None:
        raise NotImplementedError

    def cycle(self, t_ns: int, record: CycleRecord) -> None:
        self._put(("/rigd/cycle", t_ns, record))

    def event(self, t_ns: int, event: LogEvent) -> None:
        self._put(("/rigd/event", t_ns, event))

    def stats(self, t_ns: int, stats: StatsRecord) -> None:
        self._put(("/rigd/stats", t_ns, stats | {"log_dropped": self.dropped}))

    def rx(self, t_ns: int, data: bytes, cycle: int) -> None:
        self._put(("/rigd/rx", t_ns, (cycle, data)))

    def tx(self, t_ns: int, data: bytes, cycle: int) -> None:
        self._put(("/rigd/tx", t_ns, (cycle, data)))


class McapSink(TopicSink):
    """A Sink that writes MCAP from a thread of this process.

    For offline runs (the simulated clock, replay tools, tests). The daemon uses
    :class:`rigd.recording.writer.ProcessMcapSink`, which keeps even the encoding out of
    the control process.
    """

    def __init__(
        self,
        path: Path,
        metadata: dict[str, dict[str, str]],
        wall_start_ns: int,
        chunk_kib: int = 128,
        flush_s: float = 1.0,
        max_queue: int = 200_000,
        block_when_full: bool = False,
        batch_s: float = 0.01,
        raw: bool = True,
        zstd_level: int = 15,
        split: Split = NO_SPLIT,
        keep: Keep = KEEP_ALL,
    ) -> None:
        self.path = path
        self.wall_start_ns = wall_start_ns
        self.dropped = 0
        self.error: str | None = None
        self._file = McapFile(
            path, metadata, wall_start_ns, chunk_kib, raw, zstd_level, split, keep
        )
        # deque.append and len are atomic in CPython: the hand-off needs no lock.
        self._items: deque[tuple[str, int, Any]] = deque()
        self._max_queue = max_queue
        self._flush_s = flush_s
        self._batch_s = batch_s
        self._block = block_when_full
        self._stopping = threading.Event()
        self._thread = threading.Thread(target=self._run, name="rigd-mcap", daemon=True)
        self._thread.start()

    # -- control path: never blocks -------------------------------------------
    def _put(self, item: tuple[str, int, Any]) -> None:
        if len(self._items) >= self._max_queue:
            if not self._block:
                self.dropped += 1
                return
            # Offline writers (the simulated clock runs far faster than real time)
            # wait for room instead; the daemon never does.
            while len(self._items) >= self._max_queue and self._thread.is_alive():
                time.sleep(0.001)
        self._items.append(item)

    def pump(self) -> None:
        """Nothing to do: the thread takes what is queued on its own."""

    def close(self) -> None:
        """Write what is queued, then the summary and footer."""
        self._stopping.set()
        self._thread.join()
        if self.error is not None:
            raise LogError(f"log {self.path}: {self.error}")

    # -- writer thread --------------------------------------------------------
    def _drain(self) -> None:
        items, write = self._items, self._file.write
        while items:
            write(items.popleft())

    def _run(self) -> None:
        next_flush = time.monotonic() + self._flush_s
        try:
            while not self._stopping.wait(self._batch_s):
                self._drain()
                if time.monotonic() >= next_flush:
                    self._file.flush()  # closes the chunk: a crash loses ≤ flush_s
                    next_flush = time.monotonic() + self._flush_s
            self._drain()
            self._file.finish()
        except (OSError, ValueError) as exc:
            self.error = f"cannot write log: {getattr(exc, 'strerror', None) or exc}"
            self._file.abandon()
