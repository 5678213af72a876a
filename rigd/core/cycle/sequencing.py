"""The run's sequence: which state the rig is in, and what moves it on.

The state machine itself is :mod:`rigd.core.safety` (a table); here is what
feeds it each cycle, in priority order: a fault the monitors found, a fault
found while decoding, a stop, a release, what the frames showed (first frame,
at rest, lifted), the device's arming acknowledgement, the landing's end.

Until the motor is first armed (ARMING), a fault is a refusal instead: the rig
goes back to WAIT, disarmed, keeps the reason, logs it when it changes, and
starts over when the checks pass.
"""

from __future__ import annotations

import math

from rigd.config import RigConfig
from rigd.core.cycle.perception import Perception
from rigd.core.estimator import AxisResult
from rigd.core.inputs import STOP_KILL, STOP_LAND, RunInputs
from rigd.core.records import LogEvent
from rigd.core.safety import Event, Fault, FaultCode, Refusal, RefusalCode, State, step
from rigd.units import NS


class Sequencer:
    def __init__(self, cfg: RigConfig) -> None:
        self.cfg = cfg
        self.state = State.WAIT
        self.state_since_ns = 0
        self.fault: Fault | None = None
        self.armed_once = False  # ARMING was entered in this run: from then on, faults latch
        self.refusal: Refusal | None = None  # the reason not to arm now (None: none)
        self.last_refusal: Refusal | None = None  # the latest there was, kept to the end
        # What a frame showed, waiting for the cycle's decision (the first per cycle)
        self._pending: Event | Fault | None = None
        self._latch_cause = ""  # the fault latch's, once LOCKED

    def observe(self, per: Perception, arrival_ns: int) -> None:
        """A valid frame arrived: what it means in this state."""
        if self._pending is not None:
            return
        st = self.state
        if st is State.WAIT:
            self._pending = Event.FRAMES_OK
        elif st is State.CALIBRATE and per.still(arrival_ns):
            hand = self.cfg.calibration.mode == "hand"
            self._pending = Event.STILL_HAND if hand else Event.STILL
        elif st in (State.LIFT, State.HAND_LIFT):
            res = per.lift()
            if res is not None and not res.ok:
                self._pending = self._axis_fault(res)

    def _axis_fault(self, res: AxisResult) -> Fault:
        cal, tol = self.cfg.calibration, self.cfg.calibration.axis_tol_deg
        tilt_deg = round(math.degrees(res.calibration.axis_tilt_rad), 3)
        if tilt_deg > tol or res.off_swing_deg is None:
            return Fault(
                FaultCode.AXIS_NOT_HORIZONTAL,
                "bearing axis is not horizontal: the stand is mounted wrong",
                {"axis_tilt_deg": tilt_deg, "tolerance_deg": tol},
            )
        return Fault(
            FaultCode.AXIS_NOT_SWING,
            "the lift turned the beam about another axis than the one it swung about",
            {"off_swing_deg": round(res.off_swing_deg, 3), "tolerance_deg": cal.swing_axis_tol_deg},
        )

    def next_event(self, run: RunInputs, per: Perception, landed: bool) -> Event | Fault | None:
        """This cycle's event when no monitor tripped (``landed``: the landing is over)."""
        pending, self._pending = self._pending, None
        if isinstance(pending, Fault):  # a fault found while decoding outranks a stop
            return pending
        if run.stop >= STOP_KILL:
            return Event.KILL
        if run.stop >= STOP_LAND and self.state is not State.LANDING:
            return Event.STOP
        if run.release and self.state is State.RUN:
            return Event.RELEASE
        if pending is Event.FRAMES_OK and run.locked:
            self._latch_cause = run.locked
            return Event.FRAMES_OK_LOCKED
        if pending is not None:
            return pending
        st, calibrated = self.state, per.tracker.calibration is not None
        if st is State.ARMING and per.armed_since(self.state_since_ns):
            return Event.ARM_ACK
        if st is State.LIFT and calibrated:
            return Event.LIFTED
        if st is State.HAND_LIFT and calibrated:
            return Event.HAND_LIFTED
        if st is State.LANDING and landed:
            return Event.LANDED
        return None

    def refuse(
        self, refusal: Refusal, t_ns: int, cycle_index: int, events: list[LogEvent]
    ) -> Event:
        """A check failed before the first arm: the event that waits, and the reason."""
        self._pending = None  # what the frames showed is void: the rig starts over
        self.note(refusal, t_ns, cycle_index, events)
        return Event.REFUSED

    def note(
        self, refusal: Refusal | None, t_ns: int, cycle_index: int, events: list[LogEvent]
    ) -> None:
        """The reason not to arm now (None: none); logged when its code changes."""
        old = self.refusal
        if refusal is None and old is None:
            return
        if (old.code if old else "") != (refusal.code if refusal else ""):
            shown = refusal or Refusal("", "the checks pass")
            events.append(
                {
                    "t": t_ns / NS,
                    "kind": "prearm",
                    "cycle": cycle_index,
                    "state": self.state.value,
                    **shown.as_dict(),
                }
            )
        self.refusal = refusal
        if refusal is not None:
            self.last_refusal = refusal

    def calibrating(
        self, per: Perception, t_ns: int, cycle_index: int, events: list[LogEvent]
    ) -> None:
        """In CALIBRATE past ``still_timeout_s`` without a rest pose: say why."""
        in_state_s = (t_ns - self.state_since_ns) / NS
        if in_state_s <= self.cfg.calibration.still_timeout_s:
            return
        why = per.calibrator.rest.refusal or Refusal(
            RefusalCode.NOT_AT_REST,
            "the beam is not still",
            {"tolerance_deg": self.cfg.calibration.still_tol_deg},
        )
        self.note(why, t_ns, cycle_index, events)

    def landing_timed_out(self, t_ns: int) -> bool:
        return t_ns - self.state_since_ns > self.cfg.landing.timeout_s * NS

    def transition(
        self, event: Event | Fault, t_ns: int, cycle_index: int, events: list[LogEvent]
    ) -> bool:
        """Apply the event; true (and the change in ``events``) when the state changed."""
        new = step(self.state, event)
        if new is self.state:
            return False
        if isinstance(event, Fault):
            self.fault = event
            events.append(
                {
                    "t": t_ns / NS,
                    "kind": "fault",
                    "cycle": cycle_index,
                    "from": self.state.value,
                    "to": new.value,
                    **event.as_dict(),
                }
            )
        else:
            events.append(
                {
                    "t": t_ns / NS,
                    "kind": "state",
                    "cycle": cycle_index,
                    "from": self.state.value,
                    "to": new.value,
                    "event": event.value,
                }
            )
        if new is State.ARMING:
            self.armed_once = True
            self.note(None, t_ns, cycle_index, events)
        elif new is State.CALIBRATE:
            self.note(None, t_ns, cycle_index, events)  # the frames are good again
        elif new is State.LOCKED:
            why = "an earlier run ended unclean: `rigd clear-fault`, then restart"
            latched = Refusal(RefusalCode.LATCHED, why, {"cause": self._latch_cause})
            self.note(latched, t_ns, cycle_index, events)
        self.state, self.state_since_ns = new, t_ns
        return True
