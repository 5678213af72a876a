"""Resting at 0°: the motor brakes a swing's downswings and nothing else."""

from __future__ import annotations

import math

from rigd.core.restbrake import DEADBAND_RAD_S, RestBrake

RATE_HZ = 200.0
WN = 6.7  # the seed's beam: √(m·g·l_m / J), rad/s


def test_brakes_only_on_downswings_and_takes_energy_out() -> None:
    """A 1° swing: thrust only while the beam moves down (the window's lag aside),
    and over a period the work it does on the beam is negative."""
    brake = RestBrake(hover_gain=0.097, rate_hz=RATE_HZ)
    amp = math.radians(1.0)
    work = 0.0
    for k in range(round(3 * RATE_HZ)):
        t = k / RATE_HZ
        u = brake.update(t, amp * math.sin(WN * t))
        rate = amp * WN * math.cos(WN * t)
        work += u * rate / RATE_HZ
        # the fit over 0.1 s lags the rate by 0.05 s: outside that, no thrust going up
        if math.cos(WN * (t - 0.05)) > 0.35:
            assert u == 0.0, t
    assert work < 0.0


def test_still_beam_gets_no_thrust() -> None:
    """At rest, or drifting slower than the deadband, the motor stays off; and
    nothing is commanded before the window is full."""
    brake = RestBrake(hover_gain=0.097, rate_hz=RATE_HZ)
    assert brake.update(0.0, 0.05) == 0.0
    brake.reset()
    for k in range(200):
        assert brake.update(k / RATE_HZ, 0.01 - 0.5 * DEADBAND_RAD_S * k / RATE_HZ) == 0.0
    brake.reset()
    assert brake.update(0.0, -1.0) == 0.0  # a fresh window after a reset
