"""The fault monitors: each turns the cycle's inputs into a Fault or nothing.

They run every cycle in a fixed priority order; the first that trips wins, so a
FAULT carries the most basic cause (a lost link before the stale frames it
causes). Every Fault names the values that tripped it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from rigd.core.estimator import NS
from rigd.core.safety import Fault, FaultCode, State

if TYPE_CHECKING:
    from rigd.core.cycle import ControlCycle
    from rigd.core.inputs import CycleInput

Monitor = Callable[["ControlCycle", "CycleInput"], Fault | None]

_AFTER_ARM_ACK = frozenset({State.LIFT, State.RUN, State.LANDING})


def _link(c: ControlCycle, inp: CycleInput) -> Fault | None:
    if inp.run.link_up:
        return None
    return Fault(
        FaultCode.LINK_LOST,
        "serial link lost (device unplugged or port closed)",
        {"error": inp.run.link_error or "closed", "rx_bytes": c.decoder.stats.bytes_in},
    )


def _device(c: ControlCycle, inp: CycleInput) -> Fault | None:
    s = c.status
    if c.state not in _AFTER_ARM_ACK or s is None or c.status_ns < c.state_since_ns:
        return None
    values: dict[str, float | int | str] = {"status_flags": s.flags, "status_seq": s.seq}
    if s.watchdog:
        return Fault(FaultCode.DEVICE_WATCHDOG, "device watchdog tripped: motor cut", values)
    if s.sensor_fault:
        return Fault(FaultCode.DEVICE_SENSOR, "device reports a sensor fault", values)
    if not s.armed:
        return Fault(FaultCode.DEVICE_DISARMED, "device reports disarmed while armed", values)
    return None


def _invalid(c: ControlCycle, inp: CycleInput) -> Fault | None:
    t = c.tracker
    if t.invalid_streak < c.cfg.safety.invalid_streak:
        return None
    return Fault(
        FaultCode.INVALID_FRAMES,
        "a streak of frames that are not rotations",
        {
            "streak": t.invalid_streak,
            "limit": c.cfg.safety.invalid_streak,
            "invalid_total": t.invalid_frames,
        },
    )


def _stale(c: ControlCycle, inp: CycleInput) -> Fault | None:
    t = c.tracker
    if t.est.rows is None:
        return None
    age_ms = t.age_ns(inp.t_ns) / 1e6
    if age_ms <= c.cfg.safety.stale_ms:
        return None
    return Fault(
        FaultCode.STALE,
        "no fresh orientation frame",
        {"age_ms": round(age_ms, 3), "limit_ms": c.cfg.safety.stale_ms, "last_seq": t.est.seq},
    )


def _frozen(c: ControlCycle, inp: CycleInput) -> Fault | None:
    t, cfg = c.tracker, c.cfg.safety
    if t.clock_frozen_frames >= cfg.frozen_frames:
        return Fault(
            FaultCode.FROZEN,
            "sensor frozen: MCU clock stopped advancing",
            {"frames": t.clock_frozen_frames, "t_us": t.est.t_us},
        )
    frozen_s = t.content_frozen_ns(inp.t_ns) / NS
    if cfg.frozen_content_s > 0 and frozen_s > cfg.frozen_content_s and c.state.armed:
        return Fault(
            FaultCode.FROZEN,
            "sensor frozen: identical frames",
            {"seconds": round(frozen_s, 3), "limit_s": cfg.frozen_content_s},
        )
    return None


def _geometry(c: ControlCycle, inp: CycleInput) -> Fault | None:
    t, cfg = c.tracker, c.cfg.safety
    if t.calibration is None or not c.state.armed:
        return None
    tilt_deg = math.degrees(t.est.tilt)
    if t.tilt_over:
        return Fault(
            FaultCode.AXIS_TILT,
            "bearing axis tilted away from horizontal: stand tipped",
            {
                "tilt_deg": round(tilt_deg, 3),
                "tolerance_deg": cfg.tilt_tol_deg,
                "median_of_frames": cfg.tilt_debounce_frames,
            },
        )
    theta_deg = math.degrees(t.est.theta)
    if abs(theta_deg) > cfg.max_angle_deg:
        return Fault(
            FaultCode.OVER_ANGLE,
            "beam angle beyond the maximum",
            {"theta_deg": round(theta_deg, 3), "max_deg": cfg.max_angle_deg},
        )
    return None


def _deadlines(c: ControlCycle, inp: CycleInput) -> Fault | None:
    if c.late_streak < c.cfg.safety.late_streak:
        return None
    return Fault(
        FaultCode.DEADLINES,
        "a streak of missed loop deadlines",
        {
            "streak": c.late_streak,
            "late_ms": round(inp.late_ns / 1e6, 3),
            "missed_total": c.missed_deadlines,
        },
    )


_TIMEOUTS: dict[State, tuple[str, str, FaultCode, str]] = {
    # state: (config section, key, fault, message)
    State.CALIBRATE: (
        "calibration",
        "still_timeout_s",
        FaultCode.STILL_TIMEOUT,
        "beam never came to rest",
    ),
    State.ARMING: (
        "safety",
        "arm_timeout_s",
        FaultCode.ARM_TIMEOUT,
        "device did not confirm arming",
    ),
    State.LIFT: (
        "calibration",
        "lift_timeout_s",
        FaultCode.LIFT_TIMEOUT,
        "beam did not reach the lift angle (blocked?)",
    ),
}


def _timeouts(c: ControlCycle, inp: CycleInput) -> Fault | None:
    entry = _TIMEOUTS.get(c.state)
    if entry is None or inp.run.stop:
        return None
    section, key, code, message = entry
    limit_s: float = getattr(getattr(c.cfg, section), key)
    in_state_s = (inp.t_ns - c.state_since_ns) / NS
    if in_state_s <= limit_s:
        return None
    values: dict[str, float | int | str] = {"seconds": round(in_state_s, 3), "limit_s": limit_s}
    if c.state is State.LIFT:
        m = c.tracker.est.matrix
        lifted = c.calibrator.lift_angle(m) if m is not None else 0.0
        values.update(lift_deg=round(math.degrees(lifted), 3), throttle=round(c.u, 4))
    return Fault(code, message, values)


MONITORS: tuple[Monitor, ...] = (
    _link,
    _device,
    _invalid,
    _stale,
    _frozen,
    _geometry,
    _deadlines,
    _timeouts,
)


def check_faults(c: ControlCycle, inp: CycleInput) -> Fault | None:
    if c.state is State.FAULT:
        return None
    for monitor in MONITORS:
        fault = monitor(c, inp)
        if fault is not None:
            return fault
    return None
