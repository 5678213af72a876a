"""Resting at 0°: the motor idle, except to brake the downswings of a swing.

At 0° nothing needs thrust, so a beam asked to rest gets none, and its
integrator is cleared. But a beam let go near 0° keeps swinging: the seed's
viscous decay (k_v/2J ≈ 0.017 s⁻¹) takes a minute to halve a swing, and no PID
can hold it still there, since thrust only pushes up and sensor noise through
the D term, rectified by the throttle's floor, keeps it jittering a degree up.
Thrust can still take energy out: on a downswing it opposes the motion. So
while resting the throttle is ``gain · (−ω − deadband)`` on downswings and 0
otherwise, with ω a least-squares slope over ``window_s`` of the angle (0.1 s:
the sensor's noise averaged down to about one deadband, lagging a swing of about
a second by well under a quarter period).
"""

from __future__ import annotations

from collections import deque

from rigd.core.estimator import slope

BRAKE_S = 0.3  # the gain is this times the hover gain: about critical damping on downswings
WINDOW_S = 0.1
DEADBAND_RAD_S = 0.02  # below this rate (a swing of ~0.2°), the motor stays off


class RestBrake:
    """Pure: fed the angle each cycle, gives the throttle while resting."""

    def __init__(self, hover_gain: float, rate_hz: float) -> None:
        # Throttle per rad/s of downswing. A throttle u shifts the beam's equilibrium
        # by about u / hover_gain rad, so scaling by the hover gain keeps the brake's
        # strength, relative to the beam, the same on every stand.
        self.gain = BRAKE_S * hover_gain
        self._angles: deque[tuple[float, float]] = deque(maxlen=max(2, round(WINDOW_S * rate_hz)))

    def reset(self) -> None:
        self._angles.clear()

    def update(self, t_s: float, theta_rad: float) -> float:
        self._angles.append((t_s, theta_rad))
        if len(self._angles) < self._angles.maxlen:  # type: ignore[operator]
            return 0.0  # not yet a full window: no rate to trust
        downswing = -slope(self._angles) - DEADBAND_RAD_S
        return min(1.0, self.gain * downswing) if downswing > 0.0 else 0.0
