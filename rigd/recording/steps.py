"""Step-response metrics, computed in one pass with python-control's definitions.

For a step that starts at angle θ0 with commanded final value θf, the response
is offset-corrected (``y = θ − θ0``, ``y_final = θf − θ0``) and measured as
``control.step_info`` does: rise time from the first sample at 10 % to the
first at 90 % of ``y_final``; settling time at the sample after the last one
outside ±2 % of ``y_final``; overshoot and undershoot in percent of
``y_final``; peak = max |y| and its time. Only the running extremes and
crossing indices are kept, so a step of any length costs constant memory.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

SETTLING = 0.02
RISE = (0.1, 0.9)


@dataclass
class StepTracker:
    t0: float
    theta0: float
    target: float
    landing: bool = False  # the ramp to rest on a stop, not a setpoint step
    tail_s: float = 0.5  # the steady-state error is the mean error over the last tail_s
    n: int = 0
    _t_lo: float | None = None
    _t_hi: float | None = None
    _settled_t: float | None = 0.0
    _peak: float = -1.0
    _peak_t: float = 0.0
    _max_signed: float = -math.inf
    _min_signed: float = math.inf
    _last_t: float = 0.0
    _tail: deque[tuple[float, float]] = field(default_factory=deque)

    @property
    def y_final(self) -> float:
        return self.target - self.theta0

    def add(self, t: float, theta: float) -> None:
        # With locals and no min/max calls: this runs once a cycle of every step, in
        # the daemon's log writer and in rigd replay (the values are the same).
        yf = self.target - self.theta0
        tr, y = t - self.t0, theta - self.theta0
        # the response and its size in the step's direction (sign flips are exact)
        sy, size = (y, yf) if yf >= 0 else (-y, -yf)
        if self._t_lo is None and sy - RISE[0] * size >= 0:
            self._t_lo = tr
        if self._t_hi is None and sy - RISE[1] * size >= 0:
            self._t_hi = tr
        if yf != 0 and abs(y / yf - 1) >= SETTLING:
            self._settled_t = None  # outside: settles no earlier than the next sample
        elif self._settled_t is None:
            self._settled_t = tr
        if abs(y) > self._peak:
            self._peak, self._peak_t = abs(y), tr
        if sy > self._max_signed:
            self._max_signed = sy
        if sy < self._min_signed:
            self._min_signed = sy
        self._last_t = tr
        tail = self._tail
        tail.append((tr, self.target - theta))
        oldest = tr - self.tail_s
        while tail[0][0] < oldest:
            tail.popleft()
        self.n += 1

    def metrics(self) -> dict[str, Any]:
        yf = self.y_final
        rise = (
            (self._t_hi - self._t_lo) if self._t_lo is not None and self._t_hi is not None else None
        )
        overshoot = 0.0
        if abs(self._max_signed) > abs(yf) and yf:
            overshoot = abs(100.0 * (abs(self._max_signed) - abs(yf)) / yf)
        undershoot = 0.0
        if self._min_signed < 0 and yf:
            undershoot = abs(100.0 * self._min_signed / yf)
        sse = sum(e for _, e in self._tail) / len(self._tail) if self._tail else None
        return {
            "t_start": self.t0,
            "landing": self.landing,
            "from_deg": math.degrees(self.theta0),
            "target_deg": math.degrees(self.target),
            "duration_s": self._last_t,
            "samples": self.n,
            "rise_time_s": rise,
            "settling_time_s": self._settled_t,
            "overshoot_pct": overshoot,
            "undershoot_pct": undershoot,
            "peak_deg": math.degrees(self._peak),
            "peak_time_s": self._peak_t,
            "steady_state_error_deg": None if sse is None else math.degrees(sse),
        }
