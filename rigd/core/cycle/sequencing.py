"""The run's sequence: which state the rig is in, and what moves it on.

The state machine itself is :mod:`rigd.core.safety` (a table); here is what
feeds it each cycle, in priority order: a fault the monitors found, a fault
found while decoding, a stop, a release, what the frames showed (first frame,
at rest, lifted), the device's arming acknowledgement, the landing's end.
"""

from __future__ import annotations

import math

from rigd.config import RigConfig
from rigd.core.cycle.perception import Perception
from rigd.core.inputs import STOP_KILL, STOP_LAND, RunInputs
from rigd.core.records import LogEvent
from rigd.core.safety import Event, Fault, FaultCode, State, step
from rigd.units import NS


class Sequencer:
    def __init__(self, cfg: RigConfig) -> None:
        self.cfg = cfg
        self.state = State.WAIT
        self.state_since_ns = 0
        self.fault: Fault | None = None
        # What a frame showed, waiting for the cycle's decision (the first per cycle)
        self._pending: Event | Fault | None = None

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
                self._pending = Fault(
                    FaultCode.AXIS_NOT_HORIZONTAL,
                    "bearing axis is not horizontal: the stand is mounted wrong",
                    {
                        "axis_tilt_deg": round(math.degrees(res.calibration.axis_tilt_rad), 3),
                        "tolerance_deg": self.cfg.calibration.axis_tol_deg,
                    },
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
        self.state, self.state_since_ns = new, t_ns
        return True
