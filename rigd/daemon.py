"""The asyncio daemon: wires the runner to the port, the timer, the signals and the log.

This is the only place (with the link and the log writer) that touches I/O.
The loop is paced on absolute deadlines: each deadline is the previous one plus
the period, never "sleep after the work", so lateness does not accumulate;
a deadline already passed is skipped and counted as missed.
"""

from __future__ import annotations

import asyncio
import math
import signal
import time
from typing import Any

import structlog

from . import rt
from .clock import MonotonicClock
from .config import RigConfig
from .experiments import Experiment
from .link import SerialLink
from .pacing import Pacer, make_pacer
from .runner import Runner
from .sink import Sink
from .timing import CycleObserver, LoopTiming

log = structlog.get_logger("rigd")


def _log_events(events: list[dict[str, Any]]) -> None:
    for ev in events:
        kind = ev["kind"]
        if kind == "notice":
            log.warning("notice", message=ev["message"], t=round(ev["t"], 4))
        elif kind == "fault":
            log.error(
                "fault",
                code=ev["code"],
                reason=ev["message"],
                values=ev["values"],
                t=round(ev["t"], 4),
            )
        elif kind == "state":
            log.info(
                "state",
                state=ev["to"],
                previous=ev["from"],
                cause=ev.get("event"),
                t=round(ev["t"], 4),
            )
        elif kind == "setpoint":
            log.info(
                "setpoint", target_deg=round(math.degrees(ev["target"]), 3), t=round(ev["t"], 4)
            )


async def run_loop(
    runner: Runner,
    link: SerialLink,
    clock: MonotonicClock,
    pacer: Pacer,
    observe: CycleObserver | None = None,
) -> None:
    """read → update → write, once per deadline, until the runner is finished."""
    period = runner.period_ns
    deadline = clock.now_ns() + period
    next_warning_ns = 0
    tracker = runner.cycle.tracker
    last_arrival = -1
    while not runner.finished:
        # The pacer says what it aimed for: the deadline, for all but a bench baseline.
        deadline = await pacer.sleep_until(clock.origin_ns + deadline) - clock.origin_ns
        now = clock.now_ns()
        late = max(0, now - deadline)
        tx = runner.tick(now, late, link.take_rx(), link.up, link.lost_reason)
        link.send(tx)
        if observe is not None:
            arrival = tracker.est.arrival_ns
            observe(deadline, now, clock.now_ns(), arrival if arrival != last_arrival else -1)
            last_arrival = arrival
        if runner.last_events:
            _log_events(runner.last_events)
        if late > period and now >= next_warning_ns:  # at most one line a second
            next_warning_ns = now + 1_000_000_000
            log.warning(
                "missed deadline",
                late_ms=round(late / 1e6, 3),
                missed_total=runner.cycle.missed_deadlines,
            )
        deadline += period
        if now >= deadline:  # overran past the next slot: skip to the next future one
            deadline += ((now - deadline) // period + 1) * period


async def serve(
    cfg: RigConfig,
    port: str,
    sink: Sink,
    duration_s: float | None,
    clock: MonotonicClock,
    experiment: Experiment | None = None,
    pacer: Pacer | None = None,
    observe: CycleObserver | None = None,
) -> Runner:
    """Run one session on an already-resolved port; returns the finished runner.
    ``pacer`` and ``observe`` default to the config's pacer and the daemon's own
    timing tally (logged at the end); benchmarks pass theirs."""
    runner = Runner(cfg, sink, duration_s, experiment)
    loop = asyncio.get_running_loop()

    def on_signal(signum: int) -> None:
        name = signal.Signals(signum).name
        runner.request_stop(name)
        log.warning("signal", signal=name, action="disarm now" if runner.stop_level > 1 else "land")

    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, on_signal, sig)
    link = SerialLink(port, cfg.serial.baudrate, clock)
    await link.open()
    pacer = pacer or make_pacer(cfg.loop.pacer)
    applied, refused = rt.apply(cfg.loop)
    log.info("realtime", applied=applied, not_applied=refused)
    timing = LoopTiming() if observe is None else None
    log.info(
        "started",
        port=port,
        rate_hz=cfg.loop.rate_hz,
        pacer=pacer.name,
        frame_type=cfg.serial.frame_type,
        duration_s=duration_s,
    )
    try:
        await run_loop(runner, link, clock, pacer, observe or timing)
        # Belt and braces: the last command on the wire is a disarm.
        link.send(runner.cycle.disarm_frame())
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)
        link.close()
        pacer.close()
        if timing is not None:
            summary = timing.summary()
            log.info("timing", pacer=pacer.name, **summary)
            sink.event(clock.now_ns(), {"t": clock.now_ns() / 1e9, "kind": "timing", **summary})
    return runner


def wall_and_clock() -> tuple[int, MonotonicClock]:
    """The run's clock and the wall time of its origin (for MCAP log times)."""
    clock = MonotonicClock()
    return time.time_ns() - clock.now_ns(), clock
