"""Setpoint: a fixed angle or a profile of timed steps, approached at a bounded rate."""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Sequence

from .config import StepConfig


class SetpointProfile:
    """Target angle as a function of time since the run started (radians)."""

    def __init__(self, default_deg: float, steps: Sequence[StepConfig]) -> None:
        self._default = math.radians(default_deg)
        self._times = [s.t_s for s in steps]
        self._values = [math.radians(s.setpoint_deg) for s in steps]

    def target(self, t_run_s: float) -> float:
        k = bisect_right(self._times, t_run_s)
        return self._default if k == 0 else self._values[k - 1]


class Ramp:
    """Moves toward a target at most ``rate`` per second (radians)."""

    def __init__(self, rate_rad_s: float, start: float = 0.0) -> None:
        self.rate = rate_rad_s
        self.value = start

    def reset(self, value: float) -> None:
        self.value = value

    def step(self, target: float, dt_s: float) -> float:
        limit = self.rate * max(0.0, dt_s)
        delta = target - self.value
        self.value = target if abs(delta) <= limit else self.value + math.copysign(limit, delta)
        return self.value
