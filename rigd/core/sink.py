"""Where the runner hands every cycle, event and raw chunk: the log's interface.

The hand-off never blocks the control path. :class:`MemorySink` keeps
everything in lists (an in-process backend for tests and tools); the MCAP
backends live in :mod:`rigd.recording.mcapfile` (a writer thread) and :mod:`rigd.recording.writer`
(a writer process, the daemon's).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

from rigd.core.records import CycleRecord, LogEvent, StatsRecord


class Sink(Protocol):
    #: Set (once) when the backend can no longer write; the runner then lands.
    error: str | None

    def cycle(self, t_ns: int, record: CycleRecord) -> None: ...
    def event(self, t_ns: int, event: LogEvent) -> None: ...
    def stats(self, t_ns: int, stats: StatsRecord) -> None: ...
    def rx(self, t_ns: int, data: bytes, cycle: int) -> None: ...
    def tx(self, t_ns: int, data: bytes, cycle: int) -> None: ...
    def pump(self) -> None:
        """Called by the loop after each cycle's command is sent: the moment for
        a backend to move its buffer on (it must not block)."""
        ...

    def close(self) -> None: ...


@dataclass
class MemorySink:
    cycles: list[CycleRecord] = field(default_factory=list)
    events: list[LogEvent] = field(default_factory=list)
    stats_records: list[StatsRecord] = field(default_factory=list)
    rx_chunks: list[tuple[int, bytes, int]] = field(default_factory=list)
    tx_frames: list[tuple[int, bytes, int]] = field(default_factory=list)
    closed: bool = False
    error: str | None = None

    def cycle(self, t_ns: int, record: CycleRecord) -> None:
        self.cycles.append(record)

    def event(self, t_ns: int, event: LogEvent) -> None:
        self.events.append(event)

    def stats(self, t_ns: int, stats: StatsRecord) -> None:
        self.stats_records.append(stats)

    def rx(self, t_ns: int, data: bytes, cycle: int) -> None:
        self.rx_chunks.append((t_ns, data, cycle))

    def tx(self, t_ns: int, data: bytes, cycle: int) -> None:
        self.tx_frames.append((t_ns, data, cycle))

    def pump(self) -> None:
        pass

    def close(self) -> None:
        self.closed = True
