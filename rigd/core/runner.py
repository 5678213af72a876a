"""The manager: drives the cycle, bounds the run, hands everything to the log.

It is shared by the asyncio daemon and the in-process simulation; neither adds
control logic of its own. ``tick`` is read → update → write for one deadline.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import cast

from rigd.config import RigConfig
from rigd.core.cycle import ControlCycle
from rigd.core.experiments import Experiment
from rigd.core.inputs import STOP_KILL, STOP_LAND, STOP_NONE, CycleInput, RunInputs
from rigd.core.records import InputEvent, LogEvent, StatsRecord
from rigd.core.safety import State
from rigd.core.setpoint import RemoteSetpoint
from rigd.core.sink import Sink
from rigd.errors import EXIT_FAULT as EXIT_FAULT  # the exit statuses: rigd/errors.py
from rigd.errors import EXIT_LOG as EXIT_LOG
from rigd.errors import EXIT_NOT_ARMED as EXIT_NOT_ARMED
from rigd.errors import EXIT_OK as EXIT_OK
from rigd.errors import EXIT_USAGE as EXIT_USAGE
from rigd.units import NS


class Runner:
    def __init__(
        self,
        cfg: RigConfig,
        sink: Sink,
        duration_s: float | None = None,
        experiment: Experiment | None = None,
        locked: str = "",
    ) -> None:
        self.cfg = cfg
        self.locked = locked  # the fault latch's cause: the cycle never arms
        # Called after each cycle's log hand-off, with (now_ns, late_ns): the daemon's
        # service notifications, the control socket's slot.
        self.after_cycle: list[Callable[[int, int], None]] = []
        self.experiment = experiment
        self.remote = RemoteSetpoint()  # `rigd ctl setpoint` / `profile`
        self.stay_up = False  # `rigd ctl land`: land, then stay up disarmed until a stop
        self.sink = sink
        self.cycle = ControlCycle(cfg)
        rate = cfg.loop.rate_hz
        self.period_ns = cfg.loop.period_ns
        self.cycles = 0  # the commands issued so far: the next cycle's index
        # A bounded run is a number of cycles; its landing happens inside it.
        self.max_cycles = None if duration_s is None else max(1, round(duration_s * rate))
        land_cycles = round(cfg.landing.timeout_s * rate)
        self._land_at = None if self.max_cycles is None else max(0, self.max_cycles - land_cycles)
        self.stop_level = STOP_NONE
        self.stop_reason = ""
        self._stop_signals = 0
        self.log_failed = False
        self._next_stats_ns = 0
        self.last_events: list[LogEvent] = []
        self._pending: tuple[int, bytes, Sequence[tuple[int, bytes]], int] | None = None
        self._last_inputs = RunInputs()  # the defaults: replay starts from them too

    @property
    def state(self) -> State:
        return self.cycle.snapshot.state

    def request_stop(self, reason: str) -> None:
        """A signal (or a failed log). First: land, then end the run. Second: disarm
        at once."""
        self._stop_signals += 1
        self.request_exit(reason)
        if self._stop_signals > 1:
            self.stop_level = STOP_KILL

    def request_exit(self, reason: str) -> None:
        """Land (if flying), then end the run (`rigd ctl stop`: never escalates)."""
        self.stay_up = False
        self.stop_level = max(self.stop_level, STOP_LAND)
        self.stop_reason = reason

    def land(self, reason: str) -> None:
        """Land and disarm, then stay up, disarmed and logging, until a stop
        (`rigd ctl land`)."""
        if self.stop_level == STOP_NONE:
            self.stay_up = True
            self.stop_level = STOP_LAND
            self.stop_reason = reason

    @property
    def _landing_due(self) -> bool:
        """A bounded run has reached the cycle where its landing starts."""
        return self._land_at is not None and self.cycles >= self._land_at

    @property
    def stopping(self) -> bool:
        """A stop was asked for, or a bounded run reached its landing."""
        if self.stop_level > STOP_NONE:
            return not self.stay_up
        return self._landing_due

    @property
    def finished(self) -> bool:
        if self.max_cycles is not None and self.cycles >= self.max_cycles:
            return True
        if self.experiment is not None and self.experiment.done:
            return True
        if self.experiment is not None and self.experiment.land:
            return self.state in (State.DONE, State.FAULT)
        stopped = self.stop_level > STOP_NONE and not self.stay_up
        return stopped and self.state in (State.DONE, State.FAULT)

    @property
    def bounded(self) -> bool:
        """A run that ends by itself: ``--duration``, or an experiment."""
        return self.max_cycles is not None or self.experiment is not None

    @property
    def exit_code(self) -> int:
        snap = self.cycle.snapshot
        if snap.state is State.FAULT:
            return EXIT_FAULT
        if self.log_failed:
            return EXIT_LOG
        return EXIT_NOT_ARMED if self.bounded and not snap.armed_once else EXIT_OK

    def tick(
        self,
        t_ns: int,
        late_ns: int,
        rx: Sequence[tuple[int, bytes]],
        link_up: bool,
        link_error: str = "",
    ) -> bytes:
        """One cycle: the command to send, with everything handed to the log."""
        tx = self.command(t_ns, late_ns, rx, link_up, link_error)
        self.record()
        return tx

    def command(
        self,
        t_ns: int,
        late_ns: int,
        rx: Sequence[tuple[int, bytes]],
        link_up: bool,
        link_error: str = "",
    ) -> bytes:
        """The cycle up to its command. The daemon sends it, then calls :meth:`record`,
        so the log's bookkeeping never delays the command."""
        if self.sink.error is not None and not self.log_failed:
            # A run that cannot be recorded cannot be accounted for: land, as on a
            # stop request (a second request, e.g. SIGINT, still disarms at once).
            self.log_failed = True
            self.request_stop(f"log failed: {self.sink.error}")
        inputs = self._inputs(t_ns, link_up, link_error)
        if inputs != self._last_inputs:
            # Inputs that are not bytes, logged when they change, so that replay can
            # feed the cycle exactly what it saw.
            self._last_inputs = inputs
            self.sink.event(
                t_ns,
                # the header, then every field of RunInputs by name
                cast(
                    InputEvent,
                    {"t": t_ns / NS, "kind": "input", "cycle": self.cycles} | inputs.event_fields(),
                ),
            )
        index = self.cycles
        if late_ns > self.period_ns:
            # The cycle record keeps `late` to 1 µs, but a late cycle's lateness sets
            # the host stall it credits to the frame's age: replay needs it exact.
            self.sink.event(
                t_ns, {"t": t_ns / NS, "kind": "late", "cycle": index, "late_ns": late_ns}
            )
        tx, self.last_events = self.cycle.command(
            CycleInput(t_ns=t_ns, late_ns=late_ns, rx=rx, run=inputs)
        )
        self.cycles += 1
        self._pending = (t_ns, tx, rx, index)
        return tx

    def _inputs(self, t_ns: int, link_up: bool, link_error: str) -> RunInputs:
        """This cycle's inputs that are not bytes: stops, link, latch, requests."""
        stop = self.stop_level
        if self._landing_due:
            stop = max(stop, STOP_LAND)
        exp = self.experiment
        if exp is not None and exp.land:
            stop = max(stop, STOP_LAND)
            self.stop_reason = self.stop_reason or "experiment finished"
        return RunInputs(
            stop=stop,
            link_up=link_up,
            link_error=link_error,
            release=exp is not None and exp.release,
            target_rad=self.remote.target_rad(t_ns) if exp is None else exp.target_rad,
            target_rate_rad_s=None if exp is None else exp.target_rate_rad_s,
            locked=self.locked,
            rest=exp is not None and exp.rest,
            gains="" if exp is None else exp.gains,
        )

    def record(self) -> None:
        """Hand the last cycle to the experiment and the log."""
        pending = self._pending
        if pending is None:
            return
        self._pending = None
        t_ns, tx, rx, index = pending
        sink = self.sink
        record = self.cycle.record()
        if self.experiment is not None:
            self.experiment.observe(record)
        if self.cfg.log.raw:
            for arrival_ns, chunk in rx:
                sink.rx(arrival_ns, chunk, index)
            sink.tx(t_ns, tx, index)
        sink.cycle(t_ns, record)
        for ev in self.last_events:
            sink.event(t_ns, ev)
        if t_ns >= self._next_stats_ns:
            self._next_stats_ns = t_ns + NS
            sink.stats(t_ns, self.counters(t_ns))

    def finish(self, t_ns: int) -> None:
        """The last stats and the "end" event: how the run ended, for replay."""
        self.record()
        fault = self.cycle.snapshot.fault
        self.sink.stats(t_ns, self.counters(t_ns))
        self.sink.event(
            t_ns,
            {
                "t": t_ns / NS,
                "kind": "end",
                "state": self.state.value,
                "exit_code": self.exit_code,
                "stop_reason": self.stop_reason,
                "cycles": self.cycles,
                "fault": None if fault is None else fault.code.value,
            },
        )

    def counters(self, t_ns: int) -> StatsRecord:
        return self.cycle.counters(t_ns)
