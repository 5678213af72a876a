"""Disturbances while holding: a push, a gust, a hand on the beam.

A hold is a setpoint that has stopped moving, in RUN, with the beam inside the
band around it for ``QUIET_S``. The band is the settling band of the step that
reached the hold (2 % of its size, as in :mod:`.steps`), or 2 % of the angle from
rest where no step did; at least ``MIN_BAND_DEG`` either way, so that a small
step's band is not narrower than the measured angle's own noise (ORIENT8's
quantisation and the sensor's: peaks of 0.6–0.8° while holding still; with a
floor of 0.5° a 30° step's holds showed five "disturbances"). So a hold begins only
where its step has settled, and an underdamped tail is the step's, not a
disturbance. A disturbance begins at the first sample outside the band; it is
over once the beam has been back inside for ``QUIET_S``, and its recovery time
runs to the first sample of that return (the step's settling time, measured from
the first sample out). Its peak is the largest deviation from the setpoint,
signed (+ above it). A setpoint that moves, or a state other than RUN, ends a
hold and the disturbance in it, which is then not recovered: a step is not one.
Samples without an angle (a non-finite estimate) are skipped.

Only the running extremes are kept, so a log of any length costs constant memory.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from rigd.recording.steps import SETTLING

QUIET_S = 0.5
MIN_BAND_DEG = 1.0


def band_rad(size_rad: float) -> float:
    """The band for a hold reached by a step of ``size_rad`` (or that far from rest)."""
    return max(SETTLING * abs(size_rad), math.radians(MIN_BAND_DEG))


@dataclass
class _Open:
    t0: float
    target: float
    band: float
    peak: float = 0.0  # signed deviation with the largest magnitude
    peak_t: float = 0.0
    back_t: float | None = None  # the first sample of the current return inside

    def metrics(self, recovered: bool) -> dict[str, Any]:
        return {
            "t_start": self.t0,
            "target_deg": math.degrees(self.target),
            "band_deg": math.degrees(self.band),
            "peak_deviation_deg": math.degrees(self.peak),
            "peak_time_s": self.peak_t - self.t0,
            "recovery_s": None if not recovered or self.back_t is None else self.back_t - self.t0,
        }


class DisturbanceTracker:
    """Feed it every cycle; read :attr:`found`."""

    def __init__(self) -> None:
        self.found: list[dict[str, Any]] = []
        self._setpoint: float | None = None
        self._band = 0.0
        self._inside: tuple[float, float] | None = None  # (first, last) inside, this stretch
        self._open: _Open | None = None

    def add(
        self,
        t: float,
        theta: float | None,
        setpoint: float | None,
        holding: bool,
        step_rad: float | None = None,
    ) -> bool:
        """One cycle (``holding``: in RUN; ``step_rad``: the size of the step that
        set this setpoint, if one did). True when a disturbance begins at it: the
        step it interrupts is over, and its metrics must not count the push."""
        if holding and theta is None:
            return False
        if not holding or setpoint is None or setpoint != self._setpoint:
            self.close()
            self._setpoint = setpoint if holding else None
            if setpoint is not None:
                self._band = band_rad(setpoint if step_rad is None else step_rad)
            self._inside = None
            if self._setpoint is None:
                return False
        assert setpoint is not None and theta is not None
        err = theta - setpoint
        inside = abs(err) < self._band
        if self._open is None:
            return self._watch(t, err, inside)
        self._follow(t, err, inside)
        return False

    def _watch(self, t: float, err: float, inside: bool) -> bool:
        """Holding, or settling into it: True when a disturbance begins."""
        span = self._inside
        if inside:
            self._inside = (t, t) if span is None else (span[0], t)
            return False
        self._inside = None
        if span is None or span[1] - span[0] < QUIET_S:
            return False  # not yet holding: still settling from a step
        assert self._setpoint is not None
        self._open = _Open(t, self._setpoint, self._band, err, t)
        return True

    def _follow(self, t: float, err: float, inside: bool) -> None:
        d = self._open
        assert d is not None
        if abs(err) > abs(d.peak):
            d.peak, d.peak_t = err, t
        if not inside:
            d.back_t = None
        elif d.back_t is None:
            d.back_t = t
        elif t - d.back_t >= QUIET_S:
            self.found.append(d.metrics(recovered=True))
            self._open, self._inside = None, (d.back_t, t)  # holding again since then

    def close(self) -> None:
        """The hold ended (a new setpoint, a landing, the log's end)."""
        if self._open is not None:
            self.found.append(self._open.metrics(recovered=False))
            self._open = None
