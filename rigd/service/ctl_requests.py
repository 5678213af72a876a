"""What the control socket's requests do, and their replies.

Pure: no I/O. The requests themselves are :mod:`rigd.core.requests`;
``rigd/service/ctl_socket.py`` serves them on a Unix socket, ``rigd ctl`` speaks
them. A reply is ``{"ok": true, ...}`` or ``{"ok": false, "error": "..."}``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, cast

import orjson

from rigd.config import RigConfig
from rigd.core.records import CtlEvent
from rigd.core.requests import (
    LandRequest,
    ProfileRequest,
    Request,
    RequestError,
    SetpointRequest,
    StatusRequest,
    StopRequest,
    WatchRequest,
)
from rigd.core.runner import Runner
from rigd.core.safety import State
from rigd.units import NS

# Where a new setpoint still means something: before and while holding.
_STEERABLE = frozenset(
    {State.WAIT, State.CALIBRATE, State.ARMING, State.HAND_LIFT, State.LIFT, State.RUN}
)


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
    rec: Mapping[str, Any] = runner.cycle.record() if snap.cycles else {}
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
        "fault": None if fault is None else fault.as_dict(),
        "waiting": None if snap.waiting is None else snap.waiting.as_dict(),
        "lock": {
            "locked": snap.lock.locked,
            "ppm": round(snap.lock.ppm, 2),
            "margin_us": round(snap.lock.margin_ns / 1000, 1),
        },
        "locked": runner.locked or None,
        "stop_reason": runner.stop_reason or None,
    }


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
    # the header, then the request's own fields (cmd and its arguments)
    event = cast(CtlEvent, {"t": t_ns / NS, "kind": "ctl", **request.model_dump()})
    runner.sink.event(t_ns, event)
    return reply
