"""How well the loop keeps time: fixed-bin histograms and the daemon's per-cycle tally.

Pure: the daemon hands in the monotonic times it read, nothing here reads a
clock. Memory stays fixed however long the run (10 µs bins up to 1 s).
"""

from __future__ import annotations

from typing import Protocol

from rigd.core.records import LoopSummary

BIN_S = 10e-6
N_BINS = 100_000  # 10 µs bins up to 1 s; the last bin takes everything above


class Histogram:
    def __init__(self) -> None:
        self.counts = [0] * (N_BINS + 1)
        self.n = 0
        self.max = 0.0

    def add(self, x: float) -> None:
        k = int(x / BIN_S)
        self.counts[k if k < N_BINS else N_BINS] += 1
        self.n += 1
        if x > self.max:
            self.max = x

    def quantile(self, q: float) -> float | None:
        if not self.n:
            return None
        rank, acc = q * self.n, 0
        for k, c in enumerate(self.counts):
            acc += c
            if acc >= rank:
                return min(self.max, (k + 1) * BIN_S)  # upper edge of the bin
        return self.max

    def summary_us(self) -> dict[str, float | None]:
        """p50, p90, p99 and max in microseconds (upper bin edges)."""
        out: dict[str, float | None] = {}
        for name, q in (("p50", 0.5), ("p90", 0.9), ("p99", 0.99)):
            v = self.quantile(q)
            out[name] = None if v is None else round(v * 1e6, 1)
        out["max"] = round(self.max * 1e6, 1) if self.n else None
        return out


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
