"""One control cycle: decode → angle → safety → PID → encode.

:class:`ControlCycle` is a pure function of its inputs (the bytes received with
their arrival times, the cycle's time and lateness, link state and stop
requests) and of its own state. It reads no clock and does no I/O, so the
daemon, the in-process simulation and replay all run exactly this code.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from rigd.config import RigConfig
from rigd.core.estimator import NS, Calibrator, FrameTracker, slope
from rigd.core.inputs import STOP_KILL, STOP_LAND, CycleInput
from rigd.core.monitors import check_faults
from rigd.core.pid import Pid, PidGains, PidTerms
from rigd.core.protocol import THROTTLE_FULL, Decoder, Orientation, Status, encode_command
from rigd.core.restbrake import RestBrake
from rigd.core.safety import Event, Fault, FaultCode, State, step
from rigd.core.setpoint import Ramp, SetpointProfile

_CALIBRATING = frozenset({State.CALIBRATE, State.LIFT, State.HAND_LIFT})


@dataclass(slots=True)
class CycleOutput:
    tx: bytes
    record: dict[str, Any]
    events: list[dict[str, Any]] = field(default_factory=list)


def _finite(x: float) -> float | None:
    """JSON readers such as Foxglove reject NaN and Infinity: map them to null."""
    return x if math.isfinite(x) else None


class ControlCycle:
    def __init__(self, cfg: RigConfig) -> None:
        self.cfg = cfg
        c = cfg.control
        self.period_ns = round(NS / cfg.loop.rate_hz)
        self.decoder = Decoder()
        self.tracker = FrameTracker(cfg.safety)
        # The rate (the D term's, and the logged omega): a least-squares slope through
        # the angle as each cycle saw it, not through the frames. Differencing two
        # ORIENT8 frames would turn one quantisation step into ±1.6 rad/s at 200 Hz,
        # hence a fit. Fitted over frames, a lost frame changed the fit's weights and
        # the rate's noise reached low frequencies, where the beam follows it (1 %
        # corrupted bytes made the hold 3× worse). Over cycles the fit is one fixed
        # filter whose integral is the angle's change, lost frame or not.
        self._cycle_angles: deque[tuple[float, float]] = deque(maxlen=c.rate_window_frames)
        self.calibrator = Calibrator(cfg.calibration)
        self.pid = Pid(
            PidGains(c.kp, c.ki, c.kd, c.d_filter_hz, c.i_limit, i_band=math.radians(c.i_band_deg))
        )
        self.profile = SetpointProfile(c.setpoint_deg, c.profile)
        # The throttle that holds 90°: the model's when there is one, else ks.
        model = cfg.model
        self._hover_gain = c.ks
        if model is not None:
            self._hover_gain = (
                model.mass_kg * model.g_m_s2 * model.l_m_m / (model.f_max_n * model.l_t_m)
            )
        self.rest_brake = RestBrake(self._hover_gain, cfg.loop.rate_hz)
        self._setpoint_rate = math.radians(c.setpoint_rate_deg_s)
        self.ramp = Ramp(self._setpoint_rate)
        self.state = State.WAIT
        self.state_since_ns = 0
        self.fault: Fault | None = None
        self.status: Status | None = None
        self.status_ns = -1
        self.seq = 0
        self.u = 0.0
        self.terms: PidTerms | None = None
        self.cycles = 0
        self.target: float | None = None  # the setpoint the ramp is heading for (rad)
        self.missed_deadlines = 0
        self.late_streak = 0
        self.last_t_ns: int | None = None
        self._events: list[dict[str, Any]] = []
        self._pending: Event | Fault | None = None
        self._frame_type: str = cfg.serial.frame_type
        self._last: tuple[CycleInput, bool] | None = None  # the last command's, for record()

    # -- inputs ---------------------------------------------------------------
    def _take_frames(self, rx: Sequence[tuple[int, bytes]]) -> None:
        for arrival_ns, chunk in rx:
            for frame in self.decoder.feed(chunk):
                if isinstance(frame, Orientation):
                    self._on_orientation(frame, arrival_ns)
                elif isinstance(frame, Status):
                    self.status, self.status_ns = frame, arrival_ns

    def _on_orientation(self, frame: Orientation, arrival_ns: int) -> None:
        if self.tracker.valid_frames == 0 and frame.frame_type.name.lower() != self._frame_type:
            self._events.append(
                {
                    "t": arrival_ns / NS,
                    "kind": "notice",
                    "cycle": self.cycles,
                    "message": f"device sends {frame.frame_type.name}, "
                    f"config says {self._frame_type.upper()}",
                }
            )
            self._frame_type = frame.frame_type.name.lower()
        if not self.tracker.feed(frame, arrival_ns) or self._pending is not None:
            return
        st = self.state
        if st is State.WAIT:
            self._pending = Event.FRAMES_OK
            return
        if st not in _CALIBRATING:
            return  # the angle is all the other states need, and feed updated it
        m = self.tracker.est.matrix
        assert m is not None
        if st is State.CALIBRATE and self.calibrator.feed_still(arrival_ns, m):
            hand = self.cfg.calibration.mode == "hand"
            self._pending = Event.STILL_HAND if hand else Event.STILL
        elif st in (State.LIFT, State.HAND_LIFT):
            res = self.calibrator.feed_lift(m)
            if res is None:
                return
            if not res.ok:
                self._pending = Fault(
                    FaultCode.AXIS_NOT_HORIZONTAL,
                    "bearing axis is not horizontal: the stand is mounted wrong",
                    {
                        "axis_tilt_deg": round(math.degrees(res.calibration.axis_tilt_rad), 3),
                        "tolerance_deg": self.cfg.calibration.axis_tol_deg,
                    },
                )
                return
            self.tracker.set_calibration(res.calibration)

    def _account_lateness(self, t_ns: int, late_ns: int) -> None:
        if late_ns > self.period_ns:
            self.missed_deadlines += late_ns // self.period_ns
            self.late_streak += 1
            # The host itself was not running: do not count that against the frames.
            self.tracker.note_stall(t_ns - late_ns, t_ns)
        else:
            self.late_streak = 0

    # -- state ----------------------------------------------------------------
    def _progress(self, inp: CycleInput) -> Event | Fault | None:
        pending, self._pending = self._pending, None
        if isinstance(pending, Fault):  # a fault found while decoding outranks a stop
            return pending
        if inp.run.stop >= STOP_KILL:
            return Event.KILL
        if inp.run.stop >= STOP_LAND and self.state is not State.LANDING:
            return Event.STOP
        if inp.run.release and self.state is State.RUN:
            return Event.RELEASE
        if pending is Event.FRAMES_OK and inp.run.locked:
            return Event.FRAMES_OK_LOCKED
        if pending is not None:
            return pending
        st, cal = self.state, self.tracker.calibration
        if st is State.ARMING and self._arm_acknowledged():
            return Event.ARM_ACK
        if st is State.LIFT and cal is not None:
            return Event.LIFTED
        if st is State.HAND_LIFT and cal is not None:
            return Event.HAND_LIFTED
        if st is State.LANDING and self._landed(inp.t_ns):
            return Event.LANDED
        return None

    def _arm_acknowledged(self) -> bool:
        """A STATUS that arrived since ARMING began reports the motor armed."""
        s = self.status
        return s is not None and s.armed and self.status_ns >= self.state_since_ns

    def _landed(self, t_ns: int) -> bool:
        land = self.cfg.landing
        if t_ns - self.state_since_ns > land.timeout_s * NS:
            return True
        est = self.tracker.est
        if self.tracker.calibration is None:
            angle = self.calibrator.lift_angle(est.matrix) if est.matrix is not None else 0.0
            return self.u <= 0.0 and math.degrees(angle) < land.done_deg
        return self.ramp.value <= 0.0 and math.degrees(est.theta) < land.done_deg

    def _transition(self, event: Event | Fault, t_ns: int) -> None:
        new = step(self.state, event)
        if new is self.state:
            return
        record: dict[str, Any] = {
            "t": t_ns / NS,
            "kind": "state",
            "cycle": self.cycles,
            "from": self.state.value,
            "to": new.value,
        }
        if isinstance(event, Fault):
            self.fault = event
            record.update(
                kind="fault", code=event.code.value, message=event.message, values=event.values
            )
        else:
            record["event"] = event.value
        self._events.append(record)
        self.state, self.state_since_ns = new, t_ns
        self._on_enter(new)

    def _on_enter(self, st: State) -> None:
        est = self.tracker.est
        if st is State.RUN:
            self.ramp.reset(est.theta)
            ff = self._feed_forward(est.theta)
            self.pid.seed(self.u, est.theta, est.theta, est.omega, ff)
        elif st is State.LANDING:
            self.ramp.rate = math.radians(self.cfg.landing.rate_deg_s)
            if self.tracker.calibration is not None and self.terms is None:
                # Stopped straight out of the lift: land from where the beam is.
                ff = self._feed_forward(est.theta)
                self.ramp.reset(est.theta)
                self.pid.seed(self.u, est.theta, est.theta, est.omega, ff)

    # -- control --------------------------------------------------------------
    def _feed_forward(self, setpoint: float) -> float:
        return self._hover_gain * math.sin(setpoint)

    def _throttle(self, inp: CycleInput, dt_s: float) -> tuple[float, bool]:
        t_ns = inp.t_ns
        st = self.state
        if st is State.ARMING:
            return 0.0, True
        if st is State.LIFT:
            cal = self.cfg.calibration
            t_lift = (t_ns - self.state_since_ns) / NS
            return min(cal.lift_cap, cal.lift_ramp_per_s * t_lift), True
        if st is State.LANDING and self.tracker.calibration is None:
            return max(0.0, self.u - self.cfg.calibration.lift_ramp_per_s * dt_s), True
        if st in (State.RUN, State.LANDING):
            return self._control(inp, st is State.RUN, dt_s), True
        return 0.0, False

    def _control(self, inp: CycleInput, running: bool, dt_s: float) -> float:
        """RUN and LANDING: ramp toward the target (0° when landing or resting),
        then the PID, or resting, the rest brake."""
        t_ns = inp.t_ns
        rest = running and inp.run.rest
        target = 0.0
        if running and not rest:
            t_run = (t_ns - self.state_since_ns) / NS
            target = (
                self.profile.target(t_run) if inp.run.target_rad is None else inp.run.target_rad
            )
            rate = inp.run.target_rate_rad_s
            self.ramp.rate = self._setpoint_rate if rate is None else rate
        if target != self.target:
            # Replay measures each step against the commanded final value.
            self.target = target
            self._events.append(
                {
                    "t": t_ns / NS,
                    "kind": "setpoint",
                    "cycle": self.cycles,
                    "target": target,
                    "from": self.ramp.value,
                }
            )
        sp = self.ramp.step(target, dt_s)
        est = self.tracker.est
        ff = self._feed_forward(sp)
        # Resting, the PID runs with a ceiling of 0, which holds its integrator at
        # zero at 0° (no feed-forward there), so that the hand-back is bumpless.
        self.terms = self.pid.update(sp, est.theta, est.omega, ff, dt_s, 0.0 if rest else None)
        if rest:
            return self.rest_brake.update(t_ns / NS, est.theta)
        self.rest_brake.reset()
        return self.terms.u

    def step(self, inp: CycleInput) -> CycleOutput:
        """One whole cycle: the command, its record and its events."""
        tx, events = self.command(inp)
        return CycleOutput(tx, self.record(), events)

    def command(self, inp: CycleInput) -> tuple[bytes, list[dict[str, Any]]]:
        """The cycle up to its command frame, and the events it raised. Its record
        comes from :meth:`record`, which the daemon calls once the command is sent."""
        dt_s = 0.0 if self.last_t_ns is None else (inp.t_ns - self.last_t_ns) / NS
        self.last_t_ns = inp.t_ns
        self._account_lateness(inp.t_ns, inp.late_ns)
        self._take_frames(inp.rx)
        est = self.tracker.est
        if self.tracker.calibration is not None and math.isfinite(est.theta):
            self._cycle_angles.append((inp.t_ns / NS, est.theta))
            est.omega = slope(self._cycle_angles)
        fault = check_faults(self, inp)
        if fault is not None:
            self._transition(fault, inp.t_ns)
        else:
            event = self._progress(inp)
            if event is not None:
                self._transition(event, inp.t_ns)
        self.u, arm = self._throttle(inp, dt_s)
        throttle = round(self.u * THROTTLE_FULL)
        tx = encode_command(self.seq, throttle, arm)
        self.seq = (self.seq + 1) & 0xFF
        self.cycles += 1
        self._last = (inp, arm)
        events, self._events = self._events, []
        return tx, events

    def record(self) -> dict[str, Any]:
        """The record of the last :meth:`command`: what it saw, what it decided."""
        assert self._last is not None, "record() before any command()"
        inp, arm = self._last
        return self._record(inp, arm)

    def disarm_frame(self) -> bytes:
        """A command with throttle 0 and ARM clear, for shutdown paths."""
        frame = encode_command(self.seq, 0, False)
        self.seq = (self.seq + 1) & 0xFF
        return frame

    def _record(self, inp: CycleInput, arm: bool) -> dict[str, Any]:
        est, terms = self.tracker.est, self.terms
        setpoint: float | None
        error: float | None
        p: float | None
        i: float | None
        d: float | None
        ff: float | None
        if terms is not None and self.state in (State.RUN, State.LANDING):
            setpoint, error, p, i, d, ff = (
                self.ramp.value,
                terms.error,
                terms.p,
                terms.i,
                terms.d,
                terms.ff,
            )
        else:
            setpoint = error = p = i = d = ff = None
        return {
            "t": inp.t_ns / NS,
            "frame_seq": est.seq,
            "frame_us": est.t_us,  # the MCU's clock (uint32 µs): immune to host stalls
            "frame_age": self.tracker.age_ns(inp.t_ns) / NS,
            "theta": _finite(est.theta),
            "omega": _finite(est.omega),
            "tilt": _finite(est.tilt),
            "setpoint": setpoint,
            "error": error,
            "p": p,
            "i": i,
            "d": d,
            "ff": ff,
            "u": self.u,
            "arm": arm,
            "state": self.state.value,
            "late": inp.late_ns / NS,
        }
