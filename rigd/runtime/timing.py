"""How well the loop keeps time: the daemon's per-cycle tally, in fixed-bin histograms
(:mod:`rigd.recording.histogram`, which the log's run summary shares).

Pure: the daemon hands in the monotonic times it read, nothing here reads a
clock. Memory stays fixed however long the run (10 µs bins up to 1 s).
"""

from __future__ import annotations

from typing import Protocol

from rigd.core.records import LoopSummary
from rigd.recording.histogram import Histogram


class CycleObserver(Protocol):
    def __call__(
        self, deadline_ns: int, woke_ns: int, ready_ns: int, sent_ns: int, frame_ns: int
    ) -> None:
        """One cycle: its deadline, when the loop woke, when the command was ready,
        when the port had it (the write returned), and the arrival of the frame it
        used if that frame was new this cycle (else -1). Monotonic nanoseconds."""
        ...


class LoopTiming:
    """The daemon's own tally: lateness, the cycle's work (the port write is part of
    it, and tallied alone too), frame → command latency."""

    def __init__(self) -> None:
        self.lateness = Histogram()
        self.work = Histogram()
        self.write = Histogram()
        self.frame_to_command = Histogram()

    def __call__(
        self, deadline_ns: int, woke_ns: int, ready_ns: int, sent_ns: int, frame_ns: int
    ) -> None:
        self.lateness.add(max(0, woke_ns - deadline_ns) / 1e9)
        self.work.add((sent_ns - woke_ns) / 1e9)
        self.write.add((sent_ns - ready_ns) / 1e9)
        if frame_ns >= 0:
            self.frame_to_command.add((sent_ns - frame_ns) / 1e9)

    def summary(self) -> LoopSummary:
        return {
            "lateness_us": self.lateness.summary_us(),
            "work_us": self.work.summary_us(),
            "write_us": self.write.summary_us(),
            "frame_to_command_us": self.frame_to_command.summary_us(),
        }
