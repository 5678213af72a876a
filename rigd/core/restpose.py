"""The rest pose M1, from a beam that hangs still or swings about its bearing.

A still beam gives M1 as the seed's does: the mean pose over a short window in
which no frame is more than ``still_tol_deg`` from it. A beam that swings
(it does for over a minute after a nudge: the seed's decays at about 0.017 s⁻¹)
gives it too, without waiting: the swing is a rotation about the bearing, so its
mean pose over whole periods is the pose it hangs in.

The test works on "up" in sensor coordinates (row 3 of M), which the fusion's
heading drift leaves alone. Turning about the bearing moves it along one line
(the swing's direction, ⊥ the axis) for the small angles allowed; motion off
that line means the beam turns about more than one axis (someone handling it, a
stand being carried), which is not rest and never becomes a rest pose.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from rigd.config import CalibrationConfig
from rigd.core.orientation import Mat3, Vec3, angles_between, project_to_rotation
from rigd.core.safety import Refusal, RefusalCode
from rigd.units import NS

ANALYSE_EVERY_NS = NS // 20  # the swing is looked at 20 times a second, not every frame
_PERIOD_SPREAD = 1.25  # whole periods that differ more than this are not one swing
_SWING_OVER_NOISE = 3.0  # a swing's amplitude against the rms motion off its line


@dataclass(frozen=True, slots=True)
class Swing:
    """A regular swing about one axis, as measured over the window."""

    direction: Vec3  # unit, sensor coordinates: where "up" moves (⊥ the bearing axis)
    amplitude_deg: float  # √2 × the rms angle: a sine's amplitude
    off_axis_deg: float  # rms motion off the swing's line: noise, if it is one swing
    period_s: float | None  # the mean whole period, None until one is seen
    periods: int


@dataclass(frozen=True, slots=True)
class SwingFit:
    swing: Swing
    m1: Mat3 | None  # the mean pose over whole periods, once there is one
    refusal: Refusal | None  # why it is not a rest pose (None: no reason, or m1)


def fit_swing(
    t_s: npt.NDArray[np.float64], mats: npt.NDArray[np.float64], cfg: CalibrationConfig
) -> SwingFit:
    """Is the window one regular swing about one axis, and where does it hang?"""
    up = mats[:, 2, :]
    d = up - up.mean(axis=0)
    _, _, vt = np.linalg.svd(d, full_matrices=False)
    direction = vt[0]
    s = d @ direction  # the swing's angle about its mean, rad (small angles)
    off = d - np.outer(s, direction)
    off_deg = math.degrees(math.sqrt(float(np.mean(np.sum(off * off, axis=1)))))
    lo, hi = float(s.min()), float(s.max())
    # A sine's amplitude is √2 × its rms: unlike the peaks, noise adds only in quadrature.
    amp_deg = math.degrees(math.sqrt(2 * float(np.mean(s * s))))
    crossings = _upward_crossings(s - (hi + lo) / 2, max((hi - lo) / 8, 3 * math.radians(off_deg)))
    periods = np.diff(t_s[crossings]) if len(crossings) > 1 else np.empty(0)
    period = float(periods.mean()) if len(periods) else None
    swing = Swing(direction, amp_deg, off_deg, period, len(periods))
    values: dict[str, float | int | str] = {
        "swing_deg": round(amp_deg, 2),
        "off_axis_deg": round(off_deg, 2),
    }
    if off_deg > cfg.swing_off_axis_deg:
        values["accepts_deg"] = cfg.swing_off_axis_deg
        why = "the beam turns about more than one axis (handled, or the stand moved)"
        return SwingFit(swing, None, Refusal(RefusalCode.IRREGULAR_MOTION, why, values))
    if amp_deg < max(cfg.still_tol_deg / 2, _SWING_OVER_NOISE * off_deg):
        # No swing to speak of: motion the size of the noise, whose crossings and
        # direction are the noise's. Not at rest either (the still test said so).
        why = "the beam is not still, and moves too little to be a swing"
        return SwingFit(swing, None, Refusal(RefusalCode.NOT_AT_REST, why, values))
    if len(periods) == 0 or float(periods.max()) > _PERIOD_SPREAD * float(periods.min()):
        why = "the beam is not at rest, and no whole swing period yet"
        return SwingFit(swing, None, Refusal(RefusalCode.NOT_AT_REST, why, values))
    if amp_deg > cfg.swing_max_deg:
        values["accepts_deg"] = cfg.swing_max_deg
        why = "the beam swings too wide to find its rest pose"
        return SwingFit(swing, None, Refusal(RefusalCode.SWING_TOO_WIDE, why, values))
    whole = mats[crossings[0] : crossings[-1]]
    return SwingFit(swing, project_to_rotation(whole.mean(axis=0)), None)


def _upward_crossings(s: npt.NDArray[np.float64], hysteresis: float) -> list[int]:
    """The first sample at or above zero of each rise from below −h to above +h."""
    out: list[int] = []
    below, first_up = False, 0
    for i, v in enumerate(s.tolist()):  # 20 times a second, some hundred samples
        if v < 0.0:
            first_up = i + 1
        if v < -hysteresis:
            below = True
        elif v > hysteresis and below:
            out.append(first_up)
            below = False
    return out


class RestPose:
    """Frames at rest in, M1 out: still first (the seed's test), else a swing."""

    def __init__(self, cfg: CalibrationConfig) -> None:
        self.cfg = cfg
        self._still: deque[tuple[int, Mat3]] = deque()
        self._long: deque[tuple[int, Mat3]] = deque()
        self._next_fit_ns = 0
        self._still_rejected = False  # the still test had a whole window and said no
        self.fit: SwingFit | None = None  # the latest look at the swing
        self.swing: Swing | None = None  # the swing M1 came from (None: still)

    @property
    def refusal(self) -> Refusal | None:
        """Why there is no rest pose yet, as of the latest look at the swing."""
        return None if self.fit is None else self.fit.refusal

    def reset(self) -> None:
        self._still.clear()
        self._long.clear()
        self.fit = None

    def feed(self, t_ns: int, m: Mat3) -> Mat3 | None:
        """Add a frame; M1 once the beam is still, or has swung whole periods."""
        m1 = self._feed_still(t_ns, m)
        if m1 is not None or self.cfg.swing_max_deg <= 0:
            return m1
        win = self._long
        win.append((t_ns, m))
        while win[0][0] < t_ns - int(self.cfg.swing_window_s * NS):
            win.popleft()
        # A swing is looked for only where the still test has had its window and
        # said no: before, a beam at rest could pass noise off as a swing.
        if t_ns < self._next_fit_ns or not self._still_rejected:
            return None
        self._next_fit_ns = t_ns + ANALYSE_EVERY_NS
        t_s = np.array([t for t, _ in win], dtype=np.float64) / NS
        fit = self.fit = fit_swing(t_s, np.stack([w for _, w in win]), self.cfg)
        if fit.m1 is None:
            return None
        self.swing = fit.swing
        self.reset()
        return fit.m1

    def _feed_still(self, t_ns: int, m: Mat3) -> Mat3 | None:
        """The seed's test: a window in which no frame is far from its mean pose."""
        win = self._still
        win.append((t_ns, m))
        horizon = t_ns - int(self.cfg.still_window_s * NS)
        while win and win[0][0] < horizon:
            win.popleft()
        self._still_rejected = False
        if win[0][0] > horizon + NS // 50 or len(win) < 3:
            return None  # the window does not span the required time yet
        stack = np.stack([w for _, w in win])
        mean = project_to_rotation(stack.mean(axis=0))
        # Every frame's angle from the window's mean pose, all at once.
        if math.degrees(float(angles_between(stack, mean).max())) > self.cfg.still_tol_deg:
            self._still_rejected = True
            return None
        self.reset()
        return mean
