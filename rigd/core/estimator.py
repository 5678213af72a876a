"""From orientation frames to what the controller and the monitors need.

:class:`Calibrator` is the seed's startup procedure (still → M1, lift → M2, axis
check). :class:`FrameTracker` validates every frame, tracks freshness and
freezing, and, once calibrated, turns frames into angle, rate and tilt.
Both are pure: time comes in as arguments.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rigd.config import CalibrationConfig, SafetyConfig
from rigd.core.fusion import AngleFusion, axis_rate
from rigd.core.orientation import (
    AxisCalibration,
    Mat3,
    angle_between,
    axis_tilt,
    beam_angle,
    calibrate_axis,
    is_rotation_rows,
    project_to_rotation,
)
from rigd.core.protocol import Orientation
from rigd.core.restpose import RestPose


@dataclass(frozen=True, slots=True)
class AxisResult:
    calibration: AxisCalibration
    ok: bool  # axis within tolerance of horizontal, and of the swing's if there was one
    # How far the lift's axis is from the one the beam swung about at rest (None: it
    # was still): the angle between the axis and the plane ⊥ the swing's direction.
    off_swing_deg: float | None = None


class Calibrator:
    """Rest pose → M1 (:class:`RestPose`); first ``lift_frames`` frames past the
    lift angle → M2; the axis from the two, checked."""

    def __init__(self, cfg: CalibrationConfig) -> None:
        self.cfg = cfg
        self.rest = RestPose(cfg)
        self.m1: Mat3 | None = None
        self._lifted: list[Mat3] = []
        self.result: AxisResult | None = None

    def reset(self) -> None:
        """Start over (a refusal before the first arm): no rest pose, no lift."""
        self.rest = RestPose(self.cfg)
        self.m1, self.result = None, None
        self._lifted.clear()

    def feed_still(self, t_ns: int, m: Mat3) -> bool:
        """Add a rest frame; True once M1 is set (still, or whole swing periods)."""
        m1 = self.rest.feed(t_ns, m)
        if m1 is None:
            return False
        self.m1 = m1
        return True

    def lift_angle(self, m: Mat3) -> float:
        """Unsigned angle from the rest pose (radians); 0 before M1."""
        return 0.0 if self.m1 is None else angle_between(self.m1, m)

    def feed_lift(self, m: Mat3) -> AxisResult | None:
        """Add a frame during the lift; the result once M2 is captured."""
        if self.m1 is None or self.result is not None:
            return self.result
        if math.degrees(self.lift_angle(m)) < self.cfg.min_lift_deg:
            self._lifted.clear()
            return None
        self._lifted.append(m)
        if len(self._lifted) < self.cfg.lift_frames:
            return None
        # Frames taken while the beam moves all share the bearing axis, so their
        # mean projects onto a rotation about the same axis.
        m2 = project_to_rotation(np.mean(np.stack(self._lifted), axis=0))
        cal = calibrate_axis(self.m1, m2)
        if cal is None:
            return None
        ok = math.degrees(cal.axis_tilt_rad) <= self.cfg.axis_tol_deg
        swing, off_swing_deg = self.rest.swing, None
        if swing is not None:
            # The bearing turns "up" ⊥ itself: the swing's direction ⊥ the lift's axis.
            dot = abs(float(swing.direction @ cal.axis_sensor))
            off_swing_deg = math.degrees(math.asin(min(1.0, dot)))
            ok = ok and off_swing_deg <= self.cfg.swing_axis_tol_deg
        self.result = AxisResult(cal, ok, off_swing_deg)
        return self.result


@dataclass(slots=True)
class Estimate:
    """The latest valid frame and what it means."""

    seq: int = -1
    t_us: int = 0
    arrival_ns: int = 0
    rows: list[list[float]] | None = None  # the matrix as it arrived, row-major
    theta: float = math.nan  # the angle the cycle flies on: the matrix's, or fused
    omega: float = 0.0  # the rate it flies on: the fit's, or the gyro's
    tilt: float = math.nan
    theta_matrix: float = math.nan  # the matrix's own angle (the fit's input)
    omega_fit: float = 0.0  # the fit's rate, whichever flies
    gyro: bool = False  # the latest frame's rate is the one flown (and theta fused)

    @property
    def matrix(self) -> Mat3 | None:
        """The matrix as an array, made when asked for: only the calibration and the
        lift need one, and making it on every frame cost more than the angle itself."""
        return None if self.rows is None else np.asarray(self.rows, dtype=np.float64)


class FrameTracker:
    """Validates frames and keeps the running estimate and the monitor counters."""

    def __init__(self, cfg: SafetyConfig, fusion: AngleFusion | None = None) -> None:
        self.cfg = cfg
        self.est = Estimate()
        # With a fusion, a frame's rate (where it carries one) is the rate flown
        # and fused into the angle; without, any rate is ignored.
        self.fusion = fusion
        self.calibration: AxisCalibration | None = None
        self.valid_frames = 0
        self.invalid_frames = 0
        self.invalid_streak = 0
        self.clock_frozen_frames = 0
        self.tilt_recent: deque[float] = deque(maxlen=cfg.tilt_debounce_frames)
        self.tilt_over = False
        self._last_raw: tuple[int, ...] | None = None
        self._raw_since_ns = 0
        self.stalls: deque[tuple[int, int]] = deque(maxlen=64)  # host stalls (start, end)
        self._rate: tuple[float, float, float] | None = None  # the latest frame's, flown

    def feed(self, frame: Orientation, arrival_ns: int) -> bool:
        """Take one orientation frame; True when it is a valid rotation."""
        rows = frame.matrix()
        if not is_rotation_rows(rows, self.cfg.rotation_tol):
            self.invalid_frames += 1
            self.invalid_streak += 1
            return False
        self.invalid_streak = 0
        self.valid_frames += 1
        est = self.est
        if est.rows is not None and frame.t_us == est.t_us:
            self.clock_frozen_frames += 1
        else:
            self.clock_frozen_frames = 0
        if frame.raw != self._last_raw:
            self._last_raw = frame.raw
            self._raw_since_ns = arrival_ns
        est.seq, est.t_us, est.arrival_ns, est.rows = frame.seq, frame.t_us, arrival_ns, rows
        while self.stalls and self.stalls[0][1] <= arrival_ns:
            self.stalls.popleft()  # stalls before this frame no longer matter
        self._rate = None if self.fusion is None else frame.rate_rad_s()
        if self.calibration is not None:
            self._update_angle(rows[2])
            self._debounce_tilt()
        return True

    def _update_angle(self, up: Sequence[float]) -> None:
        est, cal, fusion, rate = self.est, self.calibration, self.fusion, self._rate
        assert cal is not None
        est.theta = est.theta_matrix = beam_angle(up, cal)
        est.tilt = axis_tilt(up, cal)
        est.gyro = rate is not None
        if fusion is not None:
            if rate is None:
                fusion.reset()  # a frame without: from the matrices again when one comes
            else:
                est.omega = axis_rate(rate, cal.axis_sensor_tuple)
                est.theta = fusion.update(est.t_us, est.theta_matrix, est.omega)

    def _debounce_tilt(self) -> None:
        est = self.est
        # Debounce: the median of the last few frames must exceed the tolerance,
        # so one glitch cannot trip it and quantisation noise cannot hide a lean.
        recent = self.tilt_recent
        recent.append(abs(est.tilt))
        median = sorted(recent)[len(recent) // 2]
        self.tilt_over = (
            len(recent) == recent.maxlen and math.degrees(median) > self.cfg.tilt_tol_deg
        )

    def set_calibration(self, cal: AxisCalibration) -> None:
        self.calibration = cal
        if self.fusion is not None:
            self.fusion.reset()
        rows = self.est.rows
        if rows is not None:  # this frame's angle, and rate: a PID seeded now starts on it
            self._update_angle(rows[2])

    def age_ns(self, now_ns: int) -> int:
        """Frame age, less the time the host itself was stalled since that frame
        arrived (a frame read just before a stall must not look stale after it)."""
        if self.est.rows is None:
            return 0
        arrival = self.est.arrival_ns
        if not self.stalls:  # the usual case: no stall since the latest frame
            return max(0, now_ns - arrival)
        stalled = sum(max(0, min(end, now_ns) - max(start, arrival)) for start, end in self.stalls)
        return max(0, now_ns - arrival - stalled)

    def note_stall(self, start_ns: int, end_ns: int) -> None:
        """The host did not run from ``start_ns`` to ``end_ns`` (a late cycle). Only
        the part after the latest frame's arrival is taken off that frame's age."""
        self.stalls.append((start_ns, end_ns))

    @property
    def content_since_ns(self) -> int:
        """When the frames' content last changed (their arrival)."""
        return self._raw_since_ns

    def content_frozen_ns(self, now_ns: int) -> int:
        return 0 if self._last_raw is None else now_ns - self._raw_since_ns


def slope(points: deque[tuple[float, float]]) -> float:
    """Least-squares slope of (t, y) points; 0 with fewer than two."""
    n = len(points)
    if n < 2:
        return 0.0
    t_sum = y_sum = 0.0
    for t, y in points:  # plain loops: this runs on every frame
        t_sum += t
        y_sum += y
    t_mean, y_mean = t_sum / n, y_sum / n
    num = den = 0.0
    for t, y in points:
        dt = t - t_mean
        num += dt * (y - y_mean)
        den += dt * dt
    return num / den if den > 0 else 0.0
