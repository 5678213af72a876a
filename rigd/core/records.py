"""What the log holds: one definition per record and per event kind.

The cycle builds :class:`CycleRecord`, the cycle and the runner build the
events, the MCAP file's JSON schemas are generated from these types
(:mod:`rigd.recording.schemas`), and replay, the experiments and the loops read
them typed, so that mypy checks every key on both sides. At run time they are
plain dicts (TypedDict): nothing is copied or validated on the control path.

The ``input`` and ``ctl`` events carry a model's fields beside their header: the
run's inputs (:class:`rigd.core.inputs.RunInputs`) and the operator's request
(:mod:`rigd.service.ctl_requests`); their schemas are merged from those models,
so their fields are written once, there.
"""

from __future__ import annotations

import typing
from typing import (
    Annotated,
    Literal,
    NotRequired,  # pydantic reads these from here before 3.12
)

from pydantic import Field
from typing_extensions import TypedDict

Seconds = Annotated[float, Field(description="s")]
Radians = Annotated[float | None, Field(description="rad (null: no value this cycle)")]
PidTerm = Annotated[float | None, Field(description="throttle, 0…1 of full (null: no PID)")]


class CycleRecord(TypedDict):
    """One control cycle: what it saw and what it decided (channel ``/rigd/cycle``)."""

    t: Annotated[float, Field(description="s since start")]
    frame_seq: Annotated[int, Field(description="the latest valid frame's sequence, -1 before")]
    frame_us: Annotated[int, Field(description="MCU time of the frame, µs (uint32)")]
    frame_age: Annotated[float, Field(description="s, less host stalls")]
    theta: Radians
    omega: Annotated[
        float | None, Field(description="rad/s: the fit's, or the gyro's about the axis")
    ]
    theta_matrix: NotRequired[
        Annotated[
            float | None,
            Field(description="rad: the matrix's own angle, where theta is fused with the gyro"),
        ]
    ]
    omega_fit: NotRequired[
        Annotated[
            float | None, Field(description="rad/s: the fit's rate, where omega is the gyro's")
        ]
    ]
    tilt: Annotated[float | None, Field(description="axis vs horizontal, rad")]
    setpoint: Annotated[
        float | None,
        Field(description="rad: what the PID steers to, the ramp or the trajectory's reference"),
    ]
    omega_ref: NotRequired[
        Annotated[float, Field(description="rad/s: the trajectory's reference rate, lagged as ω")]
    ]
    error: Radians
    p: PidTerm
    i: PidTerm
    d: PidTerm
    ff: PidTerm
    saturated: Annotated[
        bool | None, Field(description="the PID's sum was outside the output range")
    ]
    i_clamped: Annotated[bool | None, Field(description="the integrator sat at its limit")]
    u: Annotated[float, Field(description="throttle 0…1")]
    arm: bool
    state: str
    late: Annotated[float, Field(description="s behind the deadline")]


class PreviewRecord(CycleRecord):
    """The whole run at a viewer's rate (channel ``/rigd/preview``, one per 20 ms of
    cycles): the window's last cycle, and the extremes of the window's cycles, so
    that a plot of an hour keeps every spike that the full-rate channel has."""

    cycles: Annotated[int, Field(description="cycles in the window")]
    theta_min: Annotated[float | None, Field(description="rad, over the window")]
    theta_max: Annotated[float | None, Field(description="rad, over the window")]
    u_min: Annotated[float, Field(description="throttle, over the window")]
    u_max: Annotated[float, Field(description="throttle, over the window")]
    frame_age_max: Annotated[float, Field(description="s, over the window")]
    late_max: Annotated[float, Field(description="s, over the window")]


# The event kinds (channel /rigd/event). "from" is a keyword, hence the functional form.
StateEvent = TypedDict(
    "StateEvent",
    {"t": float, "kind": Literal["state"], "cycle": int, "from": str, "to": str, "event": str},
)
FaultEvent = TypedDict(
    "FaultEvent",
    {
        "t": float,
        "kind": Literal["fault"],
        "cycle": int,
        "from": str,
        "to": str,
        "code": str,
        "message": str,
        "values": dict[str, float | int | str],
    },
)


