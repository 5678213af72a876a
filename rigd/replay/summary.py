"""One pass over a run's log: everything ``rigd replay`` reports.

Memory stays bounded however long the log: quantiles come from fixed
histograms (10 µs bins), step metrics are computed on the fly
(:mod:`.steps`), and the plot series are decimated to a fixed size.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import orjson

from rigd.config import RigConfig
from rigd.core.records import (
    CycleRecord,
    EndEvent,
    FaultEvent,
    LogEvent,
    SetpointEvent,
    StateEvent,
    StatsRecord,
)
from rigd.recording.histogram import Histogram
from rigd.recording.runsteps import StepSegmenter
from rigd.replay.mcapscan import McapScan, ScanReport

MAX_PLOTTED_STEPS = 12  # steps whose samples are kept for the step panel (all get metrics)
SAMPLES_PER_PLOTTED_STEP = 5000


class Decimated:
    """At most ``cap`` rows: when full, keep every other row and double the stride."""

    def __init__(self, cap: int = 20_000) -> None:
        self.cap, self.stride, self._k = cap, 1, 0
        self.rows: list[tuple[Any, ...]] = []

    def wants(self) -> bool:
        """Whether the next row is kept (each call counts one row offered): the row
        is then handed to :meth:`add`, and a row not kept is never built."""
        self._k += 1
        return self._k >= self.stride

    def add(self, row: tuple[Any, ...]) -> None:
        """A row that :meth:`wants` asked for."""
        self._k = 0
        self.rows.append(row)
        if len(self.rows) >= self.cap:
            self.rows = self.rows[::2]
            self.stride *= 2


@dataclass
class Summary:
    report: ScanReport
    rigd: dict[str, str] = field(default_factory=dict)
    config: RigConfig | None = None
    cycles: int = 0
    t_first: float | None = None
    t_last: float | None = None
    states: list[list[Any]] = field(default_factory=list)  # [state, t_start, t_end]
    faults: list[dict[str, Any]] = field(default_factory=list)
    transitions: list[StateEvent | FaultEvent] = field(default_factory=list)
    end: EndEvent | None = None
    stats: StatsRecord | None = None
    steps: list[dict[str, Any]] = field(default_factory=list)
    disturbances: list[dict[str, Any]] = field(default_factory=list)  # while holding
    late: Histogram = field(default_factory=Histogram)
    age: Histogram = field(default_factory=Histogram)
    over_budget: int = 0
    missed: int = 0
    saturated_s: float = 0.0
    i_clamped_s: float = 0.0
    max_tilt_deg: float = 0.0
    max_angle_deg: float = 0.0
    non_finite: int = 0
    non_monotonic: int = 0
    counts: dict[str, int] = field(default_factory=dict)
    series: Decimated = field(default_factory=Decimated)
    step_series: list[list[tuple[float, float]]] = field(default_factory=list)


class Tap(Protocol):
    """Another reader of the same pass (the page's series): handed each decoded
    cycle record and event after the summary has seen it."""

    def cycle(self, c: CycleRecord) -> None: ...

    def event(self, e: LogEvent) -> None: ...


class Summarizer:
    """Feed it ``(topic, log_time, data)`` in file order; read ``summary`` at the end."""

    def __init__(self, report: ScanReport, tap: Tap | None = None) -> None:
        self.s = Summary(report)
        self._tap = tap
        self._recent: deque[CycleRecord] = deque(maxlen=10)
        self._steps = StepSegmenter()  # the log's own run summary segments the same
        self._series: list[tuple[float, float]] | None = None
        self._period = 0.005
        self._i_limit = math.inf
        self._prev_t: float | None = None
        # Typed by channel: each handler reads its record type's keys (mypy checks them)
        self._handlers: dict[str, Callable[[Any], None]] = {
            "/rigd/cycle": self._cycle,
            "/rigd/event": self._event,
            "/rigd/stats": self._stats,
        }

    def configure(self, metadata: dict[str, dict[str, str]]) -> None:
        self.s.rigd = metadata.get("rigd", {})
        cfg_json = metadata.get("config", {}).get("json")
        if cfg_json:
            self.s.config = RigConfig.model_validate_json(cfg_json)
            self._period = 1.0 / self.s.config.loop.rate_hz
            self._i_limit = self.s.config.control.i_limit

    def feed(self, messages: Iterable[tuple[str, int, bytes]]) -> Summary:
        counts = self.s.counts
        configured = False
        for topic, _, data in messages:
            if not configured:
                self.configure(self.s.report.metadata)  # metadata precedes the chunks
                configured = True
            counts[topic] = counts.get(topic, 0) + 1
            handler = self._handlers.get(topic)
            if handler is not None:
                handler(orjson.loads(data))
        self.s.disturbances = self._steps.close()
        self.s.steps = self._steps.steps
        self._close_state()
        return self.s

    # -- per message ------------------------------------------------------------
    def _cycle(self, c: CycleRecord) -> None:
        # Spelled out, with locals: this runs once a cycle (1.8 M times for an hour's
        # page), and each helper call cost as much as its work.
        s = self.s
        t, state, theta, late = c["t"], c["state"], c["theta"], c["late"]
        s.cycles += 1
        prev = self._prev_t  # the log's time: first and last, times that do not increase
        if prev is None:
            s.t_first, dt = t, 0.0
        else:
            dt = t - prev
            if t <= prev:
                s.non_monotonic += 1
        self._prev_t = s.t_last = t
        states = s.states
        if not states or states[-1][0] != state:
            self._close_state()
            states.append([state, t, t])
        s.late.add(late)  # lateness, missed deadlines, cycles over budget, frame age
        period = self._period
        if late > 0.5 * period:
            s.over_budget += 1
            if late > period:
                s.missed += int(late / period)
        if c["frame_seq"] >= 0:
            s.age.add(c["frame_age"])
        if state == "RUN" or state == "LANDING":
            if theta is None:
                s.non_finite += 1
            if self._saturated(c):
                s.saturated_s += dt
            if self._i_clamped(c):
                s.i_clamped_s += dt
        if theta is not None:
            angle_deg = abs(math.degrees(theta))
            if angle_deg > s.max_angle_deg:
                s.max_angle_deg = angle_deg
            tilt = c["tilt"]
            if tilt is not None:
                tilt_deg = abs(math.degrees(tilt))
                if tilt_deg > s.max_tilt_deg:
                    s.max_tilt_deg = tilt_deg
        self._recent.append(c)
        if self._steps.cycle(c) and theta is not None:
            self._sample(t, theta)
        series = s.series
        if series.wants():
            pid = (c["setpoint"], c["u"], c["p"], c["i"], c["d"], c["ff"])
            series.add((t, theta, *pid, c["frame_age"], late, state))
        if self._tap is not None:
            self._tap.cycle(c)

    def _saturated(self, c: CycleRecord) -> bool:
        """What the PID found; a log from before it was recorded, from the limits."""
        sat = c.get("saturated")
        if sat is None:
            return c["u"] <= 0.0 or c["u"] >= 1.0
        return sat

    def _i_clamped(self, c: CycleRecord) -> bool:
        clamped = c.get("i_clamped")
        if clamped is None:
            i = c["i"]
            return i is not None and abs(i) >= self._i_limit - 1e-12
        return clamped

    def _start_step(self, ev: SetpointEvent) -> None:
        """A new target: a step, if it is one, with its samples kept for the plot."""
        self._series = None
        if not self._steps.setpoint(ev):
            return
        if len(self.s.step_series) < MAX_PLOTTED_STEPS:  # bounded memory on long logs
            self._series = []
            self.s.step_series.append(self._series)
        last = self._recent[-1]
        assert last["theta"] is not None
        self._sample(last["t"], last["theta"])

    def _sample(self, t: float, theta: float) -> None:
        step, series = self._steps.current, self._series
        if step is not None and series is not None and len(series) < SAMPLES_PER_PLOTTED_STEP:
            series.append((t - step.t0, theta))

    def _close_state(self) -> None:
        if self.s.states and self.s.t_last is not None:
            self.s.states[-1][2] = self.s.t_last

    def _event(self, e: LogEvent) -> None:
        if e["kind"] == "state":
            self.s.transitions.append(e)
        elif e["kind"] == "fault":
            self.s.transitions.append(e)
            self.s.faults.append(dict(e, last_cycles=list(self._recent)))
        elif e["kind"] == "setpoint":
            # The event follows the record of the cycle it happened in.
            self._start_step(e)
        elif e["kind"] == "end":
            self.s.end = e
        if self._tap is not None:
            self._tap.event(e)

    def _stats(self, st: StatsRecord) -> None:
        self.s.stats = st


TOPICS = (
    "/rigd/cycle",
    "/rigd/preview",  # counted, for the sanity check of empty channels
    "/rigd/event",
    "/rigd/stats",
    "/rigd/rx",
    "/rigd/tx",
)


def summarize_run(
    parts: Path | Sequence[Path],
    progress: Callable[[int], None] | None = None,
    tap: Tap | None = None,
) -> Summary:
    """One pass over a run's file (or a split run's files, in order), each part
    read and let go in turn; ``tap`` sees every cycle and event on the way."""
    scan = McapScan(parts, TOPICS, progress=progress)
    return Summarizer(scan.report, tap).feed(scan)
