"""Experiments the daemon runs under the same safety state machine as any run.

An experiment watches each cycle's record and may ask for one thing the normal
run never does: to release the beam (cut the motor) while holding. It also
says when it is done. Everything else (calibration, lift, limits, faults) is
the ordinary run's.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Protocol

import numpy as np

from rigd.core.records import CycleRecord


class Experiment(Protocol):
    @property
    def release(self) -> bool: ...  # cut the motor while holding
    @property
    def target_rad(self) -> float | None: ...  # the setpoint, instead of the profile's
    @property
    def target_rate_rad_s(self) -> float | None: ...  # its ramp rate (None: the config's)
    @property
    def rest(self) -> bool: ...  # rest at 0°: motor idle but for braking a swing
    @property
    def land(self) -> bool: ...  # finished: land and disarm, then end the run
    @property
    def done(self) -> bool: ...  # end the run now (the motor is already off)
    @property
    def gains(self) -> str: ...  # gains to fly instead of the config's (JSON; "": its own)
    def observe(self, record: CycleRecord) -> None: ...


class _Requests:
    """What an experiment asks of the run; by default nothing."""

    def __init__(self) -> None:
        self.release = False
        self.done = False
        self.land = False
        self.target_rad: float | None = None
        self.target_rate_rad_s: float | None = None
        self.rest = False
        self.gains = ""


class _Window:
    """The (t, value) samples of the last ``span_s`` seconds."""

    def __init__(self, span_s: float) -> None:
        self.span_s = span_s
        self._points: deque[tuple[float, float]] = deque()

    def add(self, t: float, value: float) -> None:
        points = self._points
        points.append((t, value))
        while points and points[0][0] < t - self.span_s:
            points.popleft()

    @property
    def covered_s(self) -> float:
        return self._points[-1][0] - self._points[0][0] if self._points else 0.0

    def values(self) -> list[float]:
        return [v for _, v in self._points]


class FreeSwing(_Requests):
    """The seed's free swing, automated: hold still at the release angle, cut the
    motor, record the damped swing until it decays below ``decay_deg`` (over a
    window of ``decay_window_s``) or ``max_swing_s`` passes."""

    def __init__(
        self,
        release_deg: float = 40.0,
        hold_s: float = 2.0,
        still_tol_deg: float = 1.0,
        decay_deg: float = 1.0,
        decay_window_s: float = 2.0,
        max_swing_s: float = 60.0,
    ) -> None:
        self.release_rad = math.radians(release_deg)
        self.hold_s = hold_s
        self.still_tol = math.radians(still_tol_deg)
        self.decay = math.radians(decay_deg)
        self.decay_window_s = decay_window_s
        self.max_swing_s = max_swing_s
        super().__init__()
        self.released_at: float | None = None
        self._still_since: float | None = None
        self._recent = _Window(decay_window_s)

    def observe(self, record: CycleRecord) -> None:
        t, state, theta = record["t"], record["state"], record["theta"]
        if state == "FAULT" or theta is None:
            self.done = self.done or state == "FAULT"
            return
        if not self.release:
            self._watch_hold(t, state, theta)
        elif state == "DONE":
            self._watch_swing(t, theta)

    def _watch_hold(self, t: float, state: str, theta: float) -> None:
        holding = state == "RUN" and abs(theta - self.release_rad) < self.still_tol
        if not holding:
            self._still_since = None
        elif self._still_since is None:
            self._still_since = t
        elif t - self._still_since >= self.hold_s:
            self.release, self.released_at = True, t

    def _watch_swing(self, t: float, theta: float) -> None:
        self._recent.add(t, abs(theta))
        assert self.released_at is not None
        spanned = t - self.released_at > self.decay_window_s
        if (
            spanned and max(self._recent.values()) < self.decay
        ) or t - self.released_at > self.max_swing_s:
            self.done = True


class StepFromRest(_Requests):
    """A setpoint step from real rest, for checking a model and gains.

    After the climb, descend to 0° at ``descent_deg_s`` (slow enough for thrust
    to brake the fall). Held there by the PID the beam is not at rest (thrust
    cannot pull down; see :mod:`rigd.core.restbrake`), so once the ramp is down and
    the beam near 0°, ask the run to rest: the motor idles (armed, throttle 0,
    the integrator cleared) but for braking the swing's downswings. When the beam
    is still, command ``target`` for ``hold_s``, bumplessly from that state; then
    land. A step from a still-swinging beam would not be the step the gains were
    designed for. ``max_wait_s`` bounds the wait from the first cycle in RUN: the
    rest is asked by half of it whatever the beam does, and the step made by all
    of it."""

    def __init__(
        self,
        target_deg: float = 90.0,
        hold_s: float = 4.0,
        rest_tol_deg: float = 0.3,
        near_deg: float = 3.0,
        rest_s: float = 1.5,
        max_wait_s: float = 60.0,
        descent_deg_s: float = 20.0,
    ) -> None:
        self.target = math.radians(target_deg)
        self.hold_s, self.rest_s, self.max_wait_s = hold_s, rest_s, max_wait_s
        self.rest_tol, self.near_rad = math.radians(rest_tol_deg), math.radians(near_deg)
        super().__init__()
        self.target_rad = 0.0  # down to rest first, slowly
        self.target_rate_rad_s = math.radians(descent_deg_s)
        self.stepped_at: float | None = None
        self.rest_at: float | None = None  # when the run was asked to rest
        self._run_since: float | None = None
        self._smooth = _Window(0.1)  # the angle over 0.1 s: sensor noise averaged out
        self._recent = _Window(rest_s)  # its mean, over rest_s
        self._near = _Window(0.5)

    def observe(self, record: CycleRecord) -> None:
        t, state, theta = record["t"], record["state"], record["theta"]
        if state == "FAULT":
            self.done = True
            return
        if state != "RUN" or theta is None:
            return
        if self._run_since is None:
            self._run_since = t
        if self.stepped_at is not None:
            self.land = t - self.stepped_at >= self.hold_s
            return
        self._smooth.add(t, theta)
        smooth = self._smooth.values()
        self._recent.add(t, sum(smooth) / len(smooth))
        self._near.add(t, theta)
        if self.rest_at is None:
            self._watch_descent(t, record["setpoint"])
        elif self._at_rest(t) or t - self._run_since > self.max_wait_s:
            self.target_rad, self.stepped_at = self.target, t
            self.target_rate_rad_s = None  # the step at the config's ramp, as tuned
            self.rest = False

    def _watch_descent(self, t: float, setpoint: float | None) -> None:
        """Ask to rest once the ramp is down and the beam has been near 0° for half a
        second, or once half of ``max_wait_s`` is gone: a beam the control mode
        itself keeps swinging (the trajectory mode's bursts on a light beam) is never
        near for long, and a run of no duration then flew on for ever."""
        near = self._near
        settled = (
            setpoint == 0.0
            and near.covered_s >= 0.45
            and max(abs(v) for v in near.values()) < self.near_rad
        )
        assert self._run_since is not None
        if settled or t - self._run_since > 0.5 * self.max_wait_s:
            self.rest, self.rest_at = True, t

    def _at_rest(self, t: float) -> bool:
        """Resting for ``rest_s`` (more than a swing period), and the swing's
        amplitude over it (√2 × the standard deviation of the smoothed angle: a
        sine's) below ``rest_tol``, near 0°."""
        assert self.rest_at is not None
        if t - self.rest_at < 0.95 * self.rest_s:
            return False
        values = np.asarray(self._recent.values(), dtype=np.float64)
        amplitude = math.sqrt(2.0) * float(np.std(values))
        return amplitude < self.rest_tol and abs(float(np.mean(values))) < self.near_rad
