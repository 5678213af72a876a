"""``rigd tune --fly``'s flight: a candidate's gains flown on the stand inside an
envelope around their own prediction, with the config's gains to fall back on.

The run climbs and holds the config's setpoint on the config's gains. First
the stand must hold it within a bound (a stand that cannot hold is no place to
try new gains: ArduPilot's proposal for its autotune). Then it rests at 0° as
``rigd experiment step-from-rest`` does, and flies the candidate: the step up
from rest, a hold, the step down, a hold. Each cycle the angle is checked
against the envelope: the prediction's least and greatest angle within
``slack_s`` of the moment, widened by ``band`` (a share of the step, at least
``band_min_deg``). Outside it, the next cycle flies the config's gains again
and lands, and the flight says which bound was crossed, when and by how much.
The candidate reaches the cycle as a run input (``RunInputs.gains``), so the
log replays exactly.
"""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right
from collections.abc import Sequence
from dataclasses import dataclass

from rigd.core.experiments import StepFromRest, _Requests
from rigd.core.records import CycleRecord


@dataclass(frozen=True)
class Envelope:
    """Where the angle may be, ``t_s`` after a step began: the predicted angles'
    least and greatest within ``slack_s`` of it, less and plus ``band_rad``."""

    t_s: Sequence[float]
    theta_rad: Sequence[float]
    slack_s: float
    band_rad: float

    def bounds(self, t_s: float) -> tuple[float, float]:
        lo_k = bisect_left(self.t_s, t_s - self.slack_s)
        hi_k = max(lo_k + 1, bisect_right(self.t_s, t_s + self.slack_s))
        near = self.theta_rad[min(lo_k, len(self.theta_rad) - 1) : hi_k]
        return min(near) - self.band_rad, max(near) + self.band_rad


@dataclass(frozen=True)
class Breach:
    phase: str  # "step up" or "step down"
    t_s: float  # since that step began
    theta_deg: float
    bound: str  # "upper" or "lower"
    bound_deg: float

    def line(self) -> str:
        by = abs(self.theta_deg - self.bound_deg)
        return (
            f"{self.phase}: {self.theta_deg:.1f}° at {self.t_s:.3f} s crossed the envelope's "
            f"{self.bound} bound {self.bound_deg:.1f}° by {by:.1f}°"
        )


@dataclass(frozen=True)
class FlightPlan:
    candidate: str  # the gains, as RunInputs.gains carries them (JSON)
    up_deg: float
    down_deg: float
    up: Envelope  # around the predicted step up, from rest
    down: Envelope  # around the predicted step down, from the hold
    hold_s: float = 2.0  # after each step
    hold_bound_deg: float = 5.0  # the check: the config's gains hold within this
    settle_s: float = 2.0  # in RUN before the check's window
    check_s: float = 2.0  # the check's window


class TuneFlight(_Requests):
    """The flight (module docstring). After it: ``refused`` (the hold check's
    reason), ``breach``, and the samples of each step flown (``steps``: phase →
    (t since the step, θ) pairs), for the caller to measure."""

    def __init__(self, plan: FlightPlan) -> None:
        super().__init__()
        self.plan = plan
        self.phase = "check"
        self.refused = ""
        self.breach: Breach | None = None
        self.steps: dict[str, list[tuple[float, float]]] = {"step up": [], "step down": []}
        self._rest = StepFromRest(plan.up_deg, hold_s=plan.hold_s)
        self._run_since: float | None = None
        self._worst_deg = 0.0
        self._step_at = 0.0

    def observe(self, record: CycleRecord) -> None:
        t, state, theta = record["t"], record["state"], record["theta"]
        if state == "FAULT":
            self.done, self.gains = True, ""
            return
        if state != "RUN" or theta is None or self.land:
            return
        if self.phase == "check":
            self._check(t, theta, record["setpoint"])
        elif self.phase == "rest":
            self._to_rest(record)
        else:
            self._fly(t, theta)

    def _check(self, t: float, theta: float, setpoint: float | None) -> None:
        plan = self.plan
        if self._run_since is None:
            self._run_since = t
        held_s = t - self._run_since
        if held_s < plan.settle_s or setpoint is None:
            return
        self._worst_deg = max(self._worst_deg, abs(math.degrees(theta - setpoint)))
        if self._worst_deg > plan.hold_bound_deg:
            self.refused = (
                f"the stand does not hold its setpoint on the config's gains: "
                f"{self._worst_deg:.1f}° off, bound {plan.hold_bound_deg:.1f}°"
            )
            self.land = True
        elif held_s >= plan.settle_s + plan.check_s:
            self.phase = "rest"

    @property
    def hold_check_deg(self) -> float:
        """The hold check's worst deviation (°)."""
        return self._worst_deg

    def _to_rest(self, record: CycleRecord) -> None:
        inner = self._rest
        inner.observe(record)
        self.target_rad, self.target_rate_rad_s = inner.target_rad, inner.target_rate_rad_s
        self.rest = inner.rest
        if inner.stepped_at is not None:  # at rest: the candidate flies the step
            self.phase, self._step_at = "step up", record["t"]
            self.gains = self.plan.candidate

    def _fly(self, t: float, theta: float) -> None:
        plan = self.plan
        since = t - self._step_at
        envelope = plan.up if self.phase == "step up" else plan.down
        self.steps[self.phase].append((since, theta))
        lo, hi = envelope.bounds(since)
        if not lo <= theta <= hi:
            bound, value = ("upper", hi) if theta > hi else ("lower", lo)
            self.breach = Breach(self.phase, since, math.degrees(theta), bound, math.degrees(value))
            self.gains, self.land = "", True  # the config's gains, from the next cycle
            return
        if since < plan.hold_s:
            return
        if self.phase == "step up":
            self.phase, self._step_at = "step down", t
            self.target_rad = math.radians(plan.down_deg)
        else:
            self.gains, self.land = "", True
