"""The control socket's language: requests, their validation, what they do, replies.

Pure: no I/O. ``rigd/service/ctl_socket.py`` serves it on a Unix socket; ``rigd ctl`` speaks it.
One JSON object per line each way. A request is ``{"cmd": ...}`` with its
arguments; a reply is ``{"ok": true, ...}`` or ``{"ok": false, "error": "..."}``.
The commands are exactly: status, watch, setpoint, profile, land, stop. None
changes the config or arms: a remote can steer a flying rig or bring it down.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

import orjson
from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError, field_validator

from rigd.config import RigConfig, StepConfig, in_time_order
from rigd.core.runner import Runner
from rigd.core.safety import Fault, State
from rigd.errors import RigdError
from rigd.units import NS

MAX_REQUEST_BYTES = 65_536  # a profile of MAX_PROFILE_STEPS steps fits, with room
MAX_PROFILE_STEPS = 1_000

# Where a new setpoint still means something: before and while holding.
_STEERABLE = frozenset(
    {State.WAIT, State.CALIBRATE, State.ARMING, State.HAND_LIFT, State.LIFT, State.RUN}
)


class RequestError(RigdError, ValueError):
    """A request that is not valid: its reply is ``{"ok": false, "error": str(exc)}``."""


class _Request(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class StatusRequest(_Request):
    cmd: Literal["status"]


class WatchRequest(_Request):
    cmd: Literal["watch"]
    hz: float = Field(10.0, ge=0.5, le=50.0)


class SetpointRequest(_Request):
    cmd: Literal["setpoint"]
    deg: float = Field(allow_inf_nan=False)


class ProfileRequest(_Request):
    cmd: Literal["profile"]
    steps: list[StepConfig] = Field(min_length=1, max_length=MAX_PROFILE_STEPS)

    _in_time_order = field_validator("steps")(in_time_order)


class LandRequest(_Request):
    cmd: Literal["land"]


class StopRequest(_Request):
    cmd: Literal["stop"]


Request = Annotated[
    StatusRequest | WatchRequest | SetpointRequest | ProfileRequest | LandRequest | StopRequest,
    Field(discriminator="cmd"),
]
_REQUEST: TypeAdapter[Request] = TypeAdapter(Request)
COMMANDS = ("status", "watch", "setpoint", "profile", "land", "stop")


def parse_request(line: bytes) -> Request:
    """One request line, validated; anything else raises :class:`RequestError`."""
    if len(line) > MAX_REQUEST_BYTES:
        raise RequestError(f"request longer than {MAX_REQUEST_BYTES} bytes")
    try:
        return _REQUEST.validate_json(line)
    except ValidationError as exc:
        err = exc.errors(include_url=False)[0]
        loc = err["loc"][1:] if err["loc"] and err["loc"][0] in COMMANDS else err["loc"]
        where = ".".join(str(p) for p in loc)
        if err["type"] in ("union_tag_invalid", "union_tag_not_found"):
            raise RequestError(f"cmd: must be one of {', '.join(COMMANDS)}") from None
        raise RequestError(f"{where}: {err['msg']}" if where else err["msg"]) from None


def encode(reply: dict[str, Any]) -> bytes:
    return orjson.dumps(reply) + b"\n"


def error_reply(message: str) -> dict[str, Any]:
    return {"ok": False, "error": message}


def setpoint_bounds_deg(cfg: RigConfig) -> tuple[float, float]:
    """``rigd ctl`` angles: within the ctl bounds and below the over-angle fault."""
    return cfg.ctl.setpoint_min_deg, min(cfg.ctl.setpoint_max_deg, cfg.safety.max_angle_deg - 1.0)


def check_angles(cfg: RigConfig, degrees: list[float]) -> None:
    lo, hi = setpoint_bounds_deg(cfg)
    for deg in degrees:
        if not lo <= deg <= hi:
            raise RequestError(f"setpoint {deg:g}° outside [{lo:g}, {hi:g}]° (config [ctl])")


def check_steerable(state: State, experiment: bool) -> None:
    if experiment:
        raise RequestError("an experiment is running: it owns the setpoint")
    if state not in _STEERABLE:
        raise RequestError(f"the rig is in {state.value}: there is nothing to steer")


def _deg(rad: float | None) -> float | None:
    return None if rad is None or not math.isfinite(rad) else round(math.degrees(rad), 3)


def snapshot(runner: Runner, t_ns: int) -> dict[str, Any]:
    """The running rig at a glance: what ``status`` and ``watch`` send."""
    snap = runner.cycle.snapshot
    rec = runner.cycle.record() if snap.cycles else {}
    fault = snap.fault
    age = rec.get("frame_age")
    return {
        "t": round(t_ns / NS, 3),
        "state": snap.state.value,
        "theta_deg": _deg(rec.get("theta")),
        "setpoint_deg": _deg(rec.get("setpoint")),
        "target_deg": _deg(snap.target_rad),
        "u": rec.get("u"),
        "arm": rec.get("arm"),
        "frame_age_ms": None if age is None else round(age * 1e3, 2),
        "late_us": round(rec.get("late", 0.0) * 1e6, 1),
        "cycles": snap.cycles,
        "missed_deadlines": snap.missed_deadlines,
        "fault": None if fault is None else _fault(fault),
        "locked": runner.locked or None,
        "stop_reason": runner.stop_reason or None,
    }


def _fault(fault: Fault) -> dict[str, Any]:
    return {"code": fault.code.value, "message": fault.message, "values": fault.values}


def apply(runner: Runner, request: Request, t_ns: int) -> dict[str, Any]:
    """Carry out one request between two cycles; its reply. A refusal raises
    :class:`RequestError`. Every command that changes something goes to the log."""
    match request:
        case StatusRequest() | WatchRequest():
            return {"ok": True, "status": snapshot(runner, t_ns)}
        case SetpointRequest(deg=deg):
            check_steerable(runner.state, runner.experiment is not None)
            check_angles(runner.cfg, [deg])
            runner.remote.hold(deg)
            reply: dict[str, Any] = {"ok": True, "setpoint_deg": deg}
        case ProfileRequest(steps=steps):
            check_steerable(runner.state, runner.experiment is not None)
            check_angles(runner.cfg, [s.setpoint_deg for s in steps])
            runner.remote.follow(steps, t_ns)
            reply = {"ok": True, "steps": len(steps), "last_step_s": steps[-1].t_s}
        case LandRequest():
            if runner.state is State.FAULT:
                raise RequestError("the rig is in FAULT: the motor is already off")
            runner.land("ctl land")
            reply = {"ok": True, "state": runner.state.value}
        case StopRequest():
            runner.request_exit("ctl stop")
            reply = {"ok": True, "state": runner.state.value}
    runner.sink.event(t_ns, {"t": t_ns / NS, "kind": "ctl", **request.model_dump()})
    return reply
