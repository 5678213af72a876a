"""The fault monitors: each turns the cycle's inputs into a Fault or nothing.

They run every cycle in a fixed priority order; the first that trips wins, so a
FAULT carries the most basic cause (a lost link before the stale frames it
causes). Every Fault names the values that tripped it.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from rigd.config import RigConfig
from rigd.core.cycle.perception import Perception
from rigd.core.cycle.sequencing import Sequencer
from rigd.core.inputs import CycleInput
from rigd.core.safety import Fault, FaultCode, Refusal, RefusalCode, State
from rigd.units import NS

_AFTER_ARM_ACK = frozenset({State.LIFT, State.RUN, State.LANDING})


_TIMEOUTS: dict[State, tuple[Callable[[RigConfig], float], FaultCode, str]] = {
    # state: (its limit in the config, fault, message). Not CALIBRATE: before the
    # first arm a beam not at rest is a reason to wait (the calibrator's), not a fault.
    State.ARMING: (
        lambda cfg: cfg.safety.arm_timeout_s,
        FaultCode.ARM_TIMEOUT,
        "device did not confirm arming",
    ),
    State.LIFT: (
        lambda cfg: cfg.calibration.lift_timeout_s,
        FaultCode.LIFT_TIMEOUT,
        "beam did not reach the lift angle (blocked?)",
    ),
}


class Monitors:
    """The monitors of one cycle's parts, in priority order."""

    def __init__(self, cfg: RigConfig, per: Perception, seq: Sequencer) -> None:
        self.cfg, self.per, self.seq = cfg, per, seq
        self.tracker, self.safety = per.tracker, cfg.safety  # read by most, every cycle
        self._t0_ns: int | None = None  # the first cycle's time
        # the throttle's range since the frames' content last changed
        self._content_since = -1
        self._u_lo = self._u_hi = 0.0
        self._order: tuple[Callable[[CycleInput, float], Fault | Refusal | None], ...] = (
            self._link,
            self._device,
            self._invalid,
            self._no_frames,
            self._rate_source,
            self._frame_type,
            self._stale,
            self._frozen,
            self._geometry,
            self._deadlines,
            self._timeouts,
        )

    def check(self, inp: CycleInput, u: float) -> Fault | Refusal | None:
        """The first monitor that trips (``u``: the last cycle's throttle). A Fault
        before the first arm is the caller's to turn into a refusal."""
        if self.seq.state is State.FAULT:
            return None
        for monitor in self._order:
            fault = monitor(inp, u)
            if fault is not None:
                return fault
        return None

    def _link(self, inp: CycleInput, u: float) -> Fault | None:
        if inp.run.link_up:
            return None
        return Fault(
            FaultCode.LINK_LOST,
            "serial link lost (device unplugged or port closed)",
            {"error": inp.run.link_error or "closed", "rx_bytes": self.per.decoder.stats.bytes_in},
        )

    def _no_frames(self, inp: CycleInput, u: float) -> Refusal | None:
        """No valid frame yet, for longer than a stale frame may be old."""
        if self._t0_ns is None:
            self._t0_ns = inp.t_ns
        if self.tracker.valid_frames or self.seq.state is not State.WAIT:
            return None
        waited_ms = (inp.t_ns - self._t0_ns) / 1e6
        if waited_ms <= self.safety.stale_ms:
            return None
        values: dict[str, float | int | str] = {
            "waited_s": round(waited_ms / 1e3, 1),
            "rx_bytes": self.per.decoder.stats.bytes_in,
        }
        return Refusal(RefusalCode.NO_FRAMES, "no valid orientation frame yet", values)

    def _frame_type(self, inp: CycleInput, u: float) -> Refusal | None:
        """Before the first arm, the device changed its orientation frame type: the
        calibration's frames were another resolution; start over with the new one."""
        change = self.per.take_type_change()
        if change is None or self.seq.armed_once:
            return None
        was, now = change
        values: dict[str, float | int | str] = {"was": was, "now": now}
        return Refusal(RefusalCode.FRAME_TYPE_CHANGED, "the device changed its frame type", values)

    def _rate_source(self, inp: CycleInput, u: float) -> Refusal | None:
        """Before the first arm, a config that flies on the gyro waits for a device
        that sends its rate."""
        per = self.per
        if self.seq.armed_once or per.rate_source != "gyro" or per.sends_rate is not False:
            return None
        return Refusal(
            RefusalCode.NO_RATE,
            "control.rate_source = gyro, but the device sends no rate",
            {"frame_type": per.frame_type.upper()},
        )

    def _device(self, inp: CycleInput, u: float) -> Fault | None:
        s = self.per.device_status
        if s is not None and s.sensor_fault and not self.seq.armed_once:
            # Before the first arm any STATUS counts: a refusal, retried as it clears.
            flags: dict[str, float | int | str] = {"status_flags": s.flags, "status_seq": s.seq}
            return Fault(FaultCode.DEVICE_SENSOR, "device reports a sensor fault", flags)
        if (
            self.seq.state not in _AFTER_ARM_ACK
            or s is None
            or self.per.device_status_ns < self.seq.state_since_ns
        ):
            return None
        values: dict[str, float | int | str] = {"status_flags": s.flags, "status_seq": s.seq}
        if s.watchdog:
            return Fault(FaultCode.DEVICE_WATCHDOG, "device watchdog tripped: motor cut", values)
        if s.sensor_fault:
            return Fault(FaultCode.DEVICE_SENSOR, "device reports a sensor fault", values)
        if not s.armed:
            return Fault(FaultCode.DEVICE_DISARMED, "device reports disarmed while armed", values)
        return None

    def _invalid(self, inp: CycleInput, u: float) -> Fault | None:
        t = self.tracker
        if t.invalid_streak < self.safety.invalid_streak:
            return None
        return Fault(
            FaultCode.INVALID_FRAMES,
            "a streak of frames that are not rotations",
            {
                "streak": t.invalid_streak,
                "limit": self.safety.invalid_streak,
                "invalid_total": t.invalid_frames,
            },
        )

    def _stale(self, inp: CycleInput, u: float) -> Fault | None:
        t = self.tracker
        if t.est.rows is None:
            return None
        age_ms = t.age_ns(inp.t_ns) / 1e6
        if age_ms <= self.safety.stale_ms:
            return None
        return Fault(
            FaultCode.STALE,
            "no fresh orientation frame",
            {
                "age_ms": round(age_ms, 3),
                "limit_ms": self.safety.stale_ms,
                "last_seq": t.est.seq,
            },
        )

    def _frozen(self, inp: CycleInput, u: float) -> Fault | None:
        t, cfg = self.tracker, self.safety
        if t.clock_frozen_frames >= cfg.frozen_frames:
            return Fault(
                FaultCode.FROZEN,
                "sensor frozen: MCU clock stopped advancing",
                {"frames": t.clock_frozen_frames, "t_us": t.est.t_us},
            )
        if t.content_since_ns != self._content_since:
            self._content_since, self._u_lo, self._u_hi = t.content_since_ns, u, u
        else:
            self._u_lo, self._u_hi = min(self._u_lo, u), max(self._u_hi, u)
        frozen_s = t.content_frozen_ns(inp.t_ns) / NS
        moved = self._u_hi - self._u_lo
        if (
            cfg.frozen_content_s > 0
            and frozen_s > cfg.frozen_content_s
            and moved >= cfg.frozen_content_du
            and self.seq.state.armed
        ):
            return Fault(
                FaultCode.FROZEN,
                "sensor frozen: identical frames while the throttle moved",
                {
                    "seconds": round(frozen_s, 3),
                    "limit_s": cfg.frozen_content_s,
                    "throttle_moved": round(moved, 4),
                    "limit_du": cfg.frozen_content_du,
                },
            )
        return None

    def _geometry(self, inp: CycleInput, u: float) -> Fault | None:
        t, cfg = self.tracker, self.safety
        if t.calibration is None or not self.seq.state.armed:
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
        # the limit on the matrices' own angle: the measurement, whatever the fusion says
        theta_deg = math.degrees(t.est.theta_matrix)
        if abs(theta_deg) > cfg.max_angle_deg:
            return Fault(
                FaultCode.OVER_ANGLE,
                "beam angle beyond the maximum",
                {"theta_deg": round(theta_deg, 3), "max_deg": cfg.max_angle_deg},
            )
        return self._rate_mismatch(t.est.theta, t.est.theta_matrix) if t.est.gyro else None

    def _rate_mismatch(self, fused_rad: float, matrix_rad: float) -> Fault | None:
        """The angle flown (the gyro's rate integrated, pulled toward the matrices')
        far from the matrices' own: a rate of the wrong sign or scale, or one about
        other axes, which would fly the PID on a beam that is not there."""
        apart_deg = math.degrees(abs(fused_rad - matrix_rad))
        limit_deg = self.safety.rate_mismatch_deg
        if apart_deg <= limit_deg:
            return None
        return Fault(
            FaultCode.RATE_MISMATCH,
            "the gyro's rate disagrees with the matrices",
            {
                "fused_deg": round(math.degrees(fused_rad), 3),
                "matrix_deg": round(math.degrees(matrix_rad), 3),
                "limit_deg": limit_deg,
            },
        )

    def _deadlines(self, inp: CycleInput, u: float) -> Fault | None:
        if self.per.late_streak < self.safety.late_streak:
            return None
        return Fault(
            FaultCode.DEADLINES,
            "a streak of missed loop deadlines",
            {
                "streak": self.per.late_streak,
                "late_ms": round(inp.late_ns / 1e6, 3),
                "missed_total": self.per.missed_deadlines,
            },
        )

    def _timeouts(self, inp: CycleInput, u: float) -> Fault | None:
        entry = _TIMEOUTS.get(self.seq.state)
        if entry is None or inp.run.stop:
            return None
        limit_of, code, message = entry
        limit_s = limit_of(self.cfg)
        in_state_s = (inp.t_ns - self.seq.state_since_ns) / NS
        if in_state_s <= limit_s:
            return None
        values: dict[str, float | int | str] = {"seconds": round(in_state_s, 3), "limit_s": limit_s}
        if self.seq.state is State.LIFT:
            lifted = self.per.lift_angle()
            values.update(lift_deg=round(math.degrees(lifted), 3), throttle=round(u, 4))
        return Fault(code, message, values)
