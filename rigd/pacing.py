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
from typing import Protocol

CLOCK_MONOTONIC = 1
TFD_TIMER_ABSTIME = 1
PR_SET_TIMERSLACK = 29
NS = 1_000_000_000


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


class _Itimerspec(ctypes.Structure):
    _fields_ = [("it_interval", _Timespec), ("it_value", _Timespec)]


class Pacer(Protocol):
    name: str

    async def sleep_until(
        self, monotonic_ns: int, waiter: asyncio.Future[None] | None = None
    ) -> int:
        """Return at ``monotonic_ns`` (``time.monotonic_ns`` time) or just after, or
        as soon as someone else resolves ``waiter``; returns the time it aimed for
        (``monotonic_ns`` for a deadline pacer)."""
        ...

    def close(self) -> None: ...


def _resolve(fut: asyncio.Future[None]) -> None:
    if not fut.done():
        fut.set_result(None)


class CallAtPacer:
    """The event loop's own timer: portable, but woken on millisecond boundaries."""

    name = "call_at"

    async def sleep_until(
        self, monotonic_ns: int, waiter: asyncio.Future[None] | None = None
    ) -> int:
        loop = asyncio.get_running_loop()
        fut = waiter if waiter is not None else loop.create_future()
        handle = loop.call_at(monotonic_ns / NS, _resolve, fut)
        try:
            await fut
        finally:
            handle.cancel()
        return monotonic_ns

    def close(self) -> None:
        pass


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
    """A timerfd armed for each absolute deadline, read by the event loop."""

    name = "timerfd"

    def __init__(self, libc: ctypes.CDLL) -> None:
        self._libc = libc
        fd = libc.timerfd_create(CLOCK_MONOTONIC, os.O_NONBLOCK | os.O_CLOEXEC)
        if fd < 0:
            raise OSError(ctypes.get_errno(), "timerfd_create failed")
        self._fd = fd
        self._spec = _Itimerspec()  # reused: nothing allocated per cycle but the future
        self._waiter: asyncio.Future[None] | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        libc.prctl(PR_SET_TIMERSLACK, 1, 0, 0, 0)  # harmless if refused

    def _expired(self) -> None:
        try:
            os.read(self._fd, 8)
        except BlockingIOError:
            return
        waiter = self._waiter
        if waiter is not None and not waiter.done():
            waiter.set_result(None)

    async def sleep_until(
        self, monotonic_ns: int, waiter: asyncio.Future[None] | None = None
    ) -> int:
        loop = asyncio.get_running_loop()
        if self._loop is not loop:
            loop.add_reader(self._fd, self._expired)
            self._loop = loop
        value = self._spec.it_value
        value.tv_sec, value.tv_nsec = divmod(max(1, monotonic_ns), NS)
        if self._libc.timerfd_settime(self._fd, TFD_TIMER_ABSTIME, ctypes.byref(self._spec), None):
            raise OSError(ctypes.get_errno(), "timerfd_settime failed")
        self._waiter = waiter if waiter is not None else loop.create_future()
        try:
            await self._waiter
        finally:
            self._waiter = None
        return monotonic_ns

    def close(self) -> None:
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
