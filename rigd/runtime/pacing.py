"""Waking the control loop at absolute deadlines.

asyncio's selector rounds every timeout up to a whole millisecond, so a loop
paced by ``loop.call_at`` wakes about half a millisecond late at the median.
A Linux timerfd armed for the absolute deadline (``TFD_TIMER_ABSTIME`` on
``CLOCK_MONOTONIC``, the clock ``time.monotonic_ns`` reads) and watched by the
event loop wakes within tens of microseconds: the loop's epoll returns when
the fd becomes readable, whatever timeout it was given. The timer slack of the
thread (50 µs by default) is set to 1 ns so the kernel does not defer the
expiry to batch wake-ups.

Python 3.11 has no ``os.timerfd_create`` (3.13 does), so it goes through
ctypes. Where it is not available, :class:`CallAtPacer` is the fallback.
"""

from __future__ import annotations

import asyncio
import ctypes
import ctypes.util
import os
import sys
from collections.abc import Callable
from typing import Protocol

from rigd.units import NS

CLOCK_MONOTONIC = 1
TFD_TIMER_ABSTIME = 1
PR_SET_TIMERSLACK = 29


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


class _Itimerspec(ctypes.Structure):
    _fields_ = [("it_interval", _Timespec), ("it_value", _Timespec)]


class Pacer(Protocol):
    name: str

    def call_at(self, monotonic_ns: int, callback: Callable[[], None]) -> None:
        """Run ``callback`` from the running event loop at ``monotonic_ns``
        (``time.monotonic_ns`` time) or just after. Arming again replaces the
        previous deadline: at most one callback is pending."""
        ...

    def cancel(self) -> None:
        """Forget the pending callback, if any."""
        ...

    def close(self) -> None: ...


class CallAtPacer:
    """The event loop's own timer: portable, but woken on millisecond boundaries."""

    name = "call_at"

    def __init__(self) -> None:
        self._handle: asyncio.TimerHandle | None = None

    def call_at(self, monotonic_ns: int, callback: Callable[[], None]) -> None:
        self.cancel()
        # loop.time() is time.monotonic(): the same clock, in seconds.
        self._handle = asyncio.get_running_loop().call_at(monotonic_ns / NS, callback)

    def cancel(self) -> None:
        if self._handle is not None:
            self._handle.cancel()
            self._handle = None

    def close(self) -> None:
        self.cancel()


def _libc() -> ctypes.CDLL | None:
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
        libc.timerfd_create, libc.timerfd_settime  # noqa: B018 - both must exist
    except (OSError, AttributeError):
        return None
    return libc


class TimerfdPacer:
    """A timerfd armed for each absolute deadline, read by the event loop.

    The callback runs inside the loop's reader callback for the timerfd: no
    future and no task switch between the expiry and the cycle, which saves an
    event-loop pass (an ``epoll_wait`` and a task step) on every cycle."""

    name = "timerfd"

    def __init__(self, libc: ctypes.CDLL) -> None:
        self._libc = libc
        fd = libc.timerfd_create(CLOCK_MONOTONIC, os.O_NONBLOCK | os.O_CLOEXEC)
        if fd < 0:
            raise OSError(ctypes.get_errno(), "timerfd_create failed")
        self._fd = fd
        self._spec = _Itimerspec()  # reused: nothing is allocated per cycle
        self._callback: Callable[[], None] | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        libc.prctl(PR_SET_TIMERSLACK, 1, 0, 0, 0)  # harmless if refused

    def _expired(self) -> None:
        try:
            os.read(self._fd, 8)
        except BlockingIOError:
            return  # re-armed after it fired: settime reset the count, not due yet
        callback, self._callback = self._callback, None
        if callback is not None:
            callback()

    def call_at(self, monotonic_ns: int, callback: Callable[[], None]) -> None:
        if self._loop is None:
            self._loop = asyncio.get_running_loop()
            self._loop.add_reader(self._fd, self._expired)
        value = self._spec.it_value
        value.tv_sec, value.tv_nsec = divmod(max(1, monotonic_ns), NS)
        if self._libc.timerfd_settime(self._fd, TFD_TIMER_ABSTIME, ctypes.byref(self._spec), None):
            raise OSError(ctypes.get_errno(), "timerfd_settime failed")
        self._callback = callback

    def cancel(self) -> None:
        self._callback = None

    def close(self) -> None:
        self._callback = None
        if self._loop is not None and not self._loop.is_closed():
            self._loop.remove_reader(self._fd)
        self._loop = None
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


def make_pacer(kind: str) -> Pacer:
    """``timerfd``, ``call_at`` or ``auto`` (timerfd where Linux has it)."""
    if kind == "call_at":
        return CallAtPacer()
    libc = _libc()
    if libc is None:
        if kind == "timerfd":
            raise OSError("timerfd is not available on this system")
        return CallAtPacer()
    return TimerfdPacer(libc)
