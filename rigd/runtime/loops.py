"""The two ways the daemon paces read → update → write.

- ``fixed`` (the default): one cycle per absolute deadline. A frame waits for
  the next deadline, up to one period.
- ``frame``: frame-synchronised. A cycle runs as soon as an orientation frame's
  worth of bytes has arrived, in the receive callback itself, so a frame waits
  only for the cycle's work. The fixed-rate deadline stays as the watchdog: with no frame
  1.5 periods after the last cycle, a cycle runs anyway, and the monitors see
  the missing frames as they would in fixed mode. The device should then send
  its frames at ``loop.rate_hz``.

The frame-size test is only a wake-up hint. The cycle's decoder still does all
the framing, so a chunk that held a status frame and half an orientation frame
costs at most that frame's latency, never a wrong decode.

Both run their cycles in event-loop callbacks (the pacer's, the link's), not in
a task woken by a future: that would cost one more pass of the event loop, an
``epoll_wait`` and a task step, between the wake-up and the cycle. The coroutine
only waits for the end.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Awaitable, Callable
from typing import Any

import structlog

from rigd.core.records import LogEvent
from rigd.core.runner import Runner
from rigd.runtime.hostclock import MonotonicClock
from rigd.runtime.link import SerialLink
from rigd.runtime.pacing import Pacer
from rigd.runtime.timing import CycleObserver
from rigd.units import NS

log = structlog.get_logger("rigd")


def _journal_line(ev: LogEvent) -> tuple[str, str, dict[str, Any]] | None:
    """The diagnostics line of an event the operator should see: level, name, values."""
    t = round(ev["t"], 4)
    if ev["kind"] == "notice":
        return "warning", "notice", {"message": ev["message"], "t": t}
    if ev["kind"] == "fault":
        return (
            "error",
            "fault",
            {"code": ev["code"], "reason": ev["message"], "values": ev["values"], "t": t},
        )
    if ev["kind"] == "prearm":
        if not ev["code"]:
            return "info", "pre-arm checks pass", {"t": t}
        why = {"code": ev["code"], "reason": ev["message"], "values": ev["values"]}
        return "warning", "not arming", {**why, "action": "waits disarmed and retries", "t": t}
    if ev["kind"] == "calibration":
        keys = ("swing_deg", "swing_period_s", "axis_tilt_deg", "off_swing_deg")
        return "info", "calibrated", {k: ev[k] for k in keys} | {"t": t}  # type: ignore[literal-required]
    if ev["kind"] == "state":
        return (
            "info",
            "state",
            {"state": ev["to"], "previous": ev["from"], "cause": ev["event"], "t": t},
        )
    if ev["kind"] == "setpoint":
        return "info", "setpoint", {"target_deg": round(math.degrees(ev["target"]), 3), "t": t}
    return None


def _log_events(events: list[LogEvent]) -> None:
    for ev in events:
        line = _journal_line(ev)
        if line is not None:
            level, name, values = line
            getattr(log, level)(name, **values)


class Cycler:
    """One cycle and what follows it: send, observe, log."""

    def __init__(
        self, runner: Runner, link: SerialLink, clock: MonotonicClock, observe: CycleObserver | None
    ) -> None:
        self.runner, self.link, self.clock, self.observe = runner, link, clock, observe
        self._last_arrival = -1
        self._next_warning_ns = 0
        self._said_log_failed = False

    def run(self, deadline_ns: int, now_ns: int, late_ns: int) -> None:
        runner, link = self.runner, self.link
        tx = runner.command(now_ns, late_ns, link.take_rx(), link.up, link.lost_reason)
        ready_ns = self.clock.now_ns() if self.observe is not None else 0
        link.send(tx)
        if self.observe is not None:
            arrival = runner.cycle.snapshot.frame_arrival_ns
            new = arrival if arrival != self._last_arrival else -1
            self.observe(deadline_ns, now_ns, ready_ns, self.clock.now_ns(), new)
            self._last_arrival = arrival
        # After the command: the log's bookkeeping and its pipe never delay it.
        runner.record()
        runner.sink.pump()
        for hook in runner.after_cycle:
            hook(now_ns, late_ns)
        if runner.log_failed and not self._said_log_failed:
            self._said_log_failed = True
            log.error("log failed", error=runner.sink.error, action="landing")
        if runner.last_events:
            _log_events(runner.last_events)
        if late_ns > runner.period_ns and now_ns >= self._next_warning_ns:  # ≤ 1 line/s
            self._next_warning_ns = now_ns + NS
            log.warning(
                "missed deadline",
                late_ms=round(late_ns / 1e6, 3),
                missed_total=runner.cycle.snapshot.missed_deadlines,
            )


PacedLoop = Callable[
    [Runner, SerialLink, MonotonicClock, Pacer, CycleObserver | None], Awaitable[None]
]


class LoopEnd:
    """How a callback-driven loop ends: the coroutine awaits this, the callbacks
    resolve it (finished, or the exception a cycle raised, which is not the event
    loop's to swallow)."""

    def __init__(self, pacer: Pacer, link: SerialLink) -> None:
        self.future: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        self.pacer, self.link = pacer, link

    @property
    def done(self) -> bool:
        return self.future.done()

    def stop(self, exc: Exception | None = None) -> None:
        self.pacer.cancel()
        self.link.on_ready = None
        if self.future.done():
            return
        if exc is None:
            self.future.set_result(None)
        else:
            self.future.set_exception(exc)

    async def wait(self) -> None:
        try:
            await self.future
        finally:
            self.stop()  # cancelled from outside too: no callback after we return


async def fixed_rate(
    runner: Runner,
    link: SerialLink,
    clock: MonotonicClock,
    pacer: Pacer,
    observe: CycleObserver | None = None,
) -> None:
    """One cycle per absolute deadline, until the runner is finished. The cycle
    runs in the pacer's own callback: nothing between the wake-up and the cycle."""
    period = runner.period_ns
    cycler = Cycler(runner, link, clock, observe)
    end = LoopEnd(pacer, link)
    deadline = clock.now_ns() + period

    def tick() -> None:
        nonlocal deadline
        try:
            now = clock.now_ns()
            cycler.run(deadline, now, max(0, now - deadline))
            deadline += period
            if now >= deadline:  # overran past the next slot: skip to the next future one
                deadline += ((now - deadline) // period + 1) * period
            if runner.finished:
                end.stop()
            else:
                pacer.call_at(clock.origin_ns + deadline, tick)
        except Exception as exc:
            end.stop(exc)

    if runner.finished:
        return
    pacer.call_at(clock.origin_ns + deadline, tick)
    await end.wait()


async def frame_synchronised(
    runner: Runner,
    link: SerialLink,
    clock: MonotonicClock,
    pacer: Pacer,
    observe: CycleObserver | None = None,
) -> None:
    """A cycle per orientation frame, with the fixed-rate deadline as the watchdog.

    The cycle runs inside the link's receive callback, the moment the frame's
    last byte is in. Each cycle re-arms the watchdog; when it expires first, its
    callback runs the cycle.
    """
    watchdog = runner.period_ns * 3 // 2
    cycler = Cycler(runner, link, clock, observe)
    end = LoopEnd(pacer, link)
    last = clock.now_ns()

    def cycle(by_frame: bool) -> None:
        nonlocal last
        try:
            deadline = last + watchdog
            now = clock.now_ns()
            # Lateness against the watchdog deadline either way: a host stall still
            # shows (and is credited to the frames' age) as in fixed mode. For the
            # observer, a frame's arrival is its deadline: lateness is the wake-up.
            cycler.run(link.last_arrival_ns if by_frame else deadline, now, max(0, now - deadline))
            last = now
            if runner.finished:
                end.stop()
            else:
                pacer.call_at(clock.origin_ns + last + watchdog, on_watchdog)
        except Exception as exc:
            end.stop(exc)

    def on_watchdog() -> None:
        cycle(by_frame=link.frames_ready > 0)

    def frame_ready() -> None:
        if not end.done:
            cycle(by_frame=True)

    if runner.finished:
        return
    link.on_ready = frame_ready
    pacer.call_at(clock.origin_ns + last + watchdog, on_watchdog)
    await end.wait()
