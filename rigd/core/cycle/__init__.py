"""One control cycle: decode → angle → safety → PID → encode.

:class:`ControlCycle` is a pure function of its inputs (the bytes received with
their arrival times, the cycle's time and lateness, and the run's inputs) and of
its own state. It reads no clock and does no I/O, so the daemon, the in-process
simulation and replay all run exactly this code. It is three parts:

- :class:`~rigd.core.cycle.perception.Perception`: decoder, frame tracker,
  calibrator, rate fit, lateness;
- :class:`~rigd.core.cycle.sequencing.Sequencer` and
  :class:`~rigd.core.cycle.monitors.Monitors`: the state machine and what moves it;
- :class:`~rigd.core.cycle.control.Controller`: lift, ramp, feed-forward, PID,
  rest brake.

Outside this package nothing reads those: the cycle publishes a
:class:`CycleSnapshot` (:attr:`ControlCycle.snapshot`) and the log's records.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

from rigd.config import RigConfig
from rigd.core.cycle.control import Controller
from rigd.core.cycle.monitors import Monitors
from rigd.core.cycle.perception import Perception
from rigd.core.cycle.sequencing import Sequencer
from rigd.core.cycle.snapshot import CycleSnapshot
from rigd.core.inputs import CycleInput
from rigd.core.protocol import THROTTLE_FULL, encode_command
from rigd.core.records import CycleRecord, LogEvent, StatsRecord
from rigd.core.safety import Event, Fault, Refusal, State
from rigd.units import NS

__all__ = ["ControlCycle", "CycleOutput", "CycleSnapshot"]


@dataclass(slots=True)
class CycleOutput:
    tx: bytes
    record: CycleRecord
    events: list[LogEvent] = field(default_factory=list)


def _finite(x: float) -> float | None:
    """JSON readers such as Foxglove reject NaN and Infinity: map them to null."""
    return x if math.isfinite(x) else None


class ControlCycle:
    def __init__(self, cfg: RigConfig) -> None:
        self._per = Perception(cfg)
        self._seq = Sequencer(cfg)
        self._ctl = Controller(cfg)
        self._monitors = Monitors(cfg, self._per, self._seq)
        self._tx_seq = 0
        self._cycles = 0
        self._last_t_ns: int | None = None
        self._events: list[LogEvent] = []
        self._last: tuple[CycleInput, bool] | None = None  # the last command's, for record()
        self._snapshot: CycleSnapshot | None = None

    def step(self, inp: CycleInput) -> CycleOutput:
        """One whole cycle: the command, its record and its events."""
        tx, events = self.command(inp)
        return CycleOutput(tx, self.record(), events)

    def command(self, inp: CycleInput) -> tuple[bytes, list[LogEvent]]:
        """The cycle up to its command frame, and the events it raised. Its record
        comes from :meth:`record`, which the daemon calls once the command is sent."""
        per, seq = self._per, self._seq
        dt_s = 0.0 if self._last_t_ns is None else (inp.t_ns - self._last_t_ns) / NS
        self._last_t_ns = inp.t_ns
        per.account_lateness(inp.t_ns, inp.late_ns)
        for arrival_ns in per.frames(inp.rx, self._cycles, self._events):
            seq.observe(per, arrival_ns)
        if seq.state in (State.LIFT, State.HAND_LIFT):
            decided = per.calibration_event(inp.t_ns, self._cycles)
            if decided is not None:
                self._events.append(decided)
        per.fit_rate(inp.t_ns)
        per.lock.expire(inp.t_ns)
        event = self._decide(inp)
        if event is not None and seq.transition(event, inp.t_ns, self._cycles, self._events):
            if event is Event.REFUSED:
                per.restart_calibration()
            calibrated = per.tracker.calibration is not None
            self._ctl.on_enter(seq.state, per.tracker.est, calibrated)
        self._ctl.u, arm = self._throttle(inp, dt_s)
        tx = encode_command(self._tx_seq, round(self._ctl.u * THROTTLE_FULL), arm)
        self._tx_seq = (self._tx_seq + 1) & 0xFF
        self._cycles += 1
        self._last = (inp, arm)
        self._snapshot = None
        events, self._events = self._events, []
        return tx, events

    def _decide(self, inp: CycleInput) -> Event | Fault | None:
        """This cycle's event: a monitor's, else the sequence's. Before the first arm
        a fault is a refusal: wait disarmed, say why, start over; nothing latches."""
        seq, per = self._seq, self._per
        found = self._monitors.check(inp, self._ctl.u)
        event: Event | Fault | Refusal | None = found
        if found is None:
            landed = seq.state is State.LANDING and self._landed(inp.t_ns)
            event = seq.next_event(inp.run, per, landed)
        if isinstance(event, Fault) and not seq.armed_once:
            event = Refusal.of_fault(event)
        if isinstance(event, Refusal):
            return seq.refuse(event, inp.t_ns, self._cycles, self._events)
        if event is None and seq.state is State.CALIBRATE:
            seq.calibrating(per, inp.t_ns, self._cycles, self._events)
        return event

    def _landed(self, t_ns: int) -> bool:
        """LANDING is over: timed out, or down below ``landing.done_deg``."""
        seq, per, ctl = self._seq, self._per, self._ctl
        if seq.landing_timed_out(t_ns):
            return True
        done_deg = seq.cfg.landing.done_deg
        if per.tracker.calibration is None:
            return ctl.u <= 0.0 and math.degrees(per.lift_angle()) < done_deg
        return ctl.ramp.value <= 0.0 and math.degrees(per.tracker.est.theta) < done_deg

    def _throttle(self, inp: CycleInput, dt_s: float) -> tuple[float, bool]:
        st, ctl = self._seq.state, self._ctl
        in_state_s = (inp.t_ns - self._seq.state_since_ns) / NS
        if st is State.ARMING:
            return 0.0, True
        if st is State.LIFT:
            return ctl.lift(in_state_s), True
        if st is State.LANDING and self._per.tracker.calibration is None:
            return ctl.unwind(dt_s), True
        if st in (State.RUN, State.LANDING):
            target, rest, event = ctl.aim(
                inp.run, st is State.RUN, in_state_s, inp.t_ns, self._cycles
            )
            if event is not None:
                self._events.append(event)
            return ctl.fly(target, rest, self._per.tracker.est, inp.t_ns, dt_s), True
        return 0.0, False

    @property
    def snapshot(self) -> CycleSnapshot:
        """The rig as of the last cycle, made when first asked for after it."""
        if self._snapshot is None:
            self._snapshot = self._make_snapshot()
        return self._snapshot

    def _make_snapshot(self) -> CycleSnapshot:
        per, seq, tracker = self._per, self._seq, self._per.tracker
        est = tracker.est
        flying = seq.state in (State.RUN, State.LANDING)
        t_ns = 0 if self._last_t_ns is None else self._last_t_ns
        return CycleSnapshot(
            t_ns=t_ns,
            cycles=self._cycles,
            state=seq.state,
            fault=seq.fault,
            u=self._ctl.u,
            theta_rad=est.theta,
            target_rad=self._ctl.target if flying else None,
            has_frame=est.rows is not None,
            frame_arrival_ns=est.arrival_ns,
            frame_age_ns=tracker.age_ns(t_ns),
            valid_frames=tracker.valid_frames,
            invalid_frames=tracker.invalid_frames,
            missed_deadlines=per.missed_deadlines,
            late_streak=per.late_streak,
            armed_once=seq.armed_once,
            refusal=seq.refusal,  # cleared at ARMING, and never set after it
            last_refusal=seq.last_refusal,
            lock=per.lock.view(),
        )

    def counters(self, t_ns: int) -> StatsRecord:
        """The link's counters (the decoder's, the frames'), for the 1 Hz stats."""
        per = self._per
        dec = asdict(per.decoder.stats)
        dec["by_type"] = {str(k): v for k, v in dec["by_type"].items()}
        return {
            "t": t_ns / NS,
            "cycles": self._cycles,
            "missed_deadlines": per.missed_deadlines,
            "valid_frames": per.tracker.valid_frames,
            "invalid_frames": per.tracker.invalid_frames,
            "decoder": dec,
            "lock": per.lock.stats(),
        }

    def record(self) -> CycleRecord:
        """The record of the last :meth:`command`: what it saw, what it decided."""
        assert self._last is not None, "record() before any command()"
        inp, arm = self._last
        return self._record(inp, arm)

    def disarm_frame(self) -> bytes:
        """A command with throttle 0 and ARM clear, for shutdown paths."""
        frame = encode_command(self._tx_seq, 0, False)
        self._tx_seq = (self._tx_seq + 1) & 0xFF
        return frame

    def _record(self, inp: CycleInput, arm: bool) -> CycleRecord:
        est, terms, ctl = self._per.tracker.est, self._ctl.terms, self._ctl
        setpoint: float | None
        error: float | None
        p: float | None
        i: float | None
        d: float | None
        ff: float | None
        saturated: bool | None
        i_clamped: bool | None
        if terms is not None and self._seq.state in (State.RUN, State.LANDING):
            setpoint, error, p, i, d, ff = (
                ctl.setpoint,
                terms.error,
                terms.p,
                terms.i,
                terms.d,
                terms.ff,
            )
            saturated, i_clamped = terms.saturated, terms.i_clamped
        else:
            setpoint = error = p = i = d = ff = saturated = i_clamped = None
        record: CycleRecord = {
            "t": inp.t_ns / NS,
            "frame_seq": est.seq,
            "frame_us": est.t_us,  # the MCU's clock (uint32 µs): immune to host stalls
            "frame_age": self._per.tracker.age_ns(inp.t_ns) / NS,
            "theta": _finite(est.theta),
            "omega": _finite(est.omega),
            "tilt": _finite(est.tilt),
            "setpoint": setpoint,
            "error": error,
            "p": p,
            "i": i,
            "d": d,
            "ff": ff,
            # What the PID found, so that replay need not guess it from the limits
            "saturated": saturated,
            "i_clamped": i_clamped,
            "u": ctl.u,
            "arm": arm,
            "state": self._seq.state.value,
            "late": inp.late_ns / NS,
        }
        if est.gyro:  # the gyro flown: what the matrices alone said, beside it
            record["theta_matrix"] = _finite(est.theta_matrix)
            record["omega_fit"] = _finite(est.omega_fit)
        if ctl.omega_ref is not None and setpoint is not None:
            record["omega_ref"] = ctl.omega_ref  # the trajectory mode's (setpoint: θ_ref)
        return record
