"""The host's monotonic clock: the one :class:`rigd.core.clock.Clock` that reads time."""

from __future__ import annotations

import time


class MonotonicClock:
    """The host's monotonic clock, with its origin at construction."""

    def __init__(self) -> None:
        self.origin_ns = time.monotonic_ns()

    def now_ns(self) -> int:
        return time.monotonic_ns() - self.origin_ns
