"""Disturbances while holding: a push, a gust, a hand on the beam.

A hold is a setpoint that has stopped moving, with the beam inside the band
around it (2 % of the angle from rest, as the step's settling band, and at least
``MIN_BAND_DEG``, so that a small angle's band is not narrower than ORIENT8's
quantisation) for ``QUIET_S``. A disturbance begins at the first sample outside
the band; it is over once the beam has been back inside for ``QUIET_S``, and its
recovery time runs to the first sample of that return (the step's settling
time, measured from the first sample out). Its peak is the largest deviation
from the setpoint, signed (+ above it). A setpoint that moves ends a hold and
the disturbance in it, which is then not recovered: a step is not one.

Only the running extremes are kept, so a log of any length costs constant memory.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from rigd.replay.steps import SETTLING

QUIET_S = 0.5
MIN_BAND_DEG = 0.5


def band_rad(setpoint_rad: float) -> float:
    return max(SETTLING * abs(setpoint_rad), math.radians(MIN_BAND_DEG))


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
    """Feed it every cycle (``holding``: the state is RUN); read :attr:`found`."""

    def __init__(self) -> None:
        self.found: list[dict[str, Any]] = []
        self._setpoint: float | None = None
        self._inside_since: float | None = None
        self._open: _Open | None = None

    def add(self, t: float, theta: float | None, setpoint: float | None, holding: bool) -> bool:
        """One cycle; True when a disturbance begins at it (the step it interrupts
        is over: its metrics must not count the push)."""
        if not holding or theta is None or setpoint is None or setpoint != self._setpoint:
            self.close()
            self._setpoint = setpoint if holding and theta is not None else None
            self._inside_since = None
            if self._setpoint is None:
                return False
        assert setpoint is not None and theta is not None
        band = band_rad(setpoint)
        err = theta - setpoint
        inside = abs(err) < band
        d = self._open
        if d is None:
            if inside:
                self._inside_since = t if self._inside_since is None else self._inside_since
            elif self._inside_since is not None and t - self._inside_since >= QUIET_S:
                self._open = _Open(t, setpoint, band, err, t)
                return True
            else:
                self._inside_since = None  # not yet holding: still settling from a step
            return False
        if abs(err) > abs(d.peak):
            d.peak, d.peak_t = err, t
        if not inside:
            d.back_t = None
        elif d.back_t is None:
            d.back_t = t
        elif t - d.back_t >= QUIET_S:
            self.found.append(d.metrics(recovered=True))
            self._open, self._inside_since = None, d.back_t  # holding again since then
        return False

    def close(self) -> None:
        """The hold ended (a new setpoint, a landing, the log's end)."""
        if self._open is not None:
            self.found.append(self._open.metrics(recovered=False))
            self._open = None
