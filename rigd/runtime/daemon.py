"""The asyncio daemon: wires the runner to the port, the timer, the signals and the log.

This is the only place (with the link and the log writer) that touches I/O.
The loop is paced on absolute deadlines: each deadline is the previous one plus
the period, never "sleep after the work", so lateness does not accumulate;
a deadline already passed is skipped and counted as missed.
"""

from __future__ import annotations

import asyncio
import contextlib
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import structlog

from rigd.config import RigConfig
from rigd.core.experiments import Experiment
from rigd.core.runner import Runner
from rigd.core.sink import Sink
from rigd.runtime import loops, rt
from rigd.runtime.hostclock import MonotonicClock
from rigd.runtime.link import SerialLink
from rigd.runtime.locked import locked
from rigd.runtime.pacing import Pacer, make_pacer
from rigd.runtime.timing import CycleObserver, LoopTiming
from rigd.service import latch
from rigd.service.ctl_socket import CtlServer
from rigd.service.sdnotify import SdNotify, watchdog_ns_from_env
from rigd.service.supervisor import Supervisor
from rigd.units import NS

log = structlog.get_logger("rigd")

PACED_LOOPS: dict[str, loops.PacedLoop] = {
    "fixed": loops.fixed_rate,
    "frame": loops.frame_synchronised,
    "locked": locked,
}


async def serve(
    cfg: RigConfig,
    port: str,
    sink: Sink,
    duration_s: float | None,
    clock: MonotonicClock,
    experiment: Experiment | None = None,
    pacer: Pacer | None = None,
    observe: CycleObserver | None = None,
    paced: loops.PacedLoop | None = None,
    locked: str = "",
    ctl_path: Path | None = None,
    state_dir: Path | None = None,
) -> Runner:
    """Run one session on an already-resolved port; returns the finished runner.
    ``pacer``, ``observe`` and ``paced`` default to the config's pacer, the daemon's
    own timing tally (logged at the end) and the config's loop mode; benchmarks
    pass theirs. ``locked`` is the fault latch's cause: the run never arms.
    ``ctl_path``: where to serve the control socket (none: no socket).
    ``state_dir``: the fault latch's directory, marked when the motor first arms."""
    runner = Runner(cfg, sink, duration_s, experiment, locked)
    ctl = None if ctl_path is None else CtlServer(runner, ctl_path, clock)
    marking = _mark_when_armed(runner, state_dir)
    if ctl is not None:
        await ctl.start()
    try:
        await _session(runner, port, duration_s, clock, pacer, observe, paced)
    finally:
        if ctl is not None:
            await ctl.close()
        if marking:  # done before the exit removes the marker, or it would outlive it
            await asyncio.gather(*marking, return_exceptions=True)
    return runner


def _mark_when_armed(runner: Runner, state_dir: Path | None) -> list[asyncio.Future[None]]:
    """Once the motor is first armed, mark the run so in the latch's directory, in a
    worker thread (an fsync has no place on the control path); the pending write."""
    pending: list[asyncio.Future[None]] = []
    if state_dir is None:
        return pending

    def after_cycle(now_ns: int, late_ns: int) -> None:
        if not pending and runner.cycle.snapshot.armed_once:
            loop = asyncio.get_running_loop()
            pending.append(loop.run_in_executor(None, latch.mark_armed, state_dir))

    runner.after_cycle.append(after_cycle)
    return pending


async def _session(
    runner: Runner,
    port: str,
    duration_s: float | None,
    clock: MonotonicClock,
    pacer: Pacer | None,
    observe: CycleObserver | None,
    paced: loops.PacedLoop | None,
) -> None:
    """Signals, service notifications, the port and the loop, for one run."""
    cfg, sink = runner.cfg, runner.sink
    notifier = SdNotify.from_env()
    supervisor = None if notifier is None else _supervise(runner, notifier)
    with _stop_on_signals(runner):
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
            if paced is None:
                paced = PACED_LOOPS[cfg.loop.mode]
            await paced(runner, link, clock, pacer, observe or timing)
            # Belt and braces: the last command on the wire is a disarm.
            link.send(runner.cycle.disarm_frame())
        finally:
            if notifier is not None and supervisor is not None:
                if not supervisor.stopping:
                    notifier.send("STOPPING=1")
                notifier.close()
            link.close()
            pacer.close()
            if timing is not None:
                _log_timing(sink, clock, pacer.name, timing)


@contextlib.contextmanager
def _stop_on_signals(runner: Runner) -> Iterator[None]:
    """SIGINT and SIGTERM ask the runner to stop: the first lands, the second disarms."""
    loop = asyncio.get_running_loop()

    def on_signal(signum: int) -> None:
        name = signal.Signals(signum).name
        runner.request_stop(name)
        log.warning("signal", signal=name, action="disarm now" if runner.stop_level > 1 else "land")

    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, on_signal, sig)
    try:
        yield
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)


def _log_timing(sink: Sink, clock: MonotonicClock, pacer: str, timing: LoopTiming) -> None:
    """How well the loop kept time: a diagnostics line and the log's ``timing`` event."""
    summary = timing.summary()
    log.info("timing", pacer=pacer, **summary)
    now_ns = clock.now_ns()
    sink.event(now_ns, {"t": now_ns / NS, "kind": "timing", **summary})


def _supervise(runner: Runner, notifier: SdNotify) -> Supervisor:
    """Send systemd its notifications from the control path, after each cycle."""
    cfg = runner.cfg
    sup = Supervisor(watchdog_ns_from_env(), round(cfg.safety.stale_ms * 1e6), runner.period_ns)

    def after_cycle(now_ns: int, late_ns: int) -> None:
        for message in sup.after_cycle(runner.cycle.snapshot, now_ns, late_ns, runner.stopping):
            notifier.send(message)

    runner.after_cycle.append(after_cycle)
    return sup


def wall_and_clock() -> tuple[int, MonotonicClock]:
    """The run's clock and the wall time of its origin (for MCAP log times)."""
    clock = MonotonicClock()
    return time.time_ns() - clock.now_ns(), clock
