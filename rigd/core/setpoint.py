"""Setpoint: a fixed angle or a profile of timed steps, approached at a bounded rate;
and the operator's (``rigd ctl``), which overrides the config's while it is set."""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Sequence

from rigd.config import StepConfig
from rigd.units import NS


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


class RemoteSetpoint:
    """The operator's setpoint: one angle, or a profile timed from its arrival.
    ``None`` leaves the config's setpoint (or profile) in charge."""

    def __init__(self) -> None:
        self._fixed_rad: float | None = None
        self._t0_ns = 0
        self._profile: SetpointProfile | None = None
        self._first_step_s = 0.0

    def hold(self, deg: float) -> None:
        self._fixed_rad, self._profile = math.radians(deg), None

    def follow(self, steps: Sequence[StepConfig], t0_ns: int) -> None:
        # Before its first step, a profile holds whatever was asked before it.
        self._fixed_rad = self.target_rad(t0_ns)
        self._t0_ns = t0_ns
        self._profile = SetpointProfile(0.0, steps)  # its default is never reached
        self._first_step_s = steps[0].t_s

    def target_rad(self, t_ns: int) -> float | None:
        t_s = (t_ns - self._t0_ns) / NS
        if self._profile is None or t_s < self._first_step_s:
            return self._fixed_rad
        return self._profile.target(t_s)
