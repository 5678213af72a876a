"""Injected time. Everything that needs "now" takes a Clock; tests pass a SimClock."""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    def now_ns(self) -> int:
        """Monotonic nanoseconds since the clock's origin."""
        ...


class MonotonicClock:
    """The host's monotonic clock, with its origin at construction."""

    def __init__(self) -> None:
        self.origin_ns = time.monotonic_ns()

    def now_ns(self) -> int:
        return time.monotonic_ns() - self.origin_ns


class SimClock:
    """A clock that moves only when told to."""

    def __init__(self, t_ns: int = 0) -> None:
        self.t_ns = t_ns

    def now_ns(self) -> int:
        return self.t_ns

    def advance(self, dt_ns: int) -> None:
        self.t_ns += dt_ns
