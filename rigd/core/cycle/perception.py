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
from rigd.core.protocol import Decoder, Orientation, Status
from rigd.core.records import LogEvent
from rigd.units import NS


class Perception:
    def __init__(self, cfg: RigConfig) -> None:
        self.period_ns = cfg.loop.period_ns
        self.decoder = Decoder()
        self.tracker = FrameTracker(cfg.safety)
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
        self.missed_deadlines = 0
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
                    if self.tracker.valid_frames == 0:  # the first valid frame still to come
                        self._note_frame_type(frame, arrival_ns, cycle_index, events)
                    if self.tracker.feed(frame, arrival_ns):
                        yield arrival_ns
                elif isinstance(frame, Status):
                    self.device_status, self.device_status_ns = frame, arrival_ns

    def _note_frame_type(
        self, frame: Orientation, arrival_ns: int, cycle_index: int, events: list[LogEvent]
    ) -> None:
        """The first valid frame's type wins over the config's, and says so."""
        seen = frame.frame_type.config_name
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

    def still(self, arrival_ns: int) -> bool:
        """Feed the rest pose; true once the beam has been still long enough."""
        m = self.tracker.est.matrix
        assert m is not None
        return self.calibrator.feed_still(arrival_ns, m)

    def lift(self) -> AxisResult | None:
        """Feed the lift; once it is decided, a good axis becomes the calibration."""
        m = self.tracker.est.matrix
        assert m is not None
        res = self.calibrator.feed_lift(m)
        if res is not None and res.ok:
            self.tracker.set_calibration(res.calibration)
        return res

    def lift_angle(self) -> float:
        """How far the beam has lifted from its rest pose (before the axis is known)."""
        m = self.tracker.est.matrix
        return self.calibrator.lift_angle(m) if m is not None else 0.0

    def fit_rate(self, t_ns: int) -> None:
        est = self.tracker.est
        if self.tracker.calibration is not None and math.isfinite(est.theta):
            self._cycle_angles.append((t_ns / NS, est.theta))
            est.omega = slope(self._cycle_angles)

    def armed_since(self, since_ns: int) -> bool:
        """A STATUS that arrived since ``since_ns`` reports the motor armed."""
        s = self.device_status
        return s is not None and s.armed and self.device_status_ns >= since_ns
