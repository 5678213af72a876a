"""Injected time. Everything that needs "now" takes a Clock; tests pass a SimClock.

The host's clock is :class:`rigd.runtime.hostclock.MonotonicClock`: the core never reads one.
"""

from __future__ import annotations

from typing import Protocol


class Clock(Protocol):
    def now_ns(self) -> int:
        """Monotonic nanoseconds since the clock's origin."""
        ...


class SimClock:
    """A clock that moves only when told to."""

    def __init__(self, t_ns: int = 0) -> None:
        self.t_ns = t_ns

    def now_ns(self) -> int:
        return self.t_ns

    def advance(self, dt_ns: int) -> None:
        self.t_ns += dt_ns
