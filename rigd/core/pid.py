"""The seed's PID, done right: a tiny pure core with the measured dt passed in.

``u = P + I + D + FF`` with ``P = Kp·e``, ``I = ∫Ki·e dt`` (clamped, with
conditional integration as anti-windup: outside a band around the setpoint it
bleeds toward zero), ``D = −Kd·ω_f`` (derivative on the measurement, so a setpoint step does
not kick; ω low-pass filtered) and a feed-forward supplied by the caller. Output
clamped to [u_min, u_max], and the integrator to what keeps ``I + FF`` inside
that range; a caller may lower that range's ceiling for one step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class PidGains:
    kp: float
    ki: float
    kd: float
    d_filter_hz: float
    i_limit: float
    u_min: float = 0.0
    u_max: float = 1.0
    i_band: float = math.inf  # beyond this |error| (rad) the integrator bleeds to 0


@dataclass(frozen=True, slots=True)
class PidTerms:
    u: float
    p: float
    i: float
    d: float
    ff: float
    error: float
    saturated: bool  # the unclamped sum was outside [u_min, u_max]
    i_clamped: bool  # the integrator sat at its limit


def _clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


class Pid:
    def __init__(self, gains: PidGains) -> None:
        self.gains = gains
        self.i_term = 0.0
        self.rate_filtered = 0.0
        self._last: PidTerms | None = None

    def seed(self, u: float, setpoint: float, measurement: float, rate: float, ff: float) -> None:
        """Bumpless start: set the integrator so the next output equals ``u``."""
        g = self.gains
        self.rate_filtered = rate if math.isfinite(rate) else 0.0
        p = g.kp * (setpoint - measurement)
        d = -g.kd * self.rate_filtered
        self.i_term = self._clamp_i(u - p - d - ff, ff)

    def _clamp_i(self, i_term: float, ff: float, u_max: float | None = None) -> float:
        g = self.gains
        hi = g.u_max if u_max is None else u_max
        i_lo, i_hi = max(-g.i_limit, g.u_min - ff), min(g.i_limit, hi - ff)
        return _clamp(i_term, i_lo, max(i_lo, i_hi))

    def update(
        self,
        setpoint: float,
        measurement: float,
        rate: float,
        ff: float,
        dt_s: float,
        u_max: float | None = None,
    ) -> PidTerms:
        """One step. A non-finite input holds the last output and never reaches the
        integrator or the filter. ``u_max`` lowers the output's ceiling for this step;
        the integrator is held to it too (anti-windup), so a ceiling of 0 at a 0°
        setpoint (no feed-forward) leaves it cleared."""
        g = self.gains
        hi = g.u_max if u_max is None else max(g.u_min, min(g.u_max, u_max))
        # One sum instead of five checks: any NaN or infinity makes it non-finite.
        if not math.isfinite(setpoint + measurement + rate + ff + dt_s) or dt_s <= 0:
            last = self._last
            if last is None:
                return PidTerms(g.u_min, 0.0, self.i_term, 0.0, 0.0, 0.0, False, False)
            return last
        # First-order low-pass on the measured rate (the D filter).
        alpha = dt_s / (dt_s + 1.0 / (2.0 * math.pi * g.d_filter_hz))
        self.rate_filtered += alpha * (rate - self.rate_filtered)
        error = setpoint - measurement
        p = g.kp * error
        d = -g.kd * self.rate_filtered
        # Conditional integration: not further into a saturated output, and not
        # while far from the setpoint (a fast step would wind it up and overshoot).
        # There it bleeds toward zero instead, at the rate it integrates at the
        # band's edge: frozen, a trim left from the lift held a beam 2.3° above a
        # 0° target for a minute, an equilibrium it was not allowed to leave.
        unclamped = p + self.i_term + d + ff
        pushing_high = unclamped >= hi and error > 0
        pushing_low = unclamped <= g.u_min and error < 0
        if abs(error) >= g.i_band:
            bleed = g.ki * g.i_band * dt_s
            self.i_term -= _clamp(self.i_term, -bleed, bleed)
        elif not (pushing_high or pushing_low):
            self.i_term += g.ki * error * dt_s
        i_clamped = abs(self.i_term) >= g.i_limit
        # The integrator trims the feed-forward; it never asks for more than the
        # output can give at the setpoint. Holding at rest (ff = 0) it would
        # otherwise creep below zero on D-term noise while thrust cannot act, and
        # the next step would start with a deficit.
        self.i_term = self._clamp_i(self.i_term, ff, hi)
        total = p + self.i_term + d + ff
        u = _clamp(total, g.u_min, hi)
        terms = PidTerms(u, p, self.i_term, d, ff, error, u != total, i_clamped)
        self._last = terms
        return terms
