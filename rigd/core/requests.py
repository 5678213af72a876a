"""What an operator may ask of a running rig (``rigd ctl``): the requests and their validation.

One JSON object per line. A request is ``{"cmd": ...}`` with its arguments. The
commands are exactly: status, watch, setpoint, profile, land, stop. None changes
the config or arms: a remote can steer a flying rig or bring it down. What each
does is :func:`rigd.service.ctl_requests.apply`; the log records every one that
changes something (a ``ctl`` event with the request's fields).
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError, field_validator

from rigd.config import StepConfig, in_time_order
from rigd.errors import RigdError

MAX_REQUEST_BYTES = 65_536  # a profile of MAX_PROFILE_STEPS steps fits, with room
MAX_PROFILE_STEPS = 1_000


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
REQUEST_MODELS = (
    StatusRequest,
    WatchRequest,
    SetpointRequest,
    ProfileRequest,
    LandRequest,
    StopRequest,
)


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
