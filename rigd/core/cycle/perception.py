"""What the wire says about the beam: frames decoded and tracked, the device's
STATUS, the axis calibration, the rate, and how late the host itself ran.

It decides nothing: the sequencer says which calibration phase a frame feeds,
and turns what is seen here into events.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterator, Sequence

from rigd.config import RigConfig
from rigd.core.estimator import AxisResult, Calibrator, FrameTracker, slope
from rigd.core.framelock import FrameLock
from rigd.core.fusion import AngleFusion
from rigd.core.protocol import Decoder, FrameType, Orientation, Status
from rigd.core.records import CalibrationEvent, LogEvent
from rigd.units import NS


class Perception:
    def __init__(self, cfg: RigConfig) -> None:
        self.period_ns = cfg.loop.period_ns
        self.decoder = Decoder()
        c = cfg.control
        self.rate_source = c.rate_source
        fusion = None if c.rate_source == "fit" else AngleFusion(c.fusion_tau_s)
        self.tracker = FrameTracker(cfg.safety, fusion)
        self.sends_rate: bool | None = None  # whether the frames carry a rate (None: no frame)
        # The rate (the D term's, and the logged omega): a least-squares slope through
        # the angle as each cycle saw it, not through the frames. Differencing two
        # ORIENT8 frames would turn one quantisation step into ±1.6 rad/s at 200 Hz,
        # hence a fit. Fitted over frames, a lost frame changed the fit's weights and
        # the rate's noise reached low frequencies, where the beam follows it (1 %
        # corrupted bytes made the hold 3× worse). Over cycles the fit is one fixed
        # filter whose integral is the angle's change, lost frame or not.
        self._cycle_angles: deque[tuple[float, float]] = deque(
            maxlen=cfg.control.rate_window_frames
        )
        self.calibrator = Calibrator(cfg.calibration)
        self.device_status: Status | None = None  # the device's latest STATUS frame
        self.device_status_ns = -1  # and when it arrived
        self.frame_type: str = cfg.serial.frame_type
        self._seen_type: FrameType | None = None  # the type of the frames arriving
        self._type_change: tuple[str, str] | None = None  # (was, now), until taken
        self._new_calibration: AxisResult | None = None  # decided, not yet logged
        self.missed_deadlines = 0
        self.lock = FrameLock(
            self.period_ns, cfg.loop.lock_bandwidth_hz, round(cfg.loop.lock_margin_us * 1000)
        )
        self.late_streak = 0

    def account_lateness(self, t_ns: int, late_ns: int) -> None:
        if late_ns > self.period_ns:
            self.missed_deadlines += late_ns // self.period_ns
            self.late_streak += 1
            # The host itself was not running: do not count that against the frames.
            self.tracker.note_stall(t_ns - late_ns, t_ns)
        else:
            self.late_streak = 0

    def frames(
        self, rx: Sequence[tuple[int, bytes]], cycle_index: int, events: list[LogEvent]
    ) -> Iterator[int]:
        """Decode the chunks; yield each valid orientation frame's arrival time,
        once the tracker has it (the caller looks at it before the next is read)."""
        for arrival_ns, chunk in rx:
            for frame in self.decoder.feed(chunk):
                if isinstance(frame, Orientation):
                    if frame.frame_type is not self._seen_type:
                        self._new_frame_type(frame, arrival_ns, cycle_index, events)
                    if (frame.rate_raw is not None) is not self.sends_rate:
                        self._rate_seen(frame, arrival_ns, cycle_index, events)
                    if self.tracker.feed(frame, arrival_ns):
                        self.lock.feed(arrival_ns, frame.t_us, frame.seq)
                        yield arrival_ns
                elif isinstance(frame, Status):
                    self.device_status, self.device_status_ns = frame, arrival_ns

    def _new_frame_type(
        self, frame: Orientation, arrival_ns: int, cycle_index: int, events: list[LogEvent]
    ) -> None:
        """The first frame's type wins over the config's, and says so; a later change
        is kept for the monitors (before the first arm it is a refusal)."""
        was, self._seen_type = self._seen_type, frame.frame_type
        seen = frame.frame_type.config_name
        if was is not None:
            self._type_change = (was.name, frame.frame_type.name)
            self.frame_type = seen
            return
        if seen == self.frame_type:
            return
        events.append(
            {
                "t": arrival_ns / NS,
                "kind": "notice",
                "cycle": cycle_index,
                "message": f"device sends {frame.frame_type.name}, "
                f"config says {self.frame_type.upper()}",
            }
        )
        self.frame_type = seen

    def _rate_seen(
        self, frame: Orientation, arrival_ns: int, cycle_index: int, events: list[LogEvent]
    ) -> None:
        """The frames began (or stopped) carrying the gyro's rate: one line says
        which rate the cycle flies on from here."""
        was, self.sends_rate = self.sends_rate, frame.rate_raw is not None
        if was is None and not self.sends_rate and self.rate_source == "fit":
            return  # nothing to say: as every run before the rate
        if self.sends_rate:
            flown = "the fit's (control.rate_source = fit)"
            if self.rate_source != "fit":
                flown = "the gyro's, and the angle fused with it"
            message = f"device sends its rate: the cycle flies on {flown}"
        else:
            message = "device sends no rate: the cycle flies on the fit's"
            if was:
                message = "device stopped sending its rate: the cycle flies on the fit's"
        note: LogEvent = {
            "t": arrival_ns / NS,
            "kind": "notice",
            "cycle": cycle_index,
            "message": message,
        }
        events.append(note)

    def take_type_change(self) -> tuple[str, str] | None:
        """A change of the frames' type since last asked: (was, now)."""
        change, self._type_change = self._type_change, None
        return change

    def restart_calibration(self) -> None:
        """Back to no rest pose and no axis (a refusal before the first arm)."""
        self.calibrator.reset()
        tracker = self.tracker
        tracker.calibration = None
        tracker.est.theta = tracker.est.tilt = tracker.est.theta_matrix = math.nan
        if tracker.fusion is not None:
            tracker.fusion.reset()
        tracker.tilt_recent.clear()
        tracker.tilt_over = False
        self._cycle_angles.clear()

    def still(self, arrival_ns: int) -> bool:
        """Feed the rest pose; true once the beam has been still long enough."""
        m = self.tracker.est.matrix
        assert m is not None
        return self.calibrator.feed_still(arrival_ns, m)

    def lift(self) -> AxisResult | None:
        """Feed the lift; once it is decided, a good axis becomes the calibration."""
        m = self.tracker.est.matrix
        assert m is not None
        had = self.tracker.calibration is not None
        res = self.calibrator.feed_lift(m)
        if res is not None and res.ok and not had:
            self.tracker.set_calibration(res.calibration)
            self._new_calibration = res
        return res

    def calibration_event(self, t_ns: int, cycle_index: int) -> CalibrationEvent | None:
        """The calibration decided since last asked, as its log event."""
        res, self._new_calibration = self._new_calibration, None
        if res is None:
            return None
        cal, swing = res.calibration, self.calibrator.rest.swing
        return {
            "t": t_ns / NS,
            "kind": "calibration",
            "cycle": cycle_index,
            "rest_up": [round(float(x), 6) for x in cal.up_rest_sensor],
            "axis_sensor": [round(float(x), 6) for x in cal.axis_sensor],
            "axis_tilt_deg": round(math.degrees(cal.axis_tilt_rad), 3),
            "lift_deg": round(math.degrees(cal.lift_rad), 3),
            "swing_deg": None if swing is None else round(swing.amplitude_deg, 3),
            "swing_period_s": None
            if swing is None or swing.period_s is None
            else round(swing.period_s, 4),
            "off_swing_deg": None if res.off_swing_deg is None else round(res.off_swing_deg, 3),
        }

    def lift_angle(self) -> float:
        """How far the beam has lifted from its rest pose (before the axis is known)."""
        m = self.tracker.est.matrix
        return self.calibrator.lift_angle(m) if m is not None else 0.0

    def fit_rate(self, t_ns: int) -> None:
        """The fit's rate, through the matrices' own angle; flown unless the gyro is."""
        est = self.tracker.est
        if self.tracker.calibration is not None and math.isfinite(est.theta_matrix):
            self._cycle_angles.append((t_ns / NS, est.theta_matrix))
            est.omega_fit = slope(self._cycle_angles)
            if not est.gyro:
                est.omega = est.omega_fit

    def armed_since(self, since_ns: int) -> bool:
        """A STATUS that arrived since ``since_ns`` reports the motor armed."""
        s = self.device_status
        return s is not None and s.armed and self.device_status_ns >= since_ns
