"""What the device check concludes from a recording: pure functions, one
:class:`Check` each (check, figure, limit, pass)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from rigd.config import SafetyConfig
from rigd.core.orientation import is_rotation, orthonormality_error
from rigd.core.protocol import DecoderStats, Status
from rigd.devicecheck import clock
from rigd.devicecheck.session import Recording

MIN_FRAME_HZ = 50.0
DRIFT_CHECK = "MCU clock drift against the host"  # the check's name, as reported
# of the frame period, p99, on the MCU's own clock. rigd dates every frame by its
# own t_us, so jitter costs it only uneven sample spacing and the locked loop's
# margin (a warning, not a failure); a board's timer-driven loop gives
# microseconds, a soft-timed one (MicroPython's) milliseconds.
MAX_JITTER_SHARE = 0.25
MAX_DRIFT_PPM = 500.0  # a crystal is within ±50; an RC oscillator is not
MIN_STATUS_HZ = 10.0
# STATUS periods in which the device's loop missed a deadline (bit 3, optional). A
# board that misses in more than one in twenty does not keep its rate.
MAX_OVERRUN_SHARE = 0.05
WATCHDOG_S = 0.100
TRANSPORT_S = 0.005  # USB-CDC and the host's scheduling, on top of the device's bound
WATCHDOG_CHECK = "watchdog: commands stop → motor off"
# The delay's floor is read over this second before the last command: a clock
# 500 ppm off moves it 0.5 ms in that time, far less than a host's stall.
FLOOR_WINDOW_S = 1.0
# the frames that came while the device took in the last command (four frame
# periods at 200 Hz, two at 100): later ones are of a device counting to its trip
TAKE_WINDOW_S = 0.020
# What rigd itself accepts as a rotation (safety.rotation_tol's default): the
# contract is what the daemon will fly on.
ROTATION_TOL = SafetyConfig().rotation_tol
STALE_MS = SafetyConfig().stale_ms  # frames further apart fault the daemon, by default


@dataclass(frozen=True)
class Check:
    """One check's result. A ``warning`` check is of what costs latency, not
    safety: failing it, the device still passes, and its figure says the cost."""

    name: str
    figure: str
    limit: str
    passed: bool
    warning: bool = False

    @property
    def ok(self) -> bool:
        """Does the device pass on this check (a failed warning does)?"""
        return self.passed or self.warning

    def as_dict(self) -> dict[str, Any]:
        """The fields, and ``ok``: a script reads the verdict, not its rule."""
        return {**asdict(self), "ok": self.ok}


def frame_timing(rec: Recording) -> list[Check]:
    """Rate and jitter of the orientation frames on the MCU's clock (``t_us``,
    unwrapped), and that clock's drift against the host's."""
    if len(rec.frames) < 10:
        return [Check("orientation frames", f"{len(rec.frames)} frames", "≥ 10", False)]
    host = np.array([t for t, _ in rec.frames])
    mcu_us = clock.mcu_seconds([f.t_us for _, f in rec.frames]) * 1e6
    d = np.diff(mcu_us)
    period_us = float(np.median(d))
    rate = 1e6 / period_us if period_us > 0 else 0.0
    jitter = float(np.percentile(np.abs(d - period_us), 99))
    steady = jitter <= MAX_JITTER_SHARE * period_us
    longest_ms = float(d.max()) / 1000
    return [
        Check(
            "orientation frame rate",
            f"{rate:.1f} Hz",
            f"≥ {MIN_FRAME_HZ:.0f} Hz",
            rate >= MIN_FRAME_HZ,
        ),
        Check(
            "frame jitter (MCU clock, p99)",
            f"{jitter:.0f} µs"
            + (
                ""
                if steady
                else f": the locked loop's slots stay open about {jitter:.0f} µs"
                " past a frame's expected arrival (a lost frame's command that late)"
            ),
            f"≤ {MAX_JITTER_SHARE * period_us:.0f} µs (25 % of the period), else a warning",
            steady,
            warning=True,
        ),
        Check(
            "longest gap between frames (MCU clock)",
            f"{longest_ms:.1f} ms",
            f"< {STALE_MS:.0f} ms (rigd's stale-frame fault, safety.stale_ms)",
            longest_ms < STALE_MS,
        ),
        clock_drift(host, mcu_us * 1e-6),
    ]


def clock_drift(host_s: np.ndarray, mcu_s: np.ndarray) -> Check:
    """The MCU clock's drift against the host's over every frame of the check (the
    longer the span, the less a wandering floor of the delay moves it); where the
    clock stood still, the figure says so and the stretches around are read apart."""
    drift, stops = clock.drift_ppm(host_s, mcu_s)
    figure = f"{drift:+.0f} ppm over {mcu_s[-1] - mcu_s[0]:.0f} s"
    if stops:
        stood_ms = sum(dt for _, dt in stops) * 1e3
        figure += f", the clock stood still {len(stops)}× ({stood_ms:.0f} ms)"
    return Check(
        DRIFT_CHECK,
        figure,
        f"within ±{MAX_DRIFT_PPM:.0f} ppm",
        abs(drift) <= MAX_DRIFT_PPM,
    )


def link_integrity(rec: Recording, stats: DecoderStats) -> list[Check]:
    """Every byte accounted for, and every matrix a rotation."""
    mats = [np.array(f.matrix()) for _, f in rec.frames]
    worst = max((orthonormality_error(m) for m in mats), default=0.0)
    bad = sum(1 for m in mats if not is_rotation(m, ROTATION_TOL))
    kind = rec.frames[0][1].frame_type.name if rec.frames else "no frames"
    return [
        Check("CRC errors", str(stats.crc_errors), "0", stats.crc_errors == 0),
        Check("sequence gaps", str(stats.seq_gaps), "0", stats.seq_gaps == 0),
        Check("unknown frame types", str(stats.unknown_type), "0", stats.unknown_type == 0),
        # a port opened mid-frame starts with part of one
        Check(
            "bytes skipped",
            str(stats.skipped_bytes),
            "≤ 28 (one frame, at the start)",
            stats.skipped_bytes <= 28,
        ),
        Check(
            f"matrices are rotations ({kind})",
            f"{bad} not; worst |MᵀM − I| {worst:.4f}",
            f"all right-handed, |MᵀM − I| ≤ {ROTATION_TOL} (rigd's own bound)",
            bool(mats) and bad == 0,
        ),
    ]


def status_rate(rec: Recording, start_s: float, end_s: float) -> tuple[Check, float]:
    """STATUS frames per second over [start, end); and the STATUS period."""
    n = sum(1 for t, _ in rec.status if start_s <= t < end_s)
    rate = n / (end_s - start_s)
    period = 1.0 / rate if rate > 0 else float("inf")
    return Check(
        "STATUS rate", f"{rate:.1f} Hz", f"≥ {MIN_STATUS_HZ:.0f} Hz", rate >= MIN_STATUS_HZ
    ), period


def status_consistent(rec: Recording) -> Check:
    """Never a throttle applied while disarmed, never the sensor-fault bit."""
    bad = [s for _, s in rec.status if (not s.armed and s.throttle_applied) or s.sensor_fault]
    return Check("STATUS flags consistent", f"{len(bad)} inconsistent", "0", not bad)


def device_overruns(rec: Recording) -> Check:
    """How often the device said its own loop missed a deadline (STATUS bit 3; a
    device that does not count overruns never sets it, and passes)."""
    n = len(rec.status)
    late = sum(1 for _, s in rec.status if s.overrun)
    return Check(
        "device loop overruns (STATUS bit 3)",
        f"in {late} of {n} STATUS",
        f"≤ {MAX_OVERRUN_SHARE * 100:.0f} % of them",
        late <= MAX_OVERRUN_SHARE * n,
    )


def never_armed(name: str, status: list[tuple[float, Status]]) -> Check:
    armed = [s for _, s in status if s.armed or s.throttle_applied]
    figure = "refused" if not armed else f"armed in {len(armed)} of {len(status)} STATUS"
    return Check(name, figure, "refused (motor off)", bool(status) and not armed)


def host_lateness_s(rec: Recording, last_command_s: float, off_index: int) -> float:
    """How late this host itself was in a timed trial, read off the frames' delay
    (host − MCU time) over its floor in the second before: at the trial's end, the
    first frame the device sent after the STATUS that said "off" (it left no
    earlier, so it arrived at least as late); at its start, the frames that came
    while the device took in the last command (a device stand-in on this host that
    ran late read the command late, and its frames of then came late). The larger
    of the two: a stall of the device's clock raises both and counts once. A late
    write of ours is not in it: the command is stamped as it is written."""
    if not rec.frames or off_index >= len(rec.status_frames_before):
        return 0.0
    host = np.array([t for t, _ in rec.frames])
    delay = host - clock.mcu_seconds([f.t_us for _, f in rec.frames])
    before = (host >= last_command_s - FLOOR_WINDOW_S) & (host <= last_command_s)
    if not before.any():
        return 0.0
    floor = float(delay[before].min())
    late = 0.0
    k = rec.status_frames_before[off_index]
    if k < len(delay):
        late = float(delay[k]) - floor
    taking = (host > last_command_s) & (host <= last_command_s + TAKE_WINDOW_S)
    if taking.any():
        late = max(late, float(delay[taking].max()) - floor)
    return max(0.0, late)


def watchdog(
    last_command_s: float, off_at_s: float | None, status_period_s: float, host_late_s: float = 0.0
) -> Check:
    """The time from the last command to the STATUS saying the motor is off, less
    what the host measurably added (:func:`host_lateness_s`): the device is judged,
    not the machine it is checked from."""
    limit = WATCHDOG_S + status_period_s + TRANSPORT_S
    text = f"≤ {limit * 1e3:.0f} ms (100 ms + a STATUS period + {TRANSPORT_S * 1e3:.0f} ms)"
    if off_at_s is None:
        return Check(WATCHDOG_CHECK, "never (1 s)", text, False)
    dt = off_at_s - last_command_s
    figure = f"{dt * 1e3:.0f} ms"
    if host_late_s >= 0.0005:
        figure += f" ({(dt - host_late_s) * 1e3:.0f} ms less the host's {host_late_s * 1e3:.0f})"
    return Check(WATCHDOG_CHECK, figure, text, dt - host_late_s <= limit)