class PrearmEvent(TypedDict):
    """Why the rig, not yet armed in this run, will not arm: each time the reason's
    code changes ("" once the checks pass again). Never a fault: nothing latches."""

    t: float
    kind: Literal["prearm"]
    cycle: int
    state: str
    code: str
    message: str
    values: dict[str, float | int | str]


class CalibrationEvent(TypedDict):
    """The axis calibration, once the lift has decided it: the rest pose it came from
    (still, or the mean over whole periods of a swing) and the axis."""

    t: float
    kind: Literal["calibration"]
    cycle: int
    rest_up: Annotated[list[float], Field(description="up at rest, sensor coordinates")]
    axis_sensor: Annotated[list[float], Field(description="the bearing axis, sensor coordinates")]
    axis_tilt_deg: float
    lift_deg: float
    swing_deg: Annotated[float | None, Field(description="the swing at rest (null: still)")]
    swing_period_s: float | None
    off_swing_deg: Annotated[float | None, Field(description="lift's axis vs the swing's")]


class NoticeEvent(TypedDict):
    t: float
    kind: Literal["notice"]
    cycle: int
    message: str


SetpointEvent = TypedDict(
    "SetpointEvent",
    {"t": float, "kind": Literal["setpoint"], "cycle": int, "target": float, "from": float},
)


class InputEvent(TypedDict):
    """The header; the fields of :class:`~rigd.core.inputs.RunInputs` follow it."""

    t: float
    kind: Literal["input"]
    cycle: int


class LateEvent(TypedDict):
    t: float
    kind: Literal["late"]
    cycle: int
    late_ns: Annotated[int, Field(description="exact lateness of a late cycle, ns")]


class EndEvent(TypedDict):
    t: float
    kind: Literal["end"]
    state: str
    exit_code: int
    stop_reason: str
    cycles: int
    fault: str | None


class CtlEvent(TypedDict):
    """The header; the request's own fields follow it (``cmd``, and its arguments)."""

    t: float
    kind: Literal["ctl"]
    cmd: str


Quantiles = dict[str, float | None]  # p50, p90, p99, max in µs


class LoopSummary(TypedDict):
    """How well the loop kept time over a run (:class:`rigd.runtime.timing.LoopTiming`)."""

    lateness_us: Quantiles
    work_us: Quantiles  # from the wake-up to the port's write returned
    write_us: Quantiles  # the port write alone (part of the work)
    frame_to_command_us: Quantiles


class RetentionEvent(TypedDict):
    """The log writer removed old runs as a part opened (``[log] keep_days``,
    ``keep_gib``; rigd/recording/retention.py). Written by the writer itself."""

    t: float
    kind: Literal["retention"]
    removed: Annotated[list[str], Field(description="the files: every part of each run")]
    removed_bytes: int
    reason: str
    left_bytes: Annotated[int, Field(description="what the log directory holds now")]
    still_over: Annotated[bool, Field(description="this run alone is over keep_gib")]


class TimingEvent(LoopSummary):
    t: float
    kind: Literal["timing"]


LogEvent = (
    StateEvent
    | FaultEvent
    | PrearmEvent
    | CalibrationEvent
    | NoticeEvent
    | SetpointEvent
    | InputEvent
    | LateEvent
    | EndEvent
    | CtlEvent
    | TimingEvent
    | RetentionEvent
)
# the kinds, for whoever walks them (the schemas, the tests): the union's own members
EVENT_KINDS: tuple[type, ...] = typing.get_args(LogEvent)


class LockStats(TypedDict):
    """The delay-locked loop on the frames: the loop's slots follow it in "locked" mode."""

    locked: bool
    ppm: Annotated[float, Field(description="the device's clock against the host's: + fast")]
    period_us: float
    margin_us: Annotated[float, Field(description="the slot's end after the expected arrival")]
    coasted: Annotated[int, Field(description="lost frames coasted over, in all")]


class StatsRecord(TypedDict):
    """Once a second and at the end (channel ``/rigd/stats``)."""

    t: float
    cycles: int
    missed_deadlines: int
    valid_frames: int
    invalid_frames: int
    decoder: dict[str, object]  # the fields of rigd.core.protocol.DecoderStats
    # the frames' clock as the cycle's DLL sees it (rigd/core/framelock.py)
    lock: LockStats
    # records the log itself had to drop (its queue full), added by the MCAP sinks
    log_dropped: NotRequired[int]
