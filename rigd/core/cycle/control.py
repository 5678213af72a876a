"""The throttle: the lift's ramp, the setpoint's ramp, feed-forward and PID, the rest brake.

Which of them runs is the state's (the sequencer's); what they compute is here.
"""

from __future__ import annotations

import math

from rigd.config import RigConfig
from rigd.core.estimator import Estimate
from rigd.core.inputs import RunInputs
from rigd.core.pid import Pid, PidGains, PidTerms
from rigd.core.records import SetpointEvent
from rigd.core.restbrake import RestBrake
from rigd.core.safety import State
from rigd.core.setpoint import Ramp, SetpointProfile
from rigd.units import NS


class Controller:
    def __init__(self, cfg: RigConfig) -> None:
        self.cfg = cfg
        c = cfg.control
        self.pid = Pid(
            PidGains(c.kp, c.ki, c.kd, c.d_filter_hz, c.i_limit, i_band=math.radians(c.i_band_deg))
        )
        self.profile = SetpointProfile(c.setpoint_deg, c.profile)
        # The throttle that holds 90°: the model's when there is one, else ks.
        self._hover_gain = c.ks if cfg.model is None else cfg.model.hover_gain
        self.rest_brake = RestBrake(self._hover_gain, cfg.loop.rate_hz)
        self._setpoint_rate = math.radians(c.setpoint_rate_deg_s)
        self.ramp = Ramp(self._setpoint_rate)
        self.u = 0.0
        self.terms: PidTerms | None = None
        self.target: float | None = None  # the setpoint the ramp is heading for (rad)

    def feed_forward(self, setpoint: float) -> float:
        return self._hover_gain * math.sin(setpoint)

    def on_enter(self, st: State, est: Estimate, calibrated: bool) -> None:
        """A bumpless start of the PID where the beam is, on entering RUN or LANDING."""
        if st is State.RUN:
            self.ramp.reset(est.theta)
            ff = self.feed_forward(est.theta)
            self.pid.seed(self.u, est.theta, est.theta, est.omega, ff)
        elif st is State.LANDING:
            self.ramp.rate = math.radians(self.cfg.landing.rate_deg_s)
            if calibrated and self.terms is None:
                # Stopped straight out of the lift: land from where the beam is.
                ff = self.feed_forward(est.theta)
                self.ramp.reset(est.theta)
                self.pid.seed(self.u, est.theta, est.theta, est.omega, ff)

    def lift(self, in_state_s: float) -> float:
        """The lift: a throttle ramp up to its cap, before the axis is known."""
        cal = self.cfg.calibration
        return min(cal.lift_cap, cal.lift_ramp_per_s * in_state_s)

    def unwind(self, dt_s: float) -> float:
        """Landing straight out of the lift (no axis yet): the lift's ramp, down."""
        return max(0.0, self.u - self.cfg.calibration.lift_ramp_per_s * dt_s)

    def aim(
        self, run: RunInputs, running: bool, in_state_s: float, t_ns: int, cycle_index: int
    ) -> tuple[float, bool, SetpointEvent | None]:
        """Where the ramp heads, whether to rest, and the event of a new final value
        (replay measures each step by it). 0° when landing or resting, else the
        operator's or the experiment's target, else the profile's."""
        rest = running and run.rest
        target = 0.0
        if running and not rest:
            target = self.profile.target(in_state_s) if run.target_rad is None else run.target_rad
            rate = run.target_rate_rad_s
            self.ramp.rate = self._setpoint_rate if rate is None else rate
        if target == self.target:
            return target, rest, None
        self.target = target
        event: SetpointEvent = {
            "t": t_ns / NS,
            "kind": "setpoint",
            "cycle": cycle_index,
            "target": target,
            "from": self.ramp.value,
        }
        return target, rest, event

    def fly(self, target: float, rest: bool, est: Estimate, t_ns: int, dt_s: float) -> float:
        """The ramp's step toward the target, then the PID, or resting, the rest brake."""
        sp = self.ramp.step(target, dt_s)
        ff = self.feed_forward(sp)
        # Resting, the PID runs with a ceiling of 0, which holds its integrator at
        # zero at 0° (no feed-forward there), so that the hand-back is bumpless.
        self.terms = self.pid.update(sp, est.theta, est.omega, ff, dt_s, 0.0 if rest else None)
        if rest:
            return self.rest_brake.update(t_ns / NS, est.theta)
        self.rest_brake.reset()
        return self.terms.u
