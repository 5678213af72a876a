"""The safety state machine: explicit states, events and one transition table.

The table is the single source of truth (docs/safety.md is written from it, and
a table-driven test walks it). FAULT is latched: no event leaves it; only a
restart of the process does. Any (state, event) pair not in the table leaves the
state unchanged, except that every fault event leads to FAULT from every state.

Before the motor has first been armed in a run, nothing is a fault: what would
be one is a :class:`Refusal` (the pre-arm checks of the flight stacks), which
sends the rig back to WAIT, disarmed, with its reason, and it tries again.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Final

from typing_extensions import TypedDict


class State(StrEnum):
    WAIT = "WAIT"  # disarmed, waiting for valid frames, or refused to arm (and why)
    LOCKED = "LOCKED"  # disarmed, arming refused: an earlier run ended unclean (latch)
    CALIBRATE = "CALIBRATE"  # disarmed, waiting for the beam to be still at rest (M1)
    ARMING = "ARMING"  # ARM with throttle 0 until the device reports armed
    HAND_LIFT = "HAND_LIFT"  # disarmed, the operator lifts the beam by hand (M2)
    LIFT = "LIFT"  # throttle ramp until the lift angle (M2); passes at once if calibrated
    RUN = "RUN"  # closed loop on the setpoint
    LANDING = "LANDING"  # setpoint ramping to rest, then disarm
    DONE = "DONE"  # disarmed after a stop; heartbeat only
    FAULT = "FAULT"  # latched: motor off until the process restarts

    @property
    def armed(self) -> bool:
        return self in _ARMED_STATES


_ARMED_STATES: Final = frozenset({State.ARMING, State.LIFT, State.RUN, State.LANDING})


class Event(StrEnum):
    FRAMES_OK = "frames_ok"
    FRAMES_OK_LOCKED = "frames_ok_locked"  # as FRAMES_OK, with the fault latch set
    STILL = "still"  # M1 captured (motor lift)
    STILL_HAND = "still_hand"  # M1 captured (hand lift)
    ARM_ACK = "arm_ack"  # device reports armed
    LIFTED = "lifted"  # M2 captured and the axis is horizontal
    HAND_LIFTED = "hand_lifted"  # as LIFTED, in hand mode, before the motor is armed
    STOP = "stop"  # signal or end of a bounded run: land
    LANDED = "landed"
    KILL = "kill"  # second signal: disarm at once
    RELEASE = "release"  # free-swing experiment: disarm while holding, keep measuring
    REFUSED = "refused"  # a pre-arm check failed before the first arm: wait, retry


class FaultCode(StrEnum):
    AXIS_TILT = "axis_tilt"
    AXIS_NOT_HORIZONTAL = "axis_not_horizontal"
    AXIS_NOT_SWING = "axis_not_swing"  # the lift's axis is not the one the beam swung about
    LIFT_TIMEOUT = "lift_timeout"
    ARM_TIMEOUT = "arm_timeout"
    OVER_ANGLE = "over_angle"
    STALE = "stale"
    FROZEN = "frozen_sensor"
    INVALID_FRAMES = "invalid_frames"
    LINK_LOST = "link_lost"
    DEVICE_WATCHDOG = "device_watchdog"
    DEVICE_SENSOR = "device_sensor_fault"
    DEVICE_DISARMED = "device_disarmed"
    DEADLINES = "missed_deadlines"
    RATE_MISMATCH = "rate_mismatch"  # the gyro's rate integrated parts from the matrices


@dataclass(frozen=True, slots=True)
class Fault:
    """Why the rig stopped: a code, a human sentence and the values that tripped it."""

    code: FaultCode
    message: str
    values: dict[str, float | int | str] = field(default_factory=dict)

    def as_dict(self) -> FaultInfo:
        """As the log, ``rigd ctl status`` and the CLI's last line show it."""
        return {"code": self.code.value, "message": self.message, "values": self.values}


class RefusalCode(StrEnum):
    """Why a rig that has not armed yet will not: its own reasons, beside which a
    monitor's fault before the first arm becomes a refusal with the fault's code."""

    NO_FRAMES = "no_frames"
    NOT_AT_REST = "not_at_rest"
    IRREGULAR_MOTION = "irregular_motion"
    SWING_TOO_WIDE = "swing_too_wide"
    FRAME_TYPE_CHANGED = "frame_type_changed"
    NO_RATE = "no_rate"
    LATCHED = "latched"


@dataclass(frozen=True, slots=True)
class Refusal:
    """Why the rig stays disarmed before its first arm: a code (a
    :class:`RefusalCode`, or the :class:`FaultCode` of a monitor that tripped), a
    human sentence and the values. It never latches."""

    code: str
    message: str
    values: dict[str, float | int | str] = field(default_factory=dict)

    @classmethod
    def of_fault(cls, fault: Fault) -> Refusal:
        return cls(fault.code.value, fault.message, fault.values)

    def line(self) -> str:
        """One line: the code, the sentence, the values."""
        values = ", ".join(f"{k}={v}" for k, v in self.values.items())
        return f"{self.code}: {self.message}" + (f" ({values})" if values else "")

    def as_dict(self) -> FaultInfo:
        return {"code": self.code, "message": self.message, "values": self.values}


class FaultInfo(TypedDict):
    code: str
    message: str
    values: dict[str, float | int | str]


TRANSITIONS: Final[dict[tuple[State, Event], State]] = {
    (State.WAIT, Event.FRAMES_OK): State.CALIBRATE,
    (State.WAIT, Event.STOP): State.DONE,
    (State.WAIT, Event.KILL): State.DONE,
    # The fault latch of an unclean end: frames are read and logged, never armed.
    (State.WAIT, Event.FRAMES_OK_LOCKED): State.LOCKED,
    (State.LOCKED, Event.STOP): State.DONE,
    (State.LOCKED, Event.KILL): State.DONE,
    (State.CALIBRATE, Event.STILL): State.ARMING,
    (State.CALIBRATE, Event.STILL_HAND): State.HAND_LIFT,
    (State.CALIBRATE, Event.STOP): State.DONE,
    (State.CALIBRATE, Event.KILL): State.DONE,
    # Before the first arm: a failed check waits in WAIT, disarmed, and starts over.
    (State.CALIBRATE, Event.REFUSED): State.WAIT,
    (State.HAND_LIFT, Event.REFUSED): State.WAIT,
    # Motor lift: arm first, then ramp. Hand lift: lift first, then arm.
    (State.ARMING, Event.ARM_ACK): State.LIFT,
    (State.ARMING, Event.STOP): State.DONE,
    (State.ARMING, Event.KILL): State.DONE,
    (State.HAND_LIFT, Event.HAND_LIFTED): State.ARMING,
    (State.HAND_LIFT, Event.STOP): State.DONE,
    (State.HAND_LIFT, Event.KILL): State.DONE,
    (State.LIFT, Event.LIFTED): State.RUN,
    (State.LIFT, Event.STOP): State.LANDING,
    (State.LIFT, Event.KILL): State.DONE,
    (State.RUN, Event.STOP): State.LANDING,
    (State.RUN, Event.KILL): State.DONE,
    (State.RUN, Event.RELEASE): State.DONE,
    (State.LANDING, Event.LANDED): State.DONE,
    (State.LANDING, Event.KILL): State.DONE,
}
"""Every legal non-fault transition. Fault events are handled by :func:`step`."""


def step(state: State, event: Event | Fault) -> State:
    """The pure transition function."""
    if state is State.FAULT:
        return State.FAULT
    if isinstance(event, Fault):
        return State.FAULT
    return TRANSITIONS.get((state, event), state)
