"""What the cycle publishes after each step: the one view the rest of rigd reads."""

from __future__ import annotations

from typing import NamedTuple

from rigd.core.framelock import LockView
from rigd.core.safety import Fault, Refusal, State


class CycleSnapshot(NamedTuple):
    """The rig as of the end of the last cycle (``cycles`` of them so far).

    Immutable, and a tuple because it is made once per cycle: a frozen dataclass
    took 4 µs to build here, a tenth of the cycle's work, a tuple 1 µs.

    The supervisor, ``rigd ctl``, the runner's counters, the loops and the CLI
    read this and never the cycle's parts, so that those can change freely."""

    t_ns: int  # the last cycle's time (0 before any)
    cycles: int
    state: State
    fault: Fault | None  # the fault that latched, once there is one
    u: float  # the throttle commanded, 0..1
    theta_rad: float  # NaN until the axis is known
    target_rad: float | None  # where the setpoint's ramp heads (None before RUN)
    has_frame: bool  # an orientation frame has arrived
    frame_arrival_ns: int  # the latest one's
    frame_age_ns: int  # at the cycle's time, less host stalls
    valid_frames: int
    invalid_frames: int
    missed_deadlines: int
    late_streak: int  # consecutive cycles that began more than a period late
    armed_once: bool  # the motor has been armed in this run: faults latch from then on
    refusal: Refusal | None  # before the first arm: the reason not to arm now
    last_refusal: Refusal | None  # the latest reason there was (a run that never armed)
    lock: LockView  # the frames' clock: period, expected next arrival, lock state

    @property
    def waiting(self) -> Refusal | None:
        """Why the rig waits disarmed now (None when it does not, or has no reason)."""
        return self.refusal if self.state in _WAITING else None


_WAITING = frozenset({State.WAIT, State.LOCKED, State.CALIBRATE, State.HAND_LIFT})
