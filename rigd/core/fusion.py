"""The beam's angle and rate from a device that sends its gyro's rate.

The rate is the gyro's about the calibrated bearing axis, with no fit: the
device's mean rate over the interval since its previous frame, the rate that
carried that frame's matrix to this one's (docs/protocol.md, "The rate"). The
angle is a complementary filter of the two: the rate integrated between frames, pulled
toward the matrices' angle with time constant ``tau_s``. So the matrices set the
angle at low frequencies (no drift from a bias left in the gyro) and the gyro at
high ones (ORIENT8's 0.45° steps, and the matrix's own noise, never reach the
PID). PX4 and Betaflight close their rate loops on the gyro for the same reason:
a differentiated attitude lags and is noisy.

Pure: the frames' MCU time comes in as an argument.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from rigd.core.protocol import us_elapsed

# A gap longer than this between two frames (a stall, the device restarting) is
# not integrated across: the angle restarts from the matrices'.
MAX_GAP_S = 0.1


def axis_rate(rate_rad_s: Sequence[float], axis_sensor: Sequence[float]) -> float:
    """The rate about the bearing axis (rad/s, positive in the lift's direction):
    the gyro's sensor-axis rate projected on the axis in the sensor's coordinates.
    The calibration's axis turns M1 into M2 as a positive rotation, in the same
    sense as the gyro's rate (device-check's "rate against the matrices' rotation")."""
    return (
        rate_rad_s[0] * axis_sensor[0]
        + rate_rad_s[1] * axis_sensor[1]
        + rate_rad_s[2] * axis_sensor[2]
    )


def correction_gain(dt_s: float, tau_s: float) -> float:
    """The weight of a frame's matrix angle ``dt_s`` after the last: a first-order
    pull toward it with time constant ``tau_s`` (0 for a repeated t_us)."""
    return dt_s / (tau_s + dt_s)


def _wrapped(angle_rad: float) -> float:
    """The angle in (−π, π]."""
    return angle_rad - 2.0 * math.pi * math.floor((angle_rad + math.pi) / (2.0 * math.pi))


class AngleFusion:
    """A complementary filter of the matrices' angle and the gyro's rate."""

    def __init__(self, tau_s: float) -> None:
        self.tau_s = tau_s
        self.theta_rad = math.nan
        self.innovation_rad = 0.0  # the matrices' angle less the prediction, last frame
        self._t_us: int | None = None

    def reset(self) -> None:
        """Forget the past: the next frame's matrices set the angle."""
        self.theta_rad, self.innovation_rad, self._t_us = math.nan, 0.0, None

    def update(self, t_us: int, theta_matrix_rad: float, omega_rad_s: float) -> float:
        """One frame: its MCU time, the angle of its matrix, the rate about the axis.
        The rate is the interval's since the last frame, so the angle moves by it
        times the interval: the turn the device's own matrices made. (A trapezoid of
        two frames' rates would take the rate for the sample's: on the reference
        firmware, whose matrix integrates each reading over the interval before it,
        that put the fused angle 1.2° behind its matrices in a 900 °/s step.)"""
        last = self._t_us
        dt_s = math.inf if last is None else us_elapsed(t_us, last) / 1e6
        self._t_us = t_us
        if dt_s > MAX_GAP_S or not math.isfinite(self.theta_rad):
            self.theta_rad, self.innovation_rad = theta_matrix_rad, 0.0
            return self.theta_rad
        predicted = self.theta_rad + omega_rad_s * dt_s
        self.innovation_rad = _wrapped(theta_matrix_rad - predicted)
        gain = correction_gain(dt_s, self.tau_s)
        self.theta_rad = _wrapped(predicted + gain * self.innovation_rad)
        return self.theta_rad
